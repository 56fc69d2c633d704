//! results/paper-tables.md: the paper's Tables I–IV on covsim's benchmark, from the aggregates of
//! a geometric suite (three seeds) and an execution suite, with the paper's numbers beside.

use std::fmt::Write as _;

use super::bar_chart::{Bar, BarGrid, BarPanel, ValueFormat};
use crate::suite::AggregateRow;
use crate::suite::summary::format_mean_std;

/// A paper cell: mean and the std it printed (if any).
type Cell = (f64, Option<f64>);

/// One method of the paper's Tables I and II: per category PCD, coverage (%), smoothness.
struct PaperMethod {
    name: &'static str,
    source: &'static str,
    cells: &'static [(Cell, Cell, f64)],
}

/// Table I of the paper (windows, cuboids, shelves).
const TABLE_I: &[PaperMethod] = &[
    PaperMethod {
        name: "Point-Wise",
        source: "point-wise",
        cells: &[((55.71, Some(3.10)), (96.49, Some(0.11)), 2.54), ((35.47, Some(0.22)), (98.73, Some(0.11)), 3.50), ((44.30, Some(0.59)), (92.96, Some(0.02)), 2.20)],
    },
    PaperMethod {
        name: "Multi-Path",
        source: "multi-path",
        cells: &[((264.69, Some(0.43)), (67.54, Some(0.13)), 1.69), ((297.40, Some(0.27)), (50.66, Some(0.15)), 3.30), ((491.86, Some(3.29)), (26.05, Some(0.32)), 0.72)],
    },
    PaperMethod {
        name: "PaintNet",
        source: "paintnet",
        cells: &[((694.88, Some(76.17)), (63.57, Some(0.16)), 1.37), ((689.84, Some(1.71)), (11.47, Some(0.14)), 1.32), ((744.64, Some(3.72)), (16.22, Some(0.80)), 0.26)],
    },
    PaperMethod {
        name: "3D-CovDiffusion",
        source: "covdiff",
        cells: &[((10.24, Some(0.49)), (99.91, Some(0.05)), 0.05), ((4.82, Some(0.14)), (98.88, Some(0.08)), 0.04), ((9.01, Some(0.30)), (95.03, Some(0.30)), 0.07)],
    },
];

/// Table II of the paper (containers, 70 train / 18 test).
const TABLE_II: &[PaperMethod] = &[
    PaperMethod { name: "Point-Wise", source: "point-wise", cells: &[((313.98, Some(2.47)), (82.86, Some(0.60)), 1.71)] },
    PaperMethod { name: "Multi-Path", source: "multi-path", cells: &[((1193.45, Some(5.97)), (14.12, Some(0.80)), 0.33)] },
    PaperMethod { name: "PaintNet", source: "paintnet", cells: &[((2621.26, Some(34.64)), (1.54, Some(0.25)), 0.17)] },
    PaperMethod { name: "3D-CovDiffusion", source: "covdiff-containers-70", cells: &[((622.16, Some(26.62)), (71.10, Some(1.22)), 0.04)] },
];

/// Tables III and IV of the paper (windows): name, source in covsim's suite (if run), PCD,
/// overlap coverage %, area coverage %, smoothness.
const TABLE_III: &[(&str, Option<&str>, f64, f64, f64, f64)] = &[
    ("PointNet", Some("windows-history"), 38.55, 77.49, 98.83, 0.0505),
    ("PointNet++", None, 31.77, 76.09, 99.23, 0.0522),
    ("Point Transformer", None, 25.25, 76.84, 98.71, 0.0490),
    ("3D-CovDiffusion encoder", None, 10.41, 75.95, 99.84, 0.0391),
];

const TABLE_IV: &[(&str, Option<&str>, f64, f64, f64, f64)] = &[
    ("Zero Traj.", Some("windows-zero-history"), 284.46, 64.10, 90.77, 0.1894),
    ("No Traj. (removed)", Some("windows-no-history"), 246.07, 71.82, 90.80, 0.1757),
    ("Previous Traj.", Some("windows-history"), 10.41, 75.95, 99.84, 0.0391),
];

/// Execution-aware columns: metric, header.
const EXECUTION: &[(&str, &str)] = &[
    ("thickness_coverage", "film ≥ 25 µm"),
    ("in_spec", "in spec"),
    ("executed_jerk", "executed jerk"),
    ("collision_steps_painting", "collisions painting"),
    ("ik_success", "IK"),
    ("verdict_pass", "verdict PASS"),
];

