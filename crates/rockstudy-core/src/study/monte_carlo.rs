//! Monte Carlo check of the statistical linearization (beyond the seed, whose analog
//! computer was too small for it, §5.1): N seeded realizations of the shaping-filter output
//! drive the nonlinear SCM in the time domain; the RMS and Welch PSD of θ_c, with confidence
//! intervals, are set beside the linearization at the same speed.

use std::sync::atomic::AtomicBool;

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};
use statrs::distribution::{ChiSquared, ContinuousCDF, StudentsT};

use crate::error::{StudyError, Validator};
use crate::integrate::{integrate, Scheme};
use crate::linearize::{self, LinearizeOptions};
use crate::lyapunov::{solve_continuous_lyapunov, PsdConvention};
use crate::model::VehicleModel;
use crate::params::VehicleParams;
use crate::params::VehiclePreset;
use crate::rng::Rng;
use crate::scm::{Law, Scm};
use crate::simulate::scheme_for;
use crate::spec::{FrictionModel, Method, ModelKind, SolverSpec};
use crate::stick_slip::FrictionLaw;
use crate::study::fanout::{self, Batches, Task, TaskOutput};
use crate::study::stochastic::{default_speed, scm, TrackPsdSpec};
use crate::study::welch::welch;
use crate::study::{RunContext, Study};
use crate::track::{RailInput, TimeSamples};

/// `kind: "monte_carlo"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct MonteCarloSpec {
    #[serde(default = "scm")]
    pub model: ModelKind,
    #[serde(default = "default_speed")]
    #[schemars(range(min = 0.5, max = 150.0))]
    pub speed_mph: f64,
    #[serde(default)]
    pub vehicle: VehicleParams,
    #[serde(default)]
    pub track_psd: TrackPsdSpec,
    #[serde(default = "default_n")]
    #[schemars(range(min = 2, max = 10000))]
    pub realizations: usize,
    /// Simulated time per realization [s].
    #[serde(default = "default_duration")]
    #[schemars(range(min = 1.0, max = 3600.0))]
    pub duration_s: f64,
    /// Initial transient discarded from the statistics [s].
    #[serde(default = "default_discard")]
    #[schemars(range(min = 0.0, max = 3600.0))]
    pub discard_s: f64,
    #[serde(default)]
    pub seed: u64,
    /// Time integration of each realization (`output_step_s` is not used: θ_c is sampled
    /// every 0.02 s). RK4 without `step_s` takes the largest step that resolves the
    /// friction band ([`default_step`]); the friction width is shared with the linearization.
    #[serde(default)]
    pub solver: SolverSpec,
    /// Welch segment length [s] (Hann window, 50 % overlap).
    #[serde(default = "default_segment")]
    #[schemars(range(min = 1.0, max = 3600.0))]
    pub segment_s: f64,
    /// Upper frequency of the reported PSD [rad/s].
    #[serde(default = "default_wmax")]
    pub max_omega_rad_s: f64,
    #[serde(default)]
    pub linearization: LinearizeOptions,
}

fn default_n() -> usize {
    20
}
fn default_duration() -> f64 {
    60.0
}
fn default_discard() -> f64 {
    10.0
}
fn default_segment() -> f64 {
    20.0
}
fn default_wmax() -> f64 {
    25.0
}

/// Output sampling step of θ_c [s].
const DT_OUT: f64 = 0.02;

/// Sampling step of the rail-input realizations [s], linearly interpolated in between. It
/// does not depend on the solver, so the same seed gives the same track at every step.
const DT_INPUT: f64 = 0.0005;

/// Largest RK4 step of a Monte Carlo run [s] (the SCM's fixed step elsewhere).
const MAX_STEP: f64 = 0.001;

/// RK4 is stable for h·|λ| ≤ 2.6 on every eigenvalue λ in the closed left half-plane (its
/// stability region holds that half-disk; on the real axis it reaches 2.785).
pub const RK4_STABLE_RADIUS: f64 = 2.6;

