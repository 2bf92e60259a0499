//! Arrow schemas of the Parquet files other crates and tools read, with conversions.

use std::sync::Arc;

use arrow::array::{
    Array, ArrayRef, BooleanArray, FixedSizeListArray, FixedSizeListBuilder, Float32Array, Float32Builder, ListArray,
    ListBuilder, RecordBatch, StringArray, StringBuilder, UInt64Array,
};
use arrow::datatypes::{DataType, Field, Schema, SchemaRef};

use crate::asset::{AssetMeta, AssetRecord, Placement, ScalingStrategy, Symmetry};
use crate::{Error, Result};

fn vec3_type() -> DataType {
    DataType::FixedSizeList(Arc::new(Field::new("item", DataType::Float32, false)), 3)
}

fn string_list_type() -> DataType {
    DataType::List(Arc::new(Field::new("item", DataType::Utf8, true)))
}

fn string_lists<'a>(lists: impl Iterator<Item = &'a [String]>) -> ArrayRef {
    let mut b = ListBuilder::new(StringBuilder::new());
    for list in lists {
        for s in list {
            b.values().append_value(s);
        }
        b.append(true);
    }
    Arc::new(b.finish())
}

/// A column added after the first catalogs were written: `None` where a catalog lacks it (its
/// rows read as empty or silent).
fn optional_column<'a, T: 'static>(batch: &'a RecordBatch, name: &str) -> Result<Option<&'a T>> {
    if batch.column_by_name(name).is_none() {
        return Ok(None);
    }
    column::<T>(batch, name).map(Some)
}

/// The strings of row `i` of such a column.
fn string_list_at(list: Option<&ListArray>, name: &str, i: usize) -> Result<Vec<String>> {
    let Some(list) = list else { return Ok(Vec::new()) };
    let row = list.value(i);
    let items = row
        .as_any()
        .downcast_ref::<StringArray>()
        .ok_or_else(|| Error::invalid(name, "items are not strings"))?;
    Ok(items.iter().map(|s| s.unwrap_or_default().to_owned()).collect())
}

/// `assets.parquet`: one row per ingested asset.
pub fn assets_schema() -> SchemaRef {
    Arc::new(Schema::new(vec![
        Field::new("id", DataType::Utf8, false),
        Field::new("category", DataType::Utf8, false),
        Field::new("retrieval_class", DataType::Utf8, false),
        Field::new("caption", DataType::Utf8, false),
        Field::new("model", DataType::Utf8, false),
        Field::new("source_model", DataType::Utf8, false),
        Field::new("mesh_path", DataType::Utf8, false),
        Field::new("size_m", vec3_type(), true),
        Field::new("extent_m", vec3_type(), false),
        Field::new("up_axis", DataType::Utf8, false),
        Field::new("front_axis", DataType::Utf8, false),
        // Null where the metadata is silent (older catalogs always give one).
        Field::new("scaling_strategy", DataType::Utf8, true),
        // Null where the metadata is silent.
        Field::new("symmetry", DataType::Utf8, true),
        Field::new(
            "placement",
            DataType::List(Arc::new(Field::new("item", DataType::Utf8, true))),
            false,
        ),
        Field::new("align_to_wall", DataType::Boolean, false),
        Field::new("subspaces_json", DataType::Utf8, false),
        Field::new("license", DataType::Utf8, false),
        Field::new("source", DataType::Utf8, false),
        Field::new("author", DataType::Utf8, false),
        Field::new("alternate_captions", string_list_type(), false),
        Field::new("aliases", string_list_type(), false),
        Field::new("triangle_count", DataType::UInt64, false),
        Field::new("vertex_count", DataType::UInt64, false),
        Field::new("content_hash", DataType::Utf8, false),
        Field::new("inferred_symmetry", DataType::Utf8, true),
        // JSON list of `SupportSurface`; null in catalogs written before ingestion read them.
        Field::new("inferred_surfaces_json", DataType::Utf8, true),
        Field::new("inferred_scaling", DataType::Utf8, true),
        // Empty where the metadata names placements; absent in catalogs written before.
        Field::new(
            "inferred_placement",
            DataType::List(Arc::new(Field::new("item", DataType::Utf8, true))),
            true,
        ),
    ]))
}

/// A nullable column of names (a symmetry, a scaling strategy): null where nothing was said.
fn optional_names(values: impl Iterator<Item = Option<&'static str>>) -> ArrayRef {
    Arc::new(StringArray::from_iter(values))
}

/// Row `row` of such a column parsed, `None` where it is null or the column is absent.
fn parsed_at<T: std::str::FromStr<Err = Error>>(column: Option<&StringArray>, row: usize) -> Result<Option<T>> {
    match column {
        Some(c) if !c.is_null(row) => Ok(Some(c.value(row).parse()?)),
        _ => Ok(None),
    }
}

fn strings<'a>(rows: &'a [AssetRecord], f: impl Fn(&'a AssetRecord) -> &'a str) -> ArrayRef {
    Arc::new(StringArray::from_iter_values(rows.iter().map(f)))
}

fn vec3s(values: impl Iterator<Item = Option<[f32; 3]>>) -> ArrayRef {
    let mut b = FixedSizeListBuilder::new(Float32Builder::new(), 3).with_field(Arc::new(Field::new(
        "item",
        DataType::Float32,
        false,
    )));
    for v in values {
        match v {
            Some(v) => {
                b.values().append_slice(&v);
                b.append(true);
            }
            None => {
                b.values().append_slice(&[0.0; 3]);
                b.append(false);
            }
        }
    }
    Arc::new(b.finish())
}

/// A list column of placements, one list a row.
fn placement_lists<'a>(lists: impl Iterator<Item = &'a [Placement]>) -> ArrayRef {
    let mut column = ListBuilder::new(StringBuilder::new());
    for list in lists {
        for p in list {
            column.values().append_value(p.name());
        }
        column.append(true);
    }
    Arc::new(column.finish())
}

