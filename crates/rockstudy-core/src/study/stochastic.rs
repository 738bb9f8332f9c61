//! Stochastic studies (ch. 7–8): the SCM under random + periodic track irregularities by
//! statistical linearization — RMS and response PSD at one speed or RMS vs speed
//! (`stochastic`), and minimax of the rocking PSD peak over design variables
//! (`stochastic_optimize`, §8.3).

use std::collections::BTreeMap;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{StudyError, Validator};
use crate::linearize::{self, phi_cdf, ElementStats, LinearizeOptions, Solution};
use crate::lyapunov::PsdConvention;
use crate::minimax::{self, OptMethod, OptOptions};
use crate::params::VehicleParams;
use crate::spec::ModelKind;
use crate::study::optimize::{validate_design, validate_search};
use crate::study::sweep::SpeedRange;
use crate::study::{Counter, RunContext};
use crate::track::TrackSpec;
use crate::track_psd::{
    PsdChannel, TrackPsd, A_PER_MPH, B_ALIGNMENT, B_CROSS_LEVEL, B_VERTICAL, OMEGA_C_PER_MPH,
    OMEGA_S_PER_MPH,
};

/// Track irregularity spectrum, eq. 3.7 with App. VIII's speed-dependent constants.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackPsdSpec {
    /// Periodicity factor h: 1 = random only (eq. 3.6), small = strong periodic peak.
    pub h: f64,
    /// A = a_per_mph · V [in²·rad/s].
    pub a_per_mph: f64,
    /// Ω_C = omega_c_per_mph · V [rad/s].
    pub omega_c_per_mph: f64,
    /// Ω_S = omega_s_per_mph · V [rad/s].
    pub omega_s_per_mph: f64,
}

impl Default for TrackPsdSpec {
    fn default() -> Self {
        Self {
            h: 0.05,
            a_per_mph: A_PER_MPH,
            omega_c_per_mph: OMEGA_C_PER_MPH,
            omega_s_per_mph: OMEGA_S_PER_MPH,
        }
    }
}

impl TrackPsdSpec {
    pub fn validate(&self, v: &mut Validator) {
        v.range("h", self.h, 1e-3, 10.0);
        v.range("a_per_mph", self.a_per_mph, 0.0, 1.0);
        v.range("omega_c_per_mph", self.omega_c_per_mph, 1e-3, 10.0);
        v.range("omega_s_per_mph", self.omega_s_per_mph, 1e-3, 10.0);
    }

    /// The three channels at `speed_mph`.
    pub fn at_speed(&self, speed_mph: f64) -> TrackPsd {
        let ch = |b| PsdChannel {
            a: self.a_per_mph * speed_mph,
            b,
            omega_c: self.omega_c_per_mph * speed_mph,
            omega_s: self.omega_s_per_mph * speed_mph,
            h: self.h,
        };
        TrackPsd {
            cross_level: ch(B_CROSS_LEVEL),
            vertical: ch(B_VERTICAL),
            alignment: ch(B_ALIGNMENT),
        }
    }
}

/// Spacing of a frequency grid.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Spacing {
    #[default]
    Linear,
    Log,
}

/// Frequency grid of the response PSD [rad/s].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FrequencyGrid {
    pub from_rad_s: f64,
    pub to_rad_s: f64,
    pub points: usize,
    pub spacing: Spacing,
}

impl Default for FrequencyGrid {
    fn default() -> Self {
        Self {
            from_rad_s: 0.05,
            to_rad_s: 25.0,
            points: 500,
            spacing: Spacing::Linear,
        }
    }
}

impl FrequencyGrid {
    fn validate(&self, v: &mut Validator) {
        v.range("from_rad_s", self.from_rad_s, 1e-4, 1e4);
        v.range("to_rad_s", self.to_rad_s, 1e-4, 1e4);
        if self.to_rad_s <= self.from_rad_s {
            v.error(
                "to_rad_s",
                format!("must be > from_rad_s ({})", self.from_rad_s),
            );
        }
        if !(2..=20_000).contains(&self.points) {
            v.error(
                "points",
                format!("must be between 2 and 20000, got {}", self.points),
            );
        }
    }

