//! The `models` perception: each stage from the user's own file where one is given, else from the
//! model configured for it (`[perception]` in `imaginarium.toml`, see `docs/backends.md`) — so
//! `reconstruct --image room.png` alone works once a depth and a segmentation model are set up,
//! and a user with a depth map of their own can still let a segmenter find the objects.
//!
//! A segmenter's class names are read as the catalog's categories through its vocabulary (category
//! names, the assets' aliases, the shipped synonyms: "couch" is a `sofa`); a detection whose class
//! names no category (a "person") is skipped, and the reason goes into the layout's provenance.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use imaginarium_shared::timings::{Stage, StageTimings};

use serde::{Deserialize, Serialize};

use super::backends::http_vlm::{HttpVlm, Seen, Unnamed};
use super::backends::onnx_text::NearestCategory;
use super::backends::{
    DepthBackendConfig, DepthEstimator, Detection, LabelsBackendConfig, Picture, SegmentationBackendConfig, Segmenter,
    TextEncoderBackendConfig,
};
use super::image::{
    DepthKind, ImageGuideFiles, Labels, camera, read_depth, read_instances, read_labels, read_picture,
    read_relative_depth,
};
use super::prompt::Vocabulary;
use super::{DepthSource, Observation, ObservationProvenance, Perception, is_room_surface};
use crate::{PipelineError, Result};

/// The `[perception]` section: a backend per stage, the camera to assume, and named profiles a
/// job may pick instead.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PerceptionConfig {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth: Option<DepthBackendConfig>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub segmentation: Option<SegmentationBackendConfig>,
    /// Names for the masks whose class no catalog word matches (else they are skipped).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub labels: Option<LabelsBackendConfig>,
    /// Reads the class names no catalog word does as the nearest category, before `labels` is
    /// asked; shared by every profile.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub text_encoder: Option<TextEncoderBackendConfig>,
    #[serde(default)]
    pub camera: CameraConfig,
    /// Fewest pixels a segmenter's mask keeps after nearer, better-scored masks took theirs.
    #[serde(default = "default_min_mask_pixels")]
    pub min_mask_pixels: usize,
    /// `[perception.profiles.NAME]`: alternatives a job picks with `options.perception` (and a
    /// command with `--perception-profile`). A profile replaces the stages it names and keeps the
    /// default's others — the same loaded model, not a second copy.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub profiles: BTreeMap<String, PerceptionProfile>,
}

/// One named profile: whatever it names replaces the default's.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PerceptionProfile {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth: Option<DepthBackendConfig>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub segmentation: Option<SegmentationBackendConfig>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub labels: Option<LabelsBackendConfig>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera: Option<CameraConfig>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_mask_pixels: Option<usize>,
}

/// The camera of guides that say nothing of theirs (a generated picture has no intrinsics).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraConfig {
    /// Vertical field of view in degrees.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fov_deg: Option<f32>,
}

fn default_min_mask_pixels() -> usize {
    64
}

/// The loaded backends of one profile.
#[derive(Clone)]
struct Stages {
    depth: Option<Arc<dyn DepthEstimator>>,
    segmenter: Option<Arc<dyn Segmenter>>,
    labeller: Option<Arc<HttpVlm>>,
    fov_deg: Option<f32>,
    min_mask_pixels: usize,
}

impl Stages {
    fn none() -> Stages {
        Stages {
            depth: None,
            segmenter: None,
            labeller: None,
            fov_deg: None,
            min_mask_pixels: default_min_mask_pixels(),
        }
    }

    /// `base` with the stages `profile` names opened in place of its own.
    fn with(base: &Stages, profile: &PerceptionProfile, name: &str) -> Result<Stages> {
        let fov_deg = match profile.camera {
            Some(camera) => checked_fov(camera.fov_deg, &format!("[perception.profiles.{name}.camera]"))?,
            None => base.fov_deg,
        };
        Ok(Stages {
            depth: match &profile.depth {
                Some(d) => Some(Arc::from(d.open()?)),
                None => base.depth.clone(),
            },
            segmenter: match &profile.segmentation {
                Some(s) => Some(Arc::from(s.open()?)),
                None => base.segmenter.clone(),
            },
            labeller: match &profile.labels {
                Some(l) => Some(Arc::new(l.open()?)),
                None => base.labeller.clone(),
            },
            fov_deg,
            min_mask_pixels: profile.min_mask_pixels.unwrap_or(base.min_mask_pixels),
        })
    }
}

