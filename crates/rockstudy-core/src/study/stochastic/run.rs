//! Running a `stochastic` study: the linearized response at each speed — RMS, PSD and
//! probabilities.

use rayon::prelude::*;
use serde::Serialize;

use crate::error::StudyError;
use crate::linearize::{self, phi_cdf, ElementStats, LinearizeOptions, Solution};
use crate::lyapunov::PsdConvention;
use crate::params::VehicleParams;
use crate::spec::ModelKind;
use crate::study::{Counter, RunContext};

use super::peak::{rocking_peak, InEveryConvention, PsdPeak};
use super::spec::{FrequencyGrid, StochasticSpec, TrackPsdSpec};

/// Response PSD in the stated convention: integrating `rock_angle` (and `lateral`) over the
/// abscissa of the convention (ω in rad/s, or f = ω/2π in Hz) gives the variance.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct Psd {
    pub convention: PsdConvention,
    pub omega_rad_s: Vec<f64>,
    pub frequency_hz: Vec<f64>,
    /// S_θc [rad² per unit of the abscissa].
    pub rock_angle: Vec<f64>,
    /// S_Yc [in² per unit of the abscissa].
    pub lateral: Vec<f64>,
}

/// Probabilities from the Gaussian response.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct Probabilities {
    /// Either side bearing in contact.
    pub side_bearing_contact: f64,
    /// Either wheel lifted.
    pub wheel_lift: f64,
    /// Either centre plate edge open.
    pub centre_plate_separation: f64,
    /// Bolster on the gib stop.
    pub gib_contact: f64,
}

/// Stationary response at one speed.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct StochasticPoint {
    pub speed_mph: f64,
    pub converged: bool,
    /// Why the linearization did not converge.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// Evaluations of the fixed-point map, over every start tried.
    pub iterations: usize,
    /// Starts of the linearization abandoned before the one that converged (> 0 where two
    /// solutions coexist and the default start lies near the end of one: docs/MODEL.md §11).
    pub restarts: usize,
    pub rms_rock_angle_rad: f64,
    pub rms_rock_angle_deg: f64,
    pub rms_lateral_in: f64,
    pub rms_vertical_in: f64,
    /// Mean response minus static equilibrium (App. VII): Z_c [in], Y_c [in], θ_c [rad].
    pub mean_offset_z_c_in: f64,
    pub mean_offset_y_c_in: f64,
    pub mean_offset_theta_c_rad: f64,
    pub probability: Probabilities,
    pub peak: PsdPeak,
    pub lyapunov_residual: f64,
}

/// Result of `kind: "stochastic"`.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct StochasticResult {
    pub model: ModelKind,
    /// One speed: the point (its `speed_mph` first) with its PSD and element statistics.
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    pub single: Option<StochasticPoint>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub psd: Option<Psd>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub elements: Option<Vec<ElementStats>>,
    /// Speed range: RMS vs speed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub points: Option<Vec<StochasticPoint>>,
}

impl StochasticResult {
    /// The speed of a one-speed result.
    pub fn speed(&self) -> Option<f64> {
        self.single.as_ref().map(|p| p.speed_mph)
    }
}

pub(super) fn solve_at(
    vehicle: &VehicleParams,
    track: &TrackPsdSpec,
    speed: f64,
    lin: &LinearizeOptions,
) -> Result<Solution, StudyError> {
    linearize::solve(vehicle, &track.at_speed(speed), lin)
        .map_err(|e| e.into_study(&format!("at {speed} mph")))
}

pub(super) fn psd_of(
    sol: &Solution,
    grid: &FrequencyGrid,
    convention: PsdConvention,
) -> Result<Psd, StudyError> {
    let omegas = grid.omegas();
    let s = sol.psd(&[2, 1], &omegas).map_err(|e| e.into_study(""))?;
    // Seed convention → the requested one. For per-Hz, S is evaluated at ω = 2πf: same grid.
    let scale = convention.scale_from_seed();
    Ok(Psd {
        convention,
        frequency_hz: omegas
            .iter()
            .map(|w| w / (2.0 * std::f64::consts::PI))
            .collect(),
        rock_angle: (0..omegas.len()).map(|i| s[(i, 0)] * scale).collect(),
        lateral: (0..omegas.len()).map(|i| s[(i, 1)] * scale).collect(),
        omega_rad_s: omegas,
    })
}