    pub fn omegas(&self) -> Vec<f64> {
        let n = self.points.max(2);
        (0..n)
            .map(|i| {
                let u = i as f64 / (n - 1) as f64;
                match self.spacing {
                    Spacing::Linear => self.from_rad_s + u * (self.to_rad_s - self.from_rad_s),
                    Spacing::Log => self.from_rad_s * (self.to_rad_s / self.from_rad_s).powf(u),
                }
            })
            .collect()
    }
}

/// Response PSD in the stated convention: integrating `rock_angle` (and `lateral`) over the
/// abscissa of the convention (ω in rad/s, or f = ω/2π in Hz) gives the variance.
#[derive(Debug, Clone, Serialize)]
pub struct Psd {
    pub convention: PsdConvention,
    pub omega_rad_s: Vec<f64>,
    pub frequency_hz: Vec<f64>,
    /// S_θc [rad² per unit of the abscissa].
    pub rock_angle: Vec<f64>,
    /// S_Yc [in² per unit of the abscissa].
    pub lateral: Vec<f64>,
}

/// A PSD value in every convention (`PsdConvention`; per Hz at f = ω/2π).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct InEveryConvention {
    /// Two-sided per rad/s, variance = (1/2π)∫S dω (the seed's eqs. 3.8–3.9).
    pub seed: f64,
    pub two_sided_per_rad_s: f64,
    pub one_sided_per_rad_s: f64,
    pub one_sided_per_hz: f64,
}

impl InEveryConvention {
    fn of_seed(s: f64) -> Self {
        Self {
            seed: s,
            two_sided_per_rad_s: s * PsdConvention::TwoSidedPerRadS.scale_from_seed(),
            one_sided_per_rad_s: s * PsdConvention::OneSidedPerRadS.scale_from_seed(),
            one_sided_per_hz: s * PsdConvention::OneSidedPerHz.scale_from_seed(),
        }
    }
}

/// Peak of the rocking PSD: the exact maximum of the analytic PSD over the frequency
/// range (see [`rocking_peak`]), with the largest output-grid sample beside it.
#[derive(Debug, Clone, Serialize)]
pub struct PsdPeak {
    pub omega_rad_s: f64,
    pub frequency_hz: f64,
    /// In the result's convention.
    pub rock_angle: f64,
    /// One-sided per Hz (the unit of the seed's Fig. 7.3, rad²/Hz).
    pub rock_angle_one_sided_per_hz: f64,
    /// The peak value in every convention.
    pub rock_angle_in: InEveryConvention,
    /// The maximum lies on an end of `peak_range_rad_s` (no resonance peak inside it).
    pub at_range_end: bool,
    /// The largest output-grid value inside `peak_range_rad_s` (result's convention) and
    /// where: the peak as a grid sample, before refinement (`null` if no grid point is in
    /// the range).
    pub grid_rock_angle: Option<f64>,
    pub grid_omega_rad_s: Option<f64>,
}

/// Points of the fixed log-spaced search grid of [`rocking_peak`].
const PEAK_SEARCH_POINTS: usize = 160;

