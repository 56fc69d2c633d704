//! The side-by-side table of an evaluation: the paper's geometric metrics of the planned and the
//! executed path, then what only execution and the film can tell.

use crate::eval::EvalMetrics;

/// One row: the metric, its planned (geometric) value and its executed value; a row measured
/// only on the execution leaves the planned column at "—".
#[derive(Debug, Clone, PartialEq)]
pub struct TableRow {
    /// What the row measures, with its unit.
    pub metric: String,
    /// On the planned path.
    pub planned: String,
    /// On the executed path and the film.
    pub executed: String,
}

fn row(metric: &str, planned: impl Into<String>, executed: impl Into<String>) -> TableRow {
    TableRow {
        metric: metric.to_string(),
        planned: planned.into(),
        executed: executed.into(),
    }
}

fn percent(share: f64) -> String {
    format!("{:.2} %", 100.0 * share)
}

const ONLY_EXECUTED: &str = "—";

/// The rows of `m`.
pub fn comparison_rows(m: &EvalMetrics) -> Vec<TableRow> {
    let (p, e) = (&m.planned, &m.executed);
    let pcd = |g: &crate::metrics::geometric::GeometricMetrics| {
        g.pcd.map_or("no reference".to_string(), |c| {
            format!("{:.3}", c.release_1e4_mean)
        })
    };
    let within = |j: Option<f64>| j.map_or("—".to_string(), |v| format!("{v:.3e}"));
    let film = &m.paint;
    let r = &m.execution.report;
    let t = &film.thickness;
    let mut rows = vec![
        row("PCD (×1e4 mean, vs reference)", pcd(p), pcd(e)),
        row(
            "overlap coverage (geometric, r = 0.1)",
            percent(p.coverage.across_strokes.overlap),
            percent(e.coverage.across_strokes.overlap),
        ),
        row(
            "area coverage (geometric, r = 0.1)",
            percent(p.coverage.across_strokes.area),
            percent(e.coverage.across_strokes.area),
        ),
        row(
            "jerk (paper)",
            format!("{:.3e}", p.jerk.paper),
            format!("{:.3e}", e.jerk.paper),
        ),
        row(
            "jerk within strokes",
            within(p.jerk.within_strokes),
            within(e.jerk.within_strokes),
        ),
        row(
            &format!(
                "thickness coverage (≥ {:.0} µm)",
                film.coverage.absolute_threshold_um
            ),
            ONLY_EXECUTED,
            percent(film.coverage.absolute),
        ),
        row(
            &format!(
                "thickness coverage (≥ {:.0} µm, relative)",
                film.coverage.relative_threshold_um
            ),
            ONLY_EXECUTED,
            percent(film.coverage.relative),
        ),
    ];
    if let (Some(share), Some(um)) = (film.coverage.reference_p10, film.coverage.reference_p10_um) {
        rows.push(row(
            &format!("thickness coverage (≥ reference p10 = {um:.1} µm)"),
            ONLY_EXECUTED,
            percent(share),
        ));
    }
    rows.extend([
        row(
            "area in spec",
            ONLY_EXECUTED,
            percent(film.coverage.in_spec),
        ),
        row(
            "area in spec at the best flow (what-if)",
            ONLY_EXECUTED,
            format!("{} at {:.2} × the flow ({:.0} cm³/min; film ≥ {:.0} µm on {})", percent(film.flow_fit.in_spec), film.flow_fit.scale, film.flow_fit.flow_cc_min, film.coverage.absolute_threshold_um, percent(film.flow_fit.thickness_coverage)),
        ),
        row(
            "film mean ± std (µm)",
            ONLY_EXECUTED,
            format!("{:.1} ± {:.1} (CoV {:.2})", t.mean_um, t.std_um, t.cov),
        ),
        row(
            "film min / p5 / p95 / max (µm)",
            ONLY_EXECUTED,
            format!(
                "{:.1} / {:.1} / {:.1} / {:.1}",
                t.min_um, t.p5_um, t.p95_um, t.max_um
            ),
        ),
        row(
            "transfer efficiency",
            ONLY_EXECUTED,
            percent(film.transfer_efficiency),
        ),
        row(
            "overspray (missed the part)",
            ONLY_EXECUTED,
            percent(film.overspray_share),
        ),
        row(
            "IK success",
            ONLY_EXECUTED,
            format!(
                "{} ({} unreachable)",
                percent(r.ik_success_rate),
                r.unreachable_poses
            ),
        ),
        row(
            "tracking error max / rms (mm)",
            ONLY_EXECUTED,
            format!(
                "{:.2} / {:.2}",
                r.max_tracking_error_m * 1e3,
                r.rms_tracking_error_m * 1e3
            ),
        ),
        row(
            "collision steps (while painting)",
            ONLY_EXECUTED,
            format!("{} ({})", r.collision_steps, r.collision_steps_painting),
        ),
        row(
            "film deposited in collision",
            ONLY_EXECUTED,
            percent(film.landed_in_collision_share),
        ),
        row(
            "joint-limit events",
            ONLY_EXECUTED,
            r.joint_limit_events.to_string(),
        ),
        row(
            "cycle time",
            ONLY_EXECUTED,
            format!("{:.1} s", r.cycle_time_s),
        ),
    ]);
    rows
}

/// `rows` as a Markdown table (also readable on a terminal).
pub fn markdown_table(rows: &[TableRow]) -> String {
    let w0 = rows
        .iter()
        .map(|r| r.metric.chars().count())
        .max()
        .unwrap_or(6)
        .max(6);
    let w1 = rows
        .iter()
        .map(|r| r.planned.chars().count())
        .max()
        .unwrap_or(7)
        .max(7);
    let w2 = rows
        .iter()
        .map(|r| r.executed.chars().count())
        .max()
        .unwrap_or(8)
        .max(8);
    let pad = |s: &str, w: usize| format!("{s}{}", " ".repeat(w.saturating_sub(s.chars().count())));
    let mut out = format!(
        "| {} | {} | {} |\n|{}|{}|{}|\n",
        pad("metric", w0),
        pad("planned", w1),
        pad("executed", w2),
        "-".repeat(w0 + 2),
        "-".repeat(w1 + 2),
        "-".repeat(w2 + 2)
    );
    for r in rows {
        out.push_str(&format!(
            "| {} | {} | {} |\n",
            pad(&r.metric, w0),
            pad(&r.planned, w1),
            pad(&r.executed, w2)
        ));
    }
    out
}