/// h·ρ of the default step: a 4 % margin inside [`RK4_STABLE_RADIUS`].
const DEFAULT_STEP_RADIUS: f64 = 2.5;

/// Spectral radius ρ [1/s] of the SCM linearized about static equilibrium with every
/// friction element inside its band (stuck): damping F₀/w per friction element (the slope
/// of F₀ sat(v/w)), its viscous dampers and the contacts engaged at equilibrium. With the
/// seed's F_t = 8000 lbf and w = 0.05 in/s the fastest mode, the bolster's and side
/// frames' roll against the stuck spring-group friction, decays at ≈ 1.7e5 1/s.
pub fn friction_band_rate(model: &Scm, width: f64) -> f64 {
    let x = model.static_state();
    let rail = crate::track::RailState::default();
    let mass = model.mass();
    let mut stiff = nalgebra::DMatrix::<f64>::zeros(9, 9);
    let mut damp = nalgebra::DMatrix::<f64>::zeros(9, 9);
    for e in model.elements_list() {
        let (d, _) = e.deflection(&x, &[0.0; 9], &rail);
        let (target, coef) = match e.law {
            Law::Linear { k } => (&mut stiff, k),
            Law::Compression { k, clearance } if d + clearance < 0.0 => (&mut stiff, k),
            Law::Gap { k, clearance } if d.abs() > clearance => (&mut stiff, k),
            Law::Viscous { c } => (&mut damp, c),
            Law::Friction { f } if width > 0.0 => (&mut damp, f / width),
            _ => continue,
        };
        let a = e.row.dense();
        for i in 0..9 {
            for j in 0..9 {
                target[(i, j)] += coef * a[i] * a[j];
            }
        }
    }
    let mut a = nalgebra::DMatrix::<f64>::zeros(18, 18);
    for i in 0..9 {
        a[(i, 9 + i)] = 1.0;
        for j in 0..9 {
            a[(9 + i, j)] = -stiff[(i, j)] / mass[i];
            a[(9 + i, 9 + j)] = -damp[(i, j)] / mass[i];
        }
    }
    a.complex_eigenvalues()
        .iter()
        .fold(0.0f64, |m, l| m.max(l.norm()))
}

/// The default RK4 step for a friction-band rate ρ: the largest divisor of the 0.02-s
/// output step with h·ρ ≤ 2.5, at most 1 ms.
pub fn default_step(rate: f64) -> f64 {
    let n = (DT_OUT / MAX_STEP)
        .ceil()
        .max((DT_OUT * rate / DEFAULT_STEP_RADIUS).ceil());
    DT_OUT / n
}

/// The friction law of `solver` (the exact stick–slip law by default).
fn friction_law(solver: &SolverSpec) -> FrictionLaw {
    match solver.friction {
        FrictionModel::Coulomb => FrictionLaw::Coulomb,
        FrictionModel::Regularized => FrictionLaw::Regularized {
            width: solver.friction_width_in_s,
        },
    }
}

/// The integration scheme of `solver` for a model whose friction band has rate `rate`, and
/// the RK4 step (`None` for the adaptive method). Without `step_s` RK4 takes the SCM's
/// 1-ms step with the exact law (it has no band), and the step that resolves the band with
/// the regularized law ([`default_step`]).
fn scheme(solver: &SolverSpec, rate: f64) -> (Scheme, Option<f64>) {
    match solver.method {
        Method::Rk4 => {
            let h = solver.step_s.unwrap_or_else(|| match solver.friction {
                FrictionModel::Coulomb => solver.step_for(ModelKind::Scm),
                FrictionModel::Regularized => default_step(rate),
            });
            (Scheme::Rk4 { h }, Some(h))
        }
        Method::Dopri5 => (scheme_for(solver, ModelKind::Scm), None),
    }
}