/// Brent's minimization (golden section with parabolic steps) of −f on [a, b] from the
/// interior point x0 (f(x0) = fx0 ≥ f(a), f(b)); returns the maximizer and the maximum.
fn brent_max(
    f: &mut impl FnMut(f64) -> Result<f64, StudyError>,
    bracket: (f64, f64),
    x0: f64,
    fx0: f64,
) -> Result<(f64, f64), StudyError> {
    const CGOLD: f64 = 0.381_966_011_250_105;
    let (mut a, mut b) = bracket;
    let (mut x, mut w, mut v) = (x0, x0, x0);
    let (mut fx, mut fw, mut fv) = (-fx0, -fx0, -fx0);
    let (mut d, mut e) = (0.0f64, 0.0f64);
    for _ in 0..200 {
        let xm = 0.5 * (a + b);
        let tol1 = 1e-10 * x.abs() + 1e-300;
        let tol2 = 2.0 * tol1;
        if (x - xm).abs() <= tol2 - 0.5 * (b - a) {
            break;
        }
        let golden = |x: f64| if x >= xm { a - x } else { b - x };
        if e.abs() > tol1 {
            let r = (x - w) * (fx - fv);
            let mut q = (x - v) * (fx - fw);
            let mut p = (x - v) * q - (x - w) * r;
            q = 2.0 * (q - r);
            if q > 0.0 {
                p = -p;
            }
            q = q.abs();
            let e_old = e;
            e = d;
            if p.abs() >= (0.5 * q * e_old).abs() || p <= q * (a - x) || p >= q * (b - x) {
                e = golden(x);
                d = CGOLD * e;
            } else {
                d = p / q;
                let u = x + d;
                if u - a < tol2 || b - u < tol2 {
                    d = tol1.copysign(xm - x);
                }
            }
        } else {
            e = golden(x);
            d = CGOLD * e;
        }
        let u = if d.abs() >= tol1 {
            x + d
        } else {
            x + tol1.copysign(d)
        };
        let fu = -f(u)?;
        if fu <= fx {
            if u >= x {
                a = x;
            } else {
                b = x;
            }
            (v, fv, w, fw, x, fx) = (w, fw, x, fx, u, fu);
        } else {
            if u < x {
                a = u;
            } else {
                b = u;
            }
            if fu <= fw || w == x {
                (v, fv, w, fw) = (w, fw, u, fu);
            } else if fu <= fv || v == x || v == w {
                (v, fv) = (u, fu);
            }
        }
    }
    Ok((x, -fx))
}

/// The maximum of the rocking PSD S_θc(ω) = |H(jω)|² S_u (seed convention) over
/// [lo, hi] rad/s — the objective E of eq. 8.1 — independent of any output grid. S_θc is
/// evaluated on a fixed log-spaced grid merged with `extra` frequencies and the pole
/// frequencies |Im λ(A0)| in the range (so a resonance narrower than the grid is not
/// missed); each local maximum is refined by Brent's method between its neighbours, and the
/// largest refined value wins. Returns (ω [rad/s], S).
pub fn rocking_peak(
    sol: &Solution,
    lo: f64,
    hi: f64,
    extra: &[f64],
) -> Result<(f64, f64), StudyError> {
    let num = |e: crate::linearize::StochasticError| StudyError::Numerical(e.to_string());
    let rp = sol.response(&[2]).map_err(num)?;
    let mut f = |w: f64| -> Result<f64, StudyError> {
        rp.auto_psd(w)
            .map(|v| v[0])
            .map_err(|e| StudyError::Numerical(e.to_string()))
    };
    let n = PEAK_SEARCH_POINTS;
    let mut ws: Vec<f64> = (0..n)
        .map(|i| lo * (hi / lo).powf(i as f64 / (n - 1) as f64))
        .collect();
    ws.extend(
        rp.poles()
            .iter()
            .map(|l| l.im.abs())
            .chain(extra.iter().copied())
            .filter(|w| *w > lo && *w < hi),
    );
    ws.sort_by(f64::total_cmp);
    ws.dedup();
    let vals: Vec<f64> = ws.iter().map(|&w| f(w)).collect::<Result<_, _>>()?;
    let mut best = (ws[0], vals[0]);
    for i in 0..ws.len() {
        let left = if i > 0 {
            vals[i - 1]
        } else {
            f64::NEG_INFINITY
        };
        let right = vals.get(i + 1).copied().unwrap_or(f64::NEG_INFINITY);
        if !(vals[i] >= left && vals[i] >= right) {
            continue;
        }
        let cand = if i == 0 || i + 1 == ws.len() {
            (ws[i], vals[i])
        } else {
            brent_max(&mut f, (ws[i - 1], ws[i + 1]), ws[i], vals[i])?
        };
        if cand.1 > best.1 {
            best = cand;
        }
    }
    Ok(best)
}

