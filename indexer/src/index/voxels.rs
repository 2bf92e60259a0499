//! Voxel proxies of the indexed assets (`voxels.parquet`), computed once at index time so that
//! layout refinement tests intersections without touching meshes. One row per asset: its grid in
//! the canonical frame and the occupancy bits; the content hash lets an unchanged asset keep its row.

use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

use arrow::array::{Array, ArrayRef, BinaryArray, Float32Array, RecordBatch, StringArray, UInt32Array};
use arrow::datatypes::{DataType, Field, Schema, SchemaRef};
use glam::Vec3;
use imaginarium_shared::asset::AssetRecord;
use imaginarium_shared::geometry::voxels::VoxelGrid;
use imaginarium_shared::schema::column;

use crate::ingest::load_canonical_mesh;
use crate::store::{read_parquet, write_parquet};
use crate::{IndexerError, Result};

pub const VOXELS_FILE: &str = "voxels.parquet";
/// Voxels along an asset's longest side.
pub const VOXEL_MAX_DIM: u32 = 24;

fn schema() -> SchemaRef {
    let f32s = ["min_x", "min_y", "min_z", "voxel_x", "voxel_y", "voxel_z"];
    let mut fields = vec![
        Field::new("asset_id", DataType::Utf8, false),
        Field::new("content_hash", DataType::Utf8, false),
        Field::new("max_dim", DataType::UInt32, false),
        Field::new("nx", DataType::UInt32, false),
        Field::new("ny", DataType::UInt32, false),
        Field::new("nz", DataType::UInt32, false),
    ];
    fields.extend(f32s.iter().map(|n| Field::new(*n, DataType::Float32, false)));
    fields.push(Field::new("occupancy", DataType::Binary, false));
    fields.push(Field::new("column_top", DataType::Binary, false));
    Arc::new(Schema::new(fields))
}

/// One asset's proxy with the hash of the content it was computed from.
#[derive(Debug, Clone)]
pub struct VoxelRow {
    pub asset_id: String,
    pub content_hash: String,
    pub grid: VoxelGrid,
}

fn pack(bits: &[bool]) -> Vec<u8> {
    bits.chunks(8)
        .map(|c| c.iter().enumerate().fold(0u8, |b, (i, &on)| b | (u8::from(on) << i)))
        .collect()
}

fn unpack(bytes: &[u8], n: usize) -> Vec<bool> {
    (0..n)
        .map(|i| bytes.get(i / 8).is_some_and(|b| b >> (i % 8) & 1 == 1))
        .collect()
}

pub fn write_voxels(out: &Path, rows: &[VoxelRow]) -> Result<()> {
    let u32s =
        |f: &dyn Fn(&VoxelRow) -> u32| -> ArrayRef { Arc::new(UInt32Array::from_iter_values(rows.iter().map(f))) };
    let f32s =
        |f: &dyn Fn(&VoxelRow) -> f32| -> ArrayRef { Arc::new(Float32Array::from_iter_values(rows.iter().map(f))) };
    let packed: Vec<Vec<u8>> = rows.iter().map(|r| pack(&r.grid.occupied)).collect();
    let tops: Vec<Vec<u8>> = rows
        .iter()
        .map(|r| r.grid.column_top.iter().flat_map(|t| t.to_le_bytes()).collect())
        .collect();
    let columns: Vec<ArrayRef> = vec![
        Arc::new(StringArray::from_iter_values(rows.iter().map(|r| r.asset_id.as_str()))),
        Arc::new(StringArray::from_iter_values(
            rows.iter().map(|r| r.content_hash.as_str()),
        )),
        u32s(&|_| VOXEL_MAX_DIM),
        u32s(&|r| r.grid.dims[0]),
        u32s(&|r| r.grid.dims[1]),
        u32s(&|r| r.grid.dims[2]),
        f32s(&|r| r.grid.min.x),
        f32s(&|r| r.grid.min.y),
        f32s(&|r| r.grid.min.z),
        f32s(&|r| r.grid.voxel.x),
        f32s(&|r| r.grid.voxel.y),
        f32s(&|r| r.grid.voxel.z),
        Arc::new(BinaryArray::from_iter_values(packed.iter().map(|p| p.as_slice()))),
        Arc::new(BinaryArray::from_iter_values(tops.iter().map(|t| t.as_slice()))),
    ];
    let path = out.join(VOXELS_FILE);
    let batch = RecordBatch::try_new(schema(), columns).map_err(|e| IndexerError::Arrow {
        path: path.clone(),
        source: e.into(),
    })?;
    write_parquet(&path, &[batch], schema())
}

