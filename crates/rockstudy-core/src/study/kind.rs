//! The [`Study`] trait: what every study kind is, one module per kind (as mini-redis's
//! `Command` delegates to one module per command). [`StudySpec`](super::StudySpec) only
//! dispatches to it; adding a kind is its module plus one line of the `studies!`
//! registration in [`registry`](super::registry).
//!
//! The kinds that run transient sweeps (sweep, sensitivity, optimize, fleet, sobol) each
//! declare the sweep's fields (`model`, `speeds_mph`, `duration_s`, `vehicle`, `track`,
//! `solver`, `criteria`, `initial`) rather than flattening one shared struct: serde's
//! `flatten` buffers the fields and loses the path of an error inside them
//! (dtolnay/path-to-error#9), and every spec error must name its field. What they share is
//! code instead: [`Study::point_sweep`] and the default [`Study::task`] / [`Study::whole`].

use schemars::JsonSchema;
use serde::de::DeserializeOwned;
use serde::Serialize;

use crate::error::{StudyError, Validator};
use crate::params::{VehicleParams, VehiclePreset};
use crate::study::fanout::{self, Batches, Task, TaskOutput, Variant};
use crate::study::sweep::SweepSpec;
use crate::study::{RunContext, StudySpec};

/// One study kind: its spec type implements this.
///
/// The spec's [`JsonSchema`] (what it deserializes from) and the output's (what it
/// serializes to) are the kind's OpenAPI schemas (the service's `openapi` module).
pub trait Study:
    Clone + std::fmt::Debug + PartialEq + Serialize + DeserializeOwned + JsonSchema + Into<StudySpec>
{
    /// The `kind` tag of the spec document.
    const KIND: &'static str;
    /// The vehicle preset the spec starts from when it names none (docs/MODEL.md §2.1).
    const PRESET: VehiclePreset = VehiclePreset::AppendixIv;
    /// The result document (serialized as the stored result, without `kind`, `inputs` and
    /// `warnings`, which the run adds and decoding ignores). The registry decodes a stored
    /// result once into it, and the CSV table and the plots read its typed fields.
    type Output: Serialize + DeserializeOwned + JsonSchema;

    /// Check every value (paths relative to the spec); all violations at once.
    fn validate(&self, v: &mut Validator);

    /// Simulations the study runs: the `total` of its progress.
    fn total_simulations(&self) -> u64;

    /// The spec field that sets the study's size, named when it is too large for a queue.
    fn size_field(&self) -> &'static str;

    /// The study's vehicle (after its preset).
    fn vehicle(&self) -> &VehicleParams;

    /// The study in one piece, in this process: what a [`Task::Whole`] runs. A kind that
    /// fans out runs its [`Study::drive`] with every task run here; one that does not
    /// overrides this.
    fn whole(&self, ctx: &RunContext) -> Result<Self::Output, StudyError> {
        fanout::in_one_piece(self, ctx, |s, b| s.drive(b))
    }

    /// Whether [`Study::drive`] fans out into independent tasks (a cluster shares those);
    /// otherwise the study is one [`Task::Whole`].
    fn fans_out(&self) -> bool {
        false
    }

    /// The driver of a study that fans out: batches of tasks through `b`. Only called
    /// when [`Study::fans_out`].
    fn drive(&self, b: &Batches) -> Result<Self::Output, StudyError> {
        let _ = b;
        Err(StudyError::Internal(format!(
            "a `{}` study does not fan out",
            Self::KIND
        )))
    }

    /// The transient sweep whose speed points a [`Task::Point`] of `variant` runs (the
    /// base car, a design, a parameter value, a fleet car); `None`: the variant is not
    /// one of this study's.
    fn point_sweep(&self, variant: &Variant) -> Option<SweepSpec> {
        let _ = variant;
        None
    }

    /// Run one task other than [`Task::Whole`]: by default a [`Task::Point`], the speed
    /// point of [`Study::point_sweep`]. `None`: the task does not belong to this kind.
    fn task(&self, task: &Task, ctx: &RunContext) -> Option<Result<TaskOutput, StudyError>> {
        let Task::Point { variant, speed } = task else {
            return None;
        };
        Some(fanout::point_output(
            Self::KIND,
            self.point_sweep(variant),
            variant,
            *speed,
            ctx,
        ))
    }

    /// Whether a result of this spec has a CSV table: decided from the spec, so a client
    /// (or the CLI's `--csv`) is told before anything is computed.
    fn has_table(&self) -> bool {
        true
    }

    /// The CSV table of a result of this spec (`None` when it has none). By default the
    /// main table of the encoded result ([`csv::to_csv`](super::csv::to_csv)); a kind
    /// whose table is not that one overrides this and builds its rows from the typed
    /// fields.
    fn table(&self, result: &Self::Output) -> Option<String> {
        if self.has_table() {
            // Encoding a result that was encoded once already cannot fail.
            encode(result).ok().and_then(|v| super::csv::to_csv(&v))
        } else {
            None
        }
    }

    /// Names of the plots a result of this spec offers (the service renders them).
    fn plots(&self) -> Vec<&'static str>;

    /// What a reviewer must be told about a result of this spec beyond its numerics
    /// verdict (an optimum on a bound, a linearization outside its range); the result's
    /// `warnings`, shown by the dashboard and printed by the CLI.
    fn warnings(&self, result: &Self::Output) -> Vec<String> {
        let _ = result;
        Vec::new()
    }
}

