//! The API's wire contract: every body a route answers with is a type here (or the job state
//! record of [`super::store`]) that both serialises the answer and describes it to utoipa, so the
//! OpenAPI document is generated from what the handlers return, not written beside them.

use std::collections::BTreeMap;

use imaginarium_shared::job::{JobKind, JobState};
use serde::Serialize;
use utoipa::openapi::schema::{ArrayBuilder, ObjectBuilder, OneOfBuilder, Schema, Type};
use utoipa::openapi::{Ref, RefOr};
use utoipa::{PartialSchema, ToSchema};

/// The media type of every error answer (RFC 9457).
pub const PROBLEM_JSON: &str = "application/problem+json";

/// The component the job message's schema is published under; its body comes from
/// `shared/src/job.rs` through schemars (see [`super::openapi_document`]).
pub const JOB_SCHEMA: &str = "Job";

/// An RFC 9457 problem document: `detail` names what was wrong; `errors` itemises the reasons
/// where a submission had several bad jobs.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct Problem {
    /// Always `about:blank`: the status code says what kind of problem it is.
    #[serde(rename = "type")]
    pub kind: String,
    /// The status code's reason phrase.
    pub title: String,
    pub status: u16,
    pub detail: String,
    /// One reason per bad job of a refused submission.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub errors: Option<Vec<String>>,
}

/// `202` to a submission: every job was published and confirmed by the broker.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Accepted {
    pub accepted: usize,
    /// In the order they were submitted.
    pub job_ids: Vec<String>,
}

/// Messages waiting, per queue name.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct QueueDepths {
    pub queues: BTreeMap<String, u32>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum HealthStatus {
    /// Serving, with a broker connection.
    Ok,
    /// Serving, but submissions fail until the broker is back.
    Degraded,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum BrokerLink {
    Connected,
    Disconnected,
}

/// `/healthz`: the API is up; whether it can reach the broker.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Health {
    pub status: HealthStatus,
    pub broker: BrokerLink,
    /// Jobs in the state log.
    pub jobs_known: usize,
}

/// What `POST /v1/jobs` takes: one job, an array of jobs, or `{"jobs": [...]}` (see
/// [`super::parse_jobs`]).
pub struct Submission;

impl PartialSchema for Submission {
    fn schema() -> RefOr<Schema> {
        let job = || RefOr::Ref(Ref::from_schema_name(JOB_SCHEMA));
        OneOfBuilder::new()
            .item(job())
            .item(ArrayBuilder::new().items(job()))
            .item(
                ObjectBuilder::new()
                    .property("jobs", ArrayBuilder::new().items(job()))
                    .required("jobs"),
            )
            .into()
    }
}

impl ToSchema for Submission {}

/// A job's kind in its state record: the kind's name, or `""` for a job the API only heard of
/// through the workers' events.
pub fn job_kind_schema() -> Schema {
    let names = std::iter::once("").chain(JobKind::ALL.map(JobKind::name));
    ObjectBuilder::new()
        .schema_type(Type::String)
        .enum_values(Some(names))
        .into()
}

pub fn job_state_schema() -> Schema {
    ObjectBuilder::new()
        .schema_type(Type::String)
        .enum_values(Some(JobState::ALL.map(JobState::name)))
        .into()
}