fn paper_cell(c: &Cell, percent: bool) -> String {
    let unit = if percent { " %" } else { "" };
    match c.1 {
        Some(s) => format!("{:.2} ± {s:.2}{unit}", c.0),
        None => format!("{:.2}{unit}", c.0),
    }
}

fn find<'a>(rows: &'a [AggregateRow], source: &str, category: &str) -> Option<&'a AggregateRow> {
    rows.iter().find(|r| r.source == source && r.category == category && r.domain == "all")
}

fn ours(rows: &[AggregateRow], source: &str, category: &str, metric: &str) -> String {
    find(rows, source, category)
        .and_then(|r| r.metrics.get(metric))
        .map_or("not run".into(), |v| format_mean_std(metric, v))
}

fn parts_note(rows: &[AggregateRow], source: &str, category: &str) -> String {
    find(rows, source, category).map_or(String::new(), |r| {
        let seeds = r.metrics.get("pcd").map_or(0, |v| v.seeds);
        let plural = if seeds == 1 { "" } else { "s" };
        format!("{} parts × {seeds} seed{plural}{}", r.parts, if r.failed > 0 { format!(", {} failed", r.failed) } else { String::new() })
    })
}

fn pcd_cov_smooth(
    out: &mut String,
    title: &str,
    methods: &[PaperMethod],
    extra: &[(&str, &str)],
    categories: &[&str],
    geometric: &[AggregateRow],
) {
    let _ = writeln!(out, "### {title}\n");
    let _ = write!(out, "| method |");
    for c in categories {
        let _ = write!(out, " {c} PCD | {c} coverage | {c} smoothness | {c} n |");
    }
    let _ = write!(out, "\n|---|");
    for _ in categories {
        let _ = write!(out, "---|---|---|---|");
    }
    out.push('\n');
    let mut sources: Vec<(&str, &str)> = methods.iter().map(|m| (m.name, m.source)).collect();
    sources.insert(1, ("Point-Wise, ordered like PaintNet", "point-wise-ordered"));
    sources.extend_from_slice(extra);
    sources.push(("expert demonstrations", "expert"));
    for (name, source) in sources {
        let _ = write!(out, "| {name} (covsim) |");
        for c in categories {
            let _ = write!(
                out,
                " {} | {} | {} | {} |",
                ours(geometric, source, c, "pcd"),
                ours(geometric, source, c, "area_coverage"),
                ours(geometric, source, c, "jerk"),
                parts_note(geometric, source, c)
            );
        }
        out.push('\n');
    }
    for m in methods {
        let _ = write!(out, "| {} (paper) |", m.name);
        for cell in m.cells {
            let _ = write!(out, " {} | {} | {:.2} | |", paper_cell(&cell.0, false), paper_cell(&cell.1, true), cell.2);
        }
        out.push('\n');
    }
    out.push('\n');
}

fn execution_table(out: &mut String, sources: &[(&str, &str)], categories: &[&str], execution: &[AggregateRow]) {
    let _ = write!(out, "Execution-aware (seed 0, `results/paper-execution`):\n\n| method | category |");
    for (_, h) in EXECUTION {
        let _ = write!(out, " {h} |");
    }
    let _ = write!(out, " n |\n|---|---|");
    for _ in EXECUTION {
        out.push_str("---|");
    }
    out.push_str("---|\n");
    for (name, source) in sources {
        for c in categories {
            if find(execution, source, c).is_none() {
                continue;
            }
            let _ = write!(out, "| {name} | {c} |");
            for (m, _) in EXECUTION {
                let _ = write!(out, " {} |", ours(execution, source, c, m));
            }
            let _ = writeln!(out, " {} |", find(execution, source, c).map_or(0, |r| r.parts));
        }
    }
    out.push('\n');
}

fn windows_table(out: &mut String, title: &str, rows: &[(&str, Option<&str>, f64, f64, f64, f64)], geometric: &[AggregateRow]) {
    let _ = writeln!(out, "### {title}\n");
    out.push_str("| variant | PCD covsim / paper | overlap coverage covsim / paper | area coverage covsim / paper | smoothness covsim / paper | n |\n|---|---|---|---|---|---|\n");
    for (name, source, pcd, overlap, area, jerk) in rows {
        let cell = |metric: &str| source.map_or("not run".to_string(), |s| ours(geometric, s, "windows", metric));
        let _ = writeln!(
            out,
            "| {name} | {} / {pcd:.2} | {} / {overlap:.2} % | {} / {area:.2} % | {} / {jerk:.4} | {} |",
            cell("pcd"),
            cell("overlap_coverage"),
            cell("area_coverage"),
            cell("jerk"),
            source.map_or(String::new(), |s| parts_note(geometric, s, "windows"))
        );
    }
    out.push('\n');
}

