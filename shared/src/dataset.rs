//! Dataset rows (the Parquet contract; these types define it): one scene row and one object row per
//! placed object, written by workers into Parquet part files and merged by compaction into
//! `scenes.parquet` and `objects.parquet`. Rows are derived from a scene's `job.json` and
//! `layout.json` alone, so a row lost with a killed worker can always be rebuilt from the scene
//! folder.

use std::sync::Arc;

use arrow::array::{Array, ArrayRef, Float32Array, RecordBatch, StringArray, UInt32Array, UInt64Array};
use arrow::datatypes::{DataType, Field, Schema, SchemaRef};

use crate::job::{Job, JobSpec};
use crate::layout::Layout;
use crate::schema::column;
use crate::{Error, Result};

pub const SCENES_FILE: &str = "scenes.parquet";
pub const OBJECTS_FILE: &str = "objects.parquet";

/// One generated scene.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneRow {
    pub job_id: String,
    /// The scene folder, relative to the dataset root.
    pub scene_path: String,
    pub prompt: Option<String>,
    pub seed: u64,
    pub object_count: u32,
    pub guide_hash: String,
    pub ceiling_height_m: f32,
    /// Sum of the layout's stage timings.
    pub total_ms: f32,
    pub violation_count: u32,
}

/// One placed object of a scene.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectRow {
    pub job_id: String,
    pub object_id: String,
    pub asset_id: String,
    pub category: String,
    pub parent: Option<String>,
    pub relation: String,
    pub translation: [f32; 3],
    /// `[w, x, y, z]`.
    pub rotation: [f32; 4],
    pub scale: [f32; 3],
}

/// The rows of one scene, from the job that made it and its layout.
pub fn rows_for_scene(job: &Job, scene_path: &str, layout: &Layout) -> (SceneRow, Vec<ObjectRow>) {
    let prompt = match &job.spec {
        JobSpec::Generate { prompt, .. } => prompt.clone(),
        JobSpec::IndexShard { .. } => None,
    };
    let scene = SceneRow {
        job_id: job.job_id.clone(),
        scene_path: scene_path.to_owned(),
        prompt,
        seed: job.seed,
        object_count: layout.objects.len() as u32,
        guide_hash: layout.provenance.guide_hash.clone(),
        ceiling_height_m: layout.room.ceiling_height,
        total_ms: layout.provenance.total_ms() as f32,
        violation_count: layout.provenance.violations.len() as u32,
    };
    let objects = layout
        .objects
        .iter()
        .map(|o| ObjectRow {
            job_id: job.job_id.clone(),
            object_id: o.id.clone(),
            asset_id: o.asset_id.clone(),
            category: o.category.clone(),
            parent: o.parent.clone(),
            relation: o.relation.name().to_owned(),
            translation: o.translation.to_array(),
            rotation: [o.rotation.w, o.rotation.x, o.rotation.y, o.rotation.z],
            scale: o.scale.to_array(),
        })
        .collect();
    (scene, objects)
}

pub fn scenes_schema() -> SchemaRef {
    Arc::new(Schema::new(vec![
        Field::new("job_id", DataType::Utf8, false),
        Field::new("scene_path", DataType::Utf8, false),
        Field::new("prompt", DataType::Utf8, true),
        Field::new("seed", DataType::UInt64, false),
        Field::new("object_count", DataType::UInt32, false),
        Field::new("guide_hash", DataType::Utf8, false),
        Field::new("ceiling_height_m", DataType::Float32, false),
        Field::new("total_ms", DataType::Float32, false),
        Field::new("violation_count", DataType::UInt32, false),
    ]))
}

const OBJECT_FLOATS: [&str; 10] = ["tx", "ty", "tz", "qw", "qx", "qy", "qz", "sx", "sy", "sz"];

pub fn objects_schema() -> SchemaRef {
    let mut fields = vec![
        Field::new("job_id", DataType::Utf8, false),
        Field::new("object_id", DataType::Utf8, false),
        Field::new("asset_id", DataType::Utf8, false),
        Field::new("category", DataType::Utf8, false),
        Field::new("parent", DataType::Utf8, true),
        Field::new("relation", DataType::Utf8, false),
    ];
    fields.extend(OBJECT_FLOATS.iter().map(|n| Field::new(*n, DataType::Float32, false)));
    Arc::new(Schema::new(fields))
}

fn utf8<'a>(values: impl Iterator<Item = &'a str>) -> ArrayRef {
    Arc::new(StringArray::from_iter_values(values))
}

fn utf8_opt<'a>(values: impl Iterator<Item = Option<&'a str>>) -> ArrayRef {
    Arc::new(StringArray::from_iter(values))
}

pub fn scenes_to_batch(rows: &[SceneRow]) -> Result<RecordBatch> {
    let columns: Vec<ArrayRef> = vec![
        utf8(rows.iter().map(|r| r.job_id.as_str())),
        utf8(rows.iter().map(|r| r.scene_path.as_str())),
        utf8_opt(rows.iter().map(|r| r.prompt.as_deref())),
        Arc::new(UInt64Array::from_iter_values(rows.iter().map(|r| r.seed))),
        Arc::new(UInt32Array::from_iter_values(rows.iter().map(|r| r.object_count))),
        utf8(rows.iter().map(|r| r.guide_hash.as_str())),
        Arc::new(Float32Array::from_iter_values(rows.iter().map(|r| r.ceiling_height_m))),
        Arc::new(Float32Array::from_iter_values(rows.iter().map(|r| r.total_ms))),
        Arc::new(UInt32Array::from_iter_values(rows.iter().map(|r| r.violation_count))),
    ];
    Ok(RecordBatch::try_new(scenes_schema(), columns)?)
}

