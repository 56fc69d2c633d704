//! `covsim path`: trajectory file conversion and resampling.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, Subcommand};
use covsim::trajectory::{
    PaintNetVariant, PathFormat, PathWriteOptions, read_path, try_resample_equal_arc_length, write_path,
};

use super::positive_f64;

#[derive(Debug, Subcommand)]
pub enum PathCommand {
    /// Convert a path between PaintNet .txt (mm), CSV and NPY (m); formats follow the extensions.
    Convert(ConvertArgs),
}

#[derive(Debug, Args)]
pub struct ConvertArgs {
    /// Input path file.
    #[arg(long = "in")]
    input: PathBuf,
    /// Output path file (written atomically).
    #[arg(long = "out")]
    output: PathBuf,
    /// Input format [default: from the extension].
    #[arg(long, value_enum)]
    from: Option<PathFormat>,
    /// Output format [default: from the extension].
    #[arg(long, value_enum)]
    to: Option<PathFormat>,
    /// Orientation columns of a PaintNet output.
    #[arg(long, value_enum, default_value = "euler")]
    paintnet_variant: PaintNetVariant,
    /// Resample every stroke to this equal arc-length spacing, in millimetres.
    #[arg(long, value_parser = positive_f64)]
    resample_mm: Option<f64>,
}

pub fn run(cmd: &PathCommand) -> anyhow::Result<()> {
    match cmd {
        PathCommand::Convert(args) => {
            let mut path = read_path(&args.input, args.from)?;
            if let Some(mm) = args.resample_mm {
                // New poses have no planned speed: resampling would drop the plan without a word.
                anyhow::ensure!(
                    path.speed_scales().is_none() && path.flow_scales().is_none(),
                    "{}: the path carries a speed plan (speed_scale or flow_scale column), which resampling would lose; resample the path before planning its speeds (covsim eval --speed-plan)",
                    args.input.display()
                );
                path = try_resample_equal_arc_length(&path, mm * 1e-3, &format!("--resample-mm {mm}"))
                    .with_context(|| args.input.display().to_string())?;
            }
            let options = PathWriteOptions {
                format: args.to,
                paintnet_variant: args.paintnet_variant,
            };
            write_path(&path, &args.output, &options)?;
            eprintln!(
                "wrote {} ({} poses, {} strokes)",
                args.output.display(),
                path.len(),
                path.strokes().len()
            );
            Ok(())
        }
    }
}
