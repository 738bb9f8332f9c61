//! The convergence check of a run (docs/MODEL.md §6): a coarser run (and a finer one when
//! they disagree) and the `numerics` verdict from their difference.

use std::sync::atomic::AtomicBool;

use crate::error::StudyError;
use crate::simulate::SimulateSpec;
use crate::spec::{Method, ModelKind, SolverSpec};

use super::{run_once, ConvergenceCheck, ModelState, Numerics, SimulateResult};

/// Check `result` (a run of `spec` from `start`) against a coarser run and set its
/// `numerics` verdict.
pub fn verify(
    spec: &SimulateSpec,
    start: Option<&ModelState>,
    result: &mut SimulateResult,
    cancel: &AtomicBool,
) -> Result<(), StudyError> {
    let mut quiet = spec.clone();
    quiet.time_series = false;
    // First the cheap check against a coarser run; if it disagrees, a finer run decides:
    // the coarse run can miss what this one resolves (a brief contact opening), and a
    // finer one that agrees shows this run converged (its difference is then an estimate
    // of this run's own error, not of the coarse one's).
    for check in [Check::Coarse, Check::Fine] {
        let solver = check.solver(&spec.solver, spec.model);
        match run_once(&quiet, &solver, start, cancel) {
            Ok(other) => {
                let mut numerics = result.numerics.clone();
                numerics.attach_check(result, &other, &spec.solver, check);
                result.numerics = numerics;
            }
            // A check run that fails numerically is a verdict on this run, not its failure.
            Err(StudyError::Numerical(msg)) => {
                result.numerics.converged = false;
                result.numerics.check_error = Some(msg);
            }
            Err(e) => return Err(e),
        }
        if result.numerics.converged {
            break;
        }
    }
    Ok(())
}

/// The run a result is checked against.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Check {
    /// RK4 at twice the step, Dopri5 at ten times the tolerances (about half the cost of
    /// the run it checks, docs/MODEL.md §6).
    Coarse,
    /// RK4 at half the step, Dopri5 at a tenth of the tolerances (only when the coarse
    /// check disagrees).
    Fine,
}

impl Check {
    fn solver(self, s: &SolverSpec, model: ModelKind) -> SolverSpec {
        let mut c = s.clone();
        let (step, tol) = match self {
            Check::Coarse => (2.0, 10.0),
            Check::Fine => (0.5, 0.1),
        };
        match s.method {
            Method::Rk4 => c.step_s = Some(step * s.step_for(model)),
            Method::Dopri5 => {
                c.rtol = (s.rtol * tol).clamp(1e-12, 1e-2);
                c.atol = (s.atol * tol).clamp(1e-14, 1e-2);
            }
        }
        c
    }

    fn describe(self, method: Method) -> &'static str {
        match (self, method) {
            (Check::Coarse, Method::Rk4) => "rk4 at twice the step",
            (Check::Coarse, Method::Dopri5) => "dopri5 at ten times the tolerances",
            (Check::Fine, Method::Rk4) => "rk4 at half the step",
            (Check::Fine, Method::Dopri5) => "dopri5 at a tenth of the tolerances",
        }
    }
}

impl Numerics {
    /// Compare with the check run and set the verdict.
    fn attach_check(
        &mut self,
        fine: &SimulateResult,
        coarse: &SimulateResult,
        s: &SolverSpec,
        check: Check,
    ) {
        let rel = |a: f64, b: f64, floor: f64| (a - b).abs() / a.abs().max(b.abs()).max(floor);
        let (m, c) = (&fine.measures, &coarse.measures);
        let max_abs = rel(m.max_abs_rock_angle_deg, c.max_abs_rock_angle_deg, 0.05);
        let p2p = rel(
            m.peak_to_peak_rock_angle_deg,
            c.peak_to_peak_rock_angle_deg,
            0.1,
        );
        let amp = match (&fine.steady_state, &coarse.steady_state) {
            (Some(a), Some(b)) => {
                Some(rel(a.amplitude_rad, b.amplitude_rad, 0.05_f64.to_radians()))
            }
            _ => None,
        };
        let wheel = (m.min_wheel_load_fraction - c.min_wheel_load_fraction).abs();
        let (fc, cc) = (&fine.criteria, &coarse.criteria);
        let same_verdict = fc.roll_pass == cc.roll_pass && fc.wheel_load_pass == cc.wheel_load_pass;
        let est = [max_abs, p2p, amp.unwrap_or(0.0)]
            .into_iter()
            .fold(0.0_f64, f64::max);
        self.error_estimate = Some(est);
        self.converged = est <= s.convergence_tol && same_verdict;
        self.check = Some(ConvergenceCheck {
            reference: check.describe(s.method).to_string(),
            max_abs_rock_angle: max_abs,
            peak_to_peak_rock_angle: p2p,
            steady_amplitude: amp,
            min_wheel_load: wheel,
            same_verdict,
            steps: coarse.numerics.steps,
        });
    }
}
