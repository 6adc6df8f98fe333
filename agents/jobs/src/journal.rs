//! The controller daemon's journal of jobs: every job id it has started, one per line, appended and
//! synced before the job's first motion, read back at start. A job id in it is never run again,
//! whatever restarts or replayed requests come.

use std::collections::HashSet;
use std::fs::OpenOptions;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Why the journal could not be read or a job id not recorded: the daemon then refuses to run
/// jobs rather than forget what it ran.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct JournalError(String);

impl JournalError {
    /// About the journal at `path`: `what` follows its name.
    fn new(path: &Path, what: String) -> Self {
        JournalError(format!("job journal {}{what}", path.display()))
    }
}

/// The ids seen, and the file that keeps them.
pub struct Journal {
    path: PathBuf,
    seen: HashSet<u64>,
}

impl Journal {
    /// Open (or create) the journal at `path`.
    pub fn open(path: &Path) -> Result<Journal, JournalError> {
        let text = match std::fs::read_to_string(path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
            Err(e) => return Err(JournalError::new(path, format!(": {e}"))),
        };
        let mut seen = HashSet::new();
        for (n, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() {
                continue;
            }
            let id = line
                .parse::<u64>()
                .map_err(|e| JournalError::new(path, format!(" line {}: {line:?} is not a job id: {e}", n + 1)))?;
            seen.insert(id);
        }
        Ok(Journal { path: path.to_path_buf(), seen })
    }

    /// Record `job` as started, durably, unless it was seen before: whether it is new.
    pub fn start(&mut self, job: u64) -> Result<bool, JournalError> {
        if self.seen.contains(&job) {
            return Ok(false);
        }
        let failed = |e: std::io::Error, then: &str| JournalError::new(&self.path, format!(": {e}{then}"));
        if let Some(dir) = self.path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| JournalError(e.to_string()))?;
        }
        let mut file = OpenOptions::new().create(true).append(true).open(&self.path).map_err(|e| failed(e, ""))?;
        writeln!(file, "{job}").and_then(|()| file.sync_all()).map_err(|e| failed(e, "; the job is not started"))?;
        self.seen.insert(job);
        Ok(true)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A job id is started once, also across a reopening (a restarted daemon).
    #[test]
    fn a_job_id_starts_once_across_restarts() {
        let dir = std::env::temp_dir().join(format!("acr-journal-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let path = dir.join("jobs.log");
        let mut j = Journal::open(&path).unwrap();
        assert!(j.start(41).unwrap());
        assert!(!j.start(41).unwrap(), "a repeat is refused");
        assert!(j.start(42).unwrap());
        let mut again = Journal::open(&path).unwrap();
        assert!(!again.start(41).unwrap() && !again.start(42).unwrap(), "the restarted daemon remembers");
        assert!(again.start(43).unwrap());
        std::fs::write(&path, "41\nnot-an-id\n").unwrap();
        assert!(Journal::open(&path).is_err(), "a damaged journal stops the daemon instead of forgetting");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
