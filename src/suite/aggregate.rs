//! Aggregates of a suite's rows: per source, category and domain (and `all` domains), each
//! metric averaged over the parts of each seed, then mean ± std over the seeds.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::record::CaseRecord;

/// Mean and sample standard deviation over seeds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MeanStd {
    /// Mean over seeds of the per-seed mean over parts.
    pub mean: f64,
    /// Sample standard deviation over seeds (0 with one seed).
    pub std: f64,
    /// Seeds that had a value.
    pub seeds: usize,
}

/// One aggregate row.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AggregateRow {
    /// Source name.
    pub source: String,
    /// Category.
    pub category: String,
    /// Domain (`in-domain`, `shifted`, `procedural`, or `all`).
    pub domain: String,
    /// Distinct parts.
    pub parts: usize,
    /// Cases that failed (no metrics).
    pub failed: usize,
    /// Metric name → mean ± std.
    pub metrics: BTreeMap<String, MeanStd>,
}

impl AggregateRow {
    /// The group's key: `source/category/domain`.
    pub fn key(&self) -> String {
        format!("{}/{}/{}", self.source, self.category, self.domain)
    }
}

/// Mean and sample standard deviation of `values`.
pub fn mean_std(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = if values.len() > 1 {
        values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    (mean, var.sqrt())
}

/// Aggregates `rows`, sorted by source, category, domain.
pub fn aggregate(rows: &[CaseRecord]) -> Vec<AggregateRow> {
    // (source, category, domain) → seed → metric → values over parts.
    type Groups<'a> = BTreeMap<(&'a str, &'a str, &'a str), BTreeMap<u64, BTreeMap<&'a str, Vec<f64>>>>;
    let mut groups: Groups = BTreeMap::new();
    let mut parts: BTreeMap<(&str, &str, &str), (Vec<&str>, usize)> = BTreeMap::new();
    for r in rows {
        for domain in [r.domain.as_str(), "all"] {
            let key = (r.source.as_str(), r.category.as_str(), domain);
            let p = parts.entry(key).or_default();
            if !p.0.contains(&r.part.as_str()) {
                p.0.push(&r.part);
            }
            if r.error.is_some() {
                p.1 += 1;
            }
            let seed = groups.entry(key).or_default().entry(r.seed).or_default();
            for (m, v) in &r.metrics {
                seed.entry(m).or_default().push(*v);
            }
        }
    }
    groups
        .into_iter()
        .map(|((source, category, domain), seeds)| {
            let mut per_metric: BTreeMap<&str, Vec<f64>> = BTreeMap::new();
            for metrics in seeds.values() {
                for (m, values) in metrics {
                    per_metric.entry(m).or_default().push(mean_std(values).0);
                }
            }
            let (part_ids, failed) = &parts[&(source, category, domain)];
            AggregateRow {
                source: source.to_string(),
                category: category.to_string(),
                domain: domain.to_string(),
                parts: part_ids.len(),
                failed: *failed,
                metrics: per_metric
                    .into_iter()
                    .map(|(m, means)| {
                        let (mean, std) = mean_std(&means);
                        (
                            m.to_string(),
                            MeanStd {
                                mean,
                                std,
                                seeds: means.len(),
                            },
                        )
                    })
                    .collect(),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(part: &str, domain: &str, seed: u64, jerk: f64) -> CaseRecord {
        CaseRecord {
            key: format!("cuboids/{part}/policy/{seed}"),
            category: "cuboids".into(),
            part: part.into(),
            domain: domain.into(),
            source: "policy".into(),
            seed,
            error: None,
            metrics: BTreeMap::from([("jerk".to_string(), jerk)]),
        }
    }

    #[test]
    fn seeds_are_averaged_over_parts_first_then_mean_and_std_over_seeds() {
        // Seed 0: parts 1, 3 → mean 2; seed 1: parts 3, 5 → mean 4. Mean 3, std √2.
        let rows = vec![
            row("a", "in-domain", 0, 1.0),
            row("b", "shifted", 0, 3.0),
            row("a", "in-domain", 1, 3.0),
            row("b", "shifted", 1, 5.0),
        ];
        let agg = aggregate(&rows);
        let all = agg.iter().find(|r| r.domain == "all").unwrap();
        assert_eq!(all.parts, 2);
        let jerk = all.metrics["jerk"];
        assert!((jerk.mean - 3.0).abs() < 1e-12);
        assert!((jerk.std - 2f64.sqrt()).abs() < 1e-12);
        assert_eq!(jerk.seeds, 2);
        let shifted = agg.iter().find(|r| r.domain == "shifted").unwrap();
        assert_eq!(shifted.parts, 1);
        assert!((shifted.metrics["jerk"].mean - 4.0).abs() < 1e-12);
    }
}