fn object_float(r: &ObjectRow, k: usize) -> f32 {
    match k {
        0..3 => r.translation[k],
        3..7 => r.rotation[k - 3],
        _ => r.scale[k - 7],
    }
}

pub fn objects_to_batch(rows: &[ObjectRow]) -> Result<RecordBatch> {
    let mut columns: Vec<ArrayRef> = vec![
        utf8(rows.iter().map(|r| r.job_id.as_str())),
        utf8(rows.iter().map(|r| r.object_id.as_str())),
        utf8(rows.iter().map(|r| r.asset_id.as_str())),
        utf8(rows.iter().map(|r| r.category.as_str())),
        utf8_opt(rows.iter().map(|r| r.parent.as_deref())),
        utf8(rows.iter().map(|r| r.relation.as_str())),
    ];
    for k in 0..OBJECT_FLOATS.len() {
        columns.push(Arc::new(Float32Array::from_iter_values(
            rows.iter().map(|r| object_float(r, k)),
        )));
    }
    Ok(RecordBatch::try_new(objects_schema(), columns)?)
}

/// Checks that a batch has exactly `expected`'s columns and types (nullability aside: Parquet
/// readers may relax it).
pub fn check_schema(batch: &RecordBatch, expected: &Schema, what: &str) -> Result<()> {
    let got = batch.schema();
    let shape = |s: &Schema| {
        s.fields()
            .iter()
            .map(|f| format!("{}:{}", f.name(), f.data_type()))
            .collect::<Vec<_>>()
            .join(", ")
    };
    if shape(&got) != shape(expected) {
        return Err(Error::invalid(
            what,
            format!("schema is [{}], expected [{}]", shape(&got), shape(expected)),
        ));
    }
    Ok(())
}

fn opt_string(a: &StringArray, i: usize) -> Option<String> {
    (!a.is_null(i)).then(|| a.value(i).to_owned())
}

pub fn scenes_from_batch(batch: &RecordBatch) -> Result<Vec<SceneRow>> {
    check_schema(batch, &scenes_schema(), SCENES_FILE)?;
    let s = |n: &str| column::<StringArray>(batch, n);
    let (job, path, prompt, hash) = (s("job_id")?, s("scene_path")?, s("prompt")?, s("guide_hash")?);
    let seed = column::<UInt64Array>(batch, "seed")?;
    let count = column::<UInt32Array>(batch, "object_count")?;
    let violations = column::<UInt32Array>(batch, "violation_count")?;
    let ceiling = column::<Float32Array>(batch, "ceiling_height_m")?;
    let total = column::<Float32Array>(batch, "total_ms")?;
    Ok((0..batch.num_rows())
        .map(|i| SceneRow {
            job_id: job.value(i).to_owned(),
            scene_path: path.value(i).to_owned(),
            prompt: opt_string(prompt, i),
            seed: seed.value(i),
            object_count: count.value(i),
            guide_hash: hash.value(i).to_owned(),
            ceiling_height_m: ceiling.value(i),
            total_ms: total.value(i),
            violation_count: violations.value(i),
        })
        .collect())
}

pub fn objects_from_batch(batch: &RecordBatch) -> Result<Vec<ObjectRow>> {
    check_schema(batch, &objects_schema(), OBJECTS_FILE)?;
    let s = |n: &str| column::<StringArray>(batch, n);
    let (job, id, asset, category, parent, relation) = (
        s("job_id")?,
        s("object_id")?,
        s("asset_id")?,
        s("category")?,
        s("parent")?,
        s("relation")?,
    );
    let floats = OBJECT_FLOATS
        .iter()
        .map(|n| column::<Float32Array>(batch, n))
        .collect::<Result<Vec<_>>>()?;
    Ok((0..batch.num_rows())
        .map(|i| {
            let f = |k: usize| floats[k].value(i);
            ObjectRow {
                job_id: job.value(i).to_owned(),
                object_id: id.value(i).to_owned(),
                asset_id: asset.value(i).to_owned(),
                category: category.value(i).to_owned(),
                parent: opt_string(parent, i),
                relation: relation.value(i).to_owned(),
                translation: [f(0), f(1), f(2)],
                rotation: [f(3), f(4), f(5), f(6)],
                scale: [f(7), f(8), f(9)],
            }
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_round_trip_through_arrow() {
        let scenes = vec![
            SceneRow {
                job_id: "a".into(),
                scene_path: "scenes/a".into(),
                prompt: Some("a bedroom".into()),
                seed: 7,
                object_count: 1,
                guide_hash: "h".into(),
                ceiling_height_m: 2.7,
                total_ms: 41.5,
                violation_count: 0,
            },
            SceneRow {
                job_id: "b".into(),
                scene_path: "scenes/b".into(),
                prompt: None,
                seed: 8,
                object_count: 0,
                guide_hash: "g".into(),
                ceiling_height_m: 3.0,
                total_ms: 1.0,
                violation_count: 2,
            },
        ];
        let batch = scenes_to_batch(&scenes).unwrap();
        assert_eq!(scenes_from_batch(&batch).unwrap(), scenes);
        let objects = vec![ObjectRow {
            job_id: "a".into(),
            object_id: "bed_0".into(),
            asset_id: "bed_01".into(),
            category: "bed".into(),
            parent: None,
            relation: "floor".into(),
            translation: [1.0, 2.0, 0.0],
            rotation: [0.0, 0.0, 0.0, 1.0],
            scale: [1.0, 1.1, 0.9],
        }];
        let batch = objects_to_batch(&objects).unwrap();
        assert_eq!(objects_from_batch(&batch).unwrap(), objects);
        let wrong = scenes_to_batch(&scenes).unwrap();
        assert!(objects_from_batch(&wrong).unwrap_err().to_string().contains("expected"));
    }
}
