//! What a suite output folder was made by (`suite.json`): the suite file, the shard, the
//! weights of every model source and the guided planner's settings of every guided source.
//! Resuming with anything else is refused, so rows from different settings or different
//! weights never mix.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::{SuiteConfig, SuiteError, io};
use crate::atomic_write::write_json_atomically;

/// The weights file of a model folder (policy, Multi-Path, guided, regressors).
const WEIGHTS_FILE: &str = "model.safetensors";

/// What a suite output folder was made by.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SuiteStamp {
    /// The suite.
    pub config: SuiteConfig,
    /// The shard, `i/n`, if any.
    pub shard: Option<String>,
    /// sha256 of each model source's weights, by source name: a model folder retrained in
    /// place (`make paper-tables` after a new model ships) gives rows of other weights under the
    /// same suite file. Empty in folders made before covsim recorded it.
    #[serde(default)]
    pub model_sha256: BTreeMap<String, String>,
    /// The guided planner's settings of each guided source, by source name, as the suite file's
    /// keys and the planner's defaults resolve them (before the scene's gun): a default changed
    /// in covsim changes them under the same suite file. Empty in folders made before covsim
    /// recorded them.
    #[serde(default)]
    pub guided_settings: BTreeMap<String, serde_json::Value>,
}

impl SuiteStamp {
    /// The stamp of `config` (its model folders relative to `base`) for `shard`; an error
    /// naming the file when a model's weights cannot be read.
    pub fn new(config: &SuiteConfig, base: &Path, shard: Option<String>) -> Result<Self, SuiteError> {
        let mut model_sha256 = BTreeMap::new();
        // Sources often share a model folder (the paper suites plan with models/covdiff three
        // ways): each weights file is read and hashed once.
        let mut by_folder: BTreeMap<&str, String> = BTreeMap::new();
        for source in &config.sources {
            if let Some(model) = source.kind.model_folder() {
                if !by_folder.contains_key(model) {
                    let file = base.join(model).join(WEIGHTS_FILE);
                    let bytes = std::fs::read(&file).map_err(io(&file))?;
                    by_folder.insert(model, format!("{:x}", Sha256::digest(&bytes)));
                }
                model_sha256.insert(source.name.clone(), by_folder[model].clone());
            }
        }
        let guided_settings = config
            .sources
            .iter()
            .filter_map(|source| {
                let options = source.kind.guided_options()?;
                Some((source.name.clone(), serde_json::to_value(options).expect("the guided settings serialise")))
            })
            .collect();
        Ok(Self { config: config.clone(), shard, model_sha256, guided_settings })
    }

    /// An error unless `other` (the stamp of the rows in `dir`) planned every guided source
    /// with the same settings, naming the source and the settings that changed; a stamp from
    /// before they were recorded passes with a warning (its rows may be of other defaults).
    pub(super) fn check_guided_settings(&self, other: &SuiteStamp, dir: &Path) -> Result<(), SuiteError> {
        if self.guided_settings == other.guided_settings {
            return Ok(());
        }
        if other.guided_settings.is_empty() {
            eprintln!(
                "warning: {}: suite.json predates recorded guided settings; its guided sources' rows may have been planned with other defaults (sources {})",
                dir.display(),
                self.guided_settings.keys().cloned().collect::<Vec<_>>().join(", ")
            );
            return Ok(());
        }
        let changes: Vec<String> = self
            .guided_settings
            .iter()
            .filter(|(name, now)| other.guided_settings.get(*name) != Some(now))
            .map(|(name, now)| {
                let keys = match (other.guided_settings.get(name), now) {
                    (Some(serde_json::Value::Object(then)), serde_json::Value::Object(now)) => now
                        .iter()
                        .filter(|(key, value)| then.get(*key) != Some(value))
                        .map(|(key, value)| format!("{key} {} there, {value} now", then.get(key).map_or("unset".to_string(), |v| v.to_string())))
                        .collect::<Vec<_>>()
                        .join(", "),
                    _ => "not a guided source there".to_string(),
                };
                format!("source '{name}': {keys}")
            })
            .collect();
        Err(SuiteError::OtherSuite { dir: dir.into(), what: format!("the guided planner's settings changed since its rows were made ({})", changes.join("; ")) })
    }

    /// An error unless `other` (the stamp of the rows in `dir`) was made with the same weights
    /// for every model source.
    pub(super) fn check_models(&self, other: &SuiteStamp, dir: &Path) -> Result<(), SuiteError> {
        if self.model_sha256 == other.model_sha256 {
            return Ok(());
        }
        let what = if self.model_sha256.is_empty() || other.model_sha256.is_empty() {
            "made before covsim recorded the models' sha256, so possibly with other weights".to_string()
        } else {
            let changed: Vec<&str> = other
                .model_sha256
                .iter()
                .filter(|(name, sha)| self.model_sha256.get(*name) != Some(sha))
                .map(|(name, _)| name.as_str())
                .collect();
            format!("the weights of source(s) {} changed since its rows were made", changed.join(", "))
        };
        Err(SuiteError::OtherSuite { dir: dir.into(), what })
    }
}

/// Checks or writes the folder's stamp.
pub(super) fn stamp_folder(out: &Path, stamp: &SuiteStamp) -> Result<(), SuiteError> {
    if check_stamp(out, stamp)? {
        return Ok(());
    }
    write_stamp(out, stamp)
}

