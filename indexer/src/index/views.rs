//! `views.parquet`: every camera of both view sets, so a matched template turns back into an
//! object rotation (R_object = R_query_camera · R_viewᵀ) without guesswork.

use std::sync::Arc;

use arrow::array::{ArrayRef, Float32Array, RecordBatch, StringArray, UInt16Array};
use arrow::datatypes::{DataType, Field, Schema, SchemaRef};
use glam::{Quat, Vec3};
use imaginarium_shared::geometry::ViewSet;
use imaginarium_shared::geometry::rotation::from_wxyz;
use imaginarium_shared::schema::column;

use crate::render::Framing;
use crate::{IndexerError, Result};

pub const VIEWS_FILE: &str = "views.parquet";

/// One view: direction from the asset centre to the camera, and the camera's world-from-camera
/// rotation (OpenCV axes) in the asset's canonical frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    pub set: ViewSet,
    pub index: u16,
    pub direction: Vec3,
    pub rotation: Quat,
}

pub fn all_views() -> Vec<View> {
    ViewSet::ALL
        .into_iter()
        .flat_map(|set| {
            set.directions()
                .into_iter()
                .zip(set.camera_rotations())
                .enumerate()
                .map(move |(i, (direction, rotation))| View {
                    set,
                    index: i as u16,
                    direction,
                    rotation,
                })
        })
        .collect()
}

pub fn views_schema() -> SchemaRef {
    let f = |n: &str| Field::new(n, DataType::Float32, false);
    Arc::new(Schema::new(vec![
        Field::new("view_set", DataType::Utf8, false),
        Field::new("view_index", DataType::UInt16, false),
        f("dir_x"),
        f("dir_y"),
        f("dir_z"),
        f("rot_w"),
        f("rot_x"),
        f("rot_y"),
        f("rot_z"),
        f("fx"),
        f("fy"),
        f("cx"),
        f("cy"),
        Field::new("image_size", DataType::UInt16, false),
    ]))
}

pub fn views_batch(views: &[View], framing: &Framing) -> Result<RecordBatch> {
    let floats =
        |f: &dyn Fn(&View) -> f32| -> ArrayRef { Arc::new(Float32Array::from_iter_values(views.iter().map(f))) };
    let columns: Vec<ArrayRef> = vec![
        Arc::new(StringArray::from_iter_values(views.iter().map(|v| v.set.name()))),
        Arc::new(UInt16Array::from_iter_values(views.iter().map(|v| v.index))),
        floats(&|v| v.direction.x),
        floats(&|v| v.direction.y),
        floats(&|v| v.direction.z),
        floats(&|v| v.rotation.w),
        floats(&|v| v.rotation.x),
        floats(&|v| v.rotation.y),
        floats(&|v| v.rotation.z),
        floats(&|v| framing.intrinsics_of(v.set).fx),
        floats(&|v| framing.intrinsics_of(v.set).fy),
        floats(&|v| framing.intrinsics_of(v.set).cx),
        floats(&|v| framing.intrinsics_of(v.set).cy),
        Arc::new(UInt16Array::from_iter_values(
            views.iter().map(|v| framing.size_of(v.set) as u16),
        )),
    ];
    RecordBatch::try_new(views_schema(), columns).map_err(|e| IndexerError::Other(format!("views batch: {e}")))
}

pub fn views_from_batch(batch: &RecordBatch) -> Result<Vec<View>> {
    let err = |e: imaginarium_shared::Error| IndexerError::Other(format!("{VIEWS_FILE}: {e}"));
    let set = column::<StringArray>(batch, "view_set").map_err(err)?;
    let index = column::<UInt16Array>(batch, "view_index").map_err(err)?;
    let f = |n: &str| column::<Float32Array>(batch, n).map_err(err);
    let (dx, dy, dz) = (f("dir_x")?, f("dir_y")?, f("dir_z")?);
    let (rw, rx, ry, rz) = (f("rot_w")?, f("rot_x")?, f("rot_y")?, f("rot_z")?);
    (0..batch.num_rows())
        .map(|i| {
            Ok(View {
                set: set.value(i).parse().map_err(err)?,
                index: index.value(i),
                direction: Vec3::new(dx.value(i), dy.value(i), dz.value(i)),
                rotation: from_wxyz([rw.value(i), rx.value(i), ry.value(i), rz.value(i)]),
            })
        })
        .collect()
}
