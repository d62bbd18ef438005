//! The evaluation cache: one JSON object per line, appended as each simulation finishes,
//! so an interrupted search loses nothing and a rerun reuses every finished simulation.
//!
//! The key is everything that determines a run's result: the model identity (e.g.
//! modelIdentifier and GUID), A, f*, every parameter value (the model's defaults overlaid
//! with the user's, so a changed default is a new key) and the communication step. Floats
//! are written in Rust's shortest round-trip form, so equal keys mean bit-equal inputs.
//!
//! `t_max` is not in the key: an entry is reused for a request with `t_max'` when it
//! answers it — a crossing at T* ≤ t_max', or no crossing up to a `t_max ≥ t_max'` (a
//! failure is reused as is). A longer `t_max` thus re-runs only the runs that stopped
//! short of it.

use std::collections::{BTreeMap, HashMap};
use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use serde::{Deserialize, Serialize};

use crate::objective::SimResult;

/// Errors of the cache file.
#[derive(Debug, thiserror::Error)]
pub enum CacheError {
    /// The file could not be opened, read or appended to.
    #[error("cache file {path}: {source}; pass --cache PATH elsewhere or --fresh")]
    Io {
        /// The cache file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
}

/// What one cached simulation gave.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CacheEntry {
    /// The key ([`cache_key`]).
    pub key: String,
    /// Model identity.
    pub model: String,
    /// A.
    pub amplitude: f64,
    /// f*.
    pub frequency: f64,
    /// Effective parameters.
    pub params: BTreeMap<String, f64>,
    /// Communication step.
    pub step: f64,
    /// The t_max the run was made with.
    pub t_max: f64,
    /// The measurement, or `None` when the run failed.
    pub result: Option<SimResult>,
    /// Why the run failed, when it did.
    pub failure: Option<String>,
    /// Wall time of the simulation (s).
    pub wall_s: f64,
}

impl CacheEntry {
    /// Does this entry answer a request with `t_max`?
    pub fn answers(&self, t_max: f64) -> bool {
        match &self.result {
            None => true,
            Some(r) => match r.migration_time {
                Some(t) => t <= t_max,
                None => self.t_max >= t_max,
            },
        }
    }
}

/// The cache key of one run (see the module doc).
pub fn cache_key(
    model: &str,
    amplitude: f64,
    frequency: f64,
    params: &BTreeMap<String, f64>,
    step: f64,
) -> String {
    let mut k = format!("model={model:?};A={amplitude:?};f={frequency:?};step={step:?}");
    for (name, v) in params {
        k.push_str(&format!(";{name:?}={v:?}"));
    }
    k
}

/// The cache: entries in memory, new ones appended to the file (if any).
#[derive(Debug, Default)]
pub struct Cache {
    path: Option<PathBuf>,
    entries: Mutex<HashMap<String, CacheEntry>>,
    /// Lines of the file that could not be parsed (skipped).
    pub skipped_lines: usize,
}

impl Cache {
    /// A cache that keeps nothing on disk.
    pub fn in_memory() -> Self {
        Self::default()
    }

    /// Open (or create on the first append) the cache at `path`. With `fresh`, existing
    /// entries are ignored (new ones are still appended). Unreadable lines are skipped and
    /// counted (a line cut by a crash, for instance).
    pub fn open(path: &Path, fresh: bool) -> Result<Self, CacheError> {
        let mut entries = HashMap::new();
        let mut skipped = 0;
        if !fresh && path.exists() {
            let f = std::fs::File::open(path).map_err(|source| CacheError::Io {
                path: path.to_path_buf(),
                source,
            })?;
            for line in std::io::BufReader::new(f).lines() {
                let line = line.map_err(|source| CacheError::Io {
                    path: path.to_path_buf(),
                    source,
                })?;
                if line.trim().is_empty() {
                    continue;
                }
                match serde_json::from_str::<CacheEntry>(&line) {
                    Ok(e) => {
                        // A later line for the same key wins (e.g. a longer t_max).
                        entries.insert(e.key.clone(), e);
                    }
                    Err(_) => skipped += 1,
                }
            }
        }
        // A line cut by a crash must not swallow the next append.
        if let Ok(bytes) = std::fs::read(path) {
            if bytes.last().is_some_and(|&b| b != b'\n') {
                let mut f = std::fs::OpenOptions::new()
                    .append(true)
                    .open(path)
                    .map_err(|source| CacheError::Io {
                        path: path.to_path_buf(),
                        source,
                    })?;
                f.write_all(b"\n").map_err(|source| CacheError::Io {
                    path: path.to_path_buf(),
                    source,
                })?;
            }
        }
        Ok(Self {
            path: Some(path.to_path_buf()),
            entries: Mutex::new(entries),
            skipped_lines: skipped,
        })
    }

