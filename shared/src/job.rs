//! Generation and index jobs: the versioned message a submitter sends to the cluster.

use serde::{Deserialize, Serialize};

use crate::{Error, Result};

pub const JOB_SCHEMA_VERSION: u32 = 1;

/// Where a job stands: the one vocabulary of the queue's events, the workers' metrics and the
/// API's records. The order is progress: a state never gives way to an earlier one (a late
/// `retrying` event after `done` is ignored).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JobState {
    /// Accepted and published; no worker has settled it yet.
    Queued,
    /// Failed and waiting out a back-off before the next attempt.
    Retrying,
    /// Dead-lettered: bad input, or out of attempts.
    Failed,
    /// Its outputs are in the dataset.
    Done,
}

impl JobState {
    pub const ALL: [JobState; 4] = [JobState::Queued, JobState::Retrying, JobState::Failed, JobState::Done];

    /// The name used in JSON, metric labels and logs.
    pub fn name(self) -> &'static str {
        match self {
            JobState::Queued => "queued",
            JobState::Retrying => "retrying",
            JobState::Failed => "failed",
            JobState::Done => "done",
        }
    }
}

impl std::fmt::Display for JobState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// What a job asks for, without its arguments.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JobKind {
    Generate,
    IndexShard,
}

impl JobKind {
    pub const ALL: [JobKind; 2] = [JobKind::Generate, JobKind::IndexShard];

    pub fn name(self) -> &'static str {
        match self {
            JobKind::Generate => "generate",
            JobKind::IndexShard => "index_shard",
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum JobSpec {
    /// Turn a prompt (procedural guide) or a user's guide image into a layout.
    Generate {
        #[serde(default, skip_serializing_if = "Option::is_none")]
        prompt: Option<String>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        guide_image: Option<String>,
    },
    /// Index one shard `shard` of `shards` of a catalog.
    IndexShard {
        #[schemars(length(min = 1))]
        catalog: String,
        shard: u32,
        #[schemars(range(min = 1))]
        shards: u32,
    },
}

impl JobSpec {
    pub fn kind(&self) -> JobKind {
        match self {
            JobSpec::Generate { .. } => JobKind::Generate,
            JobSpec::IndexShard { .. } => JobKind::IndexShard,
        }
    }
}

/// Guide and template sides a job may ask for, in pixels.
pub const JOB_SIZE_RANGE: std::ops::RangeInclusive<u32> = 16..=4096;
/// Vertical fields of view a job may give, in degrees.
pub const JOB_FOV_RANGE: std::ops::RangeInclusive<f32> = 10.0..=170.0;

/// Which of a worker's configured guide sources draws a prompt job's picture.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum PromptGuide {
    /// Composed from the library and rendered (the true layout comes along).
    Procedural,
    /// Drawn by the worker's OpenAI-compatible image generator (`[guide.http-images]`).
    HttpImages,
}

/// What a guide's depth map holds.
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "kebab-case")]
pub enum DepthKind {
    /// Metres along the optical axis (a 16-bit PNG in millimetres; a metric model's answer).
    #[default]
    Metric,
    /// A relative (affine-invariant) model's inverse depth under an unknown scale and shift: an 8-
    /// or 16-bit PNG, larger is nearer, 0 where there is no answer. Scale and shift are found from
    /// the scene.
    Relative,
}

/// Longest name of a configured perception profile.
pub const MAX_PROFILE_NAME: usize = 64;

/// Whether `name` may name a perception profile: 1–64 of `[a-z0-9_-]`.
pub fn is_profile_name(name: &str) -> bool {
    !name.is_empty()
        && name.len() <= MAX_PROFILE_NAME
        && name
            .chars()
            .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '-' || c == '_')
}

