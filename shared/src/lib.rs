//! Shared vocabulary of Imaginarium.
//!
//! Everything another crate needs to agree on lives here and nowhere else: asset metadata
//! ([`asset`]), CPU meshes ([`mesh`]), geometry in the world frame ([`geometry`]: rotations, planes,
//! oriented boxes, view spheres, cameras), layouts and scene graphs ([`layout`]), generation jobs and their states
//! ([`job`]), stage timings ([`timings`]), dataset rows ([`dataset`]), the Arrow schemas of the Parquet files ([`schema`])
//! and the JSON Schemas of the JSON files ([`contracts`]).
//!
//! Conventions (README.md, "Conventions"): metres, right-handed world with **+Z up**; assets in their
//! canonical frame face **−Y** with the origin at the bottom centre of their bounding box; cameras use
//! the OpenCV convention (x right, y down, z forward); quaternions are serialised `[w, x, y, z]`.
//! No GPU and no heavy I/O in this crate.

pub mod asset;
pub mod contracts;
pub mod dataset;
pub mod error;
pub mod geometry;
pub mod job;
pub mod layout;
pub mod mesh;
pub mod schema;
pub mod timings;

pub use error::{Error, Result};
