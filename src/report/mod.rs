//! What an evaluation leaves behind: the side-by-side table, the thickness PNG and the rerun log;
//! and the paper's tables from suites.

pub mod bar_chart;
pub mod curve_png;
pub mod figure;
pub mod paper_tables;
pub mod program_csv;
pub mod rrd;
pub mod runs_png;
pub mod table;
pub mod thickness_png;

pub use paper_tables::paper_tables_markdown;
pub use rrd::{RrdError, write_engines_rrd, write_loss_rrd, write_rrd};
pub use table::{TableRow, comparison_rows, markdown_table};
pub use figure::{Figure, PngError};
pub use thickness_png::write_thickness_png;
