//! Periodic responses by shooting, their Floquet multipliers, and pseudo-arclength
//! continuation in speed (issue 15; docs/MODEL.md §13).
//!
//! The forced car is a T-periodic hybrid system, T = 2L/v (one rail length per period,
//! `RailInput::period`). A periodic orbit is a section state y₀ at t ≡ 0 (mod kT) with
//! φ_kT(y₀) = y₀, the discrete state (friction phases) included. Newton on the shooting
//! residual r(y) = φ(y) − y uses the monodromy M = ∂φ/∂y by **forward finite differences of
//! the flow**: n + 1 runs of one period, independent, on rayon. The flow is integrated by
//! RK4 on a grid that ends exactly at kT and steps onto every joint; events (contact kinks,
//! stick–slip) are located inside the step as in every run, so the differences see the
//! saltation of each switch without modelling it (docs/MODEL.md §13 on why the location
//! error does not spoil them).
//!
//! Pure and deterministic: no I/O, no global state; `cancel` is polled inside every run.

use std::sync::atomic::AtomicBool;

use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;
use serde::Serialize;

use crate::error::StudyError;
use crate::integrate::{integrate, Scheme};
use crate::model::VehicleModel;
use crate::params::VehicleParams;
use crate::scm::Scm;
use crate::stick_slip::{FrictionLaw, Phases};
use crate::track::TrackSpec;

/// A model whose periodic responses can be computed: its discrete state at the section and
/// the weights that make its state components comparable (inches of motion).
pub trait PeriodicModel: VehicleModel + Clone + Send {
    /// The discrete state carried across the section (friction phases, configuration).
    type Discrete: Copy + PartialEq + std::fmt::Debug + Send + Sync;
    fn discrete(&self) -> Self::Discrete;
    fn set_discrete(&mut self, d: Self::Discrete);
    /// Weight of each state component in the norms and finite differences: a unit change of
    /// component j counts as `w[j]` inches of motion (angles × a lever, rates / ω).
    fn weights(&self, n: usize, omega: f64) -> Vec<f64>;
}

/// Lever [in] that turns a roll angle into inches of motion (about the half-gauge f).
const LEVER_IN: f64 = 40.0;

impl PeriodicModel for Scm {
    type Discrete = Phases;

    fn discrete(&self) -> Phases {
        self.phases()
    }

    fn set_discrete(&mut self, d: Phases) {
        *self = self.clone().with_phases(d);
    }

    fn weights(&self, n: usize, omega: f64) -> Vec<f64> {
        // x = [Z_c, Y_c, θ_c, Z_t, Y_t, θ_t, Z_w, Y_w, θ_w], then the rates.
        (0..n)
            .map(|j| {
                let pos = if j % 3 == 2 { LEVER_IN } else { 1.0 };
                if j < n / 2 {
                    pos
                } else {
                    pos / omega.max(1e-3)
                }
            })
            .collect()
    }
}

/// Numerical settings of shooting and continuation.
#[derive(Debug, Clone, Copy)]
pub struct ShootingOptions {
    /// RK4 step [s] (rounded down so that a whole number of steps, a multiple of 2k, fills kT).
    pub step_s: f64,
    /// Subharmonic order k: the orbit repeats after k forcing periods.
    pub period_multiple: u32,
    /// Converged when the weighted residual ‖W(φ(y) − y)‖ is below this [in].
    pub tol_in: f64,
    /// Newton iterations per orbit.
    pub max_iter: u32,
    /// Forward-difference increment [in of weighted motion].
    pub fd_step_in: f64,
}

impl Default for ShootingOptions {
    fn default() -> Self {
        Self {
            step_s: 1e-3,
            period_multiple: 1,
            tol_in: 1e-7,
            max_iter: 12,
            fd_step_in: 1e-7,
        }
    }
}

/// What one orbit looks like (over its k periods).
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct OrbitMeasures {
    /// Amplitude of the θ_c component at the forcing frequency [deg].
    pub amplitude_deg: f64,
    pub max_abs_rock_angle_deg: f64,
    pub peak_to_peak_rock_angle_deg: f64,
    pub min_wheel_load_fraction: f64,
    /// Time in each configuration over the orbit [s], by `config::label` index.
    #[serde(skip)]
    pub configuration_time: [f64; 8],
}

/// The map y₀ ↦ φ_kT(y₀) of one model at one speed.
#[derive(Debug, Clone)]
pub struct PoincareMap<M: PeriodicModel> {
    model: M,
    /// kT [s].
    pub span_s: f64,
    pub omega: f64,
    h: f64,
}