/// Probabilities from the Gaussian response.
#[derive(Debug, Clone, Serialize)]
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
#[derive(Debug, Clone, Serialize)]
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
#[derive(Debug, Clone, Serialize)]
pub struct StochasticResult {
    pub model: ModelKind,
    /// One speed: the point with its PSD and element statistics.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub speed_mph: Option<f64>,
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

/// `kind: "stochastic"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StochasticSpec {
    #[serde(default = "scm")]
    pub model: ModelKind,
    #[serde(default)]
    pub speed_mph: Option<f64>,
    #[serde(default)]
    pub speeds_mph: Option<SpeedRange>,
    #[serde(default)]
    pub vehicle: VehicleParams,
    #[serde(default)]
    pub track_psd: TrackPsdSpec,
    #[serde(default)]
    pub frequency: FrequencyGrid,
    #[serde(default = "default_convention")]
    pub convention: PsdConvention,
    /// Frequency range [rad/s] of `peak`: where the exact maximum of S_θc is sought.
    #[serde(default = "default_peak_range")]
    pub peak_range_rad_s: [f64; 2],
    #[serde(default)]
    pub linearization: LinearizeOptions,
}

pub(crate) fn scm() -> ModelKind {
    ModelKind::Scm
}

fn default_convention() -> PsdConvention {
    PsdConvention::OneSidedPerRadS
}

/// 1–9 rad/s: the frequencies at which the App. VIII listing evaluates the response PSD
/// (subroutine ALIA, OS = 1 to 9 in steps of 0.2), around the 3.5–4 rad/s rocking mode.
/// Below it the car follows the cross level quasi-statically (S_θc → S_Zcr(0)/W_B²), which
/// is no rocking: with h = 1 that plateau would otherwise be the "peak".
fn default_peak_range() -> [f64; 2] {
    [1.0, 9.0]
}

fn validate_peak_range(v: &mut Validator, range: [f64; 2]) {
    let [lo, hi] = range;
    v.range("peak_range_rad_s", lo, 1e-4, 1e4);
    v.range("peak_range_rad_s", hi, 1e-4, 1e4);
    if lo.is_finite() && hi.is_finite() && lo >= hi {
        v.error(
            "peak_range_rad_s",
            format!("must be [lo, hi] with lo < hi, got [{lo}, {hi}]"),
        );
    }
}

fn validate_common(
    v: &mut Validator,
    model: ModelKind,
    vehicle: &VehicleParams,
    track_psd: &TrackPsdSpec,
    frequency: &FrequencyGrid,
    lin: &LinearizeOptions,
) {
    if model != ModelKind::Scm {
        v.error(
            "model",
            "stochastic studies use the single configuration model: must be \"scm\"",
        );
    }
    v.nested("vehicle", |v| vehicle.validate(v));
    v.nested("track_psd", |v| track_psd.validate(v));
    v.nested("frequency", |v| frequency.validate(v));
    v.nested("linearization", |v| lin.validate(v));
}

impl StochasticSpec {
    pub fn validate(&self, v: &mut Validator) {
        validate_common(
            v,
            self.model,
            &self.vehicle,
            &self.track_psd,
            &self.frequency,
            &self.linearization,
        );
        validate_peak_range(v, self.peak_range_rad_s);
        match (self.speed_mph, &self.speeds_mph) {
            (Some(s), None) => v.range("speed_mph", s, 0.5, 150.0),
            (None, Some(r)) => v.nested("speeds_mph", |v| r.validate(v)),
            (None, None) => v.error(
                "speed_mph",
                "give speed_mph (one speed) or speeds_mph (a range)",
            ),
            (Some(_), Some(_)) => v.error(
                "speeds_mph",
                "give either speed_mph or speeds_mph, not both",
            ),
        }
    }

