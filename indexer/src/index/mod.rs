//! The index of an asset library: feature store, views, HNSW graph and manifest in one folder per
//! library and extractor (files listed in README.md, "The index"), built incrementally and in shards.

mod build;
mod checkpoint;
pub mod feature_store;
mod feature_stream;
pub mod manifest;
mod merge;
mod reader;
pub mod views;
pub mod voxels;

use std::fmt;
use std::str::FromStr;

pub use build::{IndexFailure, IndexOptions, IndexReport, build_index, render_asset, view_features};
pub use checkpoint::PARTIAL_DIR;
pub use manifest::{Manifest, RENDERER_VERSION};
pub use merge::merge_shards;
pub use reader::{AssetHit, AssetIndex};

/// Base name of the HNSW files over the retrieval vectors.
pub const HNSW_BASENAME: &str = "retrieval";

/// A deterministic slice `index` of `count` of a catalog: an asset belongs to the shard its id
/// hashes to, so machines agree without talking to each other.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    pub index: u32,
    pub count: u32,
}

impl Shard {
    pub fn contains(&self, asset_id: &str) -> bool {
        let h = blake3::hash(asset_id.as_bytes());
        let v = u64::from_le_bytes(h.as_bytes()[..8].try_into().unwrap_or([0; 8]));
        v % u64::from(self.count) == u64::from(self.index)
    }
}

impl FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (i, n) = s.split_once('/').ok_or_else(|| format!("shard '{s}' is not i/n"))?;
        let (index, count) = (
            i.trim()
                .parse::<u32>()
                .map_err(|_| format!("shard index '{i}' is not a number"))?,
            n.trim()
                .parse::<u32>()
                .map_err(|_| format!("shard count '{n}' is not a number"))?,
        );
        if count == 0 || index >= count {
            return Err(format!("shard {index}/{count}: need 0 <= i < n"));
        }
        Ok(Shard { index, count })
    }
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}
