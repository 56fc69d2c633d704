//! The validation curve: a fixed set of parts the model never trains on, planned at every
//! checkpoint (K DDIM steps, the model's own stopping rule, no oracle), with the paper's
//! metrics and surface fidelity per category, logged against training CPU time. Design
//! decisions are taken on this curve at equal CPU time, not on the loss.
//!
//! The set is a dataset of its own (`covsim dataset generate --seed 1`): parts drawn from the
//! same generator as the training split with another seed, so disjoint from both the training
//! and the test split; all its samples (both its splits) are used.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::{GuidedOptions, PlanOptions, Policy, PolicyError, RepairReport, plan_meshes, plan_meshes_guided};
use crate::dataset::Category;
use crate::dataset::layout::open_dataset;
use crate::geometry::{Normalization, ScaleSource, TriMesh};
use crate::metrics::geometric::{GeometricOptions, geometric_metrics};
use crate::trajectory::Trajectory;

/// One validation part: its mesh, category and the expert's path (the PCD reference).
pub struct ValidationPart {
    /// Category.
    pub category: Category,
    /// Mesh, part frame, metres.
    pub mesh: TriMesh,
    /// The expert's demonstration.
    pub expert: Trajectory,
}

/// The validation parts of a dataset folder.
pub struct ValidationSet {
    /// Every sample of every category of the folder.
    pub parts: Vec<ValidationPart>,
}

impl ValidationSet {
    /// Every sample (both splits) of the dataset at `root`.
    pub fn load(root: &Path) -> Result<Self, PolicyError> {
        let err = |message: String| PolicyError::File {
            path: root.into(),
            message,
        };
        let mut parts = Vec::new();
        for dir in open_dataset(root).map_err(|e| err(e.to_string()))? {
            let category = Category::from_name(&dir.name).ok_or_else(|| err(format!("{}: not a covsim category", dir.name)))?;
            for id in dir.ids() {
                let sample = dir.load(id).map_err(|e| err(e.to_string()))?;
                parts.push(ValidationPart {
                    category,
                    mesh: sample.mesh,
                    expert: sample.trajectory,
                });
            }
        }
        if parts.is_empty() {
            return Err(err("no validation parts".into()));
        }
        Ok(Self { parts })
    }

    /// The parts of `categories` only (a model of some categories is validated on those).
    pub fn of_categories(mut self, categories: &[Category]) -> Self {
        self.parts.retain(|p| categories.contains(&p.category));
        self
    }
}

/// The means over one category's validation parts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CategoryValidation {
    /// The category.
    pub category: String,
    /// Parts.
    pub parts: usize,
    /// Parts the policy produced no path for (they count as 0 coverage).
    pub failed: usize,
    /// Overlap coverage across strokes, r = 0.1.
    pub overlap_coverage: f64,
    /// PCD against the expert (×1e4 mean form).
    pub pcd: f64,
    /// The paper's jerk.
    pub jerk: f64,
    /// Median distance of the path's points from the surface, mm.
    pub surface_median_mm: f64,
    /// Share of the path's points inside the part.
    pub inside_share: f64,
}

/// Plans every validation part with `policy` at `ddim_steps` (guided by `guided` when given) and
/// averages the metrics per category (categories in [`Category::ALL`] order).
pub fn validate(policy: &Policy, set: &ValidationSet, ddim_steps: usize, guided: Option<&GuidedOptions>) -> Result<Vec<CategoryValidation>, PolicyError> {
    let meshes: Vec<(&TriMesh, Category)> = set.parts.iter().map(|p| (&p.mesh, p.category)).collect();
    let options = PlanOptions {
        ddim_steps,
        ..Default::default()
    };
    // A guided path's surface figures are the network's, before the repair moved its poses.
    let paths: Vec<Option<(Trajectory, Option<RepairReport>)>> = match guided {
        Some(g) => plan_meshes_guided(policy, &meshes, &options, g)?.into_iter().map(|p| p.map(|p| (p.path, Some(p.repair)))).collect(),
        None => plan_meshes(policy, &meshes, &options)?.into_iter().map(|p| p.map(|p| (p, None))).collect(),
    };
    let mut rows = Vec::new();
    for category in Category::ALL {
        let mut sums = [0.0; 5];
        let (mut n, mut failed) = (0, 0);
        for (part, path) in set.parts.iter().zip(&paths).filter(|(p, _)| p.category == category) {
            n += 1;
            let Some((path, repair)) = path else {
                failed += 1;
                continue;
            };
            let normalization = Normalization::of_mesh(&part.mesh, ScaleSource::Category(category));
            let Ok(g) = geometric_metrics(&part.mesh, path, Some(&part.expert), &normalization, &GeometricOptions::default()) else {
                failed += 1;
                continue;
            };
            let pcd = g.pcd.as_ref().map_or(f64::NAN, |p| p.release_1e4_mean);
            let (surface_mm, inside) = repair.map_or((g.surface.median_mm, g.surface.inside_share), |r| (r.raw_surface_median_mm, r.raw_inside_share));
            for (s, v) in sums.iter_mut().zip([g.coverage.across_strokes.overlap, pcd, g.jerk.paper, surface_mm, inside]) {
                *s += v;
            }
        }
        if n == 0 {
            continue;
        }
        // Coverage over every part (a failed part covers nothing); the rest over planned ones.
        let planned = (n - failed).max(1) as f64;
        rows.push(CategoryValidation {
            category: category.name().to_string(),
            parts: n,
            failed,
            overlap_coverage: sums[0] / n as f64,
            pcd: sums[1] / planned,
            jerk: sums[2] / planned,
            surface_median_mm: sums[3] / planned,
            inside_share: sums[4] / planned,
        });
    }
    Ok(rows)
}