/// The one place a Monte Carlo realization integrates the nonlinear SCM: `solver`'s scheme
/// from `y0` over `duration_s`, `observe` after every step.
fn integrate_scm(
    spec: &MonteCarloSpec,
    solver: &SolverSpec,
    model: &mut Scm,
    y0: Vec<f64>,
    cancel: &AtomicBool,
    observe: impl FnMut(f64, &[f64], &Scm),
) -> Result<RealizationNumerics, StudyError> {
    // The exact law has no band; the regularized law's is resolved when h·ρ is inside
    // RK4's stability region (Dopri5's error control keeps its steps inside its own).
    let rate = match solver.friction {
        FrictionModel::Coulomb => 0.0,
        FrictionModel::Regularized => friction_band_rate(model, solver.friction_width_in_s),
    };
    let (scheme, step) = scheme(solver, rate);
    let (_, stats) = integrate(model, y0, 0.0, spec.duration_s, scheme, cancel, observe)?;
    let band_resolved = step.is_none_or(|h| h * rate <= RK4_STABLE_RADIUS);
    Ok(RealizationNumerics {
        steps: stats.steps,
        rejected: stats.rejected,
        rhs_evaluations: stats.rhs_evaluations,
        events_located: stats.events_located,
        friction_switches: model.friction_switches,
        friction_band_rate_1_s: rate,
        band_resolved,
        error_estimate: None,
        converged: false,
    })
}

impl MonteCarloSpec {
    pub fn validate(&self, v: &mut Validator) {
        if self.model != ModelKind::Scm {
            v.error(
                "model",
                "the Monte Carlo check drives the single configuration model: must be \"scm\"",
            );
        }
        v.range("speed_mph", self.speed_mph, 0.5, 150.0);
        v.nested("vehicle", |v| self.vehicle.validate(v));
        v.nested("track_psd", |v| self.track_psd.validate(v));
        if !(2..=10_000).contains(&self.realizations) {
            v.error(
                "realizations",
                format!("must be between 2 and 10000, got {}", self.realizations),
            );
        }
        v.range("duration_s", self.duration_s, 1.0, 3600.0);
        v.range("discard_s", self.discard_s, 0.0, 3600.0);
        if self.discard_s >= self.duration_s {
            v.error(
                "discard_s",
                format!("must be < duration_s ({})", self.duration_s),
            );
        }
        v.nested("solver", |v| self.solver.validate(v));
        v.range("segment_s", self.segment_s, 1.0, 3600.0);
        if self.segment_s > self.duration_s - self.discard_s {
            v.error("segment_s", "must fit in duration_s − discard_s");
        }
        v.range(
            "max_omega_rad_s",
            self.max_omega_rad_s,
            0.1,
            0.5 * std::f64::consts::PI / DT_OUT,
        );
        v.nested("linearization", |v| self.linearization.validate(v));
        // Bound the work: with the default step (taken also as the adaptive method's
        // estimate) at most 5e9 steps. The band rate needs a valid vehicle.
        if !v.is_empty_so_far() {
            return;
        }
        let step = match (self.solver.method, self.solver.step_s, self.solver.friction) {
            (Method::Rk4, Some(h), _) => h,
            (_, _, FrictionModel::Coulomb) => self.solver.step_for(ModelKind::Scm),
            _ => {
                let model = Scm::new(
                    self.vehicle.clone(),
                    crate::track::TrackSpec::default().at_speed(self.speed_mph),
                    self.solver.friction_width_in_s,
                );
                default_step(friction_band_rate(&model, self.solver.friction_width_in_s))
            }
        };
        let work = self.realizations as f64 * self.duration_s / step;
        if work > 5e9 {
            v.error(
                "realizations",
                format!(
                    "realizations × duration_s / step ({step:.3e} s) = {work:.0} steps; at \
                     most 5e9"
                ),
            );
        }
    }

    pub fn total_simulations(&self) -> u64 {
        self.realizations as u64
    }
}

/// A value with its 95 % confidence interval.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct Estimate {
    pub value: f64,
    pub ci95: [f64; 2],
}

/// RMS of θ_c.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct RmsComparison {
    pub monte_carlo: Estimate,
    pub linearization: f64,
    /// Monte Carlo RMS / linearization RMS.
    pub ratio: Estimate,
}

