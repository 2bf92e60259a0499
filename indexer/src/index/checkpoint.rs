//! The progress of a build that has not finished: the feature rows of finished assets are flushed
//! to Parquet part files in `<index>/.partial/` as the build goes, so that a build killed half-way
//! and started again on the same catalog and settings renders only the assets it had not finished.
//! The parts are also where the finished rows wait for the final write (read back a part at a
//! time), so a build holds no more than a few assets' rows whatever the library's size. The
//! checkpoint is removed once the index itself is written.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::feature_store::{FeatureRow, features_batch, features_from_batch, features_schema};
use crate::store::{read_parquet, write_atomic, write_parquet};
use crate::{IndexerError, Result};

/// The checkpoint's folder inside an index folder.
pub const PARTIAL_DIR: &str = ".partial";
const STATE_FILE: &str = "state.json";
/// Finished assets held before they are flushed as one part: a kill loses at most these.
const FLUSH_ASSETS: usize = 8;

/// What the checkpoint holds: for which settings, and which assets (at which content hash) each
/// part file has the rows of.
#[derive(Debug, Default, Serialize, Deserialize)]
struct State {
    settings_key: String,
    parts: Vec<Part>,
}

#[derive(Debug, Serialize, Deserialize)]
struct Part {
    file: String,
    /// Asset id → content hash.
    assets: BTreeMap<String, String>,
}

/// An open checkpoint of one build.
pub struct Checkpoint {
    dir: PathBuf,
    state: State,
    pending: Vec<(String, String, Vec<FeatureRow>)>,
    /// Asset id → the part holding its current rows.
    located: HashMap<String, usize>,
    /// Parts read back for [`Checkpoint::take`], with the rows not yet taken.
    loaded: HashMap<usize, HashMap<String, Vec<FeatureRow>>>,
}

impl Checkpoint {
    /// The checkpoint in `out` for a build with `settings_key`. One left by a build with other
    /// settings, or unreadable, is discarded: it only means less can be resumed.
    pub fn open(out: &Path, settings_key: &str) -> Result<Checkpoint> {
        let dir = out.join(PARTIAL_DIR);
        let state = std::fs::read(dir.join(STATE_FILE))
            .ok()
            .and_then(|bytes| serde_json::from_slice::<State>(&bytes).ok())
            .filter(|s| s.settings_key == settings_key);
        let state = match state {
            Some(state) => state,
            None => {
                if dir.exists() {
                    std::fs::remove_dir_all(&dir).map_err(|e| IndexerError::io(&dir, e))?;
                }
                State {
                    settings_key: settings_key.to_owned(),
                    parts: Vec::new(),
                }
            }
        };
        std::fs::create_dir_all(&dir).map_err(|e| IndexerError::io(&dir, e))?;
        Ok(Checkpoint {
            dir,
            state,
            pending: Vec::new(),
            located: HashMap::new(),
            loaded: HashMap::new(),
        })
    }

    /// The assets a previous run finished whose content hash is still the one in `wanted` (asset
    /// id → hash). Each part is read through once to check it; one that cannot be read is skipped
    /// (its assets are rendered again).
    pub fn finished(&mut self, wanted: &BTreeMap<String, String>) -> BTreeSet<String> {
        let mut found = BTreeSet::new();
        for (k, part) in self.state.parts.iter().enumerate() {
            let current: Vec<&String> = part
                .assets
                .iter()
                .filter(|(id, h)| wanted.get(id.as_str()) == Some(h))
                .map(|(id, _)| id)
                .collect();
            if current.is_empty() {
                continue;
            }
            let path = self.dir.join(&part.file);
            match read_part(&path) {
                Ok(rows) => {
                    for id in current.into_iter().filter(|id| rows.contains_key(id.as_str())) {
                        self.located.insert(id.clone(), k);
                        found.insert(id.clone());
                    }
                }
                Err(e) => {
                    tracing::warn!(part = %path.display(), error = %e, "checkpoint part unreadable; its assets are rendered again")
                }
            }
        }
        found
    }

    /// The rows of a finished asset (one that [`Checkpoint::finished`] named or that was added),
    /// read back from its part; each asset's rows can be taken once.
    pub fn take(&mut self, asset_id: &str) -> Result<Vec<FeatureRow>> {
        self.flush()?;
        let missing = || IndexerError::Other(format!("index checkpoint: no rows for asset '{asset_id}'"));
        let k = self.located.remove(asset_id).ok_or_else(missing)?;
        if !self.loaded.contains_key(&k) {
            let path = self.dir.join(&self.state.parts[k].file);
            let mut rows = read_part(&path)?;
            // Only the assets still to be taken from this part are held.
            rows.retain(|id, _| id == asset_id || self.located.get(id) == Some(&k));
            self.loaded.insert(k, rows);
        }
        let rows = self.loaded.get_mut(&k).and_then(|part| part.remove(asset_id));
        if self.loaded.get(&k).is_some_and(HashMap::is_empty) {
            self.loaded.remove(&k);
        }
        rows.ok_or_else(missing)
    }