/// `fov`, refused with `section` named when it is no field of view.
fn checked_fov(fov: Option<f32>, section: &str) -> Result<Option<f32>> {
    match fov {
        Some(f) if !(f.is_finite() && f > 1.0 && f < 179.0) => Err(PipelineError::Backend(format!(
            "{section} fov_deg = {f} is no field of view (1 … 179 degrees)"
        ))),
        _ => Ok(fov),
    }
}

pub struct ModelPerception {
    default: Stages,
    profiles: BTreeMap<String, Stages>,
    vocabulary: Vocabulary,
    /// The catalog's phrases in a text encoder's space, when one is configured.
    nearest: Option<NearestCategory>,
}

impl ModelPerception {
    /// Loads the configured models once; class names are read in `catalog`'s words.
    pub fn open(config: &PerceptionConfig, catalog: &Path) -> Result<ModelPerception> {
        let records = imaginarium_indexer::ingest::read_catalog(catalog)?;
        ModelPerception::with_vocabulary(config, Vocabulary::for_records(&records))
    }

    /// No model: every stage from the user's files (the `exact-files` perception).
    pub fn files_only() -> ModelPerception {
        ModelPerception {
            default: Stages::none(),
            profiles: BTreeMap::new(),
            vocabulary: Vocabulary::for_library(std::iter::empty()),
            nearest: None,
        }
    }

    pub fn with_vocabulary(config: &PerceptionConfig, vocabulary: Vocabulary) -> Result<ModelPerception> {
        let default = Stages {
            depth: config
                .depth
                .as_ref()
                .map(DepthBackendConfig::open)
                .transpose()?
                .map(Arc::from),
            segmenter: config
                .segmentation
                .as_ref()
                .map(SegmentationBackendConfig::open)
                .transpose()?
                .map(Arc::from),
            labeller: config
                .labels
                .as_ref()
                .map(LabelsBackendConfig::open)
                .transpose()?
                .map(Arc::new),
            fov_deg: checked_fov(config.camera.fov_deg, "[perception.camera]")?,
            min_mask_pixels: config.min_mask_pixels,
        };
        let mut profiles = BTreeMap::new();
        for (name, profile) in &config.profiles {
            if !imaginarium_shared::job::is_profile_name(name) {
                return Err(PipelineError::Backend(format!(
                    "[perception.profiles.{name}]: a profile's name must be 1-64 of [a-z0-9_-]"
                )));
            }
            profiles.insert(name.clone(), Stages::with(&default, profile, name)?);
        }
        let nearest = config
            .text_encoder
            .as_ref()
            .map(|t| NearestCategory::new(t.open()?, &vocabulary))
            .transpose()?;
        Ok(ModelPerception {
            default,
            profiles,
            vocabulary,
            nearest,
        })
    }

    /// The configured profiles' names.
    pub fn profiles(&self) -> impl Iterator<Item = &str> {
        self.profiles.keys().map(String::as_str)
    }

    /// The backends of the named profile (the default's when `None`).
    fn stages(&self, profile: Option<&str>) -> Result<&Stages> {
        let Some(name) = profile else {
            return Ok(&self.default);
        };
        self.profiles.get(name).ok_or_else(|| {
            let known: Vec<&str> = self.profiles().collect();
            PipelineError::Input(format!(
                "perception profile '{name}' is not configured ({}; add [perception.profiles.{name}] to imaginarium.toml)",
                if known.is_empty() {
                    "none is".to_owned()
                } else {
                    format!("configured: {}", known.join(", "))
                }
            ))
        })
    }
}

