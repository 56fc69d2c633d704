//! A suite's rows: one JSON line per finished case, appended as each case ends, so a killed run
//! loses at most the cases still running; the CSV beside it is rewritten from the lines.

use std::collections::{BTreeMap, BTreeSet};
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::SuiteError;
use crate::atomic_write::write_atomically;

/// One finished case.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CaseRecord {
    /// `category/id/source/seed`.
    pub key: String,
    /// Category.
    pub category: String,
    /// Part id.
    pub part: String,
    /// Aggregate group (`in-domain`, `shifted`, `procedural`).
    pub domain: String,
    /// Source name.
    pub source: String,
    /// Seed.
    pub seed: u64,
    /// Why the case has no metrics (no path, IK or simulation error), if it failed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// Metric name → value (finite values only).
    pub metrics: BTreeMap<String, f64>,
}

/// The rows file of a suite output folder, open for appending.
pub struct RecordLog {
    path: PathBuf,
    file: File,
}

impl RecordLog {
    /// The rows file in `dir`.
    pub fn path_in(dir: &Path) -> PathBuf {
        dir.join("cases.jsonl")
    }

    /// Reads the finished rows in `dir` (none if there is no file). A last line without its
    /// newline was cut short by a killed run, even if it parses (its newline may be what was
    /// lost): it is dropped (its case runs again) and the file is rewritten without it; any other
    /// line that does not parse is an error naming the file and line.
    pub fn open(dir: &Path) -> Result<(Self, Vec<CaseRecord>), SuiteError> {
        let path = Self::path_in(dir);
        let io = super::io(&path);
        let mut rows = Vec::new();
        if path.is_file() {
            let text = std::fs::read_to_string(&path).map_err(&io)?;
            let lines: Vec<&str> = text.lines().collect();
            let complete = text.ends_with('\n');
            let mut cut_short = false;
            for (i, line) in lines.iter().enumerate() {
                if line.trim().is_empty() {
                    continue;
                }
                if i + 1 == lines.len() && !complete {
                    cut_short = true;
                    continue;
                }
                match serde_json::from_str::<CaseRecord>(line) {
                    Ok(r) => rows.push(r),
                    Err(e) => {
                        return Err(SuiteError::Row {
                            path: path.clone(),
                            line: i + 1,
                            message: e.to_string(),
                        });
                    }
                }
            }
            if cut_short {
                write_rows(&path, &rows).map_err(&io)?;
            }
        }
        let file = OpenOptions::new().create(true).append(true).open(&path).map_err(&io)?;
        Ok((Self { path: path.clone(), file }, rows))
    }

    /// Appends one row and flushes it to disk.
    pub fn append(&mut self, row: &CaseRecord) -> Result<(), SuiteError> {
        let mut line = serde_json::to_string(row).expect("rows serialise");
        line.push('\n');
        self.file
            .write_all(line.as_bytes())
            .and_then(|_| self.file.sync_data())
            .map_err(super::io(&self.path))
    }
}

/// Writes `rows` as JSON lines (atomically).
pub fn write_rows(path: &Path, rows: &[CaseRecord]) -> std::io::Result<()> {
    write_atomically(path, |w| {
        for r in rows {
            writeln!(w, "{}", serde_json::to_string(r).map_err(std::io::Error::other)?)?;
        }
        Ok(())
    })
}

/// Writes `rows` as CSV: the case columns, then one column per metric (empty where absent).
pub fn write_csv(path: &Path, rows: &[CaseRecord]) -> std::io::Result<()> {
    let metrics: BTreeSet<&String> = rows.iter().flat_map(|r| r.metrics.keys()).collect();
    write_atomically(path, |w| {
        write!(w, "key,category,part,domain,source,seed,error")?;
        for m in &metrics {
            write!(w, ",{m}")?;
        }
        writeln!(w)?;
        for r in rows {
            let error = r.error.as_deref().unwrap_or("").replace(['"', '\n'], "'");
            write!(
                w,
                "{},{},{},{},{},{},\"{}\"",
                r.key, r.category, r.part, r.domain, r.source, r.seed, error
            )?;
            for m in &metrics {
                match r.metrics.get(*m) {
                    Some(v) => write!(w, ",{v}")?,
                    None => write!(w, ",")?,
                }
            }
            writeln!(w)?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(key: &str, v: f64) -> CaseRecord {
        CaseRecord {
            key: key.into(),
            category: "cuboids".into(),
            part: "00001".into(),
            domain: "in-domain".into(),
            source: "expert".into(),
            seed: 0,
            error: None,
            metrics: BTreeMap::from([("jerk".to_string(), v)]),
        }
    }

    #[test]
    fn a_line_cut_short_by_a_kill_is_dropped_and_the_finished_rows_kept() {
        let dir = tempfile::tempdir().unwrap();
        {
            let (mut log, rows) = RecordLog::open(dir.path()).unwrap();
            assert!(rows.is_empty());
            log.append(&row("a", 1.0)).unwrap();
            log.append(&row("b", 2.0)).unwrap();
        }
        let path = RecordLog::path_in(dir.path());
        let mut text = std::fs::read_to_string(&path).unwrap();
        text.push_str("{\"key\":\"c\",\"categ");
        std::fs::write(&path, text).unwrap();
        let (mut log, rows) = RecordLog::open(dir.path()).unwrap();
        assert_eq!(rows, vec![row("a", 1.0), row("b", 2.0)]);
        log.append(&row("c", 3.0)).unwrap();
        let (_, rows) = RecordLog::open(dir.path()).unwrap();
        assert_eq!(rows.len(), 3);
        assert_eq!(rows[2], row("c", 3.0));
    }

    #[test]
    fn a_last_row_that_lost_only_its_newline_is_dropped_not_joined_to_the_next() {
        let dir = tempfile::tempdir().unwrap();
        let path = RecordLog::path_in(dir.path());
        let (a, b) = (serde_json::to_string(&row("a", 1.0)).unwrap(), serde_json::to_string(&row("b", 2.0)).unwrap());
        std::fs::write(&path, format!("{a}\n{b}")).unwrap();
        let (mut log, rows) = RecordLog::open(dir.path()).unwrap();
        assert_eq!(rows, vec![row("a", 1.0)], "b runs again");
        log.append(&row("b", 2.0)).unwrap();
        let (_, rows) = RecordLog::open(dir.path()).unwrap();
        assert_eq!(rows, vec![row("a", 1.0), row("b", 2.0)]);
    }

    #[test]
    fn a_corrupt_line_in_the_middle_is_an_error_naming_file_and_line() {
        let dir = tempfile::tempdir().unwrap();
        let path = RecordLog::path_in(dir.path());
        let good = serde_json::to_string(&row("a", 1.0)).unwrap();
        std::fs::write(&path, format!("{good}\nnot json\n{good}\n")).unwrap();
        let Err(e) = RecordLog::open(dir.path()) else { panic!("accepted a corrupt file") };
        let text = e.to_string();
        assert!(text.contains("cases.jsonl") && text.contains("line 2"), "{text}");
    }
}
