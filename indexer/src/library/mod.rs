//! The built-in asset library: a deterministic generator of part-based furniture and decor for
//! bedrooms, living rooms, dining rooms, offices and kitchens, written as GLB + `asset.json`.

pub mod furniture;
pub mod generate;
pub mod shapes;
pub mod textures;

pub use generate::{GeneratedAsset, KINDS, generate_library, write_library};