impl<M: PeriodicModel> PoincareMap<M> {
    /// The map of `model` (on an input of frequency `omega`) over k periods.
    pub fn new(model: M, omega: f64, opts: &ShootingOptions) -> Self {
        let k = opts.period_multiple.max(1) as f64;
        let span_s = k * 2.0 * std::f64::consts::PI / omega;
        // A multiple of 2k steps puts every joint (t = jT/2) on the grid.
        let m = 2.0 * k;
        let n = ((span_s / opts.step_s / m).ceil() * m).max(m);
        Self {
            model,
            span_s,
            omega,
            h: span_s / n,
        }
    }

    pub fn model(&self) -> &M {
        &self.model
    }

    /// φ(y₀) from discrete state `d`, the discrete state at the end, and with `measure` the
    /// orbit's measures.
    pub fn apply(
        &self,
        y0: &[f64],
        d: M::Discrete,
        measure: bool,
        cancel: &AtomicBool,
    ) -> Result<(Vec<f64>, M::Discrete, Option<OrbitMeasures>), StudyError> {
        let mut m = self.model.clone();
        m.set_discrete(d);
        let static_load = m.static_wheel_load();
        let omega = self.omega;
        let mut acc = MeasureAcc::default();
        let (y, _) = integrate(
            &mut m,
            y0.to_vec(),
            0.0,
            self.span_s,
            Scheme::Rk4 { h: self.h },
            cancel,
            |t, y, sys| {
                if measure {
                    acc.observe(t, &sys.sample(t, y), omega, static_load);
                }
            },
        )?;
        if y.len() != y0.len() {
            return Err(StudyError::Numerical(format!(
                "the state changed dimension over the period ({} → {}): a configuration \
                 change at the section",
                y0.len(),
                y.len()
            )));
        }
        let d_end = m.discrete();
        Ok((y, d_end, measure.then(|| acc.finish(self.span_s))))
    }
}

#[derive(Debug, Default)]
struct MeasureAcc {
    last: Option<(f64, f64, usize)>,
    c: f64,
    s: f64,
    max_abs: f64,
    lo: f64,
    hi: f64,
    min_wheel: f64,
    config_time: [f64; 8],
    started: bool,
}

impl MeasureAcc {
    fn observe(&mut self, t: f64, s: &crate::model::Sample, omega: f64, static_load: f64) {
        let th = s.theta_c;
        if !self.started {
            self.started = true;
            self.lo = th;
            self.hi = th;
            self.min_wheel = f64::INFINITY;
        }
        if let Some((t0, th0, cfg)) = self.last {
            let dt = t - t0;
            let (sn, cs) = (omega * 0.5 * (t + t0)).sin_cos();
            let m = 0.5 * (th + th0);
            self.c += m * cs * dt;
            self.s += m * sn * dt;
            self.config_time[cfg.min(7)] += dt;
        }
        self.last = Some((t, th, s.config));
        self.max_abs = self.max_abs.max(th.abs());
        self.lo = self.lo.min(th);
        self.hi = self.hi.max(th);
        self.min_wheel = self.min_wheel.min(s.r_r.min(s.r_l) / static_load);
    }

    fn finish(&self, span: f64) -> OrbitMeasures {
        let k = 2.0 / span;
        OrbitMeasures {
            amplitude_deg: (self.c * k).hypot(self.s * k).to_degrees(),
            max_abs_rock_angle_deg: self.max_abs.to_degrees(),
            peak_to_peak_rock_angle_deg: (self.hi - self.lo).to_degrees(),
            min_wheel_load_fraction: if self.min_wheel.is_finite() {
                self.min_wheel
            } else {
                1.0
            },
            configuration_time: self.config_time,
        }
    }
}

/// φ(y₀) and its Jacobian by forward differences (weighted increments), optionally with the
/// derivative in speed (`speed`: the map at v + δv and δv [mph]). Columns run in parallel.
pub struct Linearization<D> {
    pub phi: Vec<f64>,
    pub d_end: D,
    pub measures: OrbitMeasures,
    /// ∂φ/∂y (n × n): the monodromy matrix.
    pub monodromy: DMatrix<f64>,
    /// ∂φ/∂v [state units per mph], if asked for.
    pub dphi_dv: Option<DVector<f64>>,
}

