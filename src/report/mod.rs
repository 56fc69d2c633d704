//! What an evaluation leaves behind: the side-by-side table, the thickness PNG and the rerun log.

pub mod rrd;
pub mod table;
pub mod thickness_png;

pub use rrd::{RrdError, write_loss_rrd, write_rrd};
pub use table::{TableRow, comparison_rows, markdown_table};
pub use thickness_png::{PngError, write_thickness_png};
