//! Layout refinement (paper §3.4, App. A.1.4), three stages that can each be switched off:
//! [`local`] rules along the scene graph, [`global`] translation optimisation against voxel
//! proxies, and a [`physics`] settle. Each stage writes its wall-clock time into the layout's
//! provenance; whatever stays violated is written there too, in words.

mod global;
mod local;
pub mod physics;
pub mod proxies;

use std::time::Instant;

use imaginarium_indexer::index::AssetIndex;
use imaginarium_shared::layout::Layout;
use imaginarium_shared::timings::Stage;

use crate::shapes::ShapeCache;

pub use global::{GlobalOptions, GlobalReport, TrustRegion, refine_global};
pub use local::refine_local;
pub use physics::{PhysicsOptions, PhysicsReport, settle};

#[derive(Debug, Clone)]
pub struct RefineOptions {
    pub local: bool,
    pub global: bool,
    pub physics: bool,
    pub global_options: GlobalOptions,
    pub physics_options: PhysicsOptions,
}

impl Default for RefineOptions {
    fn default() -> Self {
        RefineOptions {
            local: true,
            global: true,
            physics: true,
            global_options: GlobalOptions::default(),
            physics_options: PhysicsOptions::default(),
        }
    }
}

impl RefineOptions {
    /// The names of the stages that run, in order (`local`, `global`, `physics`).
    pub fn stages(&self) -> Vec<&'static str> {
        [
            (self.local, "local"),
            (self.global, "global"),
            (self.physics, "physics"),
        ]
        .into_iter()
        .filter_map(|(on, name)| on.then_some(name))
        .collect()
    }

    /// No refinement at all.
    pub fn none() -> RefineOptions {
        RefineOptions {
            local: false,
            global: false,
            physics: false,
            ..Default::default()
        }
    }
}

/// What the stages did.
#[derive(Debug, Clone, Default)]
pub struct RefineReport {
    pub local_changed: usize,
    pub global: GlobalReport,
    pub physics: PhysicsReport,
}

fn time(layout: &mut Layout, stage: Stage, start: Instant) {
    layout.provenance.stage_timings_ms.record(stage, start);
}

/// Runs the enabled stages in order on `layout`.
pub fn refine(layout: &mut Layout, index: &AssetIndex, shapes: &ShapeCache, options: &RefineOptions) -> RefineReport {
    let mut report = RefineReport::default();
    if options.local {
        let t = Instant::now();
        report.local_changed = refine_local(layout, index, options.global_options.max_snap_m);
        time(layout, Stage::RefineLocal, t);
    }
    if !(options.global || options.physics) {
        return report;
    }
    // Built once: the stages move objects but never change which asset each one is.
    let t = Instant::now();
    let proxies = proxies::layout_proxies(index, layout);
    time(layout, Stage::RefineProxies, t);
    if options.global {
        let t = Instant::now();
        report.global = refine_global(layout, &proxies, &options.global_options);
        layout
            .provenance
            .violations
            .extend(report.global.violations.iter().cloned());
        time(layout, Stage::RefineGlobal, t);
    }
    if options.physics {
        let t = Instant::now();
        report.physics = settle(layout, &proxies, shapes, &options.physics_options);
        layout
            .provenance
            .violations
            .extend(report.physics.violations.iter().cloned());
        time(layout, Stage::RefinePhysics, t);
    }
    report
}
