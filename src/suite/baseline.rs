//! Comparing a suite's aggregates with a committed baseline: a metric that moved the wrong way by
//! more than its tolerance, a group that disappeared or more failed cases is a regression.

use std::fmt::Write as _;

use super::aggregate::AggregateRow;
use super::case::{Better, metric_direction};
use super::config::SuiteConfig;

/// One difference from the baseline.
#[derive(Debug, Clone, PartialEq)]
pub struct Change {
    /// `source/category/domain`.
    pub group: String,
    /// Metric name (or `failed`, `group`).
    pub metric: String,
    /// The baseline's value.
    pub baseline: f64,
    /// This run's value.
    pub now: f64,
    /// The allowance.
    pub allowed: f64,
    /// Worse beyond the allowance (else better beyond it).
    pub regressed: bool,
}

/// The comparison with a baseline.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Comparison {
    /// Metrics and groups that moved beyond their tolerance.
    pub changes: Vec<Change>,
    /// Metric values compared.
    pub compared: usize,
}

impl Comparison {
    /// Whether anything regressed.
    pub fn regressed(&self) -> bool {
        self.changes.iter().any(|c| c.regressed)
    }

    /// A readable report: a line per change, regressions first.
    pub fn report(&self) -> String {
        let mut out = String::new();
        let regressions = self.changes.iter().filter(|c| c.regressed).count();
        let _ = writeln!(
            out,
            "baseline: {} values compared, {} regressed, {} improved beyond tolerance",
            self.compared,
            regressions,
            self.changes.len() - regressions
        );
        let mut sorted: Vec<&Change> = self.changes.iter().collect();
        sorted.sort_by_key(|c| !c.regressed);
        for c in sorted {
            let tag = if c.regressed { "REGRESSED" } else { "improved " };
            if c.metric == "group" {
                let _ = writeln!(out, "  {tag} {}: in the baseline, missing from this run", c.group);
                continue;
            }
            let _ = writeln!(
                out,
                "  {tag} {} {}: baseline {} → now {} (Δ {:+.4e}, allowed ±{:.4e})",
                c.group,
                c.metric,
                fmt(c.baseline),
                fmt(c.now),
                c.now - c.baseline,
                c.allowed
            );
        }
        if !self.changes.iter().any(|c| !c.regressed) && regressions > 0 {
            let _ = writeln!(out, "(a change that is intended: rerun with the new numbers as the baseline)");
        }
        out
    }
}

fn fmt(v: f64) -> String {
    if v != 0.0 && (v.abs() < 1e-3 || v.abs() >= 1e5) {
        format!("{v:.4e}")
    } else {
        format!("{v:.4}")
    }
}

/// Compares `now` with `baseline` under `config`'s tolerances. Metrics without a better
/// direction (counts, timings) are not compared.
pub fn compare(config: &SuiteConfig, baseline: &[AggregateRow], now: &[AggregateRow]) -> Comparison {
    let mut out = Comparison::default();
    for b in baseline {
        let Some(n) = now.iter().find(|n| n.key() == b.key()) else {
            out.changes.push(Change {
                group: b.key(),
                metric: "group".into(),
                baseline: b.parts as f64,
                now: 0.0,
                allowed: 0.0,
                regressed: true,
            });
            continue;
        };
        out.compared += 1;
        if n.failed != b.failed {
            out.changes.push(Change {
                group: b.key(),
                metric: "failed".into(),
                baseline: b.failed as f64,
                now: n.failed as f64,
                allowed: 0.0,
                regressed: n.failed > b.failed,
            });
        }
        for (metric, bv) in &b.metrics {
            let Some(better) = metric_direction(metric) else {
                continue;
            };
            let Some(nv) = n.metrics.get(metric) else {
                out.changes.push(Change {
                    group: b.key(),
                    metric: metric.clone(),
                    baseline: bv.mean,
                    now: f64::NAN,
                    allowed: 0.0,
                    regressed: true,
                });
                continue;
            };
            out.compared += 1;
            let t = config.tolerance(metric);
            let allowed = t.abs.max(t.rel * bv.mean.abs());
            let gain = match better {
                Better::Higher => nv.mean - bv.mean,
                Better::Lower => bv.mean - nv.mean,
            };
            if gain.abs() > allowed {
                out.changes.push(Change {
                    group: b.key(),
                    metric: metric.clone(),
                    baseline: bv.mean,
                    now: nv.mean,
                    allowed,
                    regressed: gain < 0.0,
                });
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use super::*;
    use crate::suite::aggregate::MeanStd;

    fn group(coverage: f64, jerk: f64, failed: usize) -> AggregateRow {
        let m = |mean| MeanStd { mean, std: 0.0, seeds: 1 };
        AggregateRow {
            source: "policy".into(),
            category: "cuboids".into(),
            domain: "all".into(),
            parts: 2,
            failed,
            metrics: BTreeMap::from([
                ("overlap_coverage".to_string(), m(coverage)),
                ("jerk".to_string(), m(jerk)),
                ("poses".to_string(), m(1000.0)),
            ]),
        }
    }

    fn config() -> SuiteConfig {
        toml::from_str(
            r#"
            scene = "s.toml"
            [parts]
            procedural = [{ category = "cuboids", index = 0 }]
            [[sources]]
            name = "expert"
            kind = "expert"
            [tolerances]
            overlap_coverage = { abs = 0.01 }
            "#,
        )
        .unwrap()
    }

    #[test]
    fn only_moves_the_wrong_way_beyond_tolerance_regress() {
        let c = config();
        let base = vec![group(0.90, 0.05, 0)];
        // Within tolerance both ways: coverage −0.005 (allowed 0.01), jerk +1 % (allowed 2 %).
        let same = compare(&c, &base, &[group(0.895, 0.0505, 0)]);
        assert!(same.changes.is_empty() && !same.regressed());
        // Coverage down 0.02, jerk up 10 %: two regressions; poses are not compared.
        let worse = compare(&c, &base, &[group(0.88, 0.055, 0)]);
        assert!(worse.regressed());
        assert_eq!(worse.changes.len(), 2);
        assert!(worse.report().contains("REGRESSED policy/cuboids/all overlap_coverage: baseline 0.9000 → now 0.8800"));
        // Better beyond tolerance is reported but does not fail.
        let better = compare(&c, &base, &[group(0.95, 0.04, 0)]);
        assert!(!better.regressed() && better.changes.len() == 2);
        // A failed case more, or a missing group, regresses.
        assert!(compare(&c, &base, &[group(0.90, 0.05, 1)]).regressed());
        assert!(compare(&c, &base, &[]).regressed());
    }
}
