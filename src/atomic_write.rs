//! Writing result files so that a killed run never leaves a half-written one: the content goes to
//! a temporary file beside the target, which is then renamed over it.

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

/// Writes a file atomically: `fill` writes the content into a buffered temporary file in the
/// target's folder, which replaces `path` only when `fill` and the flush succeed.
pub fn write_atomically(
    path: &Path,
    fill: impl FnOnce(&mut dyn Write) -> io::Result<()>,
) -> io::Result<()> {
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let name = path
        .file_name()
        .ok_or_else(|| io::Error::new(io::ErrorKind::InvalidInput, "path has no file name"))?;
    // The process id and a per-process count: two threads writing the same file each have a
    // temporary of their own, and the last rename wins with a whole file.
    static WRITES: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let tmp = dir.join(format!(
        ".{}.tmp{}.{}",
        name.to_string_lossy(),
        std::process::id(),
        WRITES.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
    ));
    let result = (|| {
        let mut writer = BufWriter::new(File::create(&tmp)?);
        fill(&mut writer)?;
        writer.flush()?;
        writer.get_ref().sync_all()?;
        Ok(())
    })();
    match result {
        Ok(()) => {
            std::fs::rename(&tmp, path)?;
            remove_orphans(dir, &name.to_string_lossy());
            Ok(())
        }
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(e)
        }
    }
}

/// An output folder written whole or not at all: every file goes to a hidden staging folder
/// beside it, and only [`StagedFolder::commit`] moves them into place (each by a rename), so a
/// run that fails part-way leaves the folder as it was. Dropped uncommitted, the staging folder
/// is removed; those of killed runs are removed by the next one.
pub struct StagedFolder {
    out: PathBuf,
    staging: PathBuf,
    committed: bool,
}

impl StagedFolder {
    /// An empty staging folder beside `out` (same file system, so the moves are renames);
    /// `out` itself is created only by the commit, so a failed run leaves no folder behind.
    pub fn new(out: &Path) -> io::Result<Self> {
        let parent = match out.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        let name = out
            .file_name()
            .ok_or_else(|| io::Error::new(io::ErrorKind::InvalidInput, "the output folder has no name"))?
            .to_string_lossy()
            .to_string();
        std::fs::create_dir_all(&parent)?;
        remove_orphans(&parent, &format!("{name}.staging"));
        let staging = parent.join(format!(".{name}.staging.tmp{}", std::process::id()));
        if staging.exists() {
            std::fs::remove_dir_all(&staging)?;
        }
        std::fs::create_dir(&staging)?;
        Ok(Self {
            out: out.to_path_buf(),
            staging,
            committed: false,
        })
    }

    /// Where to write the output file `name` (in the staging folder).
    pub fn path(&self, name: &str) -> PathBuf {
        self.staging.join(name)
    }

    /// The final path of the output file `name`.
    pub fn final_path(&self, name: &str) -> PathBuf {
        self.out.join(name)
    }

    /// Moves every staged file into the output folder, replacing older ones.
    pub fn commit(mut self) -> io::Result<()> {
        std::fs::create_dir_all(&self.out)?;
        for entry in std::fs::read_dir(&self.staging)? {
            let entry = entry?;
            std::fs::rename(entry.path(), self.out.join(entry.file_name()))?;
        }
        std::fs::remove_dir(&self.staging)?;
        self.committed = true;
        Ok(())
    }
}

impl Drop for StagedFolder {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_dir_all(&self.staging);
        }
    }
}