pub(super) fn point(
    speed: f64,
    sol: &Solution,
    psd: &Psd,
    range: [f64; 2],
) -> Result<StochasticPoint, StudyError> {
    let prob = |pred: &dyn Fn(&ElementStats) -> bool, active: bool| {
        // Union bound over the matching elements, capped at 1 (they are mirror images).
        sol.elements
            .iter()
            .filter(|e| pred(e))
            .map(|e| if active { e.p_active } else { 1.0 - e.p_active })
            .fold(0.0f64, |a, b| a.max(b))
            .min(1.0)
    };
    let [lo, hi] = range;
    // The largest output-grid sample inside the range (NaN if none falls in it).
    let (grid_w, grid_peak) = psd
        .omega_rad_s
        .iter()
        .zip(&psd.rock_angle)
        .filter(|(w, _)| (lo..=hi).contains(*w))
        .fold((f64::NAN, f64::NAN), |(bw, bv), (w, v)| {
            if bv.is_nan() || *v > bv {
                (*w, *v)
            } else {
                (bw, bv)
            }
        });
    // The exact peak; the grid's best sample joins the candidates only as a safeguard (the
    // peak is then never below a grid value in the range).
    let extra: Vec<f64> = [grid_w].into_iter().filter(|w| w.is_finite()).collect();
    let (w, seed_peak) = rocking_peak(sol, lo, hi, &extra)?;
    let var_theta = sol.variance(2);
    let values = InEveryConvention::of_seed(seed_peak);
    Ok(StochasticPoint {
        speed_mph: speed,
        converged: sol.converged,
        reason: sol.reason.clone(),
        iterations: sol.iterations,
        restarts: sol.restarts,
        rms_rock_angle_rad: var_theta.sqrt(),
        rms_rock_angle_deg: var_theta.sqrt().to_degrees(),
        rms_lateral_in: sol.variance(1).sqrt(),
        rms_vertical_in: sol.variance(0).sqrt(),
        mean_offset_z_c_in: sol.mean_x[0] - sol.static_x[0],
        mean_offset_y_c_in: sol.mean_x[1] - sol.static_x[1],
        mean_offset_theta_c_rad: sol.mean_x[2] - sol.static_x[2],
        probability: Probabilities {
            side_bearing_contact: prob(&|e| e.name.starts_with("side_bearing"), true),
            wheel_lift: prob(&|e| e.name.starts_with("wheel_"), false),
            centre_plate_separation: prob(
                &|e| e.name.starts_with("centre_plate_") && e.law == "compression",
                false,
            ),
            gib_contact: prob(&|e| e.name == "gib_stop", true),
        },
        peak: PsdPeak {
            omega_rad_s: w,
            frequency_hz: w / (2.0 * std::f64::consts::PI),
            rock_angle: seed_peak * psd.convention.scale_from_seed(),
            rock_angle_one_sided_per_hz: values.one_sided_per_hz,
            rock_angle_in: values,
            at_range_end: w <= lo || w >= hi,
            grid_rock_angle: grid_peak.is_finite().then_some(grid_peak),
            grid_omega_rad_s: grid_w.is_finite().then_some(grid_w),
        },
        lyapunov_residual: sol.lyapunov_residual,
    })
}

/// Run a `stochastic` study.
pub fn run(spec: &StochasticSpec, ctx: &RunContext) -> Result<StochasticResult, StudyError> {
    let counter = Counter::new(ctx, spec.total_simulations());
    let result = if let Some(speed) = spec.speed_mph {
        let sol = solve_at(&spec.vehicle, &spec.track_psd, speed, &spec.linearization)?;
        let psd = psd_of(&sol, &spec.frequency, spec.convention)?;
        counter.tick(1);
        StochasticResult {
            model: spec.model,
            single: Some(point(speed, &sol, &psd, spec.peak_range_rad_s)?),
            psd: Some(psd),
            elements: Some(sol.elements.clone()),
            points: None,
        }
    } else {
        let speeds = spec.speeds_mph.map(|r| r.speeds()).unwrap_or_default();
        let points = speeds
            .par_iter()
            .map(|&v| {
                ctx.check()?;
                let sol = solve_at(&spec.vehicle, &spec.track_psd, v, &spec.linearization)?;
                let psd = psd_of(&sol, &spec.frequency, spec.convention)?;
                let pt = point(v, &sol, &psd, spec.peak_range_rad_s)?;
                counter.tick(1);
                Ok(pt)
            })
            .collect::<Result<Vec<_>, StudyError>>()?;
        StochasticResult {
            model: spec.model,
            single: None,
            psd: None,
            elements: None,
            points: Some(points),
        }
    };
    counter.finish();
    Ok(result)
}

/// Probability that a Gaussian with mean `mu` and deviation `sigma` exceeds `x`.
pub fn exceedance(mu: f64, sigma: f64, x: f64) -> f64 {
    1.0 - phi_cdf((x - mu) / sigma.max(1e-300))
}