/// Welch PSD of θ_c beside the linearization's, one-sided per rad/s.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct PsdComparison {
    pub convention: PsdConvention,
    pub omega_rad_s: Vec<f64>,
    pub monte_carlo: Vec<f64>,
    pub ci95_lo: Vec<f64>,
    pub ci95_hi: Vec<f64>,
    pub linearization: Vec<f64>,
    /// Segments averaged per frequency.
    pub segments: usize,
}

/// How the realizations were integrated, aggregated over them.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct MonteCarloNumerics {
    pub method: Method,
    /// Friction law of the realizations (the exact stick–slip law by default).
    pub friction: FrictionModel,
    /// Every realization was checked (`solver.verify`) and converged.
    pub converged: bool,
    pub realizations_converged: usize,
    /// Largest error estimate of a realization (null: none checked).
    pub max_error_estimate: Option<f64>,
    /// RK4 step [s] (`null` for the adaptive method).
    pub step_s: Option<f64>,
    /// Whether the step is the default one (exact law: the SCM's 1 ms; regularized: the
    /// largest that resolves the friction band).
    pub default_step: bool,
    /// Friction regularization width [in/s] (shared with the linearization).
    pub friction_width_in_s: f64,
    /// Spectral radius of the stuck-friction linearization [1/s] ([`friction_band_rate`]).
    pub friction_band_rate_1_s: f64,
    /// Largest RK4 step stable on it, 2.6/ρ [s] (`null` without friction and dampers).
    pub band_stable_step_s: Option<f64>,
    /// Every realization's step resolves the friction band.
    pub band_resolved: bool,
    pub realizations_band_resolved: usize,
    pub steps_total: u64,
    pub steps_min: u64,
    pub steps_max: u64,
    pub rejected_total: u64,
    pub rhs_evaluations_total: u64,
    pub events_located_total: u64,
    /// Sampling step of the rail-input realizations [s].
    pub input_step_s: f64,
}

/// Result of `kind: "monte_carlo"`.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct MonteCarloResult {
    pub speed_mph: f64,
    pub realizations: usize,
    pub rms_rock_angle_rad: RmsComparison,
    pub psd: PsdComparison,
    pub per_realization_rms_rad: Vec<f64>,
    pub linearization_converged: bool,
    pub max_abs_rock_angle_rad: f64,
    pub wheel_lift_fraction: f64,
    pub numerics: MonteCarloNumerics,
}

/// The 97.5 % point of Student's t for `dof` degrees of freedom (half-width factor of a
/// two-sided 95 % interval); infinite without a degree of freedom.
fn t975(dof: usize) -> f64 {
    StudentsT::new(0.0, 1.0, dof as f64).map_or(f64::INFINITY, |t| t.inverse_cdf(0.975))
}

/// The `p` quantile of χ² with `k` (real, positive) degrees of freedom.
fn chi2_quantile(k: f64, p: f64) -> f64 {
    ChiSquared::new(k).map_or(f64::NAN, |c| c.inverse_cdf(p))
}

/// Lower-triangular L with L Lᵀ ≈ S (symmetric PSD), via the eigen decomposition so that a
/// numerically singular S (e.g. the one-step noise of a smooth filter) is handled.
fn sqrt_psd(s: &DMatrix<f64>) -> DMatrix<f64> {
    let sym = (s + s.transpose()) * 0.5;
    let eig = sym.symmetric_eigen();
    let mut l = eig.eigenvectors.clone();
    for (j, lam) in eig.eigenvalues.iter().enumerate() {
        let r = lam.max(0.0).sqrt();
        for i in 0..l.nrows() {
            l[(i, j)] *= r;
        }
    }
    l
}

