//! `covsim metrics`: the paper's geometric metrics, printed as a table or JSON.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use covsim::dataset::Category;
use covsim::geometry::{DegenerateFaces, MeshReadOptions, Normalization, ScaleSource, read_mesh};
use covsim::metrics::geometric::{GeometricMetrics, GeometricOptions, geometric_metrics};
use covsim::trajectory::{PathFormat, read_path};
use covsim::units::LengthUnit;
use serde::Serialize;

use super::positive_f64;

#[derive(Debug, Args)]
pub struct MetricsArgs {
    /// Part mesh (.obj, .stl, .ply, or the authors' .npz with mesh_vertices/mesh_faces).
    #[arg(long)]
    mesh: PathBuf,
    /// Path to evaluate (.txt PaintNet in mm, .csv or .npy in m).
    #[arg(long)]
    path: PathBuf,
    /// Reference path for PCD (same formats).
    #[arg(long)]
    reference: Option<PathBuf>,
    /// Spray radius for coverage, in normalised units.
    #[arg(long, default_value_t = 0.1, value_parser = positive_f64)]
    radius: f64,
    /// Normalisation scale in millimetres [default: the part's largest vertex distance from its
    /// vertex mean].
    #[arg(long, visible_alias = "scale", value_parser = positive_f64, conflicts_with = "category")]
    scale_mm: Option<f64>,
    /// Normalise with this category's scale (the authors' setting).
    #[arg(long, value_enum)]
    category: Option<Category>,
    /// Unit of the mesh file's coordinates.
    #[arg(long, value_enum, default_value = "mm")]
    mesh_unit: LengthUnit,
    /// Format of --path and --reference [default: from the extension].
    #[arg(long, value_enum)]
    path_format: Option<PathFormat>,
    /// Drop degenerate triangles instead of rejecting the mesh.
    #[arg(long)]
    drop_degenerate: bool,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

#[derive(Serialize)]
struct MetricsOutput<'a> {
    mesh: &'a std::path::Path,
    path: &'a std::path::Path,
    reference: Option<&'a std::path::Path>,
    scale_source: String,
    #[serde(flatten)]
    metrics: &'a GeometricMetrics,
}

pub fn run(args: &MetricsArgs) -> anyhow::Result<()> {
    let options = MeshReadOptions {
        unit: args.mesh_unit,
        degenerate_faces: if args.drop_degenerate {
            DegenerateFaces::Drop
        } else {
            DegenerateFaces::Reject
        },
    };
    let mesh = read_mesh(&args.mesh, &options)?;
    let path = read_path(&args.path, args.path_format)?;
    let reference = args
        .reference
        .as_deref()
        .map(|r| read_path(r, args.path_format))
        .transpose()?;
    let (source, scale_source) = match (args.scale_mm, args.category) {
        (Some(s), _) => (
            ScaleSource::Given { scale_m: s * 1e-3 },
            "given (--scale-mm)".to_string(),
        ),
        (None, Some(c)) => {
            if let Some(w) = Normalization::scale_warning(&mesh, c) {
                eprintln!("warning: {}: {w}", args.mesh.display());
            }
            (ScaleSource::Category(c), format!("category {}", c.name()))
        }
        (None, None) => (
            ScaleSource::PartRadius,
            "part radius (largest vertex distance from the mean)".into(),
        ),
    };
    let normalization = Normalization::of_mesh(&mesh, source);
    let metrics = geometric_metrics(
        &mesh,
        &path,
        reference.as_ref(),
        &normalization,
        &GeometricOptions {
            spray_radius: args.radius,
        },
    )
    .with_context(|| format!("{}", args.path.display()))?;
    if args.json {
        let out = MetricsOutput {
            mesh: &args.mesh,
            path: &args.path,
            reference: args.reference.as_deref(),
            scale_source,
            metrics: &metrics,
        };
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        print_table(args, &metrics, &scale_source);
    }
    Ok(())
}

fn print_table(args: &MetricsArgs, m: &GeometricMetrics, scale_source: &str) {
    let n = &m.normalization;
    println!("covsim metrics: the paper's geometric metrics, in normalised space");
    println!("  mesh       {} ({} faces)", args.mesh.display(), m.faces);
    println!(
        "  path       {} ({} poses, {} strokes)",
        args.path.display(),
        m.poses,
        m.strokes
    );
    if let Some(r) = &args.reference {
        println!("  reference  {}", r.display());
    }
    println!(
        "  normalised centre ({:.4}, {:.4}, {:.4}) m, scale {:.2} mm ({scale_source})",
        n.center_m[0],
        n.center_m[1],
        n.center_m[2],
        n.scale_m * 1e3
    );
    println!(
        "  spray radius {} normalised = {:.1} mm",
        m.spray_radius,
        m.spray_radius * n.scale_m * 1e3
    );
    println!();
    let row = |name: &str, value: String, note: &str| {
        println!("{}", format!("  {name:<36} {value:>14}  {note}").trim_end())
    };
    row("metric", "value".into(), "");
    if let Some(p) = &m.pcd {
        row(
            "PCD, release form (1e4 x mean)",
            format!("{:.4}", p.release_1e4_mean),
            "the paper's tables report this",
        );
        row(
            "PCD, paper's sum form",
            format!("{:.6}", p.paper_sum),
            "sums over both point sets",
        );
    }
    let pct = |v: f64| format!("{:.2} %", 100.0 * v);
    let c = &m.coverage;
    row(
        "overlap coverage, across strokes",
        pct(c.across_strokes.overlap),
        "segments join strokes (paper)",
    );
    row(
        "overlap coverage, within strokes",
        pct(c.within_strokes.overlap),
        "gun off between strokes",
    );
    row(
        "area coverage, across strokes",
        pct(c.across_strokes.area),
        "",
    );
    row(
        "area coverage, within strokes",
        pct(c.within_strokes.area),
        "",
    );
    row(
        "jerk (paper, whole sequence)",
        format!("{:.6e}", m.jerk.paper),
        "normalised units",
    );
    let within = m
        .jerk
        .within_strokes
        .map_or("n/a".into(), |j| format!("{j:.6e}"));
    row(
        "jerk, within strokes",
        within,
        "stroke-to-stroke jumps excluded",
    );
    let l = &m.length;
    row(
        "path length, within strokes",
        format!("{:.3}", l.within_strokes),
        &format!("normalised ({:.3} m)", l.within_strokes_m),
    );
    row(
        "path length, across strokes",
        format!("{:.3}", l.across_strokes),
        &format!("normalised ({:.3} m)", l.across_strokes_m),
    );
}
