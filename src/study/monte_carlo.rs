//! Monte Carlo check of the statistical linearization (beyond the seed, whose analog
//! computer was too small for it, §5.1): N seeded realizations of the shaping-filter output
//! drive the nonlinear SCM in the time domain; the RMS and Welch PSD of θ_c, with confidence
//! intervals, are set beside the linearization at the same speed.

use std::sync::atomic::AtomicBool;

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use crate::error::{StudyError, Validator};
use crate::integrate::{integrate, Scheme};
use crate::linearize::{self, LinearizeOptions};
use crate::lyapunov::{solve_continuous_lyapunov, PsdConvention};
use crate::model::VehicleModel;
use crate::params::VehicleParams;
use crate::rng::Rng;
use crate::scm::Scm;
use crate::spec::{ModelKind, StudySpec};
use crate::study::fanout::{self, Batches, Task, TaskOutput};
use crate::study::stochastic::{default_speed, scm, TrackPsdSpec};
use crate::study::RunContext;
use crate::track::{RailInput, TimeSamples};

/// `kind: "monte_carlo"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MonteCarloSpec {
    #[serde(default = "scm")]
    pub model: ModelKind,
    #[serde(default = "default_speed")]
    pub speed_mph: f64,
    #[serde(default)]
    pub vehicle: VehicleParams,
    #[serde(default)]
    pub track_psd: TrackPsdSpec,
    #[serde(default = "default_n")]
    pub realizations: usize,
    /// Simulated time per realization [s].
    #[serde(default = "default_duration")]
    pub duration_s: f64,
    /// Initial transient discarded from the statistics [s].
    #[serde(default = "default_discard")]
    pub discard_s: f64,
    #[serde(default)]
    pub seed: u64,
    /// RK4 step [s].
    #[serde(default = "default_step")]
    pub step_s: f64,
    /// Friction regularization width [in/s], shared with the linearization.
    #[serde(default = "default_width")]
    pub friction_width_in_s: f64,
    /// Welch segment length [s] (Hann window, 50 % overlap).
    #[serde(default = "default_segment")]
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
fn default_step() -> f64 {
    0.001
}
fn default_width() -> f64 {
    0.05
}
fn default_segment() -> f64 {
    20.0
}
fn default_wmax() -> f64 {
    25.0
}

/// Output sampling step of θ_c [s].
const DT_OUT: f64 = 0.02;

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
        v.range("step_s", self.step_s, 1e-5, 0.005);
        v.range("friction_width_in_s", self.friction_width_in_s, 1e-4, 10.0);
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
        let work = self.realizations as f64 * self.duration_s / self.step_s;
        if work > 5e9 {
            v.error(
                "realizations",
                format!("realizations × duration_s / step_s = {work:.0} steps; at most 5e9"),
            );
        }
    }

    pub fn total_simulations(&self) -> u64 {
        self.realizations as u64
    }
}

/// A value with its 95 % confidence interval.
#[derive(Debug, Clone, Serialize)]
pub struct Estimate {
    pub value: f64,
    pub ci95: [f64; 2],
}

/// RMS of θ_c.
#[derive(Debug, Clone, Serialize)]
pub struct RmsComparison {
    pub monte_carlo: Estimate,
    pub linearization: f64,
    /// Monte Carlo RMS / linearization RMS.
    pub ratio: Estimate,
}

/// Welch PSD of θ_c beside the linearization's, one-sided per rad/s.
#[derive(Debug, Clone, Serialize)]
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

/// Result of `kind: "monte_carlo"`.
#[derive(Debug, Clone, Serialize)]
pub struct MonteCarloResult {
    pub speed_mph: f64,
    pub realizations: usize,
    pub rms_rock_angle_rad: RmsComparison,
    pub psd: PsdComparison,
    pub per_realization_rms_rad: Vec<f64>,
    pub linearization_converged: bool,
    pub max_abs_rock_angle_rad: f64,
    pub wheel_lift_fraction: f64,
}

/// Two-sided 97.5 % Student t quantile for `dof` degrees of freedom.
fn t975(dof: usize) -> f64 {
    const T: [f64; 30] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160,
        2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056,
        2.052, 2.048, 2.045, 2.042,
    ];
    if dof == 0 {
        f64::INFINITY
    } else if dof <= 30 {
        T[dof - 1]
    } else {
        1.96 + 2.4 / dof as f64
    }
}

/// χ² quantile by the Wilson–Hilferty approximation (z = standard normal quantile).
fn chi2_quantile(k: f64, z: f64) -> f64 {
    let a = 2.0 / (9.0 * k);
    k * (1.0 - a + z * a.sqrt()).powi(3)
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

/// One realization's response: what the statistics of the study are assembled from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Realization {
    /// θ_c after the discarded transient, every output step (0.02 s) [rad].
    pub theta_c_rad: Vec<f64>,
    /// Max |θ_c| after the discarded transient, over every integration step [rad].
    pub max_abs_rock_angle_rad: f64,
    /// Whether a wheel lifted (sampled every output step) after the discarded transient.
    pub wheel_lift: bool,
}

