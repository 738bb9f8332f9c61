//! `objective: "worst_stable_amplitude"` (issue 15): a design is scored by the largest max
//! |θ_c| over the stable periodic responses of its response curve over the speed range —
//! every stable branch, the severe one past the up fold included — rather than by one
//! transient start per speed, which may settle on the light branch where the severe one
//! also exists (docs/MODEL.md §13). One design's curve is one [`Task::Curve`]
//! (`fanout`), so a cluster shares the designs of a search.
//!
//! The curve is `periodic_response` with `method: "stable_branches"` at the study's
//! speed step, without the unstable middle branch (it does not change the worst stable
//! response and costs about 80 % of the runs).

use serde::{Deserialize, Serialize};

use crate::error::{StudyError, Validator};
use crate::params::VehicleParams;
use crate::spec::ModelKind;
use crate::study::periodic::{
    self, ContinuationSpec, CurveMethod, CurveSpeeds, PeriodicSpec, ShootingSpec, WorstStable,
};
use crate::study::RunContext;
use crate::track::TrackSpec;

use super::OptimizeSpec;

/// What one curve counts for in a study's progress and size, in simulations: about the cost
/// of a hundred transient speed points (a curve over 12–16 mph is ~7 s, an SCM point of a
/// sweep ~0.05–0.1 s), so the progress is not dominated by the cheap `before`/`after`
/// sweeps and a curve search is never sized as a quick study.
pub const CURVE_SIMULATIONS: u64 = 100;

/// Folds of a design's curve are located to this [mph] (the 0.05 mph).
const LOCATE_MPH: f64 = 0.05;

/// What the curve of one design gave.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct CurveOutcome {
    /// The largest stable response in the range (null: no stable orbit was found, or the
    /// curve failed; the design scores +∞).
    pub worst_stable: Option<WorstStable>,
    /// Speeds [mph] of the folds (jumps) of the stable branches.
    pub folds_mph: Vec<f64>,
    /// Whether the branches covered the whole range.
    pub reached_to: bool,
    /// One-period runs the curve took.
    pub flow_runs: u64,
    /// Why the curve failed numerically (then `worst_stable` is null).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub failed: Option<String>,
}

impl CurveOutcome {
    /// The objective [deg]: the worst stable max |θ_c|, +∞ without one (extreme barrier).
    pub fn objective(&self) -> f64 {
        self.worst_stable
            .as_ref()
            .map_or(f64::INFINITY, |w| w.max_abs_rock_angle_deg)
    }

    /// Its floats, for the task's finiteness check.
    pub(crate) fn floats(&self) -> Vec<f64> {
        let w = self
            .worst_stable
            .iter()
            .flat_map(|w| [w.speed_mph, w.amplitude_deg, w.max_abs_rock_angle_deg]);
        w.chain(self.folds_mph.iter().copied()).collect()
    }
}

/// The baseline's and the best design's curves.
#[derive(Debug, Clone, Serialize, Deserialize, schemars::JsonSchema)]
pub struct CurveOutcomes {
    pub baseline: CurveOutcome,
    pub best: CurveOutcome,
}

impl OptimizeSpec {
    /// The response curve a design with `vehicle` and `track` is scored by.
    pub(crate) fn curve_spec(&self, vehicle: VehicleParams, track: TrackSpec) -> PeriodicSpec {
        PeriodicSpec {
            model: self.model,
            speeds_mph: CurveSpeeds {
                from: self.speeds_mph.from,
                to: self.speeds_mph.to,
            },
            vehicle,
            track,
            shooting: ShootingSpec::default(),
            continuation: ContinuationSpec {
                method: Some(CurveMethod::StableBranches),
                step_mph: self.speeds_mph.step,
                locate_tolerance_mph: LOCATE_MPH,
                middle_branch: false,
                ..ContinuationSpec::default()
            },
        }
    }

    /// The curve objective's own checks: its model, and the curve of the base design
    /// (speed step, range) as `periodic_response` checks it.
    pub(crate) fn validate_curve(&self, v: &mut Validator) {
        if self.model != ModelKind::Scm {
            v.error(
                "model",
                "objective worst_stable_amplitude supports the scm so far",
            );
            return;
        }
        let mut inner = Validator::default();
        self.curve_spec(self.vehicle.clone(), self.track.clone())
            .validate(&mut inner);
        for e in inner.into_errors() {
            let field = match e.field.as_str() {
                "continuation.step_mph" => "speeds_mph.step".to_string(),
                f if f.starts_with("speeds_mph") => e.field.clone(),
                // Vehicle and track errors are the sweep's too (reported once).
                _ => continue,
            };
            v.error(
                &field,
                format!("for objective worst_stable_amplitude: {}", e.message),
            );
        }
    }
}

/// The curve of `spec` (one design), a numerical failure kept as its outcome.
pub(crate) fn curve(spec: &PeriodicSpec, ctx: &RunContext) -> Result<CurveOutcome, StudyError> {
    // The curve reports its own progress in curve points; the task counts as one.
    let quiet = |_: u64, _: u64| {};
    let inner = RunContext {
        progress: &quiet,
        cancel: ctx.cancel,
    };
    match periodic::run(spec, &inner) {
        Ok(r) => Ok(CurveOutcome {
            worst_stable: r.worst_stable,
            folds_mph: r
                .bifurcations
                .iter()
                .filter(|b| b.kind == crate::periodic::BifurcationKind::Fold)
                .map(|b| b.speed_mph)
                .collect(),
            reached_to: r.reached_to,
            flow_runs: r.flow_runs,
            failed: None,
        }),
        Err(StudyError::Numerical(m)) => Ok(CurveOutcome {
            worst_stable: None,
            folds_mph: Vec::new(),
            reached_to: false,
            flow_runs: 0,
            failed: Some(m),
        }),
        Err(e) => Err(e),
    }
}
