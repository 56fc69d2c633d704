//! Suite files (TOML): which parts, which path sources, which seeds, how each case is evaluated
//! and how far a metric may move before it counts as a regression.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::SuiteError;
use crate::dataset::Category;
use crate::dataset::layout::open_dataset;
use crate::scene::PartSource;
pub use super::source::{HistoryMode, SourceConfig, SourceKind};

/// The id of a case's part in rows and file names: the sample id, five digits for a procedural
/// part (as in a generated dataset), the file stem of a mesh.
pub fn part_id(part: &PartSource) -> String {
    match part {
        PartSource::Procedural { index, .. } => crate::dataset::generate::part_id(*index),
        PartSource::Dataset { id, .. } => id.clone(),
        PartSource::Mesh { file, .. } => file.file_stem().map_or(String::new(), |s| s.to_string_lossy().into_owned()),
    }
}

/// A suite file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SuiteConfig {
    /// Scene file per case, `{category}` replaced by the part's category; relative to the suite
    /// file. Its robot, gun, motion and film are used; its part is replaced by the case's.
    pub scene: String,
    /// Execute and paint every case (the execution-aware metrics). Without it only the paper's
    /// geometric metrics are computed.
    #[serde(default = "yes")]
    pub execution: bool,
    /// Write each executed case's rerun log to `logs/<case>.rrd` in the output folder (for
    /// `covsim view <out>`); needs `execution`. A cuboid case's log is about 6 MB.
    #[serde(default)]
    pub logs: bool,
    /// Write each case's planned path to `paths/<case>.csv` in the output folder (metres, part
    /// frame: `covsim eval --path` reads it back).
    #[serde(default)]
    pub paths: bool,
    /// Refine parts to this edge length for deposition, mm [default: the scene's].
    #[serde(default)]
    pub max_edge_mm: Option<f64>,
    /// Seeds (the policy's noise and point-cloud seed). Deterministic sources run the first only.
    #[serde(default = "seed_zero")]
    pub seeds: Vec<u64>,
    /// The parts.
    pub parts: PartSelection,
    /// The path sources, each a column of the comparison.
    pub sources: Vec<SourceConfig>,
    /// Regression tolerances per metric (see [`Tolerance`]); metrics not listed use
    /// [`Tolerance::default`].
    #[serde(default)]
    pub tolerances: BTreeMap<String, Tolerance>,
}

fn yes() -> bool {
    true
}

fn seed_zero() -> Vec<u64> {
    vec![0]
}

/// Which parts a suite runs on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PartSelection {
    /// A dataset root (relative to the suite file): its test split, in-domain vs geometry-shifted
    /// from its `geometry_shift.json`.
    #[serde(default)]
    pub data: Option<String>,
    /// Categories of `data` [default: all].
    #[serde(default)]
    pub categories: Vec<Category>,
    /// At most this many test parts per category of `data`, in split order.
    #[serde(default)]
    pub per_category: Option<usize>,
    /// Per-category limits that replace `per_category` (e.g. `{ containers = 18 }`).
    #[serde(default)]
    pub limits: BTreeMap<Category, usize>,
    /// Procedural parts, generated on the fly as `covsim dataset generate --seed 0` would.
    #[serde(default)]
    pub procedural: Vec<ProceduralPart>,
    /// A folder of the user's meshes (relative to the suite file): `<category>/<name>.obj|stl|ply`,
    /// each a part of that category (its scale normalises it), with no expert path: a suite of
    /// them has no expert source and no PCD. Group `meshes` in the aggregates.
    #[serde(default)]
    pub meshes: Option<String>,
    /// Unit of the files in `meshes`.
    #[serde(default = "millimetres")]
    pub meshes_unit: crate::units::LengthUnit,
}

fn millimetres() -> crate::units::LengthUnit {
    crate::units::LengthUnit::Millimetre
}