/// One realization of the rail inputs at step `dt` for `duration` seconds: the stacked
/// shaping filter discretized exactly (Φ = e^{A_F dt}, Q_d = P∞ − Φ P∞ Φᵀ), started in its
/// stationary distribution.
fn rail_realization(
    track: &crate::track_psd::TrackPsd,
    dt: f64,
    duration: f64,
    rng: &mut Rng,
) -> Result<TimeSamples, StudyError> {
    let f = track.stacked_filter();
    let q = &f.b_f * &f.noise_intensity * f.b_f.transpose();
    let p_inf = solve_continuous_lyapunov(&f.a_f, &q)
        .map_err(|e| StudyError::Numerical(format!("filter covariance: {e:?}")))?;
    let phi = (&f.a_f * dt).exp();
    let q_d = &p_inf - &phi * &p_inf * phi.transpose();
    let l_d = sqrt_psd(&q_d);
    let l_0 = sqrt_psd(&p_inf);
    let n = (duration / dt).ceil() as usize + 2;
    let draw = |rng: &mut Rng, l: &DMatrix<f64>| {
        let z = nalgebra::DVector::from_fn(9, |_, _| rng.normal());
        l * z
    };
    let mut psi = draw(rng, &l_0);
    let mut out = TimeSamples {
        dt,
        z_r: Vec::with_capacity(n),
        z_l: Vec::with_capacity(n),
        y_r: Vec::with_capacity(n),
        y_l: Vec::with_capacity(n),
    };
    for _ in 0..n {
        let u = &f.c_f * &psi;
        // u = [Z_cr, Z_v, Z_A]: Z_R = Z_v + Z_cr, Z_L = Z_v − Z_cr, Y_R = Y_L = Z_A (eq. 3.13).
        out.z_r.push(u[1] + u[0]);
        out.z_l.push(u[1] - u[0]);
        out.y_r.push(u[2]);
        out.y_l.push(u[2]);
        psi = &phi * &psi + draw(rng, &l_d);
    }
    Ok(out)
}

/// Integration statistics of one realization.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct RealizationNumerics {
    pub steps: u64,
    pub rejected: u64,
    pub rhs_evaluations: u64,
    pub events_located: u64,
    /// Spectral radius of the stuck-friction linearization [1/s] ([`friction_band_rate`]).
    pub friction_band_rate_1_s: f64,
    /// Whether the step resolves the friction band (exact law: there is none; RK4 with the
    /// regularized law: h·ρ ≤ 2.6; Dopri5: always, its error control keeps the step stable).
    pub band_resolved: bool,
    /// Stick–slip transitions of the exact law.
    pub friction_switches: u32,
    /// Relative difference of the RMS and max |θ_c| to the check run (`solver.verify`:
    /// RK4 at twice the step, Dopri5 at ten times the tolerances); null if not checked.
    pub error_estimate: Option<f64>,
    /// Checked and within `solver.convergence_tol`.
    pub converged: bool,
}

/// One realization's response: what the statistics of the study are assembled from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Realization {
    /// θ_c after the discarded transient, every output step (0.02 s) [rad].
    pub theta_c_rad: Vec<f64>,
    /// Max |θ_c| after the discarded transient, over every integration step [rad].
    pub max_abs_rock_angle_rad: f64,
    /// Whether a wheel lifted (sampled every output step) after the discarded transient.
    pub wheel_lift: bool,
    pub numerics: RealizationNumerics,
}

/// Realization number `index` of `spec`: its own seed (the `index + 1`-th draw from the
/// study seed), its own rail inputs (sampled every 0.5 ms whatever the solver), one run of
/// the nonlinear SCM.
pub(crate) fn realization(
    spec: &MonteCarloSpec,
    index: usize,
    cancel: &AtomicBool,
) -> Result<Realization, StudyError> {
    let mut r = realization_with(spec, &spec.solver, index, cancel)?;
    if spec.solver.verify {
        let mut coarse = spec.solver.clone();
        match coarse.method {
            Method::Rk4 => {
                let (_, h) = scheme(&spec.solver, r.numerics.friction_band_rate_1_s);
                coarse.step_s = h.map(|h| 2.0 * h);
            }
            Method::Dopri5 => {
                coarse.rtol = (coarse.rtol * 10.0).min(1e-2);
                coarse.atol = (coarse.atol * 10.0).min(1e-2);
            }
        }
        // A check run that fails numerically is a verdict on this realization.
        let est = match realization_with(spec, &coarse, index, cancel) {
            Ok(c) => {
                let rel = |a: f64, b: f64| (a - b).abs() / a.abs().max(b.abs()).max(1e-9);
                rel(rms_of(&r.theta_c_rad), rms_of(&c.theta_c_rad))
                    .max(rel(r.max_abs_rock_angle_rad, c.max_abs_rock_angle_rad))
            }
            Err(StudyError::Numerical(_)) => f64::INFINITY,
            Err(e) => return Err(e),
        };
        r.numerics.error_estimate = est.is_finite().then_some(est);
        r.numerics.converged = est <= spec.solver.convergence_tol;
    }
    Ok(r)
}