/// The monodromy of `map` at (y, d) by forward differences; with `speed` also ∂φ/∂v.
pub fn linearize<M: PeriodicModel>(
    map: &PoincareMap<M>,
    y: &[f64],
    d: M::Discrete,
    speed: Option<(&PoincareMap<M>, f64)>,
    opts: &ShootingOptions,
    cancel: &AtomicBool,
) -> Result<Linearization<M::Discrete>, StudyError> {
    let n = y.len();
    let w = map.model.weights(n, map.omega);
    // Column j < n perturbs y_j, column n is the speed column, n + 1 the base run. The
    // models hold caches (not Sync): every job gets its own copy of its map.
    let jobs: Vec<(usize, Vec<f64>, PoincareMap<M>)> = (0..=n + 1)
        .filter(|&j| j != n || speed.is_some())
        .map(|j| {
            let mut yj = y.to_vec();
            let which = match speed {
                Some((m, _)) if j == n => m,
                _ => map,
            };
            if j < n {
                yj[j] += opts.fd_step_in / w[j];
            }
            (j, yj, which.clone())
        })
        .collect();
    let runs: Vec<_> = jobs
        .into_par_iter()
        .map(|(j, yj, which)| Ok((j, which.apply(&yj, d, j == n + 1, cancel)?)))
        .collect::<Result<Vec<_>, StudyError>>()?;
    let mut base = None;
    let mut dv = None;
    let mut mono = DMatrix::zeros(n, n);
    let mut pending = Vec::new();
    for (j, out) in runs {
        if j == n + 1 {
            base = Some(out);
        } else {
            pending.push((j, out.0));
        }
    }
    let (phi, d_end, measures) =
        base.ok_or_else(|| StudyError::Numerical("the base run of a Jacobian is missing".into()))?;
    for (j, yj) in pending {
        if j < n {
            let hj = opts.fd_step_in / w[j];
            for i in 0..n {
                mono[(i, j)] = (yj[i] - phi[i]) / hj;
            }
        } else if let Some((_, dvs)) = speed {
            dv = Some(DVector::from_iterator(
                n,
                (0..n).map(|i| (yj[i] - phi[i]) / dvs),
            ));
        }
    }
    Ok(Linearization {
        phi,
        d_end,
        measures: measures.unwrap_or_default(),
        monodromy: mono,
        dphi_dv: dv,
    })
}

/// Floquet multipliers of a monodromy matrix and what they say.
#[derive(Debug, Clone, Serialize)]
pub struct Floquet {
    /// Multipliers as [re, im], by decreasing modulus.
    pub multipliers: Vec<[f64; 2]>,
    pub max_abs_multiplier: f64,
    /// All multipliers inside the unit circle (by `STABILITY_MARGIN`).
    pub stable: bool,
    /// Multipliers of modulus below 1e-9: directions the section's constraints (stuck
    /// friction, whose rates are projected out) remove from the flow.
    pub constrained_directions: usize,
}

/// A multiplier counts as outside the unit circle above 1 + this margin (the forward
/// differences are good to ~1e-6).
pub const STABILITY_MARGIN: f64 = 1e-5;

/// Eigenvalues of `m` (the monodromy): its Floquet multipliers. The matrix is singular in
/// the directions a stuck element's constraint removes (the flow projects them out at the
/// first update), which gives exact zero multipliers: reported, harmless for stability and
/// for Newton (M − I stays regular there).
pub fn floquet(m: &DMatrix<f64>) -> Floquet {
    let ev = m.clone().complex_eigenvalues();
    let mut mult: Vec<[f64; 2]> = ev.iter().map(|z| [z.re, z.im]).collect();
    mult.sort_by(|a, b| b[0].hypot(b[1]).total_cmp(&a[0].hypot(a[1])));
    let max_abs = mult.first().map_or(0.0, |z| z[0].hypot(z[1]));
    Floquet {
        constrained_directions: mult.iter().filter(|z| z[0].hypot(z[1]) < 1e-9).count(),
        stable: max_abs < 1.0 + STABILITY_MARGIN,
        max_abs_multiplier: max_abs,
        multipliers: mult,
    }
}

/// A converged periodic orbit at one speed.
#[derive(Debug, Clone)]
pub struct Orbit<D> {
    pub speed_mph: f64,
    pub y0: Vec<f64>,
    pub discrete: D,
    pub measures: OrbitMeasures,
    pub monodromy: DMatrix<f64>,
    pub floquet: Floquet,
    /// Weighted residual ‖W(φ(y₀) − y₀)‖ [in].
    pub residual_in: f64,
    pub iterations: u32,
}

fn wnorm(v: &[f64], w: &[f64]) -> f64 {
    v.iter().zip(w).map(|(a, b)| (a * b).powi(2)).sum::<f64>().sqrt()
}

/// Solve A x = b; a singular A (at a fold) falls back to the least-squares solution.
fn solve(a: DMatrix<f64>, b: &DVector<f64>) -> Result<DVector<f64>, StudyError> {
    if let Some(x) = a.clone().lu().solve(b) {
        if x.iter().all(|v| v.is_finite()) {
            return Ok(x);
        }
    }
    a.svd(true, true)
        .solve(b, 1e-12)
        .map_err(|e| StudyError::Numerical(format!("singular shooting system: {e}")))
}

