//! `features-<extractor>.parquet`: one row per (asset, view set, view): the global vector for
//! retrieval views, the patch grid for template views.

use std::sync::Arc;

use arrow::array::{
    Array, ArrayRef, Float32Array, Float32Builder, ListArray, ListBuilder, RecordBatch, StringArray, UInt16Array,
};
use arrow::datatypes::{DataType, Field, Schema, SchemaRef};
use imaginarium_shared::geometry::ViewSet;
use imaginarium_shared::schema::column;

use crate::{IndexerError, Result};

pub fn features_file(extractor: &str) -> String {
    format!("features-{extractor}.parquet")
}

/// One stored row.
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureRow {
    pub asset_id: String,
    pub view_set: ViewSet,
    pub view_index: u16,
    pub global: Vec<f32>,
    pub grid: Vec<f32>,
}

fn list_field(name: &str) -> Field {
    Field::new(
        name,
        DataType::List(Arc::new(Field::new("item", DataType::Float32, true))),
        false,
    )
}

pub fn features_schema() -> SchemaRef {
    Arc::new(Schema::new(vec![
        Field::new("asset_id", DataType::Utf8, false),
        Field::new("view_set", DataType::Utf8, false),
        Field::new("view_index", DataType::UInt16, false),
        list_field("global"),
        list_field("grid"),
    ]))
}

fn floats<'a>(rows: impl Iterator<Item = &'a [f32]>) -> ArrayRef {
    let mut b = ListBuilder::new(Float32Builder::new());
    for r in rows {
        b.values().append_slice(r);
        b.append(true);
    }
    Arc::new(b.finish())
}

pub fn features_batch(rows: &[FeatureRow]) -> Result<RecordBatch> {
    let columns: Vec<ArrayRef> = vec![
        Arc::new(StringArray::from_iter_values(rows.iter().map(|r| r.asset_id.as_str()))),
        Arc::new(StringArray::from_iter_values(rows.iter().map(|r| r.view_set.name()))),
        Arc::new(UInt16Array::from_iter_values(rows.iter().map(|r| r.view_index))),
        floats(rows.iter().map(|r| r.global.as_slice())),
        floats(rows.iter().map(|r| r.grid.as_slice())),
    ];
    RecordBatch::try_new(features_schema(), columns).map_err(|e| IndexerError::Other(format!("features batch: {e}")))
}

fn list_values(list: &ListArray, i: usize) -> Result<Vec<f32>> {
    let v = list.value(i);
    let f = v
        .as_any()
        .downcast_ref::<Float32Array>()
        .ok_or_else(|| IndexerError::Other("feature list items are not float32".into()))?;
    Ok(f.values().to_vec())
}

pub fn features_from_batch(batch: &RecordBatch) -> Result<Vec<FeatureRow>> {
    let err = |e: imaginarium_shared::Error| IndexerError::Other(format!("features: {e}"));
    let asset = column::<StringArray>(batch, "asset_id").map_err(err)?;
    let set = column::<StringArray>(batch, "view_set").map_err(err)?;
    let index = column::<UInt16Array>(batch, "view_index").map_err(err)?;
    let global = column::<ListArray>(batch, "global").map_err(err)?;
    let grid = column::<ListArray>(batch, "grid").map_err(err)?;
    (0..batch.num_rows())
        .map(|i| {
            Ok(FeatureRow {
                asset_id: asset.value(i).to_owned(),
                view_set: set.value(i).parse().map_err(err)?,
                view_index: index.value(i),
                global: if global.is_null(i) {
                    Vec::new()
                } else {
                    list_values(global, i)?
                },
                grid: if grid.is_null(i) {
                    Vec::new()
                } else {
                    list_values(grid, i)?
                },
            })
        })
        .collect()
}
