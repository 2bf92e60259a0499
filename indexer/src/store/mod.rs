//! Parquet files written atomically (temporary file, then rename) and read back whole, and the
//! durable-write steps every output goes through ([`durable`]).

pub mod durable;

use std::fs::File;
use std::path::{Path, PathBuf};

use arrow::array::RecordBatch;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::arrow::{ArrowWriter, ProjectionMask};
use parquet::basic::Compression;
use parquet::file::properties::WriterProperties;

use crate::{IndexerError, Result};

/// Bytes a row group may buffer before it is written out.
const ROW_GROUP_BYTES: usize = 32 << 20;

/// A Parquet file written batch by batch: the batches go to a temporary file beside `path`, which
/// replaces `path` durably only at [`ParquetSink::finish`]; a sink dropped unfinished removes its
/// temporary file and leaves `path` as it was, so readers never see half a file.
pub struct ParquetSink {
    path: PathBuf,
    tmp: PathBuf,
    writer: Option<ArrowWriter<File>>,
}

impl ParquetSink {
    pub fn create(path: &Path, schema: arrow::datatypes::SchemaRef) -> Result<ParquetSink> {
        let tmp = path.with_extension("parquet.tmp");
        let file = File::create(&tmp).map_err(|e| IndexerError::io(&tmp, e))?;
        let props = WriterProperties::builder().set_compression(Compression::SNAPPY).build();
        let writer = ArrowWriter::try_new(file, schema, Some(props)).map_err(|source| IndexerError::Parquet {
            path: path.to_path_buf(),
            source,
        })?;
        Ok(ParquetSink {
            path: path.to_path_buf(),
            tmp,
            writer: Some(writer),
        })
    }

    pub fn write(&mut self, batch: &RecordBatch) -> Result<()> {
        let Some(writer) = self.writer.as_mut() else {
            return Ok(());
        };
        let error = |source| IndexerError::Parquet {
            path: self.path.clone(),
            source,
        };
        writer.write(batch).map_err(error)?;
        // A row group is buffered whole until it is closed: closed early for wide rows, so that
        // a feature store of any size is written in bounded memory.
        if writer.in_progress_size() >= ROW_GROUP_BYTES {
            writer.flush().map_err(error)?;
        }
        Ok(())
    }

    /// Closes the file and puts it in place (fsync'd, renamed, folder fsync'd).
    pub fn finish(mut self) -> Result<()> {
        let Some(writer) = self.writer.take() else {
            return Ok(());
        };
        let file = writer.into_inner().map_err(|source| IndexerError::Parquet {
            path: self.path.clone(),
            source,
        })?;
        durable::sync_file(&file, &self.tmp).map_err(|e| IndexerError::io(&self.tmp, e))?;
        drop(file);
        durable::rename(&self.tmp, &self.path).map_err(|e| IndexerError::io(&self.path, e))?;
        durable::sync_parent(&self.path).map_err(|e| IndexerError::io(&self.path, e))
    }
}

impl Drop for ParquetSink {
    fn drop(&mut self) {
        if self.writer.take().is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// Writes batches (all of one schema) to `path` atomically; readers never see half a file.
pub fn write_parquet(path: &Path, batches: &[RecordBatch], schema: arrow::datatypes::SchemaRef) -> Result<()> {
    let mut sink = ParquetSink::create(path, schema)?;
    for b in batches {
        sink.write(b)?;
    }
    sink.finish()
}

/// The batches of a Parquet file one at a time (each a row group or less), for files too large to
/// hold whole.
pub fn parquet_batches(path: &Path) -> Result<impl Iterator<Item = Result<RecordBatch>> + use<>> {
    batches(path, None)
}

/// The batches of some columns of a Parquet file, one at a time: the other columns are not read.
pub fn parquet_column_batches(
    path: &Path,
    columns: &[&str],
) -> Result<impl Iterator<Item = Result<RecordBatch>> + use<>> {
    batches(path, Some(columns))
}

fn batches(path: &Path, columns: Option<&[&str]>) -> Result<impl Iterator<Item = Result<RecordBatch>> + use<>> {
    let pq = |source| IndexerError::Parquet {
        path: path.to_path_buf(),
        source,
    };
    let file = File::open(path).map_err(|e| IndexerError::io(path, e))?;
    let mut builder = ParquetRecordBatchReaderBuilder::try_new(file).map_err(pq)?;
    if let Some(columns) = columns {
        let mask = ProjectionMask::columns(builder.parquet_schema(), columns.iter().copied());
        builder = builder.with_projection(mask);
    }
    let reader = builder.build().map_err(pq)?;
    let path = path.to_path_buf();
    Ok(reader.map(move |batch| {
        batch.map_err(|e| IndexerError::Parquet {
            path: path.clone(),
            source: e.into(),
        })
    }))
}

/// Reads every batch of a Parquet file.
pub fn read_parquet(path: &Path) -> Result<Vec<RecordBatch>> {
    parquet_batches(path)?.collect()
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
