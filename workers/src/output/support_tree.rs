//! The layout's support tree as scene files nest it (a vase under its table): one mechanism for
//! every exporter, so `scene.glb` and `scene.usda` cut a looping `parent` chain the same way.

use std::collections::HashMap;

use imaginarium_shared::layout::PlacedObject;

/// Each object's support within the exported tree, and an order in which supports come first.
pub(crate) struct SupportTree {
    /// The index of the object holding each one up; `None` at the top level (no support, a
    /// support not in the layout, or a chain that loops back).
    pub parent: Vec<Option<usize>>,
    /// Every object once, supports before what they hold.
    pub order: Vec<usize>,
}

impl SupportTree {
    pub fn of(objects: &[PlacedObject]) -> SupportTree {
        let by_id: HashMap<&str, usize> = objects.iter().enumerate().map(|(i, o)| (o.id.as_str(), i)).collect();
        let supporting = |i: usize| objects[i].parent.as_deref().and_then(|p| by_id.get(p).copied());
        // How many supports stand below each object (0 where the chain loops: a layout should not
        // have one, a file must still open).
        let depth: Vec<usize> = (0..objects.len())
            .map(|i| {
                let mut chain = vec![i];
                let mut at = i;
                while let Some(p) = supporting(at) {
                    if chain.contains(&p) {
                        return 0;
                    }
                    chain.push(p);
                    at = p;
                }
                chain.len()
            })
            .collect();
        let mut order: Vec<usize> = (0..objects.len()).collect();
        order.sort_by_key(|&i| (depth[i], i));
        let mut placed = vec![false; objects.len()];
        let mut parent = vec![None; objects.len()];
        for &i in &order {
            parent[i] = supporting(i).filter(|&p| placed[p]);
            placed[i] = true;
        }
        SupportTree { parent, order }
    }

    /// The objects `of` holds up (`None`: the top level), in support order.
    pub fn children(&self, of: Option<usize>) -> impl Iterator<Item = usize> + '_ {
        self.order.iter().copied().filter(move |&i| self.parent[i] == of)
    }
}

#[cfg(test)]
mod tests {
    use glam::{Quat, Vec3};
    use imaginarium_shared::layout::Relation;

    use super::*;

    fn object(id: &str, parent: Option<&str>) -> PlacedObject {
        PlacedObject {
            id: id.into(),
            asset_id: "a".into(),
            category: "c".into(),
            rotation: Quat::IDENTITY,
            translation: Vec3::ZERO,
            scale: Vec3::ONE,
            parent: parent.map(Into::into),
            relation: if parent.is_some() {
                Relation::On
            } else {
                Relation::Floor
            },
            subspace: None,
        }
    }

    #[test]
    fn supports_come_before_what_they_hold_and_loops_are_cut() {
        let objects = vec![
            object("vase", Some("table")),
            object("table", None),
            object("book", Some("vase")),
            object("x", Some("y")),
            object("y", Some("x")),
            object("orphan", Some("gone")),
        ];
        let tree = SupportTree::of(&objects);
        let pos = |id: &str| tree.order.iter().position(|&i| objects[i].id == id).unwrap();
        assert!(pos("table") < pos("vase") && pos("vase") < pos("book"));
        assert_eq!(tree.order.len(), objects.len());
        assert!(
            pos("x") < pos("vase") && pos("y") < pos("vase"),
            "a loop goes to the top level"
        );
        assert_eq!(tree.parent, [Some(1), None, Some(0), None, Some(3), None]);
        assert_eq!(tree.children(None).collect::<Vec<_>>(), [3, 1, 5]);
        assert_eq!(tree.children(Some(1)).collect::<Vec<_>>(), [0]);
    }
}
