//! `covsim suite`: many evaluations (parts × path sources × seeds) in parallel, a row per case,
//! aggregates per source, category and domain, resume after a kill, shards and their merge, and
//! the comparison with a committed baseline that gates CI.

pub mod aggregate;
pub mod baseline;
pub mod case;
pub mod config;
pub mod record;
pub mod source;
mod stamp;
pub mod summary;

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use rayon::prelude::*;

pub use aggregate::{AggregateRow, MeanStd, aggregate};
pub use baseline::{Comparison, compare};
pub use case::{Better, LOGS_DIR, METRICS, SuiteContext, log_file_name, metric_direction};
pub use config::{Case, Shard, SuiteConfig, shard_cases};
pub use record::{CaseRecord, RecordLog};
pub use stamp::SuiteStamp;
use stamp::{check_stamp, stamp_folder, write_stamp};
pub use summary::summary_markdown;

use crate::atomic_write::write_json_atomically;

/// Errors of suites.
#[derive(Debug, thiserror::Error)]
pub enum SuiteError {
    /// A file could not be read or written.
    #[error("{path}: {source}", path = path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A picture could not be drawn or written.
    #[error(transparent)]
    Picture(#[from] crate::report::PngError),
    /// The suite file is not valid.
    #[error("{path}: {message}", path = path.display())]
    Config {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A rows file has a line that is not a row.
    #[error("{path}, line {line}: not a case row ({message})", path = path.display())]
    Row {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// The parser's message.
        message: String,
    },
    /// The output folder holds the rows of another suite or shard.
    #[error(
        "{dir}: holds the results of a different suite or shard ({what}); give another --out, or delete the folder to start over",
        dir = dir.display()
    )]
    OtherSuite {
        /// The folder.
        dir: PathBuf,
        /// What differs.
        what: String,
    },
    /// A model could not be loaded.
    #[error("{dir}: {message}", dir = dir.display())]
    Model {
        /// The model folder.
        dir: PathBuf,
        /// Why.
        message: String,
    },
    /// The dataset could not be opened.
    #[error(transparent)]
    Dataset(#[from] crate::dataset::layout::DatasetError),
    /// A scene could not be loaded.
    #[error(transparent)]
    Scene(#[from] crate::scene::SceneError),
    /// A baseline file is not an aggregate file.
    #[error("{path}: not a suite aggregate file ({message})", path = path.display())]
    Baseline {
        /// The file.
        path: PathBuf,
        /// Why.
        message: String,
    },
}

/// The outcome of [`run_suite`].
#[derive(Debug, Clone)]
pub struct SuiteOutcome {
    /// Every row of the folder, in case order.
    pub rows: Vec<CaseRecord>,
    /// The aggregates.
    pub aggregates: Vec<AggregateRow>,
    /// Cases run now.
    pub ran: usize,
    /// Cases already finished before (resumed).
    pub resumed: usize,
}

/// The error of an I/O failure on `path` (for `map_err`).
fn io(path: &Path) -> impl Fn(std::io::Error) -> SuiteError + '_ {
    move |source| SuiteError::Io {
        path: path.into(),
        source,
    }
}

/// Runs the cases of `config` (of `shard`) not yet finished in `out`, `threads` cases at a time,
/// calling `progress(done, total, row)` as each ends; then writes cases.csv, aggregate.json,
/// aggregate.csv and summary.md. `base` is the suite file's folder.
pub fn run_suite(
    config: &SuiteConfig,
    base: &Path,
    out: &Path,
    shard: Option<Shard>,
    progress: impl Fn(usize, usize, &CaseRecord) + Sync,
) -> Result<SuiteOutcome, SuiteError> {
    let cases = shard_cases(config.cases(base)?, shard);
    let stamp = SuiteStamp::new(config, base, shard.map(|s| format!("{}/{}", s.index, s.count)))?;
    // The folder is stamped only once the suite can start (its models load): a suite that
    // fails before its first case leaves `out` as it was.
    let stamped = check_stamp(out, &stamp)?;
    if !stamped && RecordLog::path_in(out).is_file() {
        return Err(SuiteError::OtherSuite {
            dir: out.into(),
            what: "cases.jsonl without suite.json: rows of an unknown suite".into(),
        });
    }
    let (mut log, finished) = if stamped {
        let (log, rows) = RecordLog::open(out)?;
        (Some(log), rows)
    } else {
        (None, Vec::new())
    };
    let done: BTreeSet<&str> = finished.iter().map(|r| r.key.as_str()).collect();
    let pending: Vec<&Case> = cases.iter().filter(|c| !done.contains(c.key(config).as_str())).collect();
    let resumed = cases.len() - pending.len();
    let mut categories: Vec<_> = pending.iter().map(|c| c.part.category()).collect();
    categories.sort();
    categories.dedup();
    let context = if pending.is_empty() {
        None
    } else {
        Some(SuiteContext::new(config, base, out, &categories)?)
    };
    if !stamped {
        write_stamp(out, &stamp)?;
        log = Some(RecordLog::open(out)?.0);
    }
    let log = log.expect("opened once stamped");
    let new_rows = if let Some(context) = context {
        let log = Mutex::new(log);
        let count = Mutex::new(resumed);
        let results: Vec<Result<CaseRecord, SuiteError>> = pending
            .par_iter()
            .map(|case| {
                let row = context.run(case);
                log.lock().expect("no panic while appending").append(&row)?;
                let mut n = count.lock().expect("no panic while counting");
                *n += 1;
                progress(*n, cases.len(), &row);
                Ok(row)
            })
            .collect();
        results.into_iter().collect::<Result<Vec<_>, _>>()?
    } else {
        Vec::new()
    };
    let ran = new_rows.len();
    let mut rows: Vec<CaseRecord> = finished.into_iter().chain(new_rows).collect();
    let order: Vec<String> = cases.iter().map(|c| c.key(config)).collect();
    rows.sort_by_key(|r| order.iter().position(|k| *k == r.key).unwrap_or(usize::MAX));
    let aggregates = write_outputs(config, out, &rows)?;
    Ok(SuiteOutcome {
        rows,
        aggregates,
        ran,
        resumed,
    })
}

/// Writes cases.csv, aggregate.json, aggregate.csv, summary.md and summary.png for `rows`.
pub fn write_outputs(config: &SuiteConfig, out: &Path, rows: &[CaseRecord]) -> Result<Vec<AggregateRow>, SuiteError> {
    let csv = out.join("cases.csv");
    record::write_csv(&csv, rows).map_err(io(&csv))?;
    let aggregates = aggregate(rows);
    let json = out.join("aggregate.json");
    write_json_atomically(&json, &aggregates).map_err(io(&json))?;
    let agg_csv = out.join("aggregate.csv");
    summary::write_aggregate_csv(&agg_csv, &aggregates).map_err(io(&agg_csv))?;
    let md = out.join("summary.md");
    let text = summary_markdown(config, rows, &aggregates);
    crate::atomic_write::write_atomically(&md, |w| write!(w, "{text}")).map_err(io(&md))?;
    let png = out.join("summary.png");
    crate::report::bar_chart::draw_bar_grid(&summary::summary_chart(config, &aggregates))
        .map_err(|e| crate::report::figure::draw_error(&png, e))?
        .write_png(&png)?;
    Ok(aggregates)
}

/// Reads an aggregate file (`aggregate.json` of an earlier run, e.g. a committed baseline).
pub fn read_aggregates(path: &Path) -> Result<Vec<AggregateRow>, SuiteError> {
    let text = std::fs::read_to_string(path).map_err(io(path))?;
    serde_json::from_str(&text).map_err(|e| SuiteError::Baseline {
        path: path.into(),
        message: e.to_string(),
    })
}

/// Merges the rows of shard folders into `out` (which gets every output of a whole run). Every
/// shard must come from `config`; a case found in two shards is kept once.
pub fn merge_shards(config: &SuiteConfig, base: &Path, shards: &[PathBuf], out: &Path) -> Result<SuiteOutcome, SuiteError> {
    let cases = config.cases(base)?;
    let order: Vec<String> = cases.iter().map(|c| c.key(config)).collect();
    let merged = SuiteStamp::new(config, base, None)?;
    let mut rows: Vec<CaseRecord> = Vec::new();
    for dir in shards {
        let file = dir.join("suite.json");
        let text = std::fs::read_to_string(&file).map_err(io(&file))?;
        let stamp: SuiteStamp = serde_json::from_str(&text).map_err(|e| SuiteError::OtherSuite {
            dir: dir.clone(),
            what: format!("suite.json unreadable: {e}"),
        })?;
        if stamp.config != *config {
            return Err(SuiteError::OtherSuite {
                dir: dir.clone(),
                what: "made by a different suite file".into(),
            });
        }
        stamp.check_models(&merged, dir)?;
        merged.check_guided_settings(&stamp, dir)?;
        let (_, shard_rows) = RecordLog::open(dir)?;
        for r in shard_rows {
            if !rows.iter().any(|x| x.key == r.key) {
                rows.push(r);
            }
        }
    }
    rows.sort_by_key(|r| order.iter().position(|k| *k == r.key).unwrap_or(usize::MAX));
    stamp_folder(out, &merged)?;
    let file = RecordLog::path_in(out);
    record::write_rows(&file, &rows).map_err(io(&file))?;
    let aggregates = write_outputs(config, out, &rows)?;
    let resumed = rows.len();
    Ok(SuiteOutcome {
        rows,
        aggregates,
        ran: 0,
        resumed,
    })
}

/// Cases of `config` with no row in `rows` (what a merge is missing).
pub fn missing_cases(config: &SuiteConfig, base: &Path, rows: &[CaseRecord]) -> Result<Vec<String>, SuiteError> {
    Ok(config
        .cases(base)?
        .iter()
        .map(|c| c.key(config))
        .filter(|k| !rows.iter().any(|r| r.key == *k))
        .collect())
}
