//! Retrieval classes for assets whose metadata names none.
//!
//! Retrieval searches among the assets of one retrieval class, so every record needs one. Where an
//! asset's metadata is silent, the library itself usually answers: other assets of the same category
//! that do name a class say which one it belongs to. Where no asset of the category names one, the
//! category is its own class — retrieval then keeps to that category, which is what a detector's
//! label of it asks for anyway.

use std::collections::{BTreeMap, HashMap};

use imaginarium_shared::asset::AssetMeta;

/// The key named most often; ties go to the first in key order, so that the answer does not
/// depend on the order the library was walked in. `None` where nothing was named.
pub(crate) fn most_named<K: Copy + Ord>(counts: &BTreeMap<K, usize>) -> Option<K> {
    counts
        .iter()
        .fold(None, |best: Option<(K, usize)>, (&k, &n)| match best {
            Some((_, most)) if most >= n => best,
            _ => Some((k, n)),
        })
        .map(|(k, _)| k)
}

/// For each category, the retrieval class most of its annotated assets name (ties: the first in
/// name order, so the answer does not depend on the order the library was walked in).
#[derive(Debug, Default)]
pub struct StatedClasses(HashMap<String, String>);

impl StatedClasses {
    pub fn of<'a>(metas: impl IntoIterator<Item = &'a AssetMeta>) -> StatedClasses {
        let mut counts: HashMap<&str, BTreeMap<&str, usize>> = HashMap::new();
        for meta in metas {
            let class = meta.retrieval_class.trim();
            if !class.is_empty() {
                *counts
                    .entry(meta.category.trim())
                    .or_default()
                    .entry(class)
                    .or_default() += 1;
            }
        }
        StatedClasses(
            counts
                .into_iter()
                .filter_map(|(category, classes)| Some((category.to_owned(), most_named(&classes)?.to_owned())))
                .collect(),
        )
    }

    /// Gives `meta` a retrieval class if it has none, and says where it came from.
    pub fn complete(&self, meta: &mut AssetMeta) -> Option<String> {
        if !meta.retrieval_class.trim().is_empty() {
            return None;
        }
        let category = meta.category.trim();
        let (class, why) = match self.0.get(category) {
            Some(class) => (class.clone(), format!("the class other '{category}' assets name")),
            None => (
                category.to_owned(),
                "its category: no asset of the category names one, so it is retrieved among its category alone"
                    .to_owned(),
            ),
        };
        meta.retrieval_class = class;
        Some(format!(
            "no retrieval_class: '{}', {why}; set \"retrieval_class\" in asset.json to say otherwise",
            meta.retrieval_class
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn meta(id: &str, category: &str, class: &str) -> AssetMeta {
        serde_json::from_value(serde_json::json!({
            "id": id, "model": "m.glb", "category": category, "retrieval_class": class,
        }))
        .unwrap()
    }

    #[test]
    fn silent_assets_take_their_categorys_class_or_the_category() {
        let library = [
            meta("a", "chair", "seating"),
            meta("b", "chair", "seating"),
            meta("c", "chair", "furniture"),
            meta("d", "chair", ""),
            meta("e", "vase", ""),
            meta("f", "lamp", "lighting"),
        ];
        let stated = StatedClasses::of(&library);
        let mut chair = library[3].clone();
        let note = stated.complete(&mut chair).unwrap();
        assert_eq!(
            chair.retrieval_class, "seating",
            "the majority of the category's classes"
        );
        assert!(note.contains("other 'chair' assets"), "{note}");
        let mut vase = library[4].clone();
        let note = stated.complete(&mut vase).unwrap();
        assert_eq!(vase.retrieval_class, "vase");
        assert!(note.contains("its category"), "{note}");
        // Stated classes are kept and say nothing.
        let mut lamp = library[5].clone();
        assert_eq!(stated.complete(&mut lamp), None);
        assert_eq!(lamp.retrieval_class, "lighting");
    }

    #[test]
    fn a_tie_goes_to_the_first_class_by_name_whatever_the_order() {
        let forward = [meta("a", "desk", "table"), meta("b", "desk", "office")];
        let backward = [meta("b", "desk", "office"), meta("a", "desk", "table")];
        for library in [&forward, &backward] {
            let mut silent = meta("c", "desk", " ");
            StatedClasses::of(library.iter()).complete(&mut silent);
            assert_eq!(silent.retrieval_class, "office");
        }
    }
}