/// Realization number `index` of `spec`: its own seed (the `index + 1`-th draw from the
/// study seed), its own rail inputs, one RK4 run of the nonlinear SCM.
pub(crate) fn realization(
    spec: &MonteCarloSpec,
    index: usize,
    cancel: &AtomicBool,
) -> Result<Realization, StudyError> {
    let track = spec.track_psd.at_speed(spec.speed_mph);
    let every = ((DT_OUT / spec.step_s).round() as u64).max(1);
    let mut seeder = Rng::new(spec.seed);
    for _ in 0..=index {
        seeder.next_u64();
    }
    let mut rng = Rng::new(seeder.next_u64());
    // Inputs at half the RK4 step so every stage reads a sample.
    let samples = rail_realization(&track, 0.5 * spec.step_s, spec.duration_s, &mut rng)?;
    let input = RailInput::from_time_samples(samples, track.cross_level.omega_c);
    let mut model = Scm::new(spec.vehicle.clone(), input, spec.friction_width_in_s);
    let y0 = model.initial_state();
    let mut theta = Vec::new();
    let mut step = 0u64;
    let (mut max_abs, mut lifted) = (0.0f64, false);
    integrate(
        &mut model,
        y0,
        0.0,
        spec.duration_s,
        Scheme::Rk4 { h: spec.step_s },
        cancel,
        |t, y, m: &Scm| {
            if t >= spec.discard_s {
                if step % every == 0 {
                    theta.push(y[2]);
                }
                max_abs = max_abs.max(y[2].abs());
                if step % every == 0 {
                    let e = m.elements(t, y);
                    lifted |= e.r_r <= 0.0 || e.r_l <= 0.0;
                }
            }
            step += 1;
        },
    )?;
    Ok(Realization {
        theta_c_rad: theta,
        max_abs_rock_angle_rad: max_abs,
        wheel_lift: lifted,
    })
}

/// Run a Monte Carlo study in process.
pub fn run(spec: &MonteCarloSpec, ctx: &RunContext) -> Result<MonteCarloResult, StudyError> {
    fanout::locally(StudySpec::MonteCarlo(spec.clone()), ctx, |b| drive(spec, b))
}

/// Driver of a Monte Carlo study: the linearization, one batch of realization tasks, and
/// the statistics over them.
pub(crate) fn drive(spec: &MonteCarloSpec, b: &Batches) -> Result<MonteCarloResult, StudyError> {
    let track = spec.track_psd.at_speed(spec.speed_mph);
    let lin_opts = LinearizeOptions {
        friction_width_in_s: spec.friction_width_in_s,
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
    // Welch PSD (Hann, 50 % overlap), one-sided per rad/s, by direct DFT up to max ω.
    let seg = (spec.segment_s / DT_OUT).round() as usize;
    let hop = (seg / 2).max(1);
    let window: Vec<f64> = (0..seg)
        .map(|k| 0.5 - 0.5 * (2.0 * std::f64::consts::PI * k as f64 / seg as f64).cos())
        .collect();
    let u: f64 = window.iter().map(|w| w * w).sum();
    let df = 1.0 / (seg as f64 * DT_OUT);
    let kmax = ((spec.max_omega_rad_s / (2.0 * std::f64::consts::PI)) / df).floor() as usize;
    let mut acc = vec![0.0; kmax + 1];
    let mut segments = 0usize;
    for r in &realizations {
        let mut start = 0;
        while start + seg <= r.theta_c_rad.len() {
            let x = &r.theta_c_rad[start..start + seg];
            let m = x.iter().sum::<f64>() / seg as f64;
            for (k, a) in acc.iter_mut().enumerate().skip(1) {
                let (mut re, mut im) = (0.0, 0.0);
                let dphi = -2.0 * std::f64::consts::PI * k as f64 / seg as f64;
                for (j, xv) in x.iter().enumerate() {
                    let (s, c) = (dphi * j as f64).sin_cos();
                    let v = (xv - m) * window[j];
                    re += v * c;
                    im += v * s;
                }
                // One-sided per Hz: 2 dt |X|² / Σw²; per rad/s: divide by 2π.
                *a += 2.0 * DT_OUT * (re * re + im * im) / u / (2.0 * std::f64::consts::PI);
            }
            segments += 1;
            start += hop;
        }
    }
    let omegas: Vec<f64> = (1..=kmax)
        .map(|k| 2.0 * std::f64::consts::PI * k as f64 * df)
        .collect();
    let mc: Vec<f64> = acc[1..]
        .iter()
        .map(|a| a / segments.max(1) as f64)
        .collect();
    // χ² interval with ≈ 2·K·(1.9/2) degrees of freedom for 50 % overlapped Hann segments.
    let dof = (1.9 * segments as f64).max(2.0);
    let (lo_f, hi_f) = (
        dof / chi2_quantile(dof, 1.96),
        dof / chi2_quantile(dof, -1.96),
    );
    let lin_psd = sol
        .psd(&[2], &omegas)
        .map_err(|e| StudyError::Numerical(e.to_string()))?;
    let scale = PsdConvention::OneSidedPerRadS.scale_from_seed();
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
    })
}