    /// The file, if any.
    pub fn path(&self) -> Option<&Path> {
        self.path.as_deref()
    }

    /// Number of entries held.
    pub fn len(&self) -> usize {
        self.lock().len()
    }

    /// True when no entry is held.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The entry for `key` if it answers a request with `t_max`.
    pub fn lookup(&self, key: &str, t_max: f64) -> Option<CacheEntry> {
        self.lock().get(key).filter(|e| e.answers(t_max)).cloned()
    }

    /// Keep `entry` and append it to the file.
    pub fn insert(&self, entry: CacheEntry) -> Result<(), CacheError> {
        let mut map = self.lock();
        if let Some(path) = &self.path {
            let io = |source| CacheError::Io {
                path: path.clone(),
                source,
            };
            if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir).map_err(io)?;
            }
            let mut f = std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(path)
                .map_err(io)?;
            let mut line = serde_json::to_string(&entry).expect("cache entries serialize");
            line.push('\n');
            f.write_all(line.as_bytes()).map_err(io)?;
        }
        map.insert(entry.key.clone(), entry);
        Ok(())
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, HashMap<String, CacheEntry>> {
        self.entries.lock().unwrap_or_else(|p| p.into_inner())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn entry(key: &str, t: Option<f64>, t_max: f64) -> CacheEntry {
        CacheEntry {
            key: key.into(),
            model: "m".into(),
            amplitude: 1.0,
            frequency: 0.01,
            params: BTreeMap::new(),
            step: 0.05,
            t_max,
            result: Some(SimResult {
                migration_time: t,
                path_length: None,
                peak_d12: None,
            }),
            failure: None,
            wall_s: 0.0,
        }
    }

    #[test]
    fn t_max_validity() {
        let crossed = entry("a", Some(5.0), 10.0);
        assert!(crossed.answers(5.0) && crossed.answers(100.0) && !crossed.answers(4.0));
        let none = entry("b", None, 10.0);
        assert!(none.answers(10.0) && none.answers(3.0) && !none.answers(10.5));
    }

    #[test]
    fn file_round_trip_and_fresh() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sub/cache.jsonl");
        let c = Cache::open(&path, false).unwrap();
        c.insert(entry("a", Some(5.0), 10.0)).unwrap();
        c.insert(entry("b", None, 10.0)).unwrap();
        // A torn last line is skipped.
        std::fs::OpenOptions::new()
            .append(true)
            .open(&path)
            .unwrap()
            .write_all(b"{\"key\": \"c\", \"mod")
            .unwrap();
        let c2 = Cache::open(&path, false).unwrap();
        assert_eq!((c2.len(), c2.skipped_lines), (2, 1));
        assert_eq!(c2.lookup("a", 10.0), Some(entry("a", Some(5.0), 10.0)));
        assert!(c2.lookup("b", 20.0).is_none());
        c2.insert(entry("d", Some(1.0), 10.0)).unwrap();
        let c3 = Cache::open(&path, false).unwrap();
        assert_eq!((c3.len(), c3.skipped_lines), (3, 1));
        let c4 = Cache::open(&path, true).unwrap();
        assert!(c4.is_empty());
    }
}