/// The error for a stage with neither a file nor a model.
fn missing(what: &str, files: &str, section: &str) -> PipelineError {
    PipelineError::Input(format!(
        "the pipeline needs {what}: add {files}, or configure a model in {section} of imaginarium.toml (docs/backends.md)"
    ))
}

/// One set of loaded models serves every source that sees through it.
impl Perception for std::sync::Arc<ModelPerception> {
    fn name(&self) -> &'static str {
        "models"
    }

    fn perceive(&self, files: &ImageGuideFiles) -> Result<Observation> {
        self.as_ref().perceive(files)
    }
}

impl Perception for ModelPerception {
    fn name(&self) -> &'static str {
        "models"
    }

    fn perceive(&self, files: &ImageGuideFiles) -> Result<Observation> {
        self.perceive_picture(read_picture(files)?, files)
    }
}

impl ModelPerception {
    /// The observation of a picture already in memory (a generated one), with whatever files
    /// beside it `files` names.
    pub fn perceive_picture(&self, img: image::RgbaImage, files: &ImageGuideFiles) -> Result<Observation> {
        let stages = self.stages(files.profile.as_deref())?;
        let limit = files.pixel_limit();
        let (width, height) = img.dimensions();
        let picture = Picture {
            width,
            height,
            rgba: img.as_raw(),
        };
        let mut backends = std::collections::BTreeMap::new();
        let mut timings = StageTimings::default();
        let mut backend = |stage: &str, what: String| backends.insert(stage.to_owned(), what);
        if let Some(profile) = &files.profile {
            backend("profile", profile.clone());
        }
        let (depth, depth_source) = match (&files.depth, &stages.depth) {
            (Some(path), _) => match files.depth_kind {
                DepthKind::Metric => {
                    backend("depth", "files".into());
                    (read_depth(path, width, height, limit)?, DepthSource::File)
                }
                DepthKind::Relative => {
                    backend("depth", "files (relative)".into());
                    (read_relative_depth(path, width, height, limit)?, DepthSource::Relative)
                }
            },
            (None, Some(model)) => {
                backend("depth", model.describe());
                let t = Instant::now();
                let depth = model.estimate(&picture)?;
                timings.record(Stage::PerceptionDepth, t);
                (depth, model.answers())
            }
            (None, None) => {
                return Err(missing(
                    "metric depth",
                    "--depth FILE (16-bit PNG in millimetres)",
                    "[perception.depth]",
                ));
            }
        };
        // A labels file gives the camera too, with or without a mask of its own.
        let labels_file = files.labels.as_deref().map(read_labels).transpose()?;
        let given_intrinsics = labels_file.as_ref().and_then(|l| l.intrinsics);
        let (instances, labels, mut notes) = match (&files.instances, &stages.segmenter, labels_file) {
            (Some(path), _, Some(Labels { labels, .. })) => {
                backend("segmentation", "files".into());
                backend("labels", "files".into());
                (read_instances(path, width, height, limit)?, labels, Vec::new())
            }
            (Some(_), _, None) => {
                return Err(PipelineError::Input(
                    "an instance mask needs its labels: add --labels FILE (JSON {\"labels\": {\"1\": \"bed\"}})".into(),
                ));
            }
            (None, Some(segmenter), _) => {
                backend("segmentation", segmenter.describe());
                let t = Instant::now();
                let detections = segmenter.segment(&picture)?;
                timings.record(Stage::PerceptionSegmentation, t);
                let mut categories = categories_of(&detections, &self.vocabulary);
                // Names the catalog's words do not read: the text encoder's nearest category,
                // then the vision-language model for what is still unnamed.
                let t = Instant::now();
                let mut notes = Vec::new();
                let mut labels_by = "catalog vocabulary".to_owned();
                if let Some(nearest) = &self.nearest {
                    notes.extend(read_nearest(nearest, &detections, &mut categories)?);
                    labels_by = format!("{labels_by}, then {}", nearest.describe());
                }
                if let Some(labeller) = &stages.labeller {
                    notes.extend(self.ask(labeller, &picture, &detections, &mut categories)?);
                    labels_by = format!("{labels_by}, then {}", labeller.describe());
                }
                if self.nearest.is_some() || stages.labeller.is_some() {
                    timings.record(Stage::PerceptionLabels, t);
                }
                backend("labels", labels_by);
                let found = instances_from(&detections, &categories, width, height, stages.min_mask_pixels);
                notes.extend(found.notes);
                if found.labels.is_empty() {
                    return Err(PipelineError::Input(format!(
                        "the segmenter found no object of the catalog's categories in {} ({})",
                        if files.image.as_os_str().is_empty() {
                            "the picture".into()
                        } else {
                            files.image.display().to_string()
                        },
                        summary(&detections)
                    )));
                }
                (found.instances, found.labels, notes)
            }
            (None, None, _) => {
                return Err(missing(
                    "instance masks with labels",
                    "--instances FILE and --labels FILE",
                    "[perception.segmentation]",
                ));
            }
        };
        let relation_hints = match &stages.labeller {
            Some(labeller) if labeller.asks_relations() => {
                backend("relations", labeller.describe());
                let t = Instant::now();
                let (hints, said) = labeller.relations(&picture, &seen_objects(&instances, &labels, width))?;
                timings.record(Stage::PerceptionRelations, t);
                notes.extend(said);
                hints
            }
            _ => Vec::new(),
        };
        let intrinsics = camera(given_intrinsics, files.fov_deg.or(stages.fov_deg), width, height).ok_or_else(|| {
            PipelineError::Input(
                "no camera intrinsics: give --fov DEGREES, \"intrinsics\" in a labels file, or fov_deg in [perception.camera] of imaginarium.toml"
                    .into(),
            )
        })?;
        let provenance = ObservationProvenance {
            backends,
            depth_source,
            notes,
            timings,
        };
        let o = Observation {
            width,
            height,
            rgba: img.into_raw(),
            intrinsics,
            depth,
            instances,
            labels,
            relation_hints,
            provenance,
        };
        o.validate()?;
        Ok(o)
    }

