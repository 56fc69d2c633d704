//! Training runs compared on their validation curves at an equal training budget: the design
//! decisions of the policy (the conditioning ablations) are taken here, not on the loss.
//!
//! A run is a `covsim train --validate` folder. Its curve is read at a budget by linear
//! interpolation between the two checkpoints around it, either in training CPU-seconds (the
//! fair measure when the variants cost differently per step) or in optimiser steps (the fair
//! measure between variants of the same cost whose runs saw different machine load, since the
//! CPU-seconds of a step vary with what else runs beside it).

use std::path::{Path, PathBuf};

use serde::Serialize;

use super::config::PolicyConfig;
use super::model::{PolicyError, PolicyMeta, read_json};
use super::train::{TrainOptions, read_train_options};
use super::validation::{CategoryValidation, CurvePoint, read_curve};

/// One training run: its settings and its validation curve.
#[derive(Debug, Clone)]
pub struct TrainingRun {
    /// The run folder.
    pub dir: PathBuf,
    /// Its settings.
    pub config: PolicyConfig,
    /// Its optimisation settings.
    pub options: TrainOptions,
    /// The categories it trained on.
    pub categories: Vec<String>,
    /// Its validation curve, oldest first.
    pub curve: Vec<CurvePoint>,
}

impl TrainingRun {
    /// The run in `dir`: config.json, train_state.json, meta.json and a validation curve with at
    /// least one point.
    pub fn load(dir: &Path) -> Result<Self, PolicyError> {
        let config: PolicyConfig = read_json(&dir.join("config.json"))?;
        let options = read_train_options(dir)?;
        let meta: PolicyMeta = read_json(&dir.join("meta.json"))?;
        let curve = read_curve(dir);
        if curve.is_empty() {
            return Err(PolicyError::File {
                path: dir.join("validation.jsonl"),
                message: "no validation curve: train with --validate".into(),
            });
        }
        Ok(Self {
            dir: dir.into(),
            config,
            options,
            categories: meta.categories,
            curve,
        })
    }

    /// Where the run ends: its last checkpoint's CPU-seconds and step.
    pub fn end(&self) -> (f64, usize) {
        let last = self.curve.last().expect("a loaded run has a curve");
        (last.cpu_s, last.step)
    }

    /// Training CPU-seconds per step over the curve.
    pub fn cpu_s_per_step(&self) -> f64 {
        let (cpu_s, step) = self.end();
        cpu_s / step.max(1) as f64
    }

    /// The settings in which this run differs from `baseline`, as `key = value` (the
    /// training categories too); empty when none.
    pub fn differences(&self, baseline: &TrainingRun) -> Vec<String> {
        let mut out = Vec::new();
        for (ours, theirs) in [
            (serde_json::to_value(&self.config), serde_json::to_value(&baseline.config)),
            (serde_json::to_value(&self.options), serde_json::to_value(&baseline.options)),
        ] {
            let (Ok(serde_json::Value::Object(ours)), Ok(serde_json::Value::Object(theirs))) = (ours, theirs) else {
                continue;
            };
            for (key, value) in &ours {
                // A run's length is its budget, not a design choice.
                if matches!(key.as_str(), "steps" | "checkpoint_every") {
                    continue;
                }
                if theirs.get(key) != Some(value) {
                    out.push(format!("{key} = {value}"));
                }
            }
        }
        if self.categories != baseline.categories {
            out.push(format!("categories = {}", self.categories.join(",")));
        }
        out
    }
}

/// The mean of the values (category, value) whose category is one of `categories`; `None` when
/// none is.
pub fn mean_over<'a>(values: impl IntoIterator<Item = (&'a str, f64)>, categories: &[String]) -> Option<f64> {
    let kept: Vec<f64> = values.into_iter().filter(|(c, _)| categories.iter().any(|k| k == c)).map(|(_, v)| v).collect();
    (!kept.is_empty()).then(|| kept.iter().sum::<f64>() / kept.len() as f64)
}

/// Which axis a budget is on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum BudgetAxis {
    /// Training CPU-seconds.
    CpuSeconds,
    /// Optimiser steps.
    Steps,
}

impl BudgetAxis {
    fn of(self, point: &CurvePoint) -> f64 {
        match self {
            Self::CpuSeconds => point.cpu_s,
            Self::Steps => point.step as f64,
        }
    }
}