/// Newton's method on r(y) = φ(y) − y from (y, d): the periodic orbit at the map's speed.
pub fn shoot<M: PeriodicModel>(
    map: &PoincareMap<M>,
    speed_mph: f64,
    mut y: Vec<f64>,
    mut d: M::Discrete,
    opts: &ShootingOptions,
    cancel: &AtomicBool,
) -> Result<Orbit<M::Discrete>, StudyError> {
    let n = y.len();
    let w = map.model.weights(n, map.omega);
    let mut last_res = f64::INFINITY;
    for it in 0..opts.max_iter {
        let lin = linearize(map, &y, d, None, opts, cancel)?;
        let r: Vec<f64> = lin.phi.iter().zip(&y).map(|(a, b)| a - b).collect();
        let res = wnorm(&r, &w);
        if res < opts.tol_in && lin.d_end == d {
            let fl = floquet(&lin.monodromy);
            return Ok(Orbit {
                speed_mph,
                y0: y,
                discrete: d,
                measures: lin.measures,
                monodromy: lin.monodromy,
                floquet: fl,
                residual_in: res,
                iterations: it,
            });
        }
        if lin.d_end != d {
            // The discrete state at the section is the flow's: restart from the image.
            y = lin.phi;
            d = lin.d_end;
            continue;
        }
        let a = &lin.monodromy - DMatrix::identity(n, n);
        let dx = solve(a, &DVector::from_vec(r.iter().map(|v| -v).collect()))?;
        // Damp steps that would grow the residual's scale by much (a poor start).
        let step = wnorm(dx.as_slice(), &w);
        let damp = if res < last_res || step < 10.0 * res {
            1.0
        } else {
            0.5
        };
        last_res = res;
        for i in 0..n {
            y[i] += damp * dx[i];
        }
    }
    Err(StudyError::Numerical(format!(
        "shooting did not converge at {speed_mph} mph in {} iterations",
        opts.max_iter
    )))
}

/// Builds the model at a speed (the study's vehicle and track).
pub trait ModelAt<M>: Sync {
    fn at(&self, speed_mph: f64) -> Result<(M, f64), StudyError>;
}

/// The SCM with the exact friction law on `track`.
pub struct ScmAt {
    pub vehicle: VehicleParams,
    pub track: TrackSpec,
}

impl ModelAt<Scm> for ScmAt {
    fn at(&self, v: f64) -> Result<(Scm, f64), StudyError> {
        let input = self.track.at_speed(v);
        let omega = input.omega;
        Ok((
            Scm::with_law(self.vehicle.clone(), input, FrictionLaw::Coulomb),
            omega,
        ))
    }
}

/// The settled response at `speed_mph` from the model's start state consistent with the
/// track: `periods` forcing periods (stopping early once the section state repeats to
/// `tol`), then shooting.
pub fn steady_orbit<M: PeriodicModel>(
    at: &dyn ModelAt<M>,
    speed_mph: f64,
    periods: u32,
    opts: &ShootingOptions,
    cancel: &AtomicBool,
) -> Result<Orbit<M::Discrete>, StudyError> {
    let (model, omega) = at.at(speed_mph)?;
    let mut y = model.initial_state();
    let mut d = model.discrete();
    let map = PoincareMap::new(model, omega, opts);
    let w = map.model.weights(y.len(), omega);
    for _ in 0..periods {
        let (y1, d1, _) = map.apply(&y, d, false, cancel)?;
        let r: Vec<f64> = y1.iter().zip(&y).map(|(a, b)| a - b).collect();
        y = y1;
        let same = d1 == d;
        d = d1;
        if same && wnorm(&r, &w) < 1e3 * opts.tol_in {
            break;
        }
    }
    shoot(&map, speed_mph, y, d, opts, cancel)
}

/// Continuation settings.
#[derive(Debug, Clone, Copy)]
pub struct ContinuationOptions {
    /// Speeds [mph]: start at `from`, stop past `to` or back below `from`.
    pub from: f64,
    pub to: f64,
    /// Arclength steps (in weighted inches ⊕ mph): first, smallest, largest.
    pub initial_step: f64,
    pub min_step: f64,
    pub max_step: f64,
    /// Most points on the curve.
    pub max_points: usize,
    /// Corrector iterations before the step is cut.
    pub max_corrector: u32,
    /// Bifurcations are located until the bracket's speeds are this close [mph].
    pub locate_tol_mph: f64,
    /// Forcing periods of the start run at `from`.
    pub start_periods: u32,
}

impl Default for ContinuationOptions {
    fn default() -> Self {
        Self {
            from: 8.0,
            to: 25.0,
            initial_step: 0.25,
            min_step: 1e-3,
            max_step: 1.0,
            max_points: 400,
            max_corrector: 6,
            locate_tol_mph: 0.02,
            start_periods: 40,
        }
    }
}