    /// Has the labeller name the detections no catalog word matched; fills `categories` in.
    fn ask(
        &self,
        labeller: &HttpVlm,
        picture: &Picture<'_>,
        detections: &[Detection],
        categories: &mut [Option<String>],
    ) -> Result<Vec<String>> {
        let unnamed: Vec<Unnamed> = detections
            .iter()
            .zip(categories.iter())
            .enumerate()
            .filter(|(_, (_, c))| c.is_none())
            .map(|(i, (d, _))| Unnamed {
                id: i as u32 + 1,
                bounds: d.bounds,
                class: d.class.clone(),
            })
            .collect();
        if unnamed.is_empty() {
            return Ok(Vec::new());
        }
        let (naming, notes) = labeller.name(picture, &unnamed, &self.vocabulary.categories())?;
        for (id, category) in naming {
            if let (Some(slot), Some(category)) = (categories.get_mut(id as usize - 1), category) {
                *slot = Some(category);
            }
        }
        Ok(notes)
    }
}

/// The objects of an instance mask (room surfaces left out) with their boxes, for the
/// scene-graph question.
fn seen_objects(instances: &[u32], labels: &BTreeMap<u32, String>, width: u32) -> Vec<Seen> {
    let mut boxes: BTreeMap<u32, [f32; 4]> = BTreeMap::new();
    for (i, &id) in instances.iter().enumerate() {
        if id == 0 {
            continue;
        }
        let (x, y) = ((i % width as usize) as f32, (i / width as usize) as f32);
        let b = boxes.entry(id).or_insert([x, y, x + 1.0, y + 1.0]);
        *b = [b[0].min(x), b[1].min(y), b[2].max(x + 1.0), b[3].max(y + 1.0)];
    }
    boxes
        .into_iter()
        .filter_map(|(id, bounds)| {
            let category = labels.get(&id)?;
            (!is_room_surface(category)).then(|| Seen {
                id,
                category: category.clone(),
                bounds,
            })
        })
        .collect()
}

