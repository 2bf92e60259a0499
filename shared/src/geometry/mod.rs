//! Geometry in the world frame (+Z up, metres): rotations, planes, boxes, view spheres, cameras.

pub mod aabb;
pub mod camera;
pub mod linalg;
pub mod obb;
pub mod plane;
pub mod rotation;
pub mod surface;
pub mod view_sphere;
pub mod voxels;

pub use aabb::Aabb;
pub use camera::{CameraPose, Intrinsics};
pub use obb::Obb;
pub use plane::Plane;
pub use view_sphere::ViewSet;