    pub fn total_simulations(&self) -> u64 {
        match &self.speeds_mph {
            Some(r) if self.speed_mph.is_none() => r.len() as u64,
            _ => 1,
        }
    }
}

fn solve_at(
    vehicle: &VehicleParams,
    track: &TrackPsdSpec,
    speed: f64,
    lin: &LinearizeOptions,
) -> Result<Solution, StudyError> {
    linearize::solve(vehicle, &track.at_speed(speed), lin)
        .map_err(|e| StudyError::Numerical(format!("at {speed} mph: {e}")))
}

fn psd_of(
    sol: &Solution,
    grid: &FrequencyGrid,
    convention: PsdConvention,
) -> Result<Psd, StudyError> {
    let omegas = grid.omegas();
    let s = sol
        .psd(&[2, 1], &omegas)
        .map_err(|e| StudyError::Numerical(e.to_string()))?;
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

fn point(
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
            speed_mph: Some(speed),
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
            speed_mph: None,
            single: None,
            psd: None,
            elements: None,
            points: Some(points),
        }
    };
    counter.finish();
    Ok(result)
}

/// `kind: "stochastic_optimize"` — minimax of max_ω S_θc(ω) (eq. 8.1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StochasticOptimizeSpec {
    #[serde(default = "scm")]
    pub model: ModelKind,
    #[serde(default = "default_speed")]
    pub speed_mph: f64,
    #[serde(default)]
    pub vehicle: VehicleParams,
    #[serde(default)]
    pub track_psd: TrackPsdSpec,
    #[serde(default)]
    pub frequency: FrequencyGrid,
    #[serde(default = "default_convention")]
    pub convention: PsdConvention,
    /// Frequency range [rad/s] of the objective E = max S_θc (eq. 8.1), independent of the
    /// output grid `frequency`.
    #[serde(default = "default_peak_range")]
    pub peak_range_rad_s: [f64; 2],
    #[serde(default)]
    pub linearization: LinearizeOptions,
    /// Design variables [lo, hi]; default Z = [K, K_h, C_t, C_c] (§8.3).
    #[serde(default = "default_design")]
    pub design: BTreeMap<String, [f64; 2]>,
    #[serde(default = "default_method")]
    pub method: OptMethod,
    #[serde(default = "one")]
    pub starts: usize,
    #[serde(default)]
    pub seed: u64,
    #[serde(default = "default_evals")]
    pub max_evaluations: usize,
    #[serde(default = "default_step")]
    pub initial_step: f64,
    #[serde(default = "default_tol")]
    pub tolerance: f64,
}