/// What a job may tune. Unknown keys are refused (a misspelt option must not be silently ignored).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct JobOptions {
    /// Guide image side (generate, procedural) or template side (index_shard), in pixels, within
    /// [`JOB_SIZE_RANGE`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(range(min = 16, max = 4096))]
    pub size: Option<u32>,
    /// A user guide's depth map, instance mask and labels file (paths under the input roots).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub instances: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub labels: Option<String>,
    /// What `depth` holds (metric millimetres when unset).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth_kind: Option<DepthKind>,
    /// A user guide's vertical field of view when its labels file has no intrinsics, within
    /// [`JOB_FOV_RANGE`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(range(min = 10.0, max = 170.0))]
    pub fov_deg: Option<f32>,
    /// The guide source of a prompt job, among those the worker has configured (its default when
    /// unset).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub guide: Option<PromptGuide>,
    /// The perception profile (`[perception.profiles.NAME]` of the worker's configuration) that
    /// sees an image or http-images guide; the worker's default backends when unset.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(regex(pattern = r"^[a-z0-9_-]{1,64}$"))]
    pub perception: Option<String>,
}

impl JobOptions {
    pub fn validate(&self) -> Result<()> {
        if let Some(size) = self.size
            && !JOB_SIZE_RANGE.contains(&size)
        {
            return Err(Error::invalid(
                "options.size",
                format!(
                    "{size} px is outside {}..={} px",
                    JOB_SIZE_RANGE.start(),
                    JOB_SIZE_RANGE.end()
                ),
            ));
        }
        if let Some(fov) = self.fov_deg
            && !JOB_FOV_RANGE.contains(&fov)
        {
            return Err(Error::invalid(
                "options.fov_deg",
                format!("{fov}° is outside {}..={}°", JOB_FOV_RANGE.start(), JOB_FOV_RANGE.end()),
            ));
        }
        if let Some(profile) = &self.perception
            && !is_profile_name(profile)
        {
            return Err(Error::invalid(
                "options.perception",
                format!("'{profile}' must be 1-{MAX_PROFILE_NAME} of [a-z0-9_-]"),
            ));
        }
        if self.depth_kind.is_some() && self.depth.is_none() {
            return Err(Error::invalid(
                "options.depth_kind",
                "says what options.depth holds, which is not given",
            ));
        }
        Ok(())
    }