/// The mesh parts of the folder `root` (`<category>/<name>.obj|stl|ply`), sorted by category and
/// name; a folder that is not a category is an error naming it.
fn mesh_parts(root: &Path, unit: crate::units::LengthUnit, categories: &[Category]) -> Result<Vec<PartSource>, SuiteError> {
    let io = |path: &Path, source: std::io::Error| SuiteError::Io { path: path.to_path_buf(), source };
    let mut parts = Vec::new();
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(root).map_err(|e| io(root, e))?.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.is_dir()).collect();
    dirs.sort();
    for dir in dirs {
        let name = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let category = Category::from_name(&name).ok_or_else(|| SuiteError::Config {
            path: dir.clone(),
            message: format!("`{name}` is not a category (windows, cuboids, shelves, containers): [parts] meshes holds one folder per category"),
        })?;
        if !categories.is_empty() && !categories.contains(&category) {
            continue;
        }
        let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
            .map_err(|e| io(&dir, e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| ["obj", "stl", "ply"].contains(&x.to_string_lossy().to_lowercase().as_str())))
            .collect();
        files.sort();
        // Case keys are `category/stem/…`: two files of one stem would share their rows and files.
        if let Some(w) = files.windows(2).find(|w| w[0].file_stem() == w[1].file_stem()) {
            return Err(SuiteError::Config {
                path: w[1].clone(),
                message: format!("has the same name as {} (a part's name is its file stem)", w[0].display()),
            });
        }
        parts.extend(files.into_iter().map(|file| PartSource::Mesh { file, unit, category }));
    }
    if parts.is_empty() {
        return Err(SuiteError::Config {
            path: root.to_path_buf(),
            message: "no meshes (.obj, .stl, .ply) in its category folders".into(),
        });
    }
    Ok(parts)
}

/// A procedural part of a suite.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProceduralPart {
    /// Category.
    pub category: Category,
    /// Index within the category.
    pub index: usize,
    /// Dataset seed.
    #[serde(default)]
    pub seed: u64,
    /// Its group in the aggregates (`in-domain`, `shifted`, …).
    #[serde(default = "unknown_domain")]
    pub domain: String,
}

fn unknown_domain() -> String {
    "procedural".into()
}

/// How far a metric may move the wrong way before it is a regression: more than
/// `max(abs, rel × |baseline|)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Tolerance {
    /// Absolute allowance.
    #[serde(default)]
    pub abs: f64,
    /// Allowance relative to the baseline's value.
    #[serde(default)]
    pub rel: f64,
}

impl Default for Tolerance {
    /// 2 % of the baseline's value, at least 1e-6.
    fn default() -> Self {
        Self { abs: 1e-6, rel: 0.02 }
    }
}

/// One evaluation: a part, a source, a seed.
#[derive(Debug, Clone, PartialEq)]
pub struct Case {
    /// The part (a procedural part or a dataset sample).
    pub part: PartSource,
    /// Its aggregate group.
    pub domain: String,
    /// Index into [`SuiteConfig::sources`].
    pub source: usize,
    /// Seed.
    pub seed: u64,
}

impl Case {
    /// The case's unique key in rows: `category/id/source/seed`.
    pub fn key(&self, config: &SuiteConfig) -> String {
        format!(
            "{}/{}/{}/{}",
            self.part.category().name(),
            part_id(&self.part),
            config.sources[self.source].name,
            self.seed
        )
    }
}

/// A shard of a suite: cases `i, i + n, i + 2n, …` (0-based), as a Slurm array index or a
/// Kubernetes job completion index gives it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// This shard, 0-based.
    pub index: usize,
    /// Shards in all.
    pub count: usize,
}

impl std::str::FromStr for Shard {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("'{s}' is not a shard: expected i/n with 0 ≤ i < n, e.g. 0/4");
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let (index, count): (usize, usize) = (i.trim().parse().map_err(|_| bad())?, n.trim().parse().map_err(|_| bad())?);
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Self { index, count })
    }
}

impl SuiteConfig {
    /// Reads and checks a suite file.
    pub fn load(path: &Path) -> Result<Self, SuiteError> {
        let text = std::fs::read_to_string(path).map_err(super::io(path))?;
        let config: Self = toml::from_str(&text).map_err(|e| SuiteError::Config {
            path: path.into(),
            message: e.to_string(),
        })?;
        config.validate().map_err(|message| SuiteError::Config {
            path: path.into(),
            message,
        })?;
        Ok(config)
    }