pub fn assets_to_batch(rows: &[AssetRecord]) -> Result<RecordBatch> {
    let subspaces: Vec<String> = rows
        .iter()
        .map(|r| serde_json::to_string(&r.meta.subspaces))
        .collect::<std::result::Result<_, _>>()
        .map_err(|source| Error::Json {
            what: "subspaces".into(),
            source,
        })?;
    let surfaces: Vec<String> = rows
        .iter()
        .map(|r| serde_json::to_string(&r.inferred_surfaces))
        .collect::<std::result::Result<_, _>>()
        .map_err(|source| Error::Json {
            what: "inferred surfaces".into(),
            source,
        })?;
    let columns: Vec<ArrayRef> = vec![
        strings(rows, |r| &r.meta.id),
        strings(rows, |r| &r.meta.category),
        strings(rows, |r| &r.meta.retrieval_class),
        strings(rows, |r| &r.meta.caption),
        strings(rows, |r| &r.meta.model),
        strings(rows, |r| &r.source_model),
        strings(rows, |r| &r.mesh_path),
        vec3s(rows.iter().map(|r| r.meta.size_m)),
        vec3s(rows.iter().map(|r| Some(r.extent_m))),
        Arc::new(StringArray::from_iter_values(
            rows.iter().map(|r| r.meta.up_axis.to_string()),
        )),
        Arc::new(StringArray::from_iter_values(
            rows.iter().map(|r| r.meta.front_axis.to_string()),
        )),
        optional_names(
            rows.iter()
                .map(|r| r.meta.scaling_strategy.map(ScalingStrategy::as_str)),
        ),
        optional_names(rows.iter().map(|r| r.meta.symmetry.map(Symmetry::name))),
        placement_lists(rows.iter().map(|r| r.meta.placement.as_slice())),
        Arc::new(BooleanArray::from_iter(rows.iter().map(|r| Some(r.meta.align_to_wall)))),
        Arc::new(StringArray::from_iter_values(subspaces)),
        strings(rows, |r| &r.meta.license),
        strings(rows, |r| &r.meta.source),
        strings(rows, |r| &r.meta.author),
        string_lists(rows.iter().map(|r| r.meta.alternate_captions.as_slice())),
        string_lists(rows.iter().map(|r| r.meta.aliases.as_slice())),
        Arc::new(UInt64Array::from_iter_values(rows.iter().map(|r| r.triangle_count))),
        Arc::new(UInt64Array::from_iter_values(rows.iter().map(|r| r.vertex_count))),
        strings(rows, |r| &r.content_hash),
        optional_names(rows.iter().map(|r| r.inferred_symmetry.map(Symmetry::name))),
        Arc::new(StringArray::from_iter_values(surfaces)),
        optional_names(rows.iter().map(|r| r.inferred_scaling.map(ScalingStrategy::as_str))),
        placement_lists(rows.iter().map(|r| r.inferred_placement.as_slice())),
    ];
    Ok(RecordBatch::try_new(assets_schema(), columns)?)
}