/// One point of the continued curve.
#[derive(Debug, Clone)]
pub struct CurvePoint<D> {
    pub orbit: Orbit<D>,
    /// Unit tangent in the scaled space (weighted state, speed last).
    pub tangent: Vec<f64>,
    /// Arclength from the start.
    pub s: f64,
}

/// A bifurcation located between two points of the curve.
#[derive(Debug, Clone, Serialize)]
pub struct Bifurcation {
    /// "fold", "period_doubling", "neimark_sacker" or "branch_point" (a real multiplier
    /// through +1 where the speed keeps its direction).
    #[serde(rename = "type")]
    pub kind: &'static str,
    pub speed_mph: f64,
    pub amplitude_deg: f64,
    pub max_abs_rock_angle_deg: f64,
    /// Speeds of the final bracket [mph] and whether it met the tolerance.
    pub bracket_mph: [f64; 2],
    pub located: bool,
    /// Index of the curve point after which it lies.
    #[serde(skip)]
    pub after: usize,
}

/// The continued curve.
#[derive(Debug, Clone)]
pub struct Curve<D> {
    pub points: Vec<CurvePoint<D>>,
    pub bifurcations: Vec<Bifurcation>,
    /// Why the continuation stopped.
    pub stop: String,
    /// Runs of one period made (every finite-difference column counts).
    pub flow_runs: u64,
}

/// Scaled coordinates u = (W y, v) and back.
struct Scale {
    w: Vec<f64>,
}

impl Scale {
    fn up(&self, y: &[f64], v: f64) -> DVector<f64> {
        let n = y.len();
        DVector::from_iterator(
            n + 1,
            y.iter().zip(&self.w).map(|(a, b)| a * b).chain([v]),
        )
    }

    fn down(&self, u: &DVector<f64>) -> (Vec<f64>, f64) {
        let n = self.w.len();
        ((0..n).map(|i| u[i] / self.w[i]).collect(), u[n])
    }
}

/// The extended Jacobian [W(M − I)W⁻¹ | W ∂φ/∂v] (n × (n+1)) in scaled coordinates.
fn extended(lin: &Linearization<impl Copy>, w: &[f64]) -> Result<DMatrix<f64>, StudyError> {
    let n = w.len();
    let dv = lin
        .dphi_dv
        .as_ref()
        .ok_or_else(|| StudyError::Numerical("speed derivative missing".into()))?;
    Ok(DMatrix::from_fn(n, n + 1, |i, j| {
        if j < n {
            w[i] * (lin.monodromy[(i, j)] - if i == j { 1.0 } else { 0.0 }) / w[j]
        } else {
            w[i] * dv[i]
        }
    }))
}

/// Unit tangent of the curve: the null vector of `jx` oriented along `prev`.
fn tangent(jx: &DMatrix<f64>, prev: &DVector<f64>) -> Result<DVector<f64>, StudyError> {
    let n = jx.nrows();
    let mut b = DMatrix::zeros(n + 1, n + 1);
    b.view_mut((0, 0), (n, n + 1)).copy_from(jx);
    for j in 0..=n {
        b[(n, j)] = prev[j];
    }
    let mut rhs = DVector::zeros(n + 1);
    rhs[n] = 1.0;
    let t = solve(b, &rhs)?;
    let norm = t.norm();
    if !(norm > 0.0 && norm.is_finite()) {
        return Err(StudyError::Numerical("degenerate tangent".into()));
    }
    Ok(t / norm)
}

/// Pseudo-arclength continuation state for one model family.
struct Continuer<'a, M: PeriodicModel> {
    at: &'a dyn ModelAt<M>,
    opts: ShootingOptions,
    scale: Scale,
    cancel: &'a AtomicBool,
    runs: u64,
    /// Speed increment of the ∂φ/∂v column [mph].
    dv: f64,
}

/// A corrected point with its linearization.
struct Corrected<D> {
    orbit: Orbit<D>,
    jx: DMatrix<f64>,
    u: DVector<f64>,
}