/// 17 mph: the seed's stochastic study speed (Fig. 7.3).
pub(crate) fn default_speed() -> f64 {
    17.0
}
fn default_method() -> OptMethod {
    OptMethod::RotatingCoordinates
}
fn one() -> usize {
    1
}
fn default_evals() -> usize {
    200
}
fn default_step() -> f64 {
    0.1
}
fn default_tol() -> f64 {
    1e-3
}
fn default_design() -> BTreeMap<String, [f64; 2]> {
    [
        ("k", [20000.0, 60000.0]),
        ("k_h", [15000.0, 45000.0]),
        ("c_t", [0.0, 800.0]),
        ("c_c", [0.0, 800.0]),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect()
}

impl StochasticOptimizeSpec {
    pub fn validate(&self, v: &mut Validator) {
        validate_common(
            v,
            self.model,
            &self.vehicle,
            &self.track_psd,
            &self.frequency,
            &self.linearization,
        );
        validate_peak_range(v, self.peak_range_rad_s);
        v.range("speed_mph", self.speed_mph, 0.5, 150.0);
        if self.design.is_empty() || self.design.len() > 20 {
            v.error(
                "design",
                "give between 1 and 20 design variables with bounds",
            );
        }
        let vars: Vec<(String, [f64; 2])> =
            self.design.iter().map(|(k, b)| (k.clone(), *b)).collect();
        validate_design(v, "design", &vars, &self.vehicle, &TrackSpec::default());
        // §8.3: Z holds suspension elements only, and the stochastic input is `track_psd`,
        // not the deterministic track those names belong to (issue 14, defect 1).
        v.nested("design", |v| {
            for name in self.design.keys() {
                if matches!(name.as_str(), "cross_level_in" | "alignment_in") {
                    v.error(
                        name,
                        "a parameter of the deterministic track, which stochastic studies do \
                         not use (their input is track_psd); design variables must be vehicle \
                         parameters",
                    );
                }
            }
        });
        validate_search(
            v,
            self.starts,
            self.max_evaluations,
            100_000,
            self.initial_step,
            self.tolerance,
        );
    }

    pub fn total_simulations(&self) -> u64 {
        self.starts as u64 * self.max_evaluations as u64 + 2
    }
}

/// One evaluation of the stochastic optimization.
#[derive(Debug, Clone, Serialize)]
pub struct StochasticHistoryRow {
    pub evaluation: usize,
    pub start: usize,
    pub objective: f64,
    pub best_so_far: f64,
    #[serde(flatten)]
    pub params: BTreeMap<String, f64>,
}

/// Result of `kind: "stochastic_optimize"`.
#[derive(Debug, Clone, Serialize)]
pub struct StochasticOptimizeResult {
    pub method: OptMethod,
    pub speed_mph: f64,
    pub best: crate::study::optimize::Best,
    pub baseline_objective: f64,
    pub reduction_pct: f64,
    pub evaluations: usize,
    pub history: Vec<StochasticHistoryRow>,
    pub before: Psd,
    pub after: Psd,
    pub before_point: StochasticPoint,
    pub after_point: StochasticPoint,
}

/// The objective of one design of the stochastic optimization. A design whose equivalent
/// system has no stationary response, or whose linearization fails numerically or does
/// not converge, scores +∞ (extreme barrier); any other error (cancellation, an internal
/// one) ends the study.
fn score(
    solved: Result<Solution, StudyError>,
    objective: impl Fn(&Solution) -> Result<f64, StudyError>,
) -> Result<f64, StudyError> {
    match solved {
        Ok(sol) if sol.converged => objective(&sol),
        Ok(_) | Err(StudyError::Numerical(_)) => Ok(f64::INFINITY),
        Err(e) => Err(e),
    }
}

/// Run a `stochastic_optimize` study.
pub fn optimize(
    spec: &StochasticOptimizeSpec,
    ctx: &RunContext,
) -> Result<StochasticOptimizeResult, StudyError> {
    let vars: Vec<(String, [f64; 2])> = spec.design.iter().map(|(k, v)| (k.clone(), *v)).collect();
    let counter = Counter::new(ctx, spec.total_simulations());
    let with = |x: &[f64]| {
        let mut veh = spec.vehicle.clone();
        for ((name, _), v) in vars.iter().zip(x) {
            if let Some(slot) = veh.get_mut(name) {
                *slot = *v;
            }
        }
        veh
    };
    let solve =
        |veh: &VehicleParams| solve_at(veh, &spec.track_psd, spec.speed_mph, &spec.linearization);
    // E of eq. 8.1 in the result's convention: the exact peak over the frequency range,
    // which does not depend on the output grid's points.
    let objective = |sol: &Solution| -> Result<f64, StudyError> {
        let [lo, hi] = spec.peak_range_rad_s;
        let (_, s) = rocking_peak(sol, lo, hi, &[])?;
        Ok(s * spec.convention.scale_from_seed())
    };
    let sol0 = solve(&spec.vehicle)?;
    let psd0 = psd_of(&sol0, &spec.frequency, spec.convention)?;
    counter.tick(1);
    let baseline_objective = objective(&sol0)?;
    let x0: Vec<f64> = vars
        .iter()
        .map(|(n, [lo, hi])| spec.vehicle.get(n).unwrap_or(f64::NAN).clamp(*lo, *hi))
        .collect();
    let bounds: Vec<(f64, f64)> = vars.iter().map(|(_, [lo, hi])| (*lo, *hi)).collect();
    let opts = OptOptions {
        max_evaluations: spec.max_evaluations,
        initial_step: spec.initial_step,
        tolerance: spec.tolerance,
    };
    let result = minimax::minimize(
        spec.method,
        &bounds,
        &x0,
        spec.starts,
        spec.seed,
        &opts,
        |pts: &[Vec<f64>]| {
            pts.par_iter()
                .map(|x| {
                    ctx.check()?;
                    let v = score(solve(&with(x)), objective)?;
                    counter.tick(1);
                    Ok(v)
                })
                .collect::<Result<Vec<f64>, StudyError>>()
        },
    )?;
    let sol1 = solve(&with(&result.best_x))?;
    let psd1 = psd_of(&sol1, &spec.frequency, spec.convention)?;
    counter.tick(1);
    let names: Vec<&String> = vars.iter().map(|(n, _)| n).collect();
    let to_map = |x: &[f64]| -> BTreeMap<String, f64> {
        names
            .iter()
            .zip(x)
            .map(|(n, v)| ((*n).clone(), *v))
            .collect()
    };
    let history = result
        .history
        .iter()
        .map(|e| StochasticHistoryRow {
            evaluation: e.evaluation,
            start: e.start,
            objective: e.objective,
            best_so_far: e.best_so_far,
            params: to_map(&e.x),
        })
        .collect();
    counter.finish();
    Ok(StochasticOptimizeResult {
        method: spec.method,
        speed_mph: spec.speed_mph,
        best: crate::study::optimize::Best {
            params: to_map(&result.best_x),
            objective: result.best_objective,
        },
        baseline_objective,
        reduction_pct: 100.0 * (baseline_objective - result.best_objective)
            / baseline_objective.max(1e-300),
        evaluations: result.evaluations,
        history,
        before_point: point(spec.speed_mph, &sol0, &psd0, spec.peak_range_rad_s)?,
        after_point: point(spec.speed_mph, &sol1, &psd1, spec.peak_range_rad_s)?,
        before: psd0,
        after: psd1,
    })
}

/// Probability that a Gaussian with mean `mu` and deviation `sigma` exceeds `x`.
pub fn exceedance(mu: f64, sigma: f64, x: f64) -> f64 {
    1.0 - phi_cdf((x - mu) / sigma.max(1e-300))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn brent_finds_the_maximum_between_grid_points() {
        // A narrow Lorentzian peak between two samples of a coarse grid.
        let peak = |x: f64| 1.0 / (1e-4 + (x - 1.234_567_89).powi(2));
        let mut f = |x: f64| Ok(peak(x));
        let (x, v) = brent_max(&mut f, (1.0, 1.5), 1.25, peak(1.25)).unwrap();
        assert!((x - 1.234_567_89).abs() < 1e-8, "{x}");
        assert!((v - 1e4).abs() < 1e-8 * 1e4, "{v}");
    }

    #[test]
    fn only_numerical_failures_of_a_design_score_infinity() {
        let never = |_: &Solution| -> Result<f64, StudyError> { unreachable!() };
        let numerical = score(Err(StudyError::Numerical("unstable".into())), never);
        assert_eq!(numerical.ok(), Some(f64::INFINITY));
        for e in [
            StudyError::Internal("the executor returned 2 outputs for 3 tasks".into()),
            StudyError::Remote("chunk 0/1: unreadable output".into()),
            StudyError::Cancelled,
        ] {
            let text = e.to_string();
            match score(Err(e), never) {
                Err(back) => assert_eq!(back.to_string(), text),
                Ok(v) => panic!("{text} scored {v}"),
            }
        }
    }
}
