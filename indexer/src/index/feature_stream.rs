//! The feature store written and read one asset at a time: building or merging an index holds a
//! few assets' rows and the retrieval vectors the HNSW graph needs, never the library's patch
//! grids (160 kB of them per asset with the classical extractor).

use std::collections::VecDeque;
use std::path::{Path, PathBuf};

use arrow::array::RecordBatch;
use imaginarium_shared::geometry::ViewSet;

use super::feature_store::{FeatureRow, features_batch, features_from_batch, features_schema};
use crate::store::{ParquetSink, parquet_batches};
use crate::{IndexerError, Result};

/// Rows per written batch.
const BATCH_ROWS: usize = 1024;

/// Writes a feature store asset by asset, in the order the assets are given (ascending id), each
/// asset's rows by view set and view; keeps only the retrieval vectors.
pub struct FeatureStoreWriter {
    sink: ParquetSink,
    pending: Vec<FeatureRow>,
    retrieval: Vec<Vec<f32>>,
    last_asset: Option<String>,
}

impl FeatureStoreWriter {
    pub fn create(path: &Path) -> Result<FeatureStoreWriter> {
        Ok(FeatureStoreWriter {
            sink: ParquetSink::create(path, features_schema())?,
            pending: Vec::new(),
            retrieval: Vec::new(),
            last_asset: None,
        })
    }

    /// Appends one asset's rows (all of one asset id, greater than the previous asset's).
    pub fn push_asset(&mut self, mut rows: Vec<FeatureRow>) -> Result<()> {
        let Some(id) = rows.first().map(|r| r.asset_id.clone()) else {
            return Ok(());
        };
        if rows.iter().any(|r| r.asset_id != id) || self.last_asset.as_ref().is_some_and(|last| *last >= id) {
            return Err(IndexerError::Other(format!(
                "feature rows of asset '{id}' out of asset order (a bug in the index writer)"
            )));
        }
        rows.sort_by(|a, b| (a.view_set.name(), a.view_index).cmp(&(b.view_set.name(), b.view_index)));
        self.retrieval.extend(
            rows.iter()
                .filter(|r| r.view_set == ViewSet::Dodeca20 && !r.global.is_empty())
                .map(|r| r.global.clone()),
        );
        self.pending.extend(rows);
        self.last_asset = Some(id);
        if self.pending.len() >= BATCH_ROWS {
            self.write_pending()?;
        }
        Ok(())
    }

    fn write_pending(&mut self) -> Result<()> {
        if !self.pending.is_empty() {
            self.sink.write(&features_batch(&self.pending)?)?;
            self.pending.clear();
        }
        Ok(())
    }

    /// Puts the store in place; returns the retrieval vectors (dodeca20 views with features) in
    /// store order, what the HNSW graph is built over.
    pub fn finish(mut self) -> Result<Vec<Vec<f32>>> {
        self.write_pending()?;
        let retrieval = std::mem::take(&mut self.retrieval);
        self.sink.finish()?;
        Ok(retrieval)
    }
}

/// Reads a feature store whose rows are grouped by asset in ascending id order (as
/// [`FeatureStoreWriter`] writes them), one asset at a time, in ascending order of the ids asked
/// for: rows of assets not asked for are skipped.
pub struct SortedStoreReader {
    path: PathBuf,
    batches: Box<dyn Iterator<Item = Result<RecordBatch>>>,
    buffered: VecDeque<FeatureRow>,
    /// The last asset id seen in the file, to catch a store that is not in asset order.
    last_seen: Option<String>,
}

impl SortedStoreReader {
    pub fn open(path: &Path) -> Result<SortedStoreReader> {
        Ok(SortedStoreReader {
            path: path.to_path_buf(),
            batches: Box::new(parquet_batches(path)?),
            buffered: VecDeque::new(),
            last_seen: None,
        })
    }

    /// The next row, reading on where the buffer is empty.
    fn peek(&mut self) -> Result<Option<&FeatureRow>> {
        while self.buffered.is_empty() {
            let Some(batch) = self.batches.next() else {
                return Ok(None);
            };
            for row in features_from_batch(&batch?)? {
                if let Some(last) = &self.last_seen
                    && row.asset_id < *last
                {
                    return Err(IndexerError::Other(format!(
                        "{}: feature rows not in asset order ('{}' after '{last}'); rebuild the index with --force",
                        self.path.display(),
                        row.asset_id
                    )));
                }
                if self.last_seen.as_ref() != Some(&row.asset_id) {
                    self.last_seen = Some(row.asset_id.clone());
                }
                self.buffered.push_back(row);
            }
        }
        Ok(self.buffered.front())
    }