/// The tables as Markdown. `header` says how the suites were run and why ours differ.
pub fn paper_tables_markdown(header: &str, geometric: &[AggregateRow], execution: &[AggregateRow]) -> String {
    let mut out = String::from("# The paper's tables on covsim's benchmark\n\n");
    out.push_str(header);
    out.push('\n');
    let main = ["windows", "cuboids", "shelves"];
    let guided = ("covdiff-guided (coverage-aware planning, beyond the paper)", "covdiff-guided");
    pcd_cov_smooth(&mut out, "Table I — windows, cuboids, shelves", TABLE_I, &[guided], &main, geometric);
    let mut sources: Vec<(&str, &str)> = TABLE_I.iter().map(|m| (m.name, m.source)).collect();
    sources.insert(1, ("Point-Wise, ordered", "point-wise-ordered"));
    sources.push(guided);
    sources.push(("expert", "expert"));
    execution_table(&mut out, &sources, &main, execution);
    pcd_cov_smooth(&mut out, "Table II — containers, low data (covsim: 70 training parts for 3D-CovDiffusion)", TABLE_II, &[("3D-CovDiffusion, joint model", "covdiff"), guided], &["containers"], geometric);
    let mut sources: Vec<(&str, &str)> = TABLE_II.iter().map(|m| (m.name, m.source)).collect();
    sources.insert(1, ("Point-Wise, ordered", "point-wise-ordered"));
    sources.push(("3D-CovDiffusion, joint model", "covdiff"));
    sources.push(guided);
    sources.push(("expert", "expert"));
    execution_table(&mut out, &sources, &["containers"], execution);
    windows_table(&mut out, "Table III — geometry encoder (windows)", TABLE_III, geometric);
    windows_table(&mut out, "Table IV — history condition (windows)", TABLE_IV, geometric);
    let sources: Vec<(&str, &str)> = TABLE_IV.iter().filter_map(|(n, s, ..)| s.map(|s| (*n, s))).collect();
    execution_table(&mut out, &sources, &["windows"], execution);
    out.push_str(WHY_DIFFERENT);
    out
}

/// The sources of paper-tables.png, in legend order: name, source in the geometric suite.
const CHART_SOURCES: &[(&str, &str)] = &[
    ("Point-Wise", "point-wise"),
    ("Point-Wise, ordered", "point-wise-ordered"),
    ("Multi-Path", "multi-path"),
    ("PaintNet", "paintnet"),
    ("3D-CovDiffusion", "covdiff"),
    ("3D-CovDiffusion, 70 parts", "covdiff-containers-70"),
    ("covdiff-guided", "covdiff-guided"),
    ("expert", "expert"),
];

/// The paper's value of `source` on `category`: (PCD, coverage share, smoothness).
fn paper_values(source: &str, category: &str) -> Option<(f64, f64, f64)> {
    let (table, column) = match category {
        "windows" => (TABLE_I, 0),
        "cuboids" => (TABLE_I, 1),
        "shelves" => (TABLE_I, 2),
        "containers" => (TABLE_II, 0),
        _ => return None,
    };
    let method = table.iter().find(|m| m.source == source)?;
    let (pcd, coverage, smoothness) = method.cells[column];
    Some((pcd.0, coverage.0 / 100.0, smoothness))
}

/// paper-tables.png's chart (Tables I and II): per category, area coverage, PCD and smoothness
/// of every source the suite ran, ± std over seeds, with the paper's number as a black line on
/// the same method's bar.
pub fn paper_tables_chart(geometric: &[AggregateRow]) -> BarGrid {
    let categories = ["windows", "cuboids", "shelves", "containers"];
    let present: Vec<(usize, &str, &str)> = CHART_SOURCES
        .iter()
        .enumerate()
        .filter(|(_, (_, s))| geometric.iter().any(|r| r.source == *s))
        .map(|(i, (n, s))| (i, *n, *s))
        .collect();
    let metrics: [(&str, &str, ValueFormat, fn((f64, f64, f64)) -> f64); 3] = [
        ("area_coverage", "coverage, %", ValueFormat::Percent, |v| v.1),
        ("pcd", "PCD (×1e4 mean)", ValueFormat::Number, |v| v.0),
        ("jerk", "smoothness (jerk)", ValueFormat::Number, |v| v.2),
    ];
    let mut panels = Vec::new();
    for (metric, label, format, paper) in metrics {
        for category in categories {
            let bars: Vec<Bar> = present
                .iter()
                .enumerate()
                .filter(|(_, (_, _, source))| find(geometric, source, category).is_some())
                .map(|(series, (_, _, source))| {
                    let v = find(geometric, source, category).and_then(|r| r.metrics.get(metric));
                    Bar {
                        series,
                        mean: v.map_or(f64::NAN, |v| v.mean),
                        std: v.map_or(0.0, |v| v.std),
                        reference: paper_values(source, category).map(paper),
                    }
                })
                .collect();
            if bars.is_empty() {
                continue;
            }
            panels.push(BarPanel {
                title: format!("{category}: {}", label.split([',', '(']).next().unwrap_or(label).trim()),
                axis: label.to_string(),
                format,
                bars,
            });
        }
    }
    BarGrid {
        title: "The paper's Tables I–II on covsim's benchmark — mean over parts, ± std over seeds".into(),
        series: present.iter().map(|(_, n, _)| n.to_string()).collect(),
        reference_label: Some("the paper's value".into()),
        columns: 4,
        panels,
    }
}

