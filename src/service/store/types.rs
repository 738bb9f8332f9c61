//! The row and value types of the study queue: states, claims, submissions, filters.

use chrono::{SecondsFormat, Utc};
use serde::{Deserialize, Serialize};
use sqlx::FromRow;

/// Lifecycle state of a study. Its names (`as_str`, `Display`, `FromStr`, the list of
/// all of them) come from `strum`, in the lowercase spelling serde also uses.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    Serialize,
    Deserialize,
    strum::IntoStaticStr,
    strum::Display,
    strum::EnumString,
    strum::VariantArray,
    sqlx::Type,
    schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
#[schemars(description = "Lifecycle state of a study.")]
#[strum(
    serialize_all = "lowercase",
    parse_err_ty = String,
    parse_err_fn = unknown_status
)]
// Stored as TEXT in the `status` column (a value the enum does not know fails the
// row's decoding).
#[sqlx(type_name = "TEXT", rename_all = "lowercase")]
pub enum Status {
    Queued,
    Running,
    Succeeded,
    Failed,
    Cancelled,
}

fn unknown_status(s: &str) -> String {
    let all: Vec<&str> = Status::ALL.iter().map(|s| s.as_str()).collect();
    format!("unknown status `{s}`; one of {}", all.join(", "))
}

impl Status {
    /// Every status, in lifecycle order.
    pub const ALL: &'static [Status] = <Status as strum::VariantArray>::VARIANTS;

    pub fn as_str(self) -> &'static str {
        self.into()
    }

    pub fn is_terminal(self) -> bool {
        matches!(self, Status::Succeeded | Status::Failed | Status::Cancelled)
    }
}

/// The fencing token of claimed work: the claiming node and the attempt number its
/// claim counted. Every write of claimed work requires both, so neither another node
/// nor an older claim of the same node (its lease expired and the work was claimed
/// again) can write over the current claim.
#[derive(Debug, Clone, Copy)]
pub struct Claim<'a> {
    pub node: &'a str,
    pub attempt: i64,
}

/// One row of `studies`.
#[derive(Debug, Clone, FromRow)]
pub struct StudyRow {
    pub seq: i64,
    pub id: String,
    pub kind: String,
    pub status: Status,
    pub spec: String,
    pub idempotency_key: Option<String>,
    pub progress_done: i64,
    pub progress_total: i64,
    pub attempts: i64,
    pub error: Option<String>,
    pub cancel_requested: bool,
    pub created_at: String,
    pub started_at: Option<String>,
    pub finished_at: Option<String>,
    /// The node coordinating the study while it runs (kept afterwards: the last one).
    pub node_id: Option<String>,
    pub lease_expires_ms: Option<i64>,
    /// The quick lane may coordinate the study and run its chunks.
    pub quick: bool,
    /// Bytes the study keeps in the database (spec, result, chunk tasks).
    pub stored_bytes: i64,
    /// Labels (`service::meta`): name, tags (a JSON array), notes.
    pub name: Option<String>,
    pub tags: String,
    pub notes: Option<String>,
    /// A running optimization's best design so far (JSON of `study::Interim`).
    pub progress_best: Option<String>,
}

impl StudyRow {
    /// The study's labels.
    pub fn meta(&self) -> crate::service::meta::StudyMeta {
        crate::service::meta::StudyMeta {
            name: self.name.clone(),
            tags: crate::service::meta::StudyMeta::tags_from_json(&self.tags),
            notes: self.notes.clone(),
        }
    }
}

/// A validated submission.
#[derive(Debug, Clone)]
pub struct NewStudy {
    pub kind: String,
    pub spec: serde_json::Value,
    pub total: u64,
    pub idempotency_key: Option<String>,
    /// Small enough for the quick lane (see [`QUICK_MAX_SIMULATIONS`]).
    pub quick: bool,
    /// Name, tags and notes (not part of the spec).
    pub meta: crate::service::meta::StudyMeta,
}

/// Studies of at most this many simulations (and their chunks) may run on a node's quick
/// lane; one whose run there outlasts the lane's budget is moved to the normal lane.
pub const QUICK_MAX_SIMULATIONS: u64 = 64;

/// Which claims a coordinator or compute slot makes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Lane {
    /// Any work, oldest (studies) or smallest virtual time (chunks) first.
    Normal,
    /// Only work marked quick.
    Quick,
}

impl Lane {
    pub(super) fn filter(self) -> &'static str {
        match self {
            Lane::Normal => "TRUE",
            Lane::Quick => "quick = TRUE",
        }
    }
}

/// What `insert` did.
#[derive(Debug)]
pub enum Inserted {
    Created(StudyRow),
    /// A study with this idempotency key exists already.
    Existing(StudyRow),
    /// The queue holds `queue_limit` studies already.
    QueueFull,
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    Succeeded { result: String },
    Failed { error: String },
    Cancelled,
}

/// Filters of the list endpoint.
#[derive(Debug, Clone, Default)]
pub struct ListFilter {
    pub status: Option<Status>,
    pub kind: Option<String>,
    /// Only rows with `seq` below this (the cursor of the previous page).
    pub before_seq: Option<i64>,
    /// Only studies whose name contains this (case-insensitive for ASCII).
    pub name: Option<String>,
    /// Only studies with this tag.
    pub tag: Option<String>,
    pub limit: i64,
}

/// Progress write-back result: whether the study should stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Liveness {
    Continue,
    /// Cancel was requested, or the row is gone (deleted).
    Stop,
}

pub fn now() -> String {
    Utc::now().to_rfc3339_opts(SecondsFormat::Millis, true)
}

/// Wall clock in Unix milliseconds (lease deadlines, heartbeats).
pub fn now_ms() -> i64 {
    Utc::now().timestamp_millis()
}

/// `i64` of a count (saturating; counts never come near the limit).
pub(crate) fn int(n: u64) -> i64 {
    i64::try_from(n).unwrap_or(i64::MAX)
}

pub(super) const COLUMNS: &str = "seq, id, kind, status, spec, idempotency_key, progress_done, \
     progress_total, attempts, error, cancel_requested, created_at, started_at, finished_at, \
     node_id, lease_expires_ms, quick, stored_bytes, name, tags, notes, progress_best";

/// [`COLUMNS`] without the spec body (the list endpoint never reads it).
pub(super) const LIST_COLUMNS: &str =
    "seq, id, kind, status, '' AS spec, idempotency_key, progress_done, \
     progress_total, attempts, error, cancel_requested, created_at, started_at, finished_at, \
     node_id, lease_expires_ms, quick, stored_bytes, name, tags, notes, progress_best";