    /// The rows of `asset_id` (none where the store has none); ids must be asked in ascending order.
    pub fn take(&mut self, asset_id: &str) -> Result<Vec<FeatureRow>> {
        let mut rows = Vec::new();
        while let Some(row) = self.peek()? {
            match row.asset_id.as_str().cmp(asset_id) {
                std::cmp::Ordering::Less => {
                    self.buffered.pop_front();
                }
                std::cmp::Ordering::Equal => rows.extend(self.buffered.pop_front()),
                std::cmp::Ordering::Greater => break,
            }
        }
        Ok(rows)
    }
}

/// The asset ids a feature store has rows for (reading the id column only).
pub fn store_asset_ids(path: &Path) -> Result<std::collections::BTreeSet<String>> {
    let mut ids = std::collections::BTreeSet::new();
    for batch in crate::store::parquet_column_batches(path, &["asset_id"])? {
        let batch = batch?;
        let column = imaginarium_shared::schema::column::<arrow::array::StringArray>(&batch, "asset_id")
            .map_err(|e| IndexerError::Other(format!("{}: {e}", path.display())))?;
        ids.extend(column.iter().flatten().map(str::to_owned));
    }
    Ok(ids)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(id: &str, set: ViewSet, view: u16) -> FeatureRow {
        FeatureRow {
            asset_id: id.into(),
            view_set: set,
            view_index: view,
            global: if set == ViewSet::Dodeca20 {
                vec![view as f32, 1.0]
            } else {
                Vec::new()
            },
            grid: if set == ViewSet::Pose162 {
                vec![0.5; 3000]
            } else {
                Vec::new()
            },
        }
    }

    fn asset(id: &str) -> Vec<FeatureRow> {
        let mut rows: Vec<FeatureRow> = (0..162).rev().map(|v| row(id, ViewSet::Pose162, v)).collect();
        rows.extend((0..20).map(|v| row(id, ViewSet::Dodeca20, v)));
        rows
    }

    #[test]
    fn a_store_written_asset_by_asset_reads_back_asset_by_asset() {
        let tmp = tempfile::tempdir().unwrap();
        let path = tmp.path().join("features.parquet");
        let mut writer = FeatureStoreWriter::create(&path).unwrap();
        for id in ["a", "b", "c", "d", "e", "f", "g"] {
            writer.push_asset(asset(id)).unwrap();
        }
        assert!(!path.exists(), "nothing in place before finish");
        let retrieval = writer.finish().unwrap();
        assert_eq!(retrieval.len(), 7 * 20);
        assert_eq!(retrieval[21], vec![1.0, 1.0], "asset b's view 1, in store order");
        assert!(!tmp.path().join("features.parquet.tmp").exists());

        assert_eq!(
            store_asset_ids(&path).unwrap().into_iter().collect::<Vec<_>>(),
            ["a", "b", "c", "d", "e", "f", "g"]
        );
        let mut reader = SortedStoreReader::open(&path).unwrap();
        let b = reader.take("b").unwrap();
        assert_eq!(b.len(), 182);
        assert_eq!(
            (b[0].view_set, b[0].view_index),
            (ViewSet::Dodeca20, 0),
            "dodeca20 first"
        );
        assert_eq!((b[181].view_set, b[181].view_index), (ViewSet::Pose162, 161));
        assert!(reader.take("bb").unwrap().is_empty(), "an asset the store lacks");
        assert_eq!(reader.take("e").unwrap(), {
            let mut e = asset("e");
            e.sort_by(|a, b| (a.view_set.name(), a.view_index).cmp(&(b.view_set.name(), b.view_index)));
            e
        });
        assert!(reader.take("z").unwrap().is_empty());
    }

    #[test]
    fn assets_out_of_order_are_refused() {
        let tmp = tempfile::tempdir().unwrap();
        let mut writer = FeatureStoreWriter::create(&tmp.path().join("f.parquet")).unwrap();
        writer.push_asset(asset("b")).unwrap();
        assert!(writer.push_asset(asset("a")).is_err());
        drop(writer);
        assert!(
            !tmp.path().join("f.parquet.tmp").exists(),
            "an unfinished store leaves nothing"
        );
    }
}