/// Each detection's catalog category by its class name: the vocabulary's reading, the room
/// surfaces as themselves, `None` where no word matches.
pub fn categories_of(detections: &[Detection], vocabulary: &Vocabulary) -> Vec<Option<String>> {
    detections
        .iter()
        .map(|d| match d.class.as_str() {
            surface if is_room_surface(surface) => Some(surface.to_owned()),
            class => vocabulary.category_of(class).map(str::to_owned),
        })
        .collect()
}

/// The categories the text encoder finds for the detections no catalog word named (room
/// surfaces aside), filled into `categories`; a note for each reading, and for each name it
/// found nothing near enough for.
fn read_nearest(
    nearest: &NearestCategory,
    detections: &[Detection],
    categories: &mut [Option<String>],
) -> Result<Vec<String>> {
    let unread: Vec<usize> = (0..detections.len()).filter(|&i| categories[i].is_none()).collect();
    let mut names: Vec<String> = unread.iter().map(|&i| detections[i].class.replace('_', " ")).collect();
    names.sort();
    names.dedup();
    let readings = nearest.read(&names)?;
    let mut notes = Vec::new();
    for (name, (reading, similarity)) in names.iter().zip(&readings) {
        notes.push(match reading {
            Some(r) => format!(
                "labels: '{name}' read as '{}' by the text encoder (nearest to '{}', cosine {:.2})",
                r.category, r.phrase, r.similarity
            ),
            None => {
                format!("labels: '{name}' is near no catalog name for the text encoder (best cosine {similarity:.2})")
            }
        });
    }
    for i in unread {
        let name = detections[i].class.replace('_', " ");
        let k = names.binary_search(&name).unwrap_or(usize::MAX);
        categories[i] = readings
            .get(k)
            .and_then(|(r, _)| r.as_ref())
            .map(|r| r.category.clone());
    }
    Ok(notes)
}

/// Detections as the pipeline's instance mask.
#[derive(Debug, Clone, PartialEq)]
pub struct Instances {
    pub instances: Vec<u32>,
    pub labels: BTreeMap<u32, String>,
    /// What was skipped, and why.
    pub notes: Vec<String>,
}

/// Paints detections (best first) into an instance mask: each pixel goes to the best-scored mask
/// that covers it, ids run 1, 2, … in that order, and a detection is skipped when it has no
/// category (`categories`, one per detection) or fewer than `min_pixels` of its pixels are left
/// to it.
pub fn instances_from(
    detections: &[Detection],
    categories: &[Option<String>],
    width: u32,
    height: u32,
    min_pixels: usize,
) -> Instances {
    let mut instances = vec![0u32; width as usize * height as usize];
    let mut labels = BTreeMap::new();
    let mut notes = Vec::new();
    for (d, category) in detections.iter().zip(categories) {
        let Some(category) = category.as_deref() else {
            notes.push(format!(
                "segmenter: a '{}' (score {:.2}) is no category of the catalog; skipped",
                d.class, d.score
            ));
            continue;
        };
        let [x0, y0, w, h] = d.window;
        let free: Vec<usize> = (y0..(y0 + h).min(height))
            .flat_map(|y| (x0..(x0 + w).min(width)).map(move |x| (x, y)))
            .filter(|&(x, y)| d.covers(x, y))
            .map(|(x, y)| (y * width + x) as usize)
            .filter(|&i| instances[i] == 0)
            .collect();
        if free.len() < min_pixels {
            notes.push(format!(
                "segmenter: a '{}' (score {:.2}) keeps {} pixels after better masks, fewer than {min_pixels}; skipped",
                d.class,
                d.score,
                free.len()
            ));
            continue;
        }
        let id = labels.len() as u32 + 1;
        for i in free {
            instances[i] = id;
        }
        if category != d.class {
            tracing::debug!(class = %d.class, category, id, "segmenter class read as a catalog category");
        }
        labels.insert(id, category.to_owned());
    }
    Instances {
        instances,
        labels,
        notes,
    }
}

