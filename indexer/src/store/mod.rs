//! Parquet files written atomically (temporary file, then rename) and read back whole, and the
//! durable-write steps every output goes through ([`durable`]).

pub mod durable;

use std::fs::File;
use std::path::Path;
use std::sync::Arc;

use arrow::array::RecordBatch;
use parquet::arrow::ArrowWriter;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::basic::Compression;
use parquet::file::properties::WriterProperties;

use crate::{IndexerError, Result};

/// Writes batches (all of one schema) to `path` atomically; readers never see half a file.
pub fn write_parquet(path: &Path, batches: &[RecordBatch], schema: arrow::datatypes::SchemaRef) -> Result<()> {
    let tmp = path.with_extension("parquet.tmp");
    let pq = |source| IndexerError::Parquet {
        path: path.to_path_buf(),
        source,
    };
    let file = File::create(&tmp).map_err(|e| IndexerError::io(&tmp, e))?;
    let props = WriterProperties::builder().set_compression(Compression::SNAPPY).build();
    let mut writer = ArrowWriter::try_new(file, Arc::clone(&schema), Some(props)).map_err(pq)?;
    for b in batches {
        writer.write(b).map_err(pq)?;
    }
    let file = writer.into_inner().map_err(pq)?;
    durable::sync_file(&file, &tmp).map_err(|e| IndexerError::io(&tmp, e))?;
    drop(file);
    durable::rename(&tmp, path).map_err(|e| IndexerError::io(path, e))?;
    durable::sync_parent(path).map_err(|e| IndexerError::io(path, e))
}

/// Reads every batch of a Parquet file.
pub fn read_parquet(path: &Path) -> Result<Vec<RecordBatch>> {
    let pq = |source| IndexerError::Parquet {
        path: path.to_path_buf(),
        source,
    };
    let file = File::open(path).map_err(|e| IndexerError::io(path, e))?;
    let reader = ParquetRecordBatchReaderBuilder::try_new(file)
        .map_err(pq)?
        .build()
        .map_err(pq)?;
    reader
        .collect::<std::result::Result<Vec<_>, _>>()
        .map_err(|e| IndexerError::Parquet {
            path: path.to_path_buf(),
            source: e.into(),
        })
}

/// Writes bytes atomically and durably: a temporary file, fsync'd, renamed over `path`, and the
/// folder fsync'd, so after a power loss `path` holds either the old bytes or all of the new.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut tmp_name = path.file_name().unwrap_or_default().to_os_string();
    tmp_name.push(".tmp");
    let tmp = path.with_file_name(tmp_name);
    let io = |p: &Path, e| IndexerError::io(p, e);
    {
        let mut file = File::create(&tmp).map_err(|e| io(&tmp, e))?;
        std::io::Write::write_all(&mut file, bytes).map_err(|e| io(&tmp, e))?;
        durable::sync_file(&file, &tmp).map_err(|e| io(&tmp, e))?;
    }
    durable::rename(&tmp, path).map_err(|e| io(path, e))?;
    durable::sync_parent(path).map_err(|e| io(path, e))
}