/// One category's metrics interpolated at a budget.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CategoryAtBudget {
    /// The category.
    pub category: String,
    /// Overlap coverage, 0–1.
    pub overlap_coverage: f64,
    /// Surface median, mm.
    pub surface_median_mm: f64,
    /// Share of deposit points inside the part.
    pub inside_share: f64,
}

/// The curve of `run` at `budget` on `axis`, per category; `None` past the run's last checkpoint
/// or before its first. Exactly at a checkpoint it is that checkpoint's values.
pub fn at_budget(run: &TrainingRun, axis: BudgetAxis, budget: f64) -> Option<Vec<CategoryAtBudget>> {
    let curve = &run.curve;
    let i = curve.iter().position(|p| axis.of(p) >= budget)?;
    let after = &curve[i];
    if i == 0 && axis.of(after) > budget + 1e-9 {
        return None;
    }
    let (before, t) = if i == 0 || axis.of(after) == budget {
        (after, 0.0)
    } else {
        let before = &curve[i - 1];
        (before, (budget - axis.of(before)) / (axis.of(after) - axis.of(before)))
    };
    let lerp = |f: fn(&CategoryValidation) -> f64, a: &CategoryValidation, b: &CategoryValidation| f(a) + t * (f(b) - f(a));
    Some(
        after
            .categories
            .iter()
            .filter_map(|b| {
                let a = before.categories.iter().find(|c| c.category == b.category)?;
                Some(CategoryAtBudget {
                    category: b.category.clone(),
                    overlap_coverage: lerp(|c| c.overlap_coverage, a, b),
                    surface_median_mm: lerp(|c| c.surface_median_mm, a, b),
                    inside_share: lerp(|c| c.inside_share, a, b),
                })
            })
            .collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(step: usize, cpu_s: f64, coverage: f64) -> CurvePoint {
        CurvePoint {
            step,
            cpu_s,
            wall_s: cpu_s,
            loss: 0.1,
            categories: vec![CategoryValidation {
                category: "shelves".into(),
                parts: 8,
                failed: 0,
                overlap_coverage: coverage,
                pcd: 1.0,
                jerk: 0.01,
                surface_median_mm: 100.0 * (1.0 - coverage),
                inside_share: 0.1,
            }],
        }
    }

    fn run(curve: Vec<CurvePoint>) -> TrainingRun {
        TrainingRun {
            dir: "run".into(),
            config: PolicyConfig::default(),
            options: TrainOptions::default(),
            categories: vec!["shelves".into()],
            curve,
        }
    }

    #[test]
    fn the_curve_is_interpolated_between_checkpoints_and_absent_outside_them() {
        let r = run(vec![point(1000, 100.0, 0.5), point(2000, 300.0, 0.9)]);
        let at = |axis, b| at_budget(&r, axis, b).map(|v| v[0].overlap_coverage);
        assert_eq!(at(BudgetAxis::CpuSeconds, 100.0), Some(0.5));
        assert!((at(BudgetAxis::CpuSeconds, 250.0).unwrap() - 0.8).abs() < 1e-12);
        assert!((at(BudgetAxis::Steps, 1500.0).unwrap() - 0.7).abs() < 1e-12);
        assert_eq!(at(BudgetAxis::Steps, 2000.0), Some(0.9));
        assert_eq!(at(BudgetAxis::CpuSeconds, 301.0), None);
        assert_eq!(at(BudgetAxis::CpuSeconds, 50.0), None);
        let median = at_budget(&r, BudgetAxis::CpuSeconds, 200.0).unwrap()[0].surface_median_mm;
        assert!((median - 30.0).abs() < 1e-9, "{median}");
    }

    #[test]
    fn the_mean_is_over_the_named_categories_and_absent_without_them() {
        let values = [("windows", 1.0), ("shelves", 0.5), ("cuboids", 0.0)];
        let names = |n: &[&str]| n.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        assert_eq!(mean_over(values, &names(&["windows", "shelves"])), Some(0.75));
        assert_eq!(mean_over(values, &names(&["containers"])), None);
    }

    #[test]
    fn differences_name_the_changed_settings_but_not_the_length() {
        let base = run(vec![point(1000, 100.0, 0.5)]);
        let mut other = base.clone();
        other.config.local_points = 64;
        other.options.steps = 99;
        other.options.history_noise = 0.05;
        other.categories = vec!["windows".into()];
        assert_eq!(
            other.differences(&base),
            vec!["local_points = 64", "history_noise = 0.05", "categories = windows"]
        );
        assert!(base.differences(&base).is_empty());
    }
}