    /// Records a finished asset; every few assets they are flushed as one part.
    pub fn add(&mut self, asset_id: &str, content_hash: &str, rows: Vec<FeatureRow>) -> Result<()> {
        self.pending.push((asset_id.to_owned(), content_hash.to_owned(), rows));
        if self.pending.len() >= FLUSH_ASSETS {
            self.flush()?;
        }
        Ok(())
    }

    /// Writes the pending assets as a part file, then the state that names it (so a kill between
    /// the two leaves an unnamed file, never a named file that is not whole).
    pub fn flush(&mut self) -> Result<()> {
        if self.pending.is_empty() {
            return Ok(());
        }
        let k = self.state.parts.len();
        let file = format!("part-{k:06}.parquet");
        let (mut rows, mut assets) = (Vec::new(), BTreeMap::new());
        for (id, hash, r) in self.pending.drain(..) {
            rows.extend(r);
            assets.insert(id, hash);
        }
        write_parquet(&self.dir.join(&file), &[features_batch(&rows)?], features_schema())?;
        self.located.extend(assets.keys().map(|id| (id.clone(), k)));
        self.state.parts.push(Part { file, assets });
        let state =
            serde_json::to_vec(&self.state).map_err(|e| IndexerError::Other(format!("checkpoint state: {e}")))?;
        write_atomic(&self.dir.join(STATE_FILE), &state)
    }

    /// Removes the checkpoint: the index it was for is written.
    pub fn remove(self) -> Result<()> {
        std::fs::remove_dir_all(&self.dir).map_err(|e| IndexerError::io(&self.dir, e))
    }
}

/// A part's rows by asset.
fn read_part(path: &Path) -> Result<HashMap<String, Vec<FeatureRow>>> {
    let mut rows: HashMap<String, Vec<FeatureRow>> = HashMap::new();
    for batch in read_parquet(path)? {
        for row in features_from_batch(&batch)? {
            rows.entry(row.asset_id.clone()).or_default().push(row);
        }
    }
    Ok(rows)
}

/// Removes a checkpoint left in `out`, if any (the index there is complete).
pub fn discard(out: &Path) -> Result<()> {
    let dir = out.join(PARTIAL_DIR);
    if dir.exists() {
        std::fs::remove_dir_all(&dir).map_err(|e| IndexerError::io(&dir, e))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use imaginarium_shared::geometry::ViewSet;

    use super::*;

    fn rows(id: &str) -> Vec<FeatureRow> {
        vec![FeatureRow {
            asset_id: id.into(),
            view_set: ViewSet::Dodeca20,
            view_index: 0,
            global: vec![1.0, 2.0],
            grid: Vec::new(),
        }]
    }

    #[test]
    fn finished_assets_survive_a_restart_while_their_hash_and_settings_hold() {
        let tmp = tempfile::tempdir().unwrap();
        let mut c = Checkpoint::open(tmp.path(), "k1").unwrap();
        for id in ["a", "b", "c"] {
            c.add(id, &format!("h-{id}"), rows(id)).unwrap();
        }
        c.flush().unwrap();
        c.add("d", "h-d", rows("d")).unwrap(); // pending, never flushed: lost with the kill
        drop(c);
        let wanted: BTreeMap<String, String> = [("a", "h-a"), ("b", "changed"), ("c", "h-c"), ("d", "h-d")]
            .into_iter()
            .map(|(a, h)| (a.to_owned(), h.to_owned()))
            .collect();
        let mut resumed = Checkpoint::open(tmp.path(), "k1").unwrap();
        let found: Vec<String> = resumed.finished(&wanted).into_iter().collect();
        assert_eq!(found, ["a", "c"], "b changed since, d was never flushed");
        assert_eq!(resumed.take("c").unwrap(), rows("c"));
        assert!(resumed.take("c").is_err(), "taken once");
        assert!(resumed.take("b").is_err(), "b's rows are stale");
        resumed.add("e", "h-e", rows("e")).unwrap();
        assert_eq!(
            resumed.take("e").unwrap(),
            rows("e"),
            "a pending asset is flushed, then read back"
        );
        assert_eq!(resumed.take("a").unwrap(), rows("a"));
        drop(resumed);
        let mut other = Checkpoint::open(tmp.path(), "k2").unwrap();
        assert!(other.finished(&wanted).is_empty(), "other settings start afresh");
        other.remove().unwrap();
        assert!(!tmp.path().join(PARTIAL_DIR).exists());
    }
}