/// Typed column access with errors that name the column.
pub fn column<'a, T: 'static>(batch: &'a RecordBatch, name: &str) -> Result<&'a T> {
    batch
        .column_by_name(name)
        .ok_or_else(|| Error::invalid(name, "column is missing"))?
        .as_any()
        .downcast_ref::<T>()
        .ok_or_else(|| Error::invalid(name, "column has the wrong type"))
}

fn vec3_at(list: &FixedSizeListArray, row: usize) -> Result<Option<[f32; 3]>> {
    if list.is_null(row) {
        return Ok(None);
    }
    let values = list.value(row);
    let v = values
        .as_any()
        .downcast_ref::<Float32Array>()
        .ok_or_else(|| Error::invalid("vec3", "items are not float32"))?;
    if v.len() != 3 {
        return Err(Error::invalid("vec3", format!("has {} items", v.len())));
    }
    Ok(Some([v.value(0), v.value(1), v.value(2)]))
}

pub fn assets_from_batch(batch: &RecordBatch) -> Result<Vec<AssetRecord>> {
    let s = |name: &str| column::<StringArray>(batch, name);
    let (id, category, class, caption, model, source_model, mesh_path) = (
        s("id")?,
        s("category")?,
        s("retrieval_class")?,
        s("caption")?,
        s("model")?,
        s("source_model")?,
        s("mesh_path")?,
    );
    let (up, front, scaling, symmetry, subspaces) = (
        s("up_axis")?,
        s("front_axis")?,
        s("scaling_strategy")?,
        s("symmetry")?,
        s("subspaces_json")?,
    );
    let (license, source, author, hash) = (s("license")?, s("source")?, s("author")?, s("content_hash")?);
    let size = column::<FixedSizeListArray>(batch, "size_m")?;
    let extent = column::<FixedSizeListArray>(batch, "extent_m")?;
    let placement = column::<ListArray>(batch, "placement")?;
    let align = column::<BooleanArray>(batch, "align_to_wall")?;
    let tris = column::<UInt64Array>(batch, "triangle_count")?;
    let verts = column::<UInt64Array>(batch, "vertex_count")?;
    let alternate_captions = optional_column::<ListArray>(batch, "alternate_captions")?;
    let aliases = optional_column::<ListArray>(batch, "aliases")?;
    let inferred_symmetry = optional_column::<StringArray>(batch, "inferred_symmetry")?;
    let inferred_scaling = optional_column::<StringArray>(batch, "inferred_scaling")?;
    let inferred_surfaces = optional_column::<StringArray>(batch, "inferred_surfaces_json")?;
    let inferred_placement = optional_column::<ListArray>(batch, "inferred_placement")?;
    let placements_at = |column: Option<&ListArray>, name: &str, i: usize| -> Result<Vec<Placement>> {
        string_list_at(column, name, i)?.iter().map(|p| p.parse()).collect()
    };
    (0..batch.num_rows())
        .map(|i| {
            let placement = placements_at(Some(placement), "placement", i)?;
            let meta = AssetMeta {
                id: id.value(i).to_owned(),
                model: model.value(i).to_owned(),
                category: category.value(i).to_owned(),
                retrieval_class: class.value(i).to_owned(),
                caption: caption.value(i).to_owned(),
                size_m: vec3_at(size, i)?,
                up_axis: up.value(i).parse()?,
                front_axis: front.value(i).parse()?,
                scaling_strategy: parsed_at(Some(scaling), i)?,
                symmetry: parsed_at(Some(symmetry), i)?,
                placement,
                align_to_wall: align.value(i),
                subspaces: serde_json::from_str(subspaces.value(i)).map_err(|source| Error::Json {
                    what: format!("subspaces of {}", id.value(i)),
                    source,
                })?,
                license: license.value(i).to_owned(),
                source: source.value(i).to_owned(),
                author: author.value(i).to_owned(),
                alternate_captions: string_list_at(alternate_captions, "alternate_captions", i)?,
                aliases: string_list_at(aliases, "aliases", i)?,
            };
            Ok(AssetRecord {
                meta,
                mesh_path: mesh_path.value(i).to_owned(),
                source_model: source_model.value(i).to_owned(),
                triangle_count: tris.value(i),
                vertex_count: verts.value(i),
                extent_m: vec3_at(extent, i)?.ok_or_else(|| Error::invalid("extent_m", "is null"))?,
                content_hash: hash.value(i).to_owned(),
                inferred_symmetry: parsed_at(inferred_symmetry, i)?,
                inferred_scaling: parsed_at(inferred_scaling, i)?,
                inferred_placement: placements_at(inferred_placement, "inferred_placement", i)?,
                inferred_surfaces: match inferred_surfaces {
                    Some(c) if !c.is_null(i) => serde_json::from_str(c.value(i)).map_err(|source| Error::Json {
                        what: format!("inferred surfaces of {}", id.value(i)),
                        source,
                    })?,
                    _ => Vec::new(),
                },
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::asset::{Axis, Subspace, SupportSurface, SurfaceKind};

    #[test]
    fn assets_round_trip_through_arrow() {
        let rec = AssetRecord {
            meta: AssetMeta {
                id: "shelf_01".into(),
                model: "model.glb".into(),
                category: "bookshelf".into(),
                retrieval_class: "storage".into(),
                caption: "tall shelf".into(),
                size_m: Some([0.8, 0.3, 1.8]),
                up_axis: Axis::PosY,
                front_axis: Axis::PosZ,
                scaling_strategy: Some(ScalingStrategy::AlignedAnisotropic),
                symmetry: None,
                placement: vec![Placement::Floor, Placement::Wall],
                align_to_wall: true,
                subspaces: vec![Subspace {
                    name: "shelf_0".into(),
                    center: [0.0, 0.0, 0.4],
                    size: [0.7, 0.25, 0.3],
                }],
                license: "CC0-1.0".into(),
                source: String::new(),
                author: String::new(),
                alternate_captions: Vec::new(),
                aliases: Vec::new(),
            },
            mesh_path: "meshes/shelf_01.glb".into(),
            source_model: "shelf_01/model.glb".into(),
            triangle_count: 120,
            vertex_count: 240,
            extent_m: [0.8, 0.3, 1.8],
            content_hash: "abc".into(),
            inferred_symmetry: Some(Symmetry::Z2),
            inferred_surfaces: vec![SupportSurface {
                kind: SurfaceKind::Shelf,
                height: 0.42,
                center: [0.0, -0.01],
                size: [0.76, 0.28],
                clearance: Some(0.36),
            }],
            inferred_scaling: None,
            inferred_placement: Vec::new(),
        };
        let mut no_size = rec.clone();
        no_size.meta.id = "other".into();
        no_size.meta.size_m = None;
        // Said by the metadata, nothing inferred: both columns round-trip either way.
        no_size.meta.symmetry = Some(Symmetry::Zinf);
        no_size.inferred_symmetry = None;
        no_size.inferred_surfaces.clear();
        // Silent on scaling: the inferred strategy round-trips in its own column.
        no_size.meta.scaling_strategy = None;
        no_size.inferred_scaling = Some(ScalingStrategy::Radial);
        // Silent on placement: what the geometry said round-trips, and is what the record gives.
        no_size.meta.placement.clear();
        no_size.inferred_placement = vec![Placement::On, Placement::Inside];
        assert_eq!(no_size.placement(), [Placement::On, Placement::Inside]);
        let batch = assets_to_batch(&[rec.clone(), no_size.clone()]).unwrap();
        let back = assets_from_batch(&batch).unwrap();
        assert_eq!(back, vec![rec, no_size]);
    }
}