    fn validate(&self) -> Result<(), String> {
        if self.sources.is_empty() {
            return Err("no [[sources]]".into());
        }
        if self.seeds.is_empty() {
            return Err("seeds is empty".into());
        }
        let mut names: Vec<&str> = self.sources.iter().map(|s| s.name.as_str()).collect();
        names.sort();
        if let Some(w) = names.windows(2).find(|w| w[0] == w[1]) {
            return Err(format!("two sources are named '{}'", w[0]));
        }
        if let Some(s) = self.sources.iter().find(|s| s.name.is_empty() || s.name.contains(['/', ','])) {
            return Err(format!("source name '{}' must be non-empty, without '/' or ','", s.name));
        }
        if self.parts.data.is_none() && self.parts.procedural.is_empty() && self.parts.meshes.is_none() {
            return Err("[parts] selects nothing: give data = \"…\", procedural = [ … ] or meshes = \"…\"".into());
        }
        if self.logs && !self.execution {
            return Err("logs = true needs execution = true (a log shows the executed run)".into());
        }
        if let Some(e) = self.max_edge_mm.filter(|e| !(e.is_finite() && *e > 0.0)) {
            return Err(format!("max_edge_mm must be positive, got {e}"));
        }
        for (name, t) in &self.tolerances {
            if !(t.abs >= 0.0 && t.rel >= 0.0 && t.abs.is_finite() && t.rel.is_finite()) {
                return Err(format!("tolerance of {name} must be finite and ≥ 0"));
            }
        }
        for s in &self.sources {
            if let SourceKind::Multipath { candidates: 0, .. } = s.kind {
                return Err(format!("source '{}': candidates must be ≥ 1", s.name));
            }
            if let (Some(guided), SourceKind::Guided { max_repair_mm, .. }) = (s.kind.guided_options(), &s.kind) {
                guided.check().map_err(|e| {
                    // The value as given (the repair's bound is checked in metres).
                    let given = if e.key == "max_repair_mm" { max_repair_mm.unwrap_or(e.value) } else { e.value };
                    format!("source '{}': {} must be {}, got {given}", s.name, e.key, e.range)
                })?;
            }
            if s.flow_scale_range.is_some() {
                s.speed_plan_options().check().map_err(|e| format!("source '{}': flow_scale_range: {e}", s.name))?;
            }
            if let SourceKind::Policy { ddim_steps: 0, .. }
            | SourceKind::Multipath { ddim_steps: 0, .. }
            | SourceKind::Guided { ddim_steps: 0, .. } = s.kind
            {
                return Err(format!("source '{}': ddim_steps must be ≥ 1", s.name));
            }
        }
        Ok(())
    }

    /// The tolerance of `metric`.
    pub fn tolerance(&self, metric: &str) -> Tolerance {
        self.tolerances.get(metric).copied().unwrap_or_default()
    }

    /// Every case, in a fixed order (parts, then sources, then seeds), resolving paths against
    /// `base` (the suite file's folder).
    pub fn cases(&self, base: &Path) -> Result<Vec<Case>, SuiteError> {
        let mut parts: Vec<(PartSource, String)> = Vec::new();
        if let Some(data) = &self.parts.data {
            let root = base.join(data);
            for dir in open_dataset(&root)? {
                let Some(category) = Category::from_name(&dir.name) else {
                    continue;
                };
                if !self.parts.categories.is_empty() && !self.parts.categories.contains(&category) {
                    continue;
                }
                let shifted = dir.geometry_shift.as_ref().map(|s| s.shifted.clone()).unwrap_or_default();
                let limit = self.parts.limits.get(&category).copied().or(self.parts.per_category).unwrap_or(usize::MAX);
                for id in dir.test.iter().take(limit) {
                    let domain = if shifted.contains(id) { "shifted" } else { "in-domain" };
                    parts.push((
                        PartSource::Dataset {
                            root: root.clone(),
                            category,
                            id: id.clone(),
                        },
                        domain.to_string(),
                    ));
                }
            }
        }
        if let Some(dir) = &self.parts.meshes {
            for part in mesh_parts(&base.join(dir), self.parts.meshes_unit, &self.parts.categories)? {
                parts.push((part, "meshes".to_string()));
            }
        }
        for p in &self.parts.procedural {
            parts.push((
                PartSource::Procedural {
                    category: p.category,
                    seed: p.seed,
                    index: p.index,
                },
                p.domain.clone(),
            ));
        }
        let mut cases = Vec::new();
        for (part, domain) in &parts {
            for (s, source) in self.sources.iter().enumerate() {
                if !source.categories.is_empty() && !source.categories.contains(&part.category()) {
                    continue;
                }
                // A user's mesh has no expert path to run.
                if matches!(part, PartSource::Mesh { .. }) && matches!(source.kind, SourceKind::Expert {}) {
                    continue;
                }
                let seeds = if source.deterministic() { &self.seeds[..1] } else { &self.seeds[..] };
                for &seed in seeds {
                    cases.push(Case {
                        part: part.clone(),
                        domain: domain.clone(),
                        source: s,
                        seed,
                    });
                }
            }
        }
        Ok(cases)
    }