/// One point of the curve: a checkpoint's validation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CurvePoint {
    /// Optimiser step.
    pub step: usize,
    /// Training CPU time up to it, s (all threads; validation excluded).
    pub cpu_s: f64,
    /// Training wall time up to it, s.
    pub wall_s: f64,
    /// Mean training loss over the last 100 steps.
    pub loss: f64,
    /// Per category.
    pub categories: Vec<CategoryValidation>,
}

/// The curve of a model folder (`validation.jsonl`, one point per line), oldest first.
pub fn read_curve(out: &Path) -> Vec<CurvePoint> {
    std::fs::read_to_string(out.join("validation.jsonl"))
        .map(|text| text.lines().filter_map(|l| serde_json::from_str(l).ok()).collect())
        .unwrap_or_default()
}

/// Appends `point` to the curve of `out` and rewrites `validation.csv` (one row per checkpoint
/// and category) from the whole curve.
pub fn append_curve(out: &Path, point: &CurvePoint) -> Result<(), PolicyError> {
    let io = |path: &Path, e: std::io::Error| PolicyError::File {
        path: path.into(),
        message: e.to_string(),
    };
    let jsonl = out.join("validation.jsonl");
    let mut curve: Vec<CurvePoint> = read_curve(out).into_iter().filter(|p| p.step < point.step).collect();
    curve.push(point.clone());
    crate::atomic_write::write_atomically(&jsonl, |w| {
        for p in &curve {
            writeln!(w, "{}", serde_json::to_string(p).expect("serialisable"))?;
        }
        Ok(())
    })
    .map_err(|e| io(&jsonl, e))?;
    let csv = out.join("validation.csv");
    crate::atomic_write::write_atomically(&csv, |w| {
        writeln!(w, "step,cpu_s,wall_s,loss,category,parts,failed,overlap_coverage,pcd,jerk,surface_median_mm,inside_share")?;
        for p in &curve {
            for c in &p.categories {
                writeln!(
                    w,
                    "{},{:.1},{:.1},{:.6},{},{},{},{:.5},{:.3},{:.5},{:.2},{:.4}",
                    p.step, p.cpu_s, p.wall_s, p.loss, c.category, c.parts, c.failed, c.overlap_coverage, c.pcd, c.jerk, c.surface_median_mm, c.inside_share
                )?;
            }
        }
        Ok(())
    })
    .map_err(|e| io(&csv, e))
}

/// CPU time this process has used, all threads, s (Linux `/proc/self/stat`; `None` elsewhere).
pub fn process_cpu_s() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the command name (which may hold spaces) end with ')'.
    let rest = &stat[stat.rfind(')')? + 2..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    // utime and stime are fields 14 and 15 of the line, 12 and 13 after the name; in clock
    // ticks of 1/100 s on Linux.
    let ticks: f64 = fields.get(11)?.parse::<f64>().ok()? + fields.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_process_cpu_time_grows_with_work() {
        // Work until the clock has counted 0.2 s of CPU: on a loaded machine that takes longer
        // than 0.2 s of wall time, so the bound is on the wall time (a clock that never moves).
        let before = process_cpu_s().expect("Linux");
        let mut x = 0u64;
        let started = std::time::Instant::now();
        let mut after = before;
        while after - before < 0.2 && started.elapsed().as_secs_f64() < 30.0 {
            for _ in 0..100_000 {
                x = x.wrapping_mul(6364136223846793005).wrapping_add(1);
            }
            after = process_cpu_s().unwrap();
        }
        std::hint::black_box(x);
        assert!(after - before >= 0.2, "{before} → {after} in {:.1} s of wall time", started.elapsed().as_secs_f64());
    }

    #[test]
    fn the_curve_appends_replaces_later_points_and_writes_csv_rows_per_category() {
        let dir = tempfile::tempdir().unwrap();
        let point = |step: usize| CurvePoint {
            step,
            cpu_s: step as f64,
            wall_s: step as f64,
            loss: 0.1,
            categories: vec![CategoryValidation {
                category: "cuboids".into(),
                parts: 8,
                failed: 0,
                overlap_coverage: 0.9,
                pcd: 50.0,
                jerk: 0.05,
                surface_median_mm: 3.0,
                inside_share: 0.0,
            }],
        };
        append_curve(dir.path(), &point(1000)).unwrap();
        append_curve(dir.path(), &point(3000)).unwrap();
        // A resumed run from an earlier checkpoint replaces what came after it.
        append_curve(dir.path(), &point(2000)).unwrap();
        let steps: Vec<usize> = read_curve(dir.path()).iter().map(|p| p.step).collect();
        assert_eq!(steps, vec![1000, 2000]);
        let csv = std::fs::read_to_string(dir.path().join("validation.csv")).unwrap();
        assert_eq!(csv.lines().count(), 3);
        assert!(csv.lines().nth(2).unwrap().starts_with("2000,2000.0,2000.0,0.100000,cuboids,8,0,0.90000"));
    }
}