/// What differs from the paper's setting by construction (the measured differences are in the
/// tables above and in the notes that cite them).
const WHY_DIFFERENT: &str = r#"## Where covsim's setting differs from the paper's, and why

- **Benchmark.** covsim's parts are procedural rectilinear solids (windows, cuboids, shelves,
  containers) with an expert raster path per planar region (`docs/dataset.md`), not the paper's
  scanned and designed parts with human demonstrations; the paper's numbers are beside ours for
  orientation, not as the same experiment.
- **Training budget.** Every model here was trained on 2 CPU cores for minutes to an hour
  (`models/README.md`: steps, wall time, loss); the paper trains 200 epochs on a GPU. The policy
  rows are those of undertrained models.
- **No ground truth at planning time.** The paper's evaluation starts each rollout from the ground
  truth's first token and stops it at the ground truth's length; covsim's policy rows start from zeros
  and stop at the policy's own progress channel (`covsim plan --oracle` measures the difference).
- **K = 10 DDIM steps** (the authors' release), not the paper's K = 100, for CPU time.
- **Baselines are covsim's re-implementations** (`src/baseline/`): set regressors with a Chamfer
  loss; Point-Wise keeps the network's output order (the paper's protocol: its coverage counts the
  segments between consecutive poses, so unordered poses cover a lot and jerk is large), PaintNet's
  segments are chained greedily by nearest neighbour; "Point-Wise, ordered" (covsim only) is the
  Point-Wise model with that chaining. Multi-Path samples the diffusion policy three times and
  keeps the best geometric coverage. They are smaller than the originals and trained as briefly.
- **Table III.** Only the PointNet encoder (covsim's default, DP3-style) is measured; PointNet++ and a
  point transformer were not trained (the CPU budget), and the paper does not describe its own
  encoder well enough to rebuild it.
- **Tables III–IV use windows-only models** trained alike (same steps, data, seed), with and without the
  history input; "zero" feeds zeros to the model trained with history.
- **Fewer test parts and seeds in the execution-aware tables** (seed 0, two parts per category, film
  refined to 30 mm) because each case runs the robot and the spray simulation. Point-Wise in output
  order is not executed: its poses in no order would be about a thousand one-pose strokes.
"#;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::suite::MeanStd;

    fn row(source: &str, category: &str, metrics: &[(&str, f64)]) -> AggregateRow {
        AggregateRow {
            source: source.into(),
            category: category.into(),
            domain: "all".into(),
            parts: 2,
            failed: 0,
            metrics: metrics.iter().map(|&(m, v)| (m.to_string(), MeanStd { mean: v, std: 0.0, seeds: 1 })).collect(),
        }
    }

    /// The execution-aware table gives every method's verdict pass rate, the expert's included,
    /// as a share of its cases.
    #[test]
    fn the_execution_table_has_a_verdict_pass_rate_per_method() {
        let execution = vec![
            row("expert", "cuboids", &[("thickness_coverage", 1.0), ("verdict_pass", 1.0)]),
            row("covdiff", "cuboids", &[("thickness_coverage", 0.9), ("verdict_pass", 0.5)]),
        ];
        let mut out = String::new();
        execution_table(&mut out, &[("Expert", "expert"), ("Ours", "covdiff")], &["cuboids"], &execution);
        assert!(out.contains("| verdict PASS |"), "{out}");
        assert!(out.contains("| Expert | cuboids | 100.0 % |") && out.contains(" 100.0 % | 2 |"), "{out}");
        assert!(out.contains("| Ours | cuboids | 90.0 % |") && out.contains(" 50.0 % | 2 |"), "{out}");
    }
}