    /// The scene file of `category`.
    pub fn scene_file(&self, base: &Path, category: Category) -> PathBuf {
        base.join(self.scene.replace("{category}", category.name()))
    }
}

/// The cases of `shard`.
pub fn shard_cases(cases: Vec<Case>, shard: Option<Shard>) -> Vec<Case> {
    match shard {
        None => cases,
        Some(s) => cases.into_iter().enumerate().filter(|(i, _)| i % s.count == s.index).map(|(_, c)| c).collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SUITE: &str = r#"
        scene = "scenes/{category}.toml"
        seeds = [0, 1, 2]
        [parts]
        procedural = [{ category = "cuboids", index = 3 }, { category = "windows", index = 5, domain = "shifted" }]
        limits = { containers = 18 }
        [[sources]]
        name = "expert"
        kind = "expert"
        [[sources]]
        name = "policy"
        kind = "policy"
        model = "models/covdiff"
        ddim_steps = 10
        [[sources]]
        name = "windows-only"
        kind = "expert"
        categories = ["windows"]
        [tolerances]
        overlap_coverage = { abs = 0.01 }
    "#;

    #[test]
    fn cases_cover_parts_sources_and_seeds_once_each_and_shards_partition_them() {
        let config: SuiteConfig = toml::from_str(SUITE).unwrap();
        config.validate().unwrap();
        let cases = config.cases(Path::new(".")).unwrap();
        // Two parts × (expert once + policy three seeds), plus the windows-only source once.
        assert_eq!(cases.len(), 2 * (1 + 3) + 1);
        let keys: Vec<String> = cases.iter().map(|c| c.key(&config)).collect();
        let mut unique = keys.clone();
        unique.sort();
        unique.dedup();
        assert_eq!(unique.len(), keys.len());
        assert!(keys.contains(&"windows/00005/policy/2".to_string()));
        assert_eq!(cases[4].domain, "shifted");
        assert!(keys.contains(&"windows/00005/windows-only/0".to_string()));
        assert!(!keys.contains(&"cuboids/00003/windows-only/0".to_string()));
        let mut sharded: Vec<String> = (0..3)
            .flat_map(|i| shard_cases(cases.clone(), Some(Shard { index: i, count: 3 })))
            .map(|c| c.key(&config))
            .collect();
        sharded.sort();
        assert_eq!(sharded, unique);
        assert_eq!(config.tolerance("overlap_coverage").abs, 0.01);
        assert_eq!(config.parts.limits[&Category::Containers], 18);
        assert_eq!(config.tolerance("jerk"), Tolerance::default());
    }

    /// A folder of meshes gives one case per mesh and source, the expert left out (a mesh has
    /// no expert path); a folder that is not a category is named.
    #[test]
    fn a_folder_of_meshes_gives_cases_without_the_expert() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(dir.path().join("meshes/cuboids")).unwrap();
        for name in ["b.obj", "a.stl", "notes.txt"] {
            std::fs::write(dir.path().join("meshes/cuboids").join(name), "").unwrap();
        }
        let config: SuiteConfig = toml::from_str(
            "scene = \"s.toml\"\n[parts]\nmeshes = \"meshes\"\n[[sources]]\nname = \"expert\"\nkind = \"expert\"\n[[sources]]\nname = \"p\"\nkind = \"policy\"\nmodel = \"m\"\n",
        )
        .unwrap();
        // A folder of meshes alone is a selection (the suite command validates before it runs).
        config.validate().unwrap();
        let keys: Vec<String> = config.cases(dir.path()).unwrap().iter().map(|c| c.key(&config)).collect();
        assert_eq!(keys, ["cuboids/a/p/0", "cuboids/b/p/0"]);
        std::fs::create_dir_all(dir.path().join("meshes/boats")).unwrap();
        let err = config.cases(dir.path()).unwrap_err().to_string();
        assert!(err.contains("boats") && err.contains("not a category"), "{err}");
    }

    #[test]
    fn unknown_keys_of_every_source_kind_are_refused() {
        for source in [
            "name = \"e\"\nkind = \"expert\"\ncategores = [\"cuboids\"]",
            "name = \"e\"\nkind = \"expert\"\nmodel = \"m\"",
            "name = \"p\"\nkind = \"policy\"\nmodel = \"m\"\nddim_step = 4",
        ] {
            let text = format!("scene = \"s.toml\"\n[parts]\nprocedural = [{{ category = \"cuboids\", index = 0 }}]\n[[sources]]\n{source}\n");
            let e = toml::from_str::<SuiteConfig>(&text).unwrap_err().to_string();
            assert!(e.contains("unknown field"), "{source}: {e}");
        }
        let ok = "scene = \"s.toml\"\n[parts]\nprocedural = [{ category = \"cuboids\", index = 0 }]\n[[sources]]\nname = \"e\"\nkind = \"expert\"\ncategories = [\"cuboids\"]\n";
        let config: SuiteConfig = toml::from_str(ok).unwrap();
        assert_eq!(config.sources[0].kind, SourceKind::Expert {});
    }

    #[test]
    fn bad_suites_and_shards_are_refused_with_the_reason() {
        let dup = SUITE.replace("name = \"policy\"", "name = \"expert\"");
        let config: SuiteConfig = toml::from_str(&dup).unwrap();
        assert!(config.validate().unwrap_err().contains("two sources are named 'expert'"));
        let none = SUITE.replace("procedural = [{ category = \"cuboids\", index = 3 }, { category = \"windows\", index = 5, domain = \"shifted\" }]", "");
        let config: SuiteConfig = toml::from_str(&none).unwrap();
        assert!(config.validate().unwrap_err().contains("selects nothing"));
        let guided = SUITE.replace("kind = \"policy\"", "kind = \"guided\"\nmax_repair_mm = -5.0");
        let config: SuiteConfig = toml::from_str(&guided).unwrap();
        let e = config.validate().unwrap_err();
        assert!(e.contains("'policy'") && e.contains("max_repair_mm") && e.contains("-5"), "{e}");
        let reaim = SUITE.replace("kind = \"policy\"", "kind = \"guided\"\nmax_reaim_deg = 95.0");
        let e = toml::from_str::<SuiteConfig>(&reaim).unwrap().validate().unwrap_err();
        assert!(e.contains("'policy'") && e.contains("max_reaim_deg") && e.contains("95"), "{e}");
        let rejected = SUITE.replace("kind = \"policy\"", "kind = \"guided\"\nfill_max_rejected = 1.5");
        let e = toml::from_str::<SuiteConfig>(&rejected).unwrap().validate().unwrap_err();
        assert!(e.contains("'policy'") && e.contains("fill_max_rejected") && e.contains("1.5"), "{e}");
        let reaim_off = SUITE.replace("kind = \"policy\"", "kind = \"guided\"\nmax_reaim_deg = 0.0");
        let config: SuiteConfig = toml::from_str(&reaim_off).unwrap();
        config.validate().unwrap();
        let guided = config.sources.iter().find(|s| s.name == "policy").unwrap().kind.guided_options().unwrap();
        assert_eq!(guided.max_reaim_deg, 0.0);
        let flow = SUITE.replace("kind = \"policy\"", "kind = \"policy\"\nflow_scale_range = [0.8, 0.5]");
        let config: SuiteConfig = toml::from_str(&flow).unwrap();
        let e = config.validate().unwrap_err();
        assert!(e.contains("'policy'") && e.contains("flow_scale_range") && e.contains("max_flow_scale"), "{e}");
        let speed_only = SUITE.replace("kind = \"policy\"", "kind = \"policy\"\nflow_scale_range = [1.0, 1.0]");
        let config: SuiteConfig = toml::from_str(&speed_only).unwrap();
        config.validate().unwrap();
        let options = config.sources.iter().find(|s| s.name == "policy").unwrap().speed_plan_options();
        assert_eq!((options.min_flow_scale, options.max_flow_scale), (1.0, 1.0));
        assert!("3/3".parse::<Shard>().is_err());
        assert!("x".parse::<Shard>().is_err());
        assert_eq!("1/4".parse::<Shard>().unwrap(), Shard { index: 1, count: 4 });
    }
}