impl<M: PeriodicModel> Continuer<'_, M> {
    fn maps(&self, v: f64) -> Result<(PoincareMap<M>, PoincareMap<M>), StudyError> {
        let (m, om) = self.at.at(v)?;
        let (m2, om2) = self.at.at(v + self.dv)?;
        Ok((
            PoincareMap::new(m, om, &self.opts),
            PoincareMap::new(m2, om2, &self.opts),
        ))
    }

    /// Linearize at u with discrete state d (n + 2 runs).
    fn lin_at(
        &mut self,
        u: &DVector<f64>,
        d: M::Discrete,
    ) -> Result<(Linearization<M::Discrete>, DMatrix<f64>), StudyError> {
        let (y, v) = self.scale.down(u);
        let (map, map2) = self.maps(v)?;
        let lin = linearize(&map, &y, d, Some((&map2, self.dv)), &self.opts, self.cancel)?;
        self.runs += y.len() as u64 + 2;
        let jx = extended(&lin, &self.scale.w)?;
        Ok((lin, jx))
    }

    /// Residual W(φ(y) − y) at u (one run), with the end discrete state.
    fn residual(
        &mut self,
        u: &DVector<f64>,
        d: M::Discrete,
    ) -> Result<(DVector<f64>, M::Discrete), StudyError> {
        let (y, v) = self.scale.down(u);
        let (m, om) = self.at.at(v)?;
        let map = PoincareMap::new(m, om, &self.opts);
        let (phi, d_end, _) = map.apply(&y, d, false, self.cancel)?;
        self.runs += 1;
        let n = y.len();
        Ok((
            DVector::from_iterator(n, (0..n).map(|i| self.scale.w[i] * (phi[i] - y[i]))),
            d_end,
        ))
    }

    /// Corrector on the hyperplane τᵀ(u − u_p) = 0 from the prediction u_p, with the chord
    /// Jacobian `jx` (refreshed once if the chord iteration stalls).
    fn correct(
        &mut self,
        u_pred: DVector<f64>,
        tau: &DVector<f64>,
        jx: &DMatrix<f64>,
        mut d: M::Discrete,
        max_iter: u32,
    ) -> Result<Option<(DVector<f64>, M::Discrete, u32)>, StudyError> {
        let n = jx.nrows();
        let mut u = u_pred.clone();
        let mut jac = jx.clone();
        let mut refreshed = false;
        let mut last = f64::INFINITY;
        let mut it = 0;
        while it < max_iter {
            it += 1;
            let (r, d_end) = self.residual(&u, d)?;
            let res = r.norm();
            if d_end != d {
                d = d_end;
                continue;
            }
            if res < self.opts.tol_in {
                return Ok(Some((u, d, it)));
            }
            if res > 0.5 * last || !res.is_finite() {
                if refreshed || !res.is_finite() {
                    return Ok(None);
                }
                let (_, j) = self.lin_at(&u, d)?;
                jac = j;
                refreshed = true;
            }
            last = res;
            let mut b = DMatrix::zeros(n + 1, n + 1);
            b.view_mut((0, 0), (n, n + 1)).copy_from(&jac);
            for j in 0..=n {
                b[(n, j)] = tau[j];
            }
            let mut rhs = DVector::zeros(n + 1);
            for i in 0..n {
                rhs[i] = -r[i];
            }
            rhs[n] = -tau.dot(&(&u - &u_pred));
            let du = solve(b, &rhs)?;
            u += du;
        }
        Ok(None)
    }

    /// Correct from u_pred and linearize there: a full curve point.
    fn point(
        &mut self,
        u_pred: DVector<f64>,
        tau: &DVector<f64>,
        jx: &DMatrix<f64>,
        d: M::Discrete,
        max_iter: u32,
    ) -> Result<Option<(Corrected<M::Discrete>, u32)>, StudyError> {
        let Some((u, d, iters)) = self.correct(u_pred, tau, jx, d, max_iter)? else {
            return Ok(None);
        };
        let (lin, jx) = self.lin_at(&u, d)?;
        if lin.d_end != d {
            return Ok(None);
        }
        let (y, v) = self.scale.down(&u);
        let res: Vec<f64> = lin
            .phi
            .iter()
            .zip(&y)
            .zip(&self.scale.w)
            .map(|((a, b), w)| (a - b) * w)
            .collect();
        let floquet = floquet(&lin.monodromy);
        Ok(Some((
            Corrected {
                orbit: Orbit {
                    speed_mph: v,
                    y0: y,
                    discrete: d,
                    measures: lin.measures,
                    monodromy: lin.monodromy,
                    floquet,
                    residual_in: res.iter().map(|x| x * x).sum::<f64>().sqrt(),
                    iterations: iters,
                },
                jx,
                u,
            },
            iters,
        )))
    }
}

/// Test functions whose sign changes mark bifurcations between neighbouring points.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Test {
    /// Speed component of the tangent.
    Fold,
    /// Largest |μ| − 1 over real multipliers > 0 / < 0 / complex pairs.
    RealPositive,
    RealNegative,
    Complex,
}