    /// The paths the options name, by option name.
    pub fn paths(&self) -> impl Iterator<Item = (&'static str, &str)> {
        [
            ("depth", &self.depth),
            ("instances", &self.instances),
            ("labels", &self.labels),
        ]
        .into_iter()
        .filter_map(|(k, v)| v.as_deref().map(|p| (k, p)))
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Job {
    /// [`JOB_SCHEMA_VERSION`]: the only version this build reads.
    #[schemars(range(min = 1, max = 1))]
    pub version: u32,
    /// Chosen by the submitter (a UUID); every output is keyed by it.
    #[schemars(regex(pattern = r"^[A-Za-z0-9_-]{1,64}$"))]
    pub job_id: String,
    #[serde(flatten)]
    pub spec: JobSpec,
    pub seed: u64,
    #[serde(default)]
    pub options: JobOptions,
    /// Where the outputs go, relative to the worker's dataset root.
    #[schemars(length(min = 1))]
    pub output: String,
}

impl Job {
    pub fn validate(&self) -> Result<()> {
        if self.version != JOB_SCHEMA_VERSION {
            return Err(Error::invalid(
                "version",
                format!(
                    "job schema version {} is not supported (expected {JOB_SCHEMA_VERSION})",
                    self.version
                ),
            ));
        }
        let id_ok = !self.job_id.is_empty()
            && self.job_id.len() <= 64
            && self
                .job_id
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
        if !id_ok {
            return Err(Error::invalid(
                "job_id",
                format!("'{}' must be 1-64 of [A-Za-z0-9_-]", self.job_id),
            ));
        }
        self.options.validate()?;
        match &self.spec {
            JobSpec::Generate {
                prompt: None,
                guide_image: None,
            } => Err(Error::invalid("spec", "a generate job needs a prompt or a guide_image")),
            JobSpec::IndexShard { shards: 0, .. } => Err(Error::invalid("shards", "must be at least 1")),
            JobSpec::IndexShard { shard, shards, .. } if shard >= shards => {
                Err(Error::invalid("shard", format!("shard {shard} is not below {shards}")))
            }
            _ => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn job_json_shape_and_validation() {
        let j: Job = serde_json::from_str(
            r#"{"version":1,"job_id":"a1b2","kind":"generate","prompt":"a bedroom","seed":3,"output":"scenes"}"#,
        )
        .unwrap();
        j.validate().unwrap();
        let bad: Job =
            serde_json::from_str(r#"{"version":1,"job_id":"x","kind":"generate","seed":3,"output":"o"}"#).unwrap();
        assert!(bad.validate().unwrap_err().to_string().contains("prompt"));
        let shard: Job = serde_json::from_str(
            r#"{"version":1,"job_id":"x","kind":"index_shard","catalog":"c","shard":2,"shards":2,"seed":0,"output":"o"}"#,
        )
        .unwrap();
        assert!(shard.validate().is_err());
    }

    #[test]
    fn depth_kind_and_perception_profile_are_checked() {
        let job = |options: &str| -> Job {
            serde_json::from_str(&format!(
                r#"{{"version":1,"job_id":"x","kind":"generate","guide_image":"g.png","seed":0,"output":"o","options":{options}}}"#
            ))
            .unwrap()
        };
        let ok = job(r#"{"depth":"d.png","depth_kind":"relative","perception":"small-gpu_2"}"#);
        ok.validate().unwrap();
        assert_eq!(ok.options.depth_kind, Some(DepthKind::Relative));
        let e = job(r#"{"depth_kind":"metric"}"#).validate().unwrap_err().to_string();
        assert!(e.contains("options.depth_kind"), "{e}");
        for bad in ["", "Fast", "a b", "../x"] {
            let e = job(&format!(r#"{{"perception":"{bad}"}}"#))
                .validate()
                .unwrap_err()
                .to_string();
            assert!(e.contains("options.perception"), "{bad}: {e}");
        }
        assert!(
            serde_json::from_str::<JobOptions>(r#"{"depth":"d.png","depth_kind":"inverse"}"#).is_err(),
            "an unknown depth kind is refused"
        );
    }

    #[test]
    fn job_states_serialise_by_name_and_order_by_progress() {
        for s in JobState::ALL {
            assert_eq!(serde_json::to_value(s).unwrap(), s.name());
            assert_eq!(serde_json::from_value::<JobState>(s.name().into()).unwrap(), s);
        }
        assert!(JobState::Queued < JobState::Retrying);
        assert!(JobState::Retrying < JobState::Failed);
        assert!(JobState::Failed < JobState::Done);
        assert!(serde_json::from_str::<JobState>(r#""dead""#).is_err());
    }

    #[test]
    fn options_are_typed_and_bounded() {
        let with = |options: &str| {
            serde_json::from_str::<Job>(&format!(
                r#"{{"version":1,"job_id":"a","kind":"generate","prompt":"p","seed":1,"output":"o","options":{options}}}"#
            ))
            .map_err(|e| e.to_string())
            .and_then(|j| j.validate().map_err(|e| e.to_string()))
        };
        with(r#"{"size": 512, "fov_deg": 60}"#).unwrap();
        for (options, words) in [
            (r#"{"size": 0}"#, "outside 16..=4096"),
            (r#"{"size": 9000}"#, "outside 16..=4096"),
            (r#"{"size": 4294967297}"#, "u32"),
            (r#"{"size": -1}"#, "u32"),
            (r#"{"size": "big"}"#, "u32"),
            (r#"{"fov_deg": 1000}"#, "outside 10..=170"),
            (r#"{"sise": 512}"#, "unknown field"),
            (r#"{"depth": 3}"#, "string"),
        ] {
            let e = with(options).unwrap_err();
            assert!(e.contains(words), "{options}: {e}");
        }
    }
}
