//! Layout refinement (paper §3.4, App. A.1.4). So far the local step: rotations and placements
//! made to agree with the scene graph. (The global translation optimisation and the physics settle
//! are still to come.)

mod local;

pub use local::refine_local;