/// "person 0.91, dog 0.40" for an error message (the first few).
fn summary(detections: &[Detection]) -> String {
    if detections.is_empty() {
        return "it detected nothing".into();
    }
    let mut parts: Vec<String> = detections
        .iter()
        .take(8)
        .map(|d| format!("{} {:.2}", d.class, d.score))
        .collect();
    if detections.len() > 8 {
        parts.push(format!("… {} in all", detections.len()));
    }
    format!("detections: {}", parts.join(", "))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn detection(class: &str, score: f32, window: [u32; 4]) -> Detection {
        let [x0, y0, w, h] = window;
        Detection {
            class: class.into(),
            score,
            bounds: [x0 as f32, y0 as f32, (x0 + w) as f32, (y0 + h) as f32],
            window,
            mask: vec![true; (w * h) as usize],
        }
    }

    #[test]
    fn better_masks_take_their_pixels_classes_become_categories_and_the_rest_is_noted() {
        let detections = [
            detection("couch", 0.9, [0, 0, 6, 4]),
            // Overlaps the couch; keeps only its free columns 6 … 8.
            detection("chair", 0.8, [4, 0, 4, 4]),
            detection("person", 0.7, [0, 4, 8, 4]),
            // Entirely under the couch: nothing left.
            detection("book", 0.6, [1, 1, 2, 2]),
            detection("floor", 0.5, [0, 6, 8, 2]),
        ];
        let found = instances_from(
            &detections,
            &categories_of(&detections, &Vocabulary::builtin()),
            8,
            8,
            4,
        );
        assert_eq!(
            found.labels,
            BTreeMap::from([(1, "sofa".into()), (2, "dining_chair".into()), (3, "floor".into())])
        );
        let row = |y: usize| found.instances[y * 8..y * 8 + 8].to_vec();
        assert_eq!(row(0), vec![1, 1, 1, 1, 1, 1, 2, 2]);
        assert_eq!(row(5), vec![0; 8]);
        assert_eq!(row(7), vec![3; 8]);
        assert_eq!(found.notes.len(), 2, "{:?}", found.notes);
        assert!(
            found.notes[0].contains("'person' (score 0.70) is no category"),
            "{:?}",
            found.notes
        );
        assert!(found.notes[1].contains("'book'") && found.notes[1].contains("keeps 0 pixels"));
    }

    #[test]
    fn configuration_reads_each_stage_and_refuses_what_it_does_not_know() {
        let text = r#"
            min_mask_pixels = 100
            [depth]
            backend = "onnx"
            model = "depth.onnx"
            input_size = [518, 392]
            resize = "keep-aspect"
            [segmentation]
            backend = "onnx"
            model = "yolo11n-seg.onnx"
            classes = "coco.names"
            confidence = 0.3
            [camera]
            fov_deg = 60
        "#;
        let c: PerceptionConfig = toml::from_str(text).unwrap();
        let Some(DepthBackendConfig::Onnx(depth)) = &c.depth else {
            panic!("{c:?}")
        };
        assert_eq!(depth.input_size, [518, 392]);
        assert_eq!(depth.output, "predicted_depth");
        let Some(SegmentationBackendConfig::Onnx(seg)) = &c.segmentation else {
            panic!("{c:?}")
        };
        assert_eq!((seg.confidence, seg.iou, seg.input_size), (0.3, 0.7, 640));
        assert_eq!(c.camera.fov_deg, Some(60.0));
        assert_eq!(c.min_mask_pixels, 100);
        let e = toml::from_str::<PerceptionConfig>("[depth]\nbackend = \"magic\"\nmodel = \"m\"").unwrap_err();
        assert!(e.to_string().contains("magic") && e.to_string().contains("onnx"), "{e}");
        let e = toml::from_str::<PerceptionConfig>("[labels]\nx = 1").unwrap_err();
        assert!(e.to_string().contains("labels"), "{e}");
    }
}
