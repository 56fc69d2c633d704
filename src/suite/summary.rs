//! A suite's summary.md, summary.png and aggregate.csv.

use std::collections::BTreeSet;
use std::fmt::Write as _;
use std::path::Path;

use super::aggregate::{AggregateRow, MeanStd};
use super::case::METRICS;
use super::config::SuiteConfig;
use super::record::CaseRecord;
use crate::atomic_write::write_atomically;
use crate::report::bar_chart::{Bar, BarGrid, BarPanel, ValueFormat};

/// Metrics shown as percentages.
const SHARES: &[&str] = &[
    "overlap_coverage",
    "area_coverage",
    "ik_success",
    "executed_overlap_coverage",
    "thickness_coverage",
    "in_spec",
    "in_spec_best_flow",
    "transfer_efficiency",
    "overspray",
    "verdict_pass",
];

/// Columns of the summary tables, in order, where the rows have them.
const COLUMNS: &[&str] = &[
    "pcd",
    "overlap_coverage",
    "area_coverage",
    "jerk",
    "thickness_coverage",
    "in_spec",
    "in_spec_best_flow",
    "executed_jerk",
    "collision_steps",
    "ik_success",
    "poses",
];

/// `mean ± std` of one metric, percentages for shares.
pub fn format_mean_std(metric: &str, v: &MeanStd) -> String {
    let (scale, unit) = if SHARES.contains(&metric) { (100.0, " %") } else { (1.0, "") };
    let digits = |x: f64| {
        let a = x.abs();
        if a == 0.0 || a >= 100.0 {
            0
        } else if a >= 1.0 {
            2
        } else {
            4
        }
    };
    let (m, s) = (v.mean * scale, v.std * scale);
    let d = if SHARES.contains(&metric) { 1 } else { digits(m) };
    if v.seeds > 1 {
        format!("{m:.d$} ± {s:.d$}{unit}")
    } else {
        format!("{m:.d$}{unit}")
    }
}

/// The summary: a table per category and domain, a row per source.
pub fn summary_markdown(config: &SuiteConfig, rows: &[CaseRecord], aggregates: &[AggregateRow]) -> String {
    let mut out = String::from("# covsim suite\n\n");
    let failed: Vec<&CaseRecord> = rows.iter().filter(|r| r.error.is_some()).collect();
    let _ = writeln!(
        out,
        "{} cases ({} failed); seeds {:?}; execution {}; mean over the parts of each seed, then mean ± std over seeds.\n",
        rows.len(),
        failed.len(),
        config.seeds,
        if config.execution { "on" } else { "off (geometric metrics only)" }
    );
    let present: BTreeSet<&str> = aggregates.iter().flat_map(|a| a.metrics.keys().map(String::as_str)).collect();
    let columns: Vec<&str> = COLUMNS.iter().copied().filter(|c| present.contains(c)).collect();
    let groups: BTreeSet<(&str, &str)> = aggregates.iter().map(|a| (a.category.as_str(), a.domain.as_str())).collect();
    for (category, domain) in groups {
        let _ = writeln!(out, "## {category}, {domain}\n");
        let _ = write!(out, "| source | parts | failed |");
        for c in &columns {
            let _ = write!(out, " {c} |");
        }
        let _ = write!(out, "\n|---|---|---|");
        for _ in &columns {
            let _ = write!(out, "---|");
        }
        out.push('\n');
        for s in &config.sources {
            let Some(a) = aggregates
                .iter()
                .find(|a| a.source == s.name && a.category == category && a.domain == domain)
            else {
                continue;
            };
            let _ = write!(out, "| {} | {} | {} |", s.name, a.parts, a.failed);
            for c in &columns {
                let cell = a.metrics.get(*c).map_or("—".to_string(), |v| format_mean_std(c, v));
                let _ = write!(out, " {cell} |");
            }
            out.push('\n');
        }
        out.push('\n');
    }
    if !failed.is_empty() {
        out.push_str("## Failed cases\n\n");
        for r in failed {
            let _ = writeln!(out, "- `{}`: {}", r.key, r.error.as_deref().unwrap_or(""));
        }
        out.push('\n');
    }
    out.push_str("## Metrics\n\n");
    for (name, _, meaning) in METRICS {
        if present.contains(name) {
            let _ = writeln!(out, "- `{name}`: {meaning}");
        }
    }
    out
}

/// aggregate.csv: a row per group and metric.
pub fn write_aggregate_csv(path: &Path, aggregates: &[AggregateRow]) -> std::io::Result<()> {
    write_atomically(path, |w| {
        writeln!(w, "source,category,domain,parts,failed,metric,mean,std,seeds")?;
        for a in aggregates {
            for (m, v) in &a.metrics {
                writeln!(
                    w,
                    "{},{},{},{},{},{m},{},{},{}",
                    a.source, a.category, a.domain, a.parts, a.failed, v.mean, v.std, v.seeds
                )?;
            }
        }
        Ok(())
    })
}

/// The headline metrics of summary.png: name in the rows, label, how it is written.
const HEADLINE: &[(&str, &str, ValueFormat)] = &[
    ("overlap_coverage", "geometric coverage, %", ValueFormat::Percent),
    ("thickness_coverage", "film coverage, %", ValueFormat::Percent),
    ("in_spec", "film in spec, %", ValueFormat::Percent),
    ("jerk", "jerk", ValueFormat::Number),
];

/// summary.png's chart: a row per headline metric the suite has, a column per category, the
/// sources side by side (all domains), error bars ± std over seeds.
pub fn summary_chart(config: &SuiteConfig, aggregates: &[AggregateRow]) -> BarGrid {
    let all: Vec<&AggregateRow> = aggregates.iter().filter(|a| a.domain == "all").collect();
    let categories: BTreeSet<&str> = all.iter().map(|a| a.category.as_str()).collect();
    let sources: Vec<&str> = config
        .sources
        .iter()
        .map(|s| s.name.as_str())
        .filter(|s| all.iter().any(|a| a.source == *s))
        .collect();
    let mut panels = Vec::new();
    for (metric, label, format) in HEADLINE {
        if !all.iter().any(|a| a.metrics.contains_key(*metric)) {
            continue;
        }
        for category in &categories {
            let bars = sources
                .iter()
                .enumerate()
                .map(|(series, source)| {
                    let v = all
                        .iter()
                        .find(|a| a.source == *source && a.category == *category)
                        .and_then(|a| a.metrics.get(*metric));
                    Bar {
                        series,
                        mean: v.map_or(f64::NAN, |v| v.mean),
                        std: v.map_or(0.0, |v| v.std),
                        reference: None,
                    }
                })
                .collect();
            panels.push(BarPanel {
                title: format!("{category}: {}", label.split(',').next().unwrap_or(label)),
                axis: label.to_string(),
                format: *format,
                bars,
            });
        }
    }
    let seeds = config.seeds.len();
    BarGrid {
        title: format!(
            "covsim suite — mean over parts{}",
            if seeds > 1 { format!(", ± std over {seeds} seeds") } else { ", one seed".to_string() }
        ),
        series: sources.iter().map(|s| s.to_string()).collect(),
        reference_label: None,
        columns: categories.len().max(1),
        panels,
    }
}