/// RMS of a sample about its mean.
fn rms_of(x: &[f64]) -> f64 {
    let n = x.len().max(1) as f64;
    let m = x.iter().sum::<f64>() / n;
    (x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / n).sqrt()
}

/// One realization integrated with `solver`.
fn realization_with(
    spec: &MonteCarloSpec,
    solver: &SolverSpec,
    index: usize,
    cancel: &AtomicBool,
) -> Result<Realization, StudyError> {
    let track = spec.track_psd.at_speed(spec.speed_mph);
    let mut seeder = Rng::new(spec.seed);
    for _ in 0..=index {
        seeder.next_u64();
    }
    let mut rng = Rng::new(seeder.next_u64());
    let samples = rail_realization(&track, DT_INPUT, spec.duration_s, &mut rng)?;
    let input = RailInput::from_time_samples(samples, track.cross_level.omega_c);
    let mut model = Scm::with_law(spec.vehicle.clone(), input, friction_law(solver));
    let y0 = model.initial_state();
    let mut theta = Vec::new();
    // θ_c at the output instants discard_s + k·0.02 s, interpolated linearly between the
    // steps around each (exact for an RK4 step dividing 0.02 s).
    let mut next_out = spec.discard_s;
    let mut prev = (0.0f64, y0.get(2).copied().unwrap_or(0.0));
    let (mut max_abs, mut lifted) = (0.0f64, false);
    let numerics = integrate_scm(spec, solver, &mut model, y0, cancel, |t, y, m: &Scm| {
        let eps = 1e-9 * DT_OUT;
        while t >= next_out - eps {
            let (t0, th0) = prev;
            let w = if t > t0 {
                ((next_out - t0) / (t - t0)).clamp(0.0, 1.0)
            } else {
                1.0
            };
            theta.push(th0 + w * (y[2] - th0));
            let e = m.elements(t, y);
            lifted |= e.r_r <= 0.0 || e.r_l <= 0.0;
            next_out = spec.discard_s + theta.len() as f64 * DT_OUT;
        }
        if t >= spec.discard_s {
            max_abs = max_abs.max(y[2].abs());
        }
        prev = (t, y[2]);
    })?;
    Ok(Realization {
        theta_c_rad: theta,
        max_abs_rock_angle_rad: max_abs,
        wheel_lift: lifted,
        numerics,
    })
}

