//! Generation and index jobs: the versioned message a submitter sends to the cluster.

use serde::{Deserialize, Serialize};

use crate::{Error, Result};

pub const JOB_SCHEMA_VERSION: u32 = 1;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
    IndexShard { catalog: String, shard: u32, shards: u32 },
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Job {
    pub version: u32,
    /// Chosen by the submitter (a UUID); every output is keyed by it.
    pub job_id: String,
    #[serde(flatten)]
    pub spec: JobSpec,
    pub seed: u64,
    #[serde(default)]
    pub options: serde_json::Map<String, serde_json::Value>,
    /// Where the outputs go, relative to the worker's dataset root.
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
}
