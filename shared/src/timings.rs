//! Where the time of one generation went: wall-clock milliseconds per [`Stage`], as a layout's
//! provenance records them and a worker's metrics export them.

use std::collections::BTreeMap;
use std::time::Instant;

use serde::{Deserialize, Serialize};

/// A timed step. The order is the pipeline's, so timings print in the order they happen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Stage {
    /// The guide picture drawn by an image generator (`http-images`).
    Guide,
    /// Depth estimated from the picture by a depth model.
    PerceptionDepth,
    /// Instance masks and labels from the picture by a segmenter.
    PerceptionSegmentation,
    /// Labels for the masks the segmenter named in no catalog word, from a vision-language model.
    PerceptionLabels,
    /// How the objects rest (scene-graph hints), from a vision-language model.
    PerceptionRelations,
    /// Points, boxes, planes and the scene graph from the observation.
    Analysis,
    /// The depth's warp and scale corrected from the room and the assets' heights.
    DepthScale,
    /// Reconstruction as a whole; the next four are parts of it.
    ReconstructTotal,
    Features,
    Retrieval,
    Rotation,
    DepthFit,
    RefineLocal,
    RefineProxies,
    RefineGlobal,
    RefinePhysics,
    /// One shard of an index job.
    IndexShard,
}

impl Stage {
    pub const ALL: [Stage; 17] = [
        Stage::Guide,
        Stage::PerceptionDepth,
        Stage::PerceptionSegmentation,
        Stage::PerceptionLabels,
        Stage::PerceptionRelations,
        Stage::Analysis,
        Stage::DepthScale,
        Stage::ReconstructTotal,
        Stage::Features,
        Stage::Retrieval,
        Stage::Rotation,
        Stage::DepthFit,
        Stage::RefineLocal,
        Stage::RefineProxies,
        Stage::RefineGlobal,
        Stage::RefinePhysics,
        Stage::IndexShard,
    ];

    /// The name in `layout.json` and in metric labels.
    pub fn name(self) -> &'static str {
        match self {
            Stage::Guide => "guide",
            Stage::PerceptionDepth => "perception_depth",
            Stage::PerceptionSegmentation => "perception_segmentation",
            Stage::PerceptionLabels => "perception_labels",
            Stage::PerceptionRelations => "perception_relations",
            Stage::Analysis => "analysis",
            Stage::DepthScale => "depth_scale",
            Stage::ReconstructTotal => "reconstruct_total",
            Stage::Features => "features",
            Stage::Retrieval => "retrieval",
            Stage::Rotation => "rotation",
            Stage::DepthFit => "depth_fit",
            Stage::RefineLocal => "refine_local",
            Stage::RefineProxies => "refine_proxies",
            Stage::RefineGlobal => "refine_global",
            Stage::RefinePhysics => "refine_physics",
            Stage::IndexShard => "index_shard",
        }
    }

    /// The stage whose time already contains this one's: summing both would count it twice.
    pub fn part_of(self) -> Option<Stage> {
        match self {
            Stage::Features | Stage::Retrieval | Stage::Rotation | Stage::DepthFit => Some(Stage::ReconstructTotal),
            _ => None,
        }
    }

    /// One of the refinement stages (local, proxies, global, physics).
    pub fn is_refinement(self) -> bool {
        matches!(
            self,
            Stage::RefineLocal | Stage::RefineProxies | Stage::RefineGlobal | Stage::RefinePhysics
        )
    }
}

impl std::fmt::Display for Stage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Milliseconds per stage (to the microsecond), serialised as a map from stage name.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(transparent)]
pub struct StageTimings(BTreeMap<Stage, f64>);

impl StageTimings {
    /// Records the time since `start` for `stage`, replacing an earlier record.
    pub fn record(&mut self, stage: Stage, start: Instant) {
        self.insert_ms(stage, start.elapsed().as_secs_f64() * 1e3);
    }

    pub fn insert_ms(&mut self, stage: Stage, ms: f64) {
        self.0.insert(stage, (ms * 1000.0).round() / 1000.0);
    }

    pub fn get(&self, stage: Stage) -> Option<f64> {
        self.0.get(&stage).copied()
    }

    /// The stage's time, 0 when it did not run.
    pub fn ms(&self, stage: Stage) -> f64 {
        self.get(stage).unwrap_or(0.0)
    }

    pub fn contains(&self, stage: Stage) -> bool {
        self.0.contains_key(&stage)
    }

    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    pub fn iter(&self) -> impl Iterator<Item = (Stage, f64)> + '_ {
        self.0.iter().map(|(s, ms)| (*s, *ms))
    }

    /// The time of every stage together, each counted once (parts are inside their whole).
    pub fn total_ms(&self) -> f64 {
        self.iter()
            .filter(|(s, _)| s.part_of().is_none())
            .map(|(_, ms)| ms)
            .sum()
    }

    /// The time of the refinement stages together.
    pub fn refinement_ms(&self) -> f64 {
        self.iter().filter(|(s, _)| s.is_refinement()).map(|(_, ms)| ms).sum()
    }

    /// Analysis, depth correction and reconstruction: the time to the unrefined layout.
    pub fn reconstruction_ms(&self) -> f64 {
        [Stage::Analysis, Stage::DepthScale, Stage::ReconstructTotal]
            .iter()
            .map(|&s| self.ms(s))
            .sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn total_time_counts_reconstruction_once() {
        let mut t = StageTimings::default();
        for (s, ms) in [
            (Stage::Analysis, 10.0),
            (Stage::ReconstructTotal, 30.0),
            (Stage::Features, 5.0),
            (Stage::Retrieval, 6.0),
            (Stage::Rotation, 7.0),
            (Stage::DepthFit, 8.0),
            (Stage::RefineGlobal, 2.0),
        ] {
            t.insert_ms(s, ms);
        }
        assert_eq!(t.total_ms(), 42.0);
        assert_eq!(t.refinement_ms(), 2.0);
        assert_eq!(t.reconstruction_ms(), 40.0);
    }

    #[test]
    fn timings_serialise_as_a_map_of_stage_names() {
        let mut t = StageTimings::default();
        t.insert_ms(Stage::RefinePhysics, 1.23456);
        t.insert_ms(Stage::Analysis, 2.0);
        let json = serde_json::to_string(&t).unwrap();
        assert_eq!(json, r#"{"analysis":2.0,"refine_physics":1.235}"#);
        assert_eq!(serde_json::from_str::<StageTimings>(&json).unwrap(), t);
        for s in Stage::ALL {
            assert_eq!(serde_json::to_value(s).unwrap(), s.name());
        }
        assert!(serde_json::from_str::<StageTimings>(r#"{"warp_drive":1.0}"#).is_err());
    }
}