/// Creates `out` and stamps it with `stamp`.
pub(super) fn write_stamp(out: &Path, stamp: &SuiteStamp) -> Result<(), SuiteError> {
    std::fs::create_dir_all(out).map_err(io(out))?;
    let file = out.join("suite.json");
    write_json_atomically(&file, stamp).map_err(io(&file))
}

/// Whether `out` is stamped with `stamp` (false: not stamped yet); an error if it holds another
/// suite, shard or weights. Writes nothing.
pub(super) fn check_stamp(out: &Path, stamp: &SuiteStamp) -> Result<bool, SuiteError> {
    let file = out.join("suite.json");
    if !file.is_file() {
        return Ok(false);
    }
    let text = std::fs::read_to_string(&file).map_err(io(&file))?;
    let old: SuiteStamp = serde_json::from_str(&text).map_err(|e| SuiteError::OtherSuite {
        dir: out.into(),
        what: format!("suite.json unreadable: {e}"),
    })?;
    if old.config != stamp.config {
        return Err(SuiteError::OtherSuite {
            dir: out.into(),
            what: "the suite file changed".into(),
        });
    }
    if old.shard != stamp.shard {
        return Err(SuiteError::OtherSuite {
            dir: out.into(),
            what: format!("shard {:?} there, {:?} now", old.shard, stamp.shard),
        });
    }
    stamp.check_models(&old, out)?;
    stamp.check_guided_settings(&old, out)?;
    Ok(true)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A folder stamped with a model's weights resumes with the same weights, and refuses
    /// weights retrained in the same folder, naming the source; a stamp without digests (an
    /// older folder) is refused too; a missing weights file is an error naming it.
    #[test]
    fn weights_retrained_in_place_are_not_resumed() {
        let dir = tempfile::tempdir().unwrap();
        let config: SuiteConfig = toml::from_str(
            "scene = \"s.toml\"\n[parts]\nmeshes = \"meshes\"\n[[sources]]\nname = \"expert\"\nkind = \"expert\"\n[[sources]]\nname = \"p\"\nkind = \"policy\"\nmodel = \"m\"\n",
        )
        .unwrap();
        let weights = dir.path().join("m").join(WEIGHTS_FILE);
        let missing = SuiteStamp::new(&config, dir.path(), None).unwrap_err().to_string();
        assert!(missing.contains("model.safetensors"), "{missing}");
        std::fs::create_dir_all(weights.parent().unwrap()).unwrap();
        std::fs::write(&weights, b"first weights").unwrap();
        let out = dir.path().join("out");
        let first = SuiteStamp::new(&config, dir.path(), None).unwrap();
        assert_eq!(first.model_sha256.keys().collect::<Vec<_>>(), ["p"], "the expert has no model");
        stamp_folder(&out, &first).unwrap();
        assert!(check_stamp(&out, &SuiteStamp::new(&config, dir.path(), None).unwrap()).unwrap());
        std::fs::write(&weights, b"retrained weights").unwrap();
        let err = check_stamp(&out, &SuiteStamp::new(&config, dir.path(), None).unwrap()).unwrap_err().to_string();
        assert!(err.contains("weights of source(s) p changed"), "{err}");
        write_stamp(&out, &SuiteStamp { model_sha256: BTreeMap::new(), ..first.clone() }).unwrap();
        let err = check_stamp(&out, &first).unwrap_err().to_string();
        assert!(err.contains("before covsim recorded"), "{err}");
    }

    /// A guided source's settings are in the stamp as the planner's defaults resolve them: a
    /// folder whose rows were planned with another default (here the restarts' rejection limit
    /// of before stop 52) is refused, naming the source and the setting; a folder from before
    /// the settings were recorded resumes (with a warning).
    #[test]
    fn rows_of_other_guided_defaults_are_not_resumed() {
        let dir = tempfile::tempdir().unwrap();
        let config: SuiteConfig =
            toml::from_str("scene = \"s.toml\"\n[parts]\nmeshes = \"meshes\"\n[[sources]]\nname = \"g\"\nkind = \"guided\"\nmodel = \"m\"\n").unwrap();
        let weights = dir.path().join("m").join(WEIGHTS_FILE);
        std::fs::create_dir_all(weights.parent().unwrap()).unwrap();
        std::fs::write(&weights, b"weights").unwrap();
        let out = dir.path().join("out");
        let now = SuiteStamp::new(&config, dir.path(), None).unwrap();
        let limit = &now.guided_settings["g"]["fill_max_rejected"];
        assert_eq!(limit.as_f64(), Some(crate::policy::GuidedOptions::default().fill_max_rejected));
        let mut then = now.clone();
        then.guided_settings.get_mut("g").unwrap()["fill_max_rejected"] = serde_json::json!(0.5);
        write_stamp(&out, &then).unwrap();
        let err = check_stamp(&out, &now).unwrap_err().to_string();
        assert!(err.contains("source 'g'") && err.contains(&format!("fill_max_rejected 0.5 there, {limit} now")), "{err}");
        write_stamp(&out, &SuiteStamp { guided_settings: BTreeMap::new(), ..now.clone() }).unwrap();
        assert!(check_stamp(&out, &now).unwrap());
        write_stamp(&out, &now).unwrap();
        assert!(check_stamp(&out, &now).unwrap());
    }
}