fn test_value(t: Test, tau: &DVector<f64>, fl: &Floquet) -> f64 {
    let pick = |f: &dyn Fn(&[f64; 2]) -> bool| {
        fl.multipliers
            .iter()
            .filter(|z| f(z))
            .map(|z| z[0].hypot(z[1]) - 1.0)
            .fold(-1.0, f64::max)
    };
    let tiny = 1e-8;
    match t {
        Test::Fold => tau[tau.len() - 1],
        Test::RealPositive => pick(&|z| z[1].abs() <= tiny && z[0] > 0.0),
        Test::RealNegative => pick(&|z| z[1].abs() <= tiny && z[0] < 0.0),
        Test::Complex => pick(&|z| z[1].abs() > tiny),
    }
}

/// Pseudo-arclength continuation of the periodic response in speed, from the settled
/// response at `copts.from`; bifurcations are located on the way.
pub fn continue_curve<M: PeriodicModel>(
    at: &dyn ModelAt<M>,
    opts: &ShootingOptions,
    copts: &ContinuationOptions,
    progress: &(dyn Fn(usize) + Sync),
    cancel: &AtomicBool,
) -> Result<Curve<M::Discrete>, StudyError> {
    let start = steady_orbit(at, copts.from, copts.start_periods, opts, cancel)?;
    let (m0, om0) = at.at(copts.from)?;
    let n = start.y0.len();
    let scale = Scale {
        w: m0.weights(n, om0),
    };
    let mut c = Continuer {
        at,
        opts: *opts,
        scale,
        cancel,
        runs: (copts.start_periods as u64) + (n as u64 + 1) * (start.iterations as u64 + 1),
        dv: 1e-4,
    };
    let u0 = c.scale.up(&start.y0, copts.from);
    let (_, jx0) = c.lin_at(&u0, start.discrete)?;
    let mut e_v = DVector::zeros(n + 1);
    e_v[n] = 1.0;
    let tau0 = tangent(&jx0, &e_v)?;
    let mut points = vec![CurvePoint {
        orbit: start,
        tangent: tau0.as_slice().to_vec(),
        s: 0.0,
    }];
    let mut cur = (u0, jx0, tau0);
    let mut step = copts.initial_step;
    let mut bifs = Vec::new();
    let stop;
    loop {
        if cancel.load(std::sync::atomic::Ordering::Relaxed) {
            return Err(StudyError::Cancelled);
        }
        if points.len() >= copts.max_points {
            stop = format!("reached max_points ({})", copts.max_points);
            break;
        }
        let (u, jx, tau) = &cur;
        let d = points[points.len() - 1].orbit.discrete;
        let pred = u + tau * step;
        let got = c.point(pred, tau, jx, d, copts.max_corrector)?;
        let accepted = match got {
            Some((p, iters)) => {
                let tau_new = tangent(&p.jx, tau)?;
                // Turning by more than ~25° in one step: too long a step near a fold or a
                // kink of the curve.
                if tau_new.dot(tau) < 0.9 && step > copts.min_step {
                    None
                } else {
                    Some((p, iters, tau_new))
                }
            }
            None => None,
        };
        let Some((p, iters, tau_new)) = accepted else {
            step *= 0.5;
            if step < copts.min_step {
                stop = format!(
                    "the step fell below min_step at {:.3} mph",
                    points[points.len() - 1].orbit.speed_mph
                );
                break;
            }
            continue;
        };
        let s_prev = points[points.len() - 1].s;
        let ds = (&p.u - u).norm();
        // Bifurcations between the previous point and this one.
        let prev_fl = points[points.len() - 1].orbit.floquet.clone();
        let mut fold_here = false;
        for test in [Test::Fold, Test::RealPositive, Test::RealNegative, Test::Complex] {
            let a = test_value(test, tau, &prev_fl);
            let b = test_value(test, &tau_new, &p.orbit.floquet);
            // At a fold a real multiplier passes +1 too: one event.
            if test == Test::RealPositive && fold_here {
                continue;
            }
            if a * b < 0.0 {
                fold_here |= test == Test::Fold;
                let prev = points.len() - 1;
                if let Some(bif) = locate(&mut c, test, (u, jx, tau, d, a), (&p, b), copts)? {
                    bifs.push(Bifurcation { after: prev, ..bif });
                }
            }
        }
        let v = p.orbit.speed_mph;
        points.push(CurvePoint {
            orbit: p.orbit,
            tangent: tau_new.as_slice().to_vec(),
            s: s_prev + ds,
        });
        progress(points.len());
        cur = (p.u, p.jx, tau_new);
        step = (step
            * match iters {
                0..=2 => 1.5,
                3..=4 => 1.0,
                _ => 0.6,
            })
        .clamp(copts.min_step, copts.max_step);
        if v > copts.to {
            stop = format!("passed to ({} mph)", copts.to);
            break;
        }
        if v < copts.from {
            stop = format!("came back below from ({} mph)", copts.from);
            break;
        }
    }
    Ok(Curve {
        points,
        bifurcations: bifs,
        stop,
        flow_runs: c.runs,
    })
}