/// Driver of a Monte Carlo study: the linearization, one batch of realization tasks, and
/// the statistics over them.
pub(crate) fn drive(spec: &MonteCarloSpec, b: &Batches) -> Result<MonteCarloResult, StudyError> {
    let track = spec.track_psd.at_speed(spec.speed_mph);
    let lin_opts = LinearizeOptions {
        friction_width_in_s: spec.solver.friction_width_in_s,
        ..spec.linearization.clone()
    };
    let sol = linearize::solve(&spec.vehicle, &track, &lin_opts)
        .map_err(|e| StudyError::Numerical(format!("linearization: {e}")))?;
    let tasks = (0..spec.realizations)
        .map(|index| Task::Realization { index })
        .collect();
    let realizations: Vec<Realization> = b
        .run(tasks)?
        .into_iter()
        .map(|o| match o {
            TaskOutput::Realization(r) => Ok(r),
            _ => Err(fanout::unexpected("realization")),
        })
        .collect::<Result<_, _>>()?;
    // RMS per realization (about its own mean: the linearization's θ_c fluctuation).
    let vars: Vec<f64> = realizations
        .iter()
        .map(|r| {
            let n = r.theta_c_rad.len().max(1) as f64;
            let m = r.theta_c_rad.iter().sum::<f64>() / n;
            r.theta_c_rad.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n
        })
        .collect();
    let n = vars.len() as f64;
    let mean_var = vars.iter().sum::<f64>() / n;
    let sd_var = (vars.iter().map(|v| (v - mean_var).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    let half = t975(vars.len() - 1) * sd_var / n.sqrt();
    let rms = mean_var.sqrt();
    let ci = [(mean_var - half).max(0.0).sqrt(), (mean_var + half).sqrt()];
    let lin_rms = sol.variance(2).sqrt();
    // Welch PSD (Hann, 50 % overlap), one-sided per rad/s, up to max ω.
    let seg = (spec.segment_s / DT_OUT).round() as usize;
    let df = 1.0 / (seg as f64 * DT_OUT);
    let kmax = ((spec.max_omega_rad_s / (2.0 * std::f64::consts::PI)) / df).floor() as usize;
    let (mc, segments) = welch(
        realizations.iter().map(|r| r.theta_c_rad.as_slice()),
        seg,
        DT_OUT,
        kmax,
    );
    let omegas: Vec<f64> = (1..=kmax)
        .map(|k| 2.0 * std::f64::consts::PI * k as f64 * df)
        .collect();
    // χ² interval with ≈ 2·K·(1.9/2) degrees of freedom for 50 % overlapped Hann segments.
    let dof = (1.9 * segments as f64).max(2.0);
    let (lo_f, hi_f) = (
        dof / chi2_quantile(dof, 0.975),
        dof / chi2_quantile(dof, 0.025),
    );
    let lin_psd = sol
        .psd(&[2], &omegas)
        .map_err(|e| StudyError::Numerical(e.to_string()))?;
    let scale = PsdConvention::OneSidedPerRadS.scale_from_seed();
    let nums: Vec<&RealizationNumerics> = realizations.iter().map(|r| &r.numerics).collect();
    let rate = nums
        .iter()
        .map(|x| x.friction_band_rate_1_s)
        .fold(0.0f64, f64::max);
    let (_, step) = scheme(&spec.solver, rate);
    let numerics = MonteCarloNumerics {
        friction: spec.solver.friction,
        converged: nums.iter().all(|x| x.converged),
        realizations_converged: nums.iter().filter(|x| x.converged).count(),
        max_error_estimate: nums
            .iter()
            .filter_map(|x| x.error_estimate)
            .fold(None, |m: Option<f64>, e| Some(m.map_or(e, |m| m.max(e)))),
        method: spec.solver.method,
        step_s: step,
        default_step: spec.solver.method == Method::Rk4 && spec.solver.step_s.is_none(),
        friction_width_in_s: spec.solver.friction_width_in_s,
        friction_band_rate_1_s: rate,
        band_stable_step_s: (rate > 0.0).then(|| RK4_STABLE_RADIUS / rate),
        band_resolved: nums.iter().all(|x| x.band_resolved),
        realizations_band_resolved: nums.iter().filter(|x| x.band_resolved).count(),
        steps_total: nums.iter().map(|x| x.steps).sum(),
        steps_min: nums.iter().map(|x| x.steps).min().unwrap_or(0),
        steps_max: nums.iter().map(|x| x.steps).max().unwrap_or(0),
        rejected_total: nums.iter().map(|x| x.rejected).sum(),
        rhs_evaluations_total: nums.iter().map(|x| x.rhs_evaluations).sum(),
        events_located_total: nums.iter().map(|x| x.events_located).sum(),
        input_step_s: DT_INPUT,
    };
    Ok(MonteCarloResult {
        speed_mph: spec.speed_mph,
        realizations: spec.realizations,
        rms_rock_angle_rad: RmsComparison {
            monte_carlo: Estimate {
                value: rms,
                ci95: ci,
            },
            linearization: lin_rms,
            ratio: Estimate {
                value: rms / lin_rms,
                ci95: [ci[0] / lin_rms, ci[1] / lin_rms],
            },
        },
        psd: PsdComparison {
            convention: PsdConvention::OneSidedPerRadS,
            ci95_lo: mc.iter().map(|v| v * lo_f).collect(),
            ci95_hi: mc.iter().map(|v| v * hi_f).collect(),
            monte_carlo: mc,
            linearization: (0..omegas.len()).map(|i| lin_psd[(i, 0)] * scale).collect(),
            omega_rad_s: omegas,
            segments,
        },
        per_realization_rms_rad: vars.iter().map(|v| v.sqrt()).collect(),
        linearization_converged: sol.converged,
        max_abs_rock_angle_rad: realizations
            .iter()
            .map(|r| r.max_abs_rock_angle_rad)
            .fold(0.0, f64::max),
        wheel_lift_fraction: realizations.iter().filter(|r| r.wheel_lift).count() as f64 / n,
        numerics,
    })
}

impl Study for MonteCarloSpec {
    const KIND: &'static str = "monte_carlo";
    const PRESET: VehiclePreset = VehiclePreset::AppendixViii;
    type Output = MonteCarloResult;

    fn validate(&self, v: &mut Validator) {
        MonteCarloSpec::validate(self, v)
    }

    fn total_simulations(&self) -> u64 {
        MonteCarloSpec::total_simulations(self)
    }

    fn size_field(&self) -> &'static str {
        "realizations"
    }

    fn vehicle(&self) -> &VehicleParams {
        &self.vehicle
    }

    fn fans_out(&self) -> bool {
        true
    }

    fn drive(&self, b: &Batches) -> Result<MonteCarloResult, StudyError> {
        drive(self, b)
    }

    fn task(&self, task: &Task, ctx: &RunContext) -> Option<Result<TaskOutput, StudyError>> {
        let Task::Realization { index } = task else {
            return None;
        };
        Some(if *index < self.realizations {
            ctx.check()
                .and_then(|()| realization(self, *index, ctx.cancel))
                .and_then(fanout::realization_output)
        } else {
            Err(fanout::foreign(format!(
                "realization {index} is out of range: the study has {}",
                self.realizations
            )))
        })
    }

    /// Statistics and two PSDs, no table of rows.
    fn has_table(&self) -> bool {
        false
    }

    fn plots(&self) -> Vec<&'static str> {
        vec!["psd_comparison"]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Tabulated quantiles (Abramowitz & Stegun 26.7 and 26.4) to the digits they give.
    #[test]
    fn the_t_and_chi_squared_quantiles_are_the_tabulated_ones() {
        for (dof, t) in [
            (1, 12.7062),
            (2, 4.3027),
            (10, 2.2281),
            (30, 2.0423),
            (120, 1.9799),
        ] {
            assert!((t975(dof) - t).abs() < 1e-4, "t({dof}) = {}", t975(dof));
        }
        assert_eq!(t975(0), f64::INFINITY);
        for (k, lo, hi) in [
            (10.0, 3.24697, 20.4832),
            (19.0, 8.90652, 32.8523),
            (100.0, 74.2219, 129.561),
        ] {
            assert!(
                (chi2_quantile(k, 0.025) / lo - 1.0).abs() < 1e-5,
                "χ²({k}) 2.5 %"
            );
            assert!(
                (chi2_quantile(k, 0.975) / hi - 1.0).abs() < 1e-5,
                "χ²({k}) 97.5 %"
            );
        }
        // A real number of degrees of freedom (1.9 per Welch segment) lies between.
        let q = chi2_quantile(19.5, 0.975);
        assert!(q > 32.8523 && q < chi2_quantile(20.0, 0.975));
    }
}