/// Warnings for design variables whose optimum lies on a bound of the search (within
/// 1e-6 of the range): the optimum may lie outside the space searched.
pub(crate) fn bound_warnings(
    vars: &[(String, [f64; 2])],
    best: &std::collections::BTreeMap<String, f64>,
) -> Vec<String> {
    let mut hits = Vec::new();
    for (name, [lo, hi]) in vars {
        let Some(&v) = best.get(name) else {
            continue;
        };
        let tol = 1e-6 * (hi - lo).abs();
        if (v - lo).abs() <= tol {
            hits.push(format!("{name} at its lower bound {lo}"));
        } else if (v - hi).abs() <= tol {
            hits.push(format!("{name} at its upper bound {hi}"));
        }
    }
    if hits.is_empty() {
        return Vec::new();
    }
    vec![format!(
        "optimum on the bounds of the design space: {}; widen the bounds to see whether it moves",
        hits.join(", ")
    )]
}

/// Encode a typed result as the stored document.
pub(crate) fn encode<T: Serialize>(result: &T) -> Result<serde_json::Value, StudyError> {
    serde_json::to_value(result).map_err(|e| StudyError::Internal(format!("result encoding: {e}")))
}

/// Decode a stored result document of kind `kind` into its typed output. The document's
/// other members (`kind`, `inputs`, `warnings`) are ignored; an error names the path of the
/// member that does not fit (`history[3].objective: invalid type ...`).
pub fn decode<T: DeserializeOwned>(
    kind: &str,
    result: &serde_json::Value,
) -> Result<T, StudyError> {
    serde_path_to_error::deserialize(result).map_err(|e| {
        let path = e.path().to_string();
        StudyError::Internal(format!(
            "a `{kind}` result does not decode: {}{}",
            if path == "." {
                String::new()
            } else {
                format!("{path}: ")
            },
            e.into_inner()
        ))
    })
}

/// Run the kind `S`: its driver when it fans out, else one [`Task::Whole`].
pub(crate) fn drive_value<S: Study>(s: &S, b: &Batches) -> Result<serde_json::Value, StudyError> {
    if s.fans_out() {
        encode(&s.drive(b)?)
    } else {
        match b.run(vec![Task::Whole])?.pop() {
            Some(TaskOutput::Whole(v)) => Ok(v),
            _ => Err(fanout::unexpected("whole")),
        }
    }
}