/// Locate a sign change of `test` between point A (u, jx, τ, d, g_A) and B by secant
/// (Illinois) on the distance σ along τ_A, correcting on the hyperplane τ_Aᵀ(u − u_A) = σ.
#[allow(clippy::type_complexity)]
fn locate<M: PeriodicModel>(
    c: &mut Continuer<M>,
    test: Test,
    a: (
        &DVector<f64>,
        &DMatrix<f64>,
        &DVector<f64>,
        M::Discrete,
        f64,
    ),
    b: (&Corrected<M::Discrete>, f64),
    copts: &ContinuationOptions,
) -> Result<Option<Bifurcation>, StudyError> {
    let (ua, jxa, taua, d, ga) = a;
    let (pb, gb) = b;
    let va = ua[ua.len() - 1];
    let sb = taua.dot(&(&pb.u - ua));
    // Brackets: (σ, g, speed, dv/dσ, measures).
    let dvds = |t: &DVector<f64>| t[t.len() - 1] / t.dot(taua).max(1e-12);
    let tau_b = tangent(&pb.jx, taua)?;
    let mut lo = (0.0, ga, va, dvds(taua), None::<OrbitMeasures>);
    let mut hi = (
        sb,
        gb,
        pb.orbit.speed_mph,
        dvds(&tau_b),
        Some(pb.orbit.measures),
    );
    let (mut w_lo, mut w_hi) = (1.0, 1.0);
    let mut side = 0;
    let estimate = |lo: &(f64, f64, f64, f64, Option<OrbitMeasures>),
                    hi: &(f64, f64, f64, f64, Option<OrbitMeasures>)| {
        if test == Test::Fold {
            // v(σ) ≈ v_f + ½c(σ − σ_f)² near the fold: from the two slopes.
            let cc = (hi.3 - lo.3) / (hi.0 - lo.0);
            if cc.is_finite() && cc != 0.0 {
                return lo.2 - lo.3 * lo.3 / (2.0 * cc);
            }
        }
        let f = lo.1 / (lo.1 - hi.1);
        lo.2 + f * (hi.2 - lo.2)
    };
    let mut located = false;
    for _ in 0..10 {
        let est = estimate(&lo, &hi);
        let spread = (lo.2 - est).abs().max((hi.2 - est).abs());
        if spread < copts.locate_tol_mph {
            located = true;
            break;
        }
        let (a1, b1) = (lo.1 * w_lo, hi.1 * w_hi);
        let mut sigma = lo.0 + (hi.0 - lo.0) * a1 / (a1 - b1);
        let span = hi.0 - lo.0;
        if !(sigma.is_finite()) {
            sigma = lo.0 + 0.5 * span;
        }
        sigma = sigma.clamp(lo.0 + 0.05 * span, hi.0 - 0.05 * span);
        let pred = ua + taua * sigma;
        // The hyperplane through the prediction, orthogonal to τ_A.
        let Some((p, _)) = c.point(pred, taua, jxa, d, copts.max_corrector + 2)? else {
            break;
        };
        let tau_p = tangent(&p.jx, taua)?;
        let g = test_value(test, &tau_p, &p.orbit.floquet);
        let entry = (sigma, g, p.orbit.speed_mph, dvds(&tau_p), Some(p.orbit.measures));
        if g * lo.1 > 0.0 {
            lo = entry;
            w_hi = if side == -1 { w_hi * 0.5 } else { 1.0 };
            w_lo = 1.0;
            side = -1;
        } else {
            hi = entry;
            w_lo = if side == 1 { w_lo * 0.5 } else { 1.0 };
            w_hi = 1.0;
            side = 1;
        }
    }
    let est = estimate(&lo, &hi);
    let m = if lo.1.abs() < hi.1.abs() && lo.4.is_some() {
        lo.4
    } else {
        hi.4
    }
    .unwrap_or_default();
    let kind = match test {
        Test::Fold => "fold",
        Test::RealPositive => "branch_point",
        Test::RealNegative => "period_doubling",
        Test::Complex => "neimark_sacker",
    };
    let (b0, b1) = if lo.2 <= hi.2 {
        (lo.2, hi.2)
    } else {
        (hi.2, lo.2)
    };
    Ok(Some(Bifurcation {
        kind,
        speed_mph: est,
        amplitude_deg: m.amplitude_deg,
        max_abs_rock_angle_deg: m.max_abs_rock_angle_deg,
        bracket_mph: [b0, b1],
        located,
        after: 0,
    }))
}
