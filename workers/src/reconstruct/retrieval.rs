//! Retrieval (paper §3.3, App. A.1.2): the assets of the object's retrieval class ranked by
//! feature similarity minus α·ΔS, the difference of their aspect ratios from the observed box's.

use glam::Vec3;
use imaginarium_indexer::index::AssetIndex;
use imaginarium_shared::asset::AssetRecord;

use crate::analysis::ObservedObject;

/// ΔS = |l/h − l'/h'| + |w/h − w'/h'| with extents sorted long to short in the horizontal plane.
fn aspect_difference(observed: Vec3, asset: Vec3) -> f32 {
    let norm = |e: Vec3| {
        let (l, w) = if e.x >= e.y { (e.x, e.y) } else { (e.y, e.x) };
        let h = e.z.max(1e-3);
        (l / h, w / h)
    };
    let (a, b) = (norm(observed), norm(asset));
    (a.0 - b.0).abs() + (a.1 - b.1).abs()
}

/// The candidates for an object, best first: the class's assets (the inverse M⁻¹ of the merge map;
/// every class without one); where the label names an asset category of that class exactly, M⁻¹
/// of it is just that category.
pub(super) fn candidates<'a>(
    index: &'a AssetIndex,
    global: &[f32],
    obs: &ObservedObject,
    class: Option<&str>,
    alpha: f32,
) -> Vec<(f32, &'a AssetRecord)> {
    let observed = obs.obb.size();
    let hits = index.search(global, 64, class);
    let same_category = hits.iter().any(|h| h.category == obs.category);
    let mut candidates: Vec<(f32, &AssetRecord)> = hits
        .into_iter()
        .filter(|h| !same_category || h.category == obs.category)
        .filter_map(|h| {
            let a = index.asset(&h.asset_id)?;
            Some((h.score - alpha * aspect_difference(observed, Vec3::from(a.extent_m)), a))
        })
        .collect();
    candidates.sort_by(|a, b| b.0.total_cmp(&a.0));
    candidates
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn aspects_by_hand() {
        assert!(aspect_difference(Vec3::new(2.0, 1.0, 1.0), Vec3::new(1.0, 2.0, 1.0)) < 1e-6);
        assert!((aspect_difference(Vec3::new(2.0, 1.0, 1.0), Vec3::new(1.0, 1.0, 1.0)) - 1.0).abs() < 1e-6);
    }
}