/// Removes the temp files (or staging folders) of `name` in `dir` left by writers that were
/// killed: those whose process no longer runs (where `/proc` tells; elsewhere they are left).
fn remove_orphans(dir: &Path, name: &str) {
    let proc = Path::new("/proc");
    if !proc.is_dir() {
        return;
    }
    let prefix = format!(".{name}.tmp");
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for entry in entries.flatten() {
        let file = entry.file_name();
        // `.NAME.tmpPID` (a staging folder) or `.NAME.tmpPID.N` (a file).
        let Some(pid) = file.to_str().and_then(|f| f.strip_prefix(&prefix)).and_then(|rest| rest.split('.').next()) else { continue };
        if pid.parse::<u32>().is_ok() && !proc.join(pid).exists() {
            let path = entry.path();
            let _ = if path.is_dir() { std::fs::remove_dir_all(path) } else { std::fs::remove_file(path) };
        }
    }
}

/// Writes `value` as pretty-printed JSON with a final newline, atomically.
pub fn write_json_atomically(path: &Path, value: &impl serde::Serialize) -> io::Result<()> {
    let text = serde_json::to_string_pretty(value).map_err(io::Error::other)?;
    write_atomically(path, |w| writeln!(w, "{text}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn failed_write_keeps_the_previous_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("result.txt");
        write_atomically(&path, |w| w.write_all(b"first")).unwrap();
        let err = write_atomically(&path, |w| {
            w.write_all(b"partial")?;
            Err(io::Error::other("killed"))
        });
        assert!(err.is_err());
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "first");
        assert_eq!(
            std::fs::read_dir(dir.path()).unwrap().count(),
            1,
            "temporary file removed"
        );
    }

    #[test]
    fn temp_files_of_killed_writers_are_removed_by_the_next_write() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("aggregate.json");
        // A pid above Linux's largest (2^22) never runs; our own one does.
        let dead = dir.path().join(".aggregate.json.tmp4294967");
        let dead_numbered = dir.path().join(".aggregate.json.tmp4294967.3");
        let other = dir.path().join(".other.json.tmp4294967");
        std::fs::write(&dead, "partial").unwrap();
        std::fs::write(&dead_numbered, "partial").unwrap();
        std::fs::write(&other, "partial").unwrap();
        write_atomically(&path, |w| w.write_all(b"whole")).unwrap();
        assert!((!dead.exists() && !dead_numbered.exists()) || !Path::new("/proc").is_dir(), "the orphans are removed");
        assert!(other.exists(), "another file's temp file is its own writer's to clean");
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "whole");
    }

    #[test]
    fn threads_writing_one_file_at_once_all_succeed_and_leave_a_whole_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("mesh.obj");
        std::thread::scope(|s| {
            for k in 0..8u8 {
                let path = &path;
                s.spawn(move || write_atomically(path, |w| w.write_all(&[b'a' + k; 4096])).unwrap());
            }
        });
        let bytes = std::fs::read(&path).unwrap();
        assert!(bytes.len() == 4096 && bytes.iter().all(|&b| b == bytes[0]), "one writer's whole file");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1, "no temporary left");
    }

    #[test]
    fn a_staged_folder_changes_only_when_committed() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("eval");
        std::fs::create_dir(&out).unwrap();
        std::fs::write(out.join("metrics.json"), "old").unwrap();
        std::fs::write(out.join("notes.txt"), "the user's").unwrap();
        {
            let staged = StagedFolder::new(&out).unwrap();
            std::fs::write(staged.path("metrics.json"), "new").unwrap();
            // Dropped: a failure before the commit.
        }
        assert_eq!(std::fs::read_to_string(out.join("metrics.json")).unwrap(), "old");
        assert_eq!(std::fs::read_dir(&out).unwrap().count(), 2, "no staging folder left");
        let staged = StagedFolder::new(&out).unwrap();
        std::fs::write(staged.path("metrics.json"), "new").unwrap();
        std::fs::write(staged.path("thickness.png"), "png").unwrap();
        staged.commit().unwrap();
        assert_eq!(std::fs::read_to_string(out.join("metrics.json")).unwrap(), "new");
        assert_eq!(std::fs::read_to_string(out.join("notes.txt")).unwrap(), "the user's");
        assert_eq!(std::fs::read_dir(&out).unwrap().count(), 3);
    }
}