/// Every proxy of an index folder, by asset id (empty when the index predates proxies).
pub fn read_voxels(dir: &Path) -> Result<HashMap<String, VoxelRow>> {
    let path = dir.join(VOXELS_FILE);
    let mut out = HashMap::new();
    if !path.is_file() {
        return Ok(out);
    }
    let bad = |e: imaginarium_shared::Error| IndexerError::Arrow {
        path: path.clone(),
        source: e,
    };
    for b in read_parquet(&path)? {
        let s = |n: &str| column::<StringArray>(&b, n).map_err(bad);
        let u = |n: &str| column::<UInt32Array>(&b, n).map_err(bad);
        let f = |n: &str| column::<Float32Array>(&b, n).map_err(bad);
        let (id, hash, max_dim) = (s("asset_id")?, s("content_hash")?, u("max_dim")?);
        let (nx, ny, nz) = (u("nx")?, u("ny")?, u("nz")?);
        let (mx, my, mz, vx, vy, vz) = (
            f("min_x")?,
            f("min_y")?,
            f("min_z")?,
            f("voxel_x")?,
            f("voxel_y")?,
            f("voxel_z")?,
        );
        let bits = column::<BinaryArray>(&b, "occupancy").map_err(bad)?;
        let tops = column::<BinaryArray>(&b, "column_top").map_err(bad)?;
        for i in 0..b.num_rows() {
            if max_dim.value(i) != VOXEL_MAX_DIM || bits.is_null(i) {
                continue;
            }
            let dims = [nx.value(i), ny.value(i), nz.value(i)];
            let n = dims.iter().map(|d| *d as usize).product();
            let column_top: Vec<f32> = tops
                .value(i)
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            if column_top.len() != (dims[0] * dims[1]) as usize {
                continue;
            }
            let grid = VoxelGrid {
                column_top,
                dims,
                min: Vec3::new(mx.value(i), my.value(i), mz.value(i)),
                voxel: Vec3::new(vx.value(i), vy.value(i), vz.value(i)),
                occupied: unpack(bits.value(i), n),
            };
            out.insert(
                id.value(i).to_owned(),
                VoxelRow {
                    asset_id: id.value(i).to_owned(),
                    content_hash: hash.value(i).to_owned(),
                    grid,
                },
            );
        }
    }
    Ok(out)
}

/// Proxies for `records`: reused from `previous` where the content is unchanged, else computed from
/// the canonical mesh. An asset whose mesh cannot be voxelised gets no proxy (refinement then
/// falls back to its bounding box) and a warning.
pub fn voxel_rows(catalog: &Path, records: &[AssetRecord], previous: &HashMap<String, VoxelRow>) -> Vec<VoxelRow> {
    records
        .iter()
        .filter_map(|rec| {
            if let Some(p) = previous.get(&rec.meta.id)
                && p.content_hash == rec.content_hash
            {
                return Some(p.clone());
            }
            let grid = load_canonical_mesh(catalog, rec)
                .map_err(|e| e.to_string())
                .and_then(|m| VoxelGrid::from_mesh(&m, VOXEL_MAX_DIM).map_err(|e| e.to_string()));
            match grid {
                Ok(grid) => Some(VoxelRow {
                    asset_id: rec.meta.id.clone(),
                    content_hash: rec.content_hash.clone(),
                    grid,
                }),
                Err(e) => {
                    tracing::warn!(asset = %rec.meta.id, "no voxel proxy: {e}");
                    None
                }
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bits_pack_and_unpack() {
        let bits: Vec<bool> = (0..29).map(|i| i % 3 == 0 || i == 28).collect();
        assert_eq!(unpack(&pack(&bits), bits.len()), bits);
    }
}
