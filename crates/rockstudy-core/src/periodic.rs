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
    /// Put the section state on the constraints of discrete state `d` (a stuck element at
    /// rest relative to its ends). A Newton or predictor step of finite size moves the rates
    /// of stuck elements by more than the integrator tolerates before it lets them slip
    /// (`stick_slip::V_REST`); projecting keeps the step on the manifold the flow's
    /// linearization describes.
    fn project(&self, d: Self::Discrete, y: &mut [f64]);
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

    fn project(&self, d: Phases, y: &mut [f64]) {
        let mask = d.stuck_mask();
        if mask == 0 || y.len() != 18 {
            return;
        }
        // The stuck rows J from the relative rates of unit velocities; the M-orthogonal
        // projection ẋ ← ẋ − M⁻¹Jᵀ(JM⁻¹Jᵀ)⁺Jẋ (the smallest kinetic-energy change).
        let stuck: Vec<usize> = (0..d.n).filter(|k| mask & (1 << k) != 0).collect();
        let mut j = DMatrix::zeros(stuck.len(), 9);
        for c in 0..9 {
            let mut e = [0.0; 18];
            e[9 + c] = 1.0;
            let rates = self.friction_rates(&e);
            for (r, &k) in stuck.iter().enumerate() {
                j[(r, c)] = rates[k];
            }
        }
        let m_inv = DMatrix::from_diagonal(&DVector::from_iterator(
            9,
            self.mass().iter().map(|m| 1.0 / m),
        ));
        let xd = DVector::from_column_slice(&y[9..18]);
        let g = &j * &m_inv * j.transpose();
        let Ok(lam) = g.svd(true, true).solve(&(&j * &xd), 1e-12) else {
            return;
        };
        let corr = &m_inv * j.transpose() * lam;
        for i in 0..9 {
            y[9 + i] -= corr[i];
        }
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
            max_iter: 20,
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

/// φ(y₀), the discrete state at the end, and the orbit's measures if asked for.
pub type Image<D> = (Vec<f64>, D, Option<OrbitMeasures>);

/// A corrected state, its discrete state and the iterations it took.
type Solved<D> = Option<(DVector<f64>, D, u32)>;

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
    ) -> Result<Image<M::Discrete>, StudyError> {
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
    /// Multipliers as [re, im], by decreasing modulus (neutral ones included).
    pub multipliers: Vec<[f64; 2]>,
    /// Largest |μ| over the multipliers that are not neutral.
    pub max_abs_multiplier: f64,
    /// Every multiplier that is not neutral lies inside the unit circle (by
    /// [`STABILITY_MARGIN`]).
    pub stable: bool,
    /// Multipliers of modulus below 1e-9: directions the section's constraints (stuck
    /// friction, whose rates are projected out) remove from the flow.
    pub constrained_directions: usize,
    /// Multipliers at +1 of a continuum of orbits: friction stuck over the whole period
    /// holds any constant deflection it is given (within its stick range), so the orbit is
    /// one of a family; the multiplier is neither growth nor decay.
    pub neutral_directions: usize,
    /// Which of `multipliers` are neutral.
    #[serde(skip)]
    pub neutral: Vec<bool>,
}

/// A multiplier counts as outside the unit circle above 1 + this margin (the forward
/// differences are good to ~1e-6).
pub const STABILITY_MARGIN: f64 = 1e-5;

/// Singular values of the weighted W(M − I)W⁻¹ below this are neutral directions (when the
/// speed derivative lies in the range, i.e. the orbit is one of a family; at a fold it
/// does not). The forward differences are good to ~1e-6.
pub const NEUTRAL_TOL: f64 = 1e-5;

/// Eigenvalues of `m` (the monodromy): its Floquet multipliers; the `neutral` multipliers
/// nearest +1 are set apart. The matrix is singular in the directions a stuck element's
/// constraint removes (the flow projects them out at the first update): exact zero
/// multipliers, harmless for stability and for Newton (M − I stays regular there).
pub fn floquet_with(m: &DMatrix<f64>, neutral: usize) -> Floquet {
    let ev = m.clone().complex_eigenvalues();
    let mut mult: Vec<[f64; 2]> = ev.iter().map(|z| [z.re, z.im]).collect();
    mult.sort_by(|a, b| b[0].hypot(b[1]).total_cmp(&a[0].hypot(a[1])));
    let mut by_one: Vec<usize> = (0..mult.len()).collect();
    by_one.sort_by(|&i, &j| {
        let d = |z: &[f64; 2]| (z[0] - 1.0).hypot(z[1]);
        d(&mult[i]).total_cmp(&d(&mult[j]))
    });
    let skip: Vec<usize> = by_one.into_iter().take(neutral).collect();
    let max_abs = (0..mult.len())
        .filter(|i| !skip.contains(i))
        .map(|i| mult[i][0].hypot(mult[i][1]))
        .fold(0.0, f64::max);
    Floquet {
        constrained_directions: mult.iter().filter(|z| z[0].hypot(z[1]) < 1e-9).count(),
        stable: max_abs < 1.0 + STABILITY_MARGIN,
        max_abs_multiplier: max_abs,
        neutral_directions: neutral,
        neutral: (0..mult.len()).map(|i| skip.contains(&i)).collect(),
        multipliers: mult,
    }
}

/// [`floquet_with`] no neutral directions.
pub fn floquet(m: &DMatrix<f64>) -> Floquet {
    floquet_with(m, 0)
}

/// The neutral directions of the weighted W(M − I)W⁻¹ (`a`, n × n): right singular vectors
/// with singular value below [`NEUTRAL_TOL`] whose left vector is (nearly) orthogonal to the
/// weighted speed derivative `b` when given (else it is a fold, not a family). Columns.
fn neutral_directions(a: &DMatrix<f64>, b: Option<&DVector<f64>>) -> DMatrix<f64> {
    let n = a.nrows();
    let svd = a.clone().svd(true, true);
    let (Some(u), Some(vt)) = (svd.u.as_ref(), svd.v_t.as_ref()) else {
        return DMatrix::zeros(n, 0);
    };
    let cols: Vec<DVector<f64>> = (0..svd.singular_values.len())
        .filter(|&i| svd.singular_values[i] < NEUTRAL_TOL)
        .filter(|&i| match b {
            Some(b) => u.column(i).dot(b).abs() <= 1e-3 * b.norm().max(1e-12),
            None => true,
        })
        .map(|i| vt.row(i).transpose())
        .collect();
    if cols.is_empty() {
        DMatrix::zeros(n, 0)
    } else {
        DMatrix::from_columns(&cols)
    }
}

/// Least-squares solve through the SVD (rank-deficient systems: the minimum-norm solution).
fn lstsq(a: DMatrix<f64>, b: &DVector<f64>) -> Result<DVector<f64>, StudyError> {
    let x = a
        .svd(true, true)
        .solve(b, 1e-12)
        .map_err(|e| StudyError::Numerical(format!("singular shooting system: {e}")))?;
    if x.iter().all(|v| v.is_finite()) {
        Ok(x)
    } else {
        Err(StudyError::Numerical("non-finite Newton step".into()))
    }
}

/// Stack `extra` (rows) under `a`, and zeros under `b`.
fn with_rows(
    a: &DMatrix<f64>,
    b: &DVector<f64>,
    extra: &[DVector<f64>],
    extra_rhs: &[f64],
) -> (DMatrix<f64>, DVector<f64>) {
    let (n, m) = a.shape();
    let k = extra.len();
    let mut big = DMatrix::zeros(n + k, m);
    big.view_mut((0, 0), (n, m)).copy_from(a);
    let mut rhs = DVector::zeros(n + k);
    rhs.rows_mut(0, n).copy_from(b);
    for (r, (row, v)) in extra.iter().zip(extra_rhs).enumerate() {
        for j in 0..m.min(row.len()) {
            big[(n + r, j)] = row[j];
        }
        rhs[n + r] = *v;
    }
    (big, rhs)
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
    v.iter()
        .zip(w)
        .map(|(a, b)| (a * b).powi(2))
        .sum::<f64>()
        .sqrt()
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
            let a = DMatrix::from_fn(n, n, |i, j| {
                w[i] * (lin.monodromy[(i, j)] - if i == j { 1.0 } else { 0.0 }) / w[j]
            });
            let fl = floquet_with(&lin.monodromy, neutral_directions(&a, None).ncols());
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
        // Weighted Newton step, orthogonal to the neutral directions (a family's member
        // nearest the iterate).
        let a = DMatrix::from_fn(n, n, |i, j| {
            w[i] * (lin.monodromy[(i, j)] - if i == j { 1.0 } else { 0.0 }) / w[j]
        });
        let nd = neutral_directions(&a, None);
        let rw = DVector::from_iterator(n, (0..n).map(|i| -w[i] * r[i]));
        let extra: Vec<DVector<f64>> = nd.column_iter().map(|c| c.into_owned()).collect();
        let zeros = vec![0.0; extra.len()];
        let (big, rhs) = with_rows(&a, &rw, &extra, &zeros);
        let dxw = lstsq(big, &rhs)?;
        let step = dxw.norm();
        let damp = if res < last_res || step < 10.0 * res {
            1.0
        } else {
            0.5
        };
        last_res = res;
        for i in 0..n {
            y[i] += damp * dxw[i] / w[i];
        }
        map.model.project(d, &mut y);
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
            max_corrector: 10,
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
    /// The point's Jacobian straddles a kink of the map (see [`KINK_TOL`]): its own
    /// multipliers are not trusted and `stable` is its predecessor's.
    pub at_kink: bool,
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
    /// Sign changes of multiplier tests set aside as kinks of the map (see [`KINK_TOL`]).
    pub kinks: usize,
    /// Friction-locked orbits below the curve's start, by shooting alone (see
    /// [`continue_curve`]).
    pub locked: Vec<Orbit<D>>,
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
        DVector::from_iterator(n + 1, y.iter().zip(&self.w).map(|(a, b)| a * b).chain([v]))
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

/// Unit tangent of the curve: the null vector of `jx` orthogonal to the neutral
/// directions `nd` (a family of orbits at each speed), oriented along `prev`.
fn tangent(
    jx: &DMatrix<f64>,
    nd: &[DVector<f64>],
    prev: &DVector<f64>,
) -> Result<DVector<f64>, StudyError> {
    let n = jx.nrows();
    let mut rows: Vec<DVector<f64>> = nd.to_vec();
    rows.push(prev.clone());
    let mut rhs = vec![0.0; nd.len()];
    rhs.push(1.0);
    let (big, b) = with_rows(jx, &DVector::zeros(n), &rows, &rhs);
    let t = lstsq(big, &b)?;
    let norm = t.norm();
    if !(norm > 0.0 && norm.is_finite()) {
        return Err(StudyError::Numerical("degenerate tangent".into()));
    }
    Ok(t / norm)
}

/// The neutral directions of an extended Jacobian [A | b], as (n+1)-vectors with no speed
/// component.
fn neutral_of(jx: &DMatrix<f64>) -> Vec<DVector<f64>> {
    let n = jx.nrows();
    let a = jx.columns(0, n).into_owned();
    let b = jx.column(n).into_owned();
    neutral_directions(&a, Some(&b))
        .column_iter()
        .map(|c| DVector::from_iterator(n + 1, c.iter().copied().chain([0.0])))
        .collect()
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
    nd: Vec<DVector<f64>>,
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

    /// u with its state put on the constraints of `d`.
    fn on_section(&self, u: &mut DVector<f64>, d: M::Discrete) -> Result<(), StudyError> {
        let (mut y, v) = self.scale.down(u);
        let (m, _) = self.at.at(v)?;
        m.project(d, &mut y);
        *u = self.scale.up(&y, v);
        Ok(())
    }

    /// Whether the extended Jacobian `jx` at u is the map's derivative and not a slope
    /// across a kink: the same differences with a 10× increment agree within
    /// [`KINK_TOL`] (n + 2 runs).
    fn smooth_at(
        &mut self,
        u: &DVector<f64>,
        d: M::Discrete,
        jx: &DMatrix<f64>,
    ) -> Result<bool, StudyError> {
        let fd = self.opts.fd_step_in;
        self.opts.fd_step_in = 10.0 * fd;
        let other = self.lin_at(u, d);
        self.opts.fd_step_in = fd;
        let (_, j2) = other?;
        Ok((&j2 - jx).norm() <= KINK_TOL * jx.norm())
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
        nd: &[DVector<f64>],
        mut d: M::Discrete,
        max_iter: u32,
    ) -> Result<Solved<M::Discrete>, StudyError> {
        let mut u = u_pred.clone();
        self.on_section(&mut u, d)?;
        let mut jac = jx.clone();
        let mut nd = nd.to_vec();
        let mut refreshed = 0;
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
            // The curve is piecewise smooth (every change of the event sequence is a kink),
            // so Newton converges linearly near kinks: a looser tolerance on the curve.
            if res < CORRECTOR_TOL_FACTOR * self.opts.tol_in {
                return Ok(Some((u, d, it)));
            }
            if res > 0.5 * last || !res.is_finite() {
                if refreshed >= 3 || !res.is_finite() {
                    return Ok(None);
                }
                let (_, j) = self.lin_at(&u, d)?;
                nd = neutral_of(&j);
                jac = j;
                refreshed += 1;
            }
            last = res;
            // Rows: the residual, no step along a family's neutral directions, the
            // hyperplane τᵀ(u − u_p) = 0.
            let mut rows = nd.clone();
            rows.push(tau.clone());
            let mut extra = vec![0.0; nd.len()];
            extra.push(-tau.dot(&(&u - &u_pred)));
            let (big, rhs) = with_rows(&jac, &(-&r), &rows, &extra);
            let du = lstsq(big, &rhs)?;
            u += du;
            self.on_section(&mut u, d)?;
        }
        Ok(None)
    }

    /// Correct from u_pred and linearize there: a full curve point.
    fn point(
        &mut self,
        u_pred: DVector<f64>,
        tau: &DVector<f64>,
        jx: &DMatrix<f64>,
        nd: &[DVector<f64>],
        d: M::Discrete,
        max_iter: u32,
    ) -> Result<Option<Corrected<M::Discrete>>, StudyError> {
        let Some((u, d, iters)) = self.correct(u_pred, tau, jx, nd, d, max_iter)? else {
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
        let nd = neutral_of(&jx);
        let floquet = floquet_with(&lin.monodromy, nd.len());
        Ok(Some(Corrected {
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
            nd,
            u,
        }))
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
            .zip(&fl.neutral)
            .filter(|(z, neutral)| !**neutral && f(z))
            .map(|(z, _)| z)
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

/// Relative difference of the Jacobians from increments ε and 10ε above which a point is
/// taken to straddle a kink of the map (a change of the event sequence within 10ε), and a
/// sign change of a test function there is not a bifurcation.
pub const KINK_TOL: f64 = 0.05;

/// Corrector tolerance on the curve, in units of the shooting tolerance.
pub const CORRECTOR_TOL_FACTOR: f64 = 100.0;

/// Speed step [mph] past friction-locked responses to the curve's start.
pub const LOCKED_STEP_MPH: f64 = 0.5;

/// Pseudo-arclength continuation of the periodic response in speed, from the settled
/// response at `copts.from` (or the first speed above whose response slips); bifurcations
/// are located on the way.
pub fn continue_curve<M: PeriodicModel>(
    at: &dyn ModelAt<M>,
    opts: &ShootingOptions,
    copts: &ContinuationOptions,
    progress: &(dyn Fn(usize) + Sync),
    cancel: &AtomicBool,
) -> Result<Curve<M::Discrete>, StudyError> {
    // A friction-locked orbit (every friction element stuck through the period) is one of
    // a family: stuck friction holds any constant deflection within its stick range. The
    // settled run ends at the family's edge, where an element just grazes its slip limit,
    // and the map is not differentiable there (a perturbation of 1e-5 in changes the
    // linearization by 60 %): such orbits are reported by shooting alone, and the curve
    // starts at the first speed, in steps of `LOCKED_STEP_MPH`, whose response slips.
    let mut locked = Vec::new();
    let mut v0 = copts.from;
    let start = loop {
        let o = steady_orbit(at, v0, copts.start_periods, opts, cancel)?;
        progress(locked.len() + 1);
        if o.floquet.neutral_directions == 0 {
            break o;
        }
        locked.push(o);
        v0 += LOCKED_STEP_MPH;
        if v0 > copts.to {
            return Ok(Curve {
                kinks: 0,
                locked,
                points: vec![],
                bifurcations: vec![],
                stop: "friction-locked over the whole range".into(),
                flow_runs: 0,
            });
        }
    };
    let (m0, om0) = at.at(v0)?;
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
    let u0 = c.scale.up(&start.y0, v0);
    let (_, jx0) = c.lin_at(&u0, start.discrete)?;
    let mut e_v = DVector::zeros(n + 1);
    e_v[n] = 1.0;
    let nd0 = neutral_of(&jx0);
    let tau0 = tangent(&jx0, &nd0, &e_v)?;
    let mut start = start;
    start.floquet = floquet_with(&start.monodromy, nd0.len());
    let mut points = vec![CurvePoint {
        orbit: start,
        tangent: tau0.as_slice().to_vec(),
        s: 0.0,
        at_kink: false,
    }];
    let mut cur = (u0, jx0, nd0, tau0);
    let mut step = copts.initial_step;
    let mut bifs = Vec::new();
    let mut kinks = 0usize;
    let stop;
    loop {
        if cancel.load(std::sync::atomic::Ordering::Relaxed) {
            return Err(StudyError::Cancelled);
        }
        if points.len() >= copts.max_points {
            stop = format!("reached max_points ({})", copts.max_points);
            break;
        }
        let (u, jx, nd, tau) = &cur;
        let d = points[points.len() - 1].orbit.discrete;
        let pred = u + tau * step;
        let got = c.point(pred, tau, jx, nd, d, copts.max_corrector)?;
        let accepted = match got {
            Some(p) => {
                let iters = p.orbit.iterations;
                let tau_new = tangent(&p.jx, &p.nd, tau)?;
                // Turning by more than ~25° in one step: too long a step near a fold or a
                // kink of the curve.
                if tau_new.dot(tau) < 0.5 && step > 4.0 * copts.min_step {
                    None
                } else {
                    Some((p, iters, tau_new))
                }
            }
            None => None,
        };
        let Some((mut p, iters, tau_new)) = accepted else {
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
        let mut at_kink = false;
        for test in [
            Test::Fold,
            Test::RealPositive,
            Test::RealNegative,
            Test::Complex,
        ] {
            let a = test_value(test, tau, &prev_fl);
            let b = test_value(test, &tau_new, &p.orbit.floquet);
            // At a fold a real multiplier passes +1 too: one event.
            if test == Test::RealPositive && fold_here {
                continue;
            }
            if a * b < 0.0 {
                fold_here |= test == Test::Fold;
                let prev = points.len() - 1;
                // A multiplier jump at a kink of the map is not a bifurcation: both ends'
                // Jacobians must be derivatives (the fold test needs only the tangent).
                if test != Test::Fold {
                    let smooth_a = c.smooth_at(u, d, jx)?;
                    let smooth_b = c.smooth_at(&p.u, p.orbit.discrete, &p.jx)?;
                    at_kink |= !smooth_b;
                    if !(smooth_a && smooth_b) {
                        kinks += 1;
                        continue;
                    }
                }
                if let Some(bif) = locate(&mut c, test, (u, jx, nd, tau, d, a), (&p, b), copts)? {
                    bifs.push(Bifurcation { after: prev, ..bif });
                }
            }
        }
        if at_kink {
            p.orbit.floquet.stable = points[points.len() - 1].orbit.floquet.stable;
        }
        let v = p.orbit.speed_mph;
        let locked_here = !p.nd.is_empty();
        points.push(CurvePoint {
            orbit: p.orbit,
            tangent: tau_new.as_slice().to_vec(),
            s: s_prev + ds,
            at_kink,
        });
        progress(points.len());
        cur = (p.u, p.jx, p.nd, tau_new);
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
        if locked_here {
            stop = format!("reached friction-locked responses at {v:.3} mph");
            break;
        }
        if v < copts.from {
            stop = format!("came back below from ({} mph)", copts.from);
            break;
        }
    }
    // Two folds a few points apart within the location tolerance are a zigzag of the
    // tangent across a kink of the piecewise-smooth curve (a change of the event
    // sequence), not a turning point: both are dropped.
    let tol = copts.locate_tol_mph.max(0.01);
    let mut keep = vec![true; bifs.len()];
    for i in 0..bifs.len() {
        for j in i + 1..bifs.len() {
            let (a, b) = (&bifs[i], &bifs[j]);
            if keep[i]
                && keep[j]
                && a.kind == "fold"
                && b.kind == "fold"
                && b.after <= a.after + 3
                && (a.speed_mph - b.speed_mph).abs() < tol
            {
                keep[i] = false;
                keep[j] = false;
            }
        }
    }
    let mut k = keep.iter();
    bifs.retain(|_| *k.next().unwrap_or(&true));
    Ok(Curve {
        kinks,
        locked,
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
        &[DVector<f64>],
        &DVector<f64>,
        M::Discrete,
        f64,
    ),
    b: (&Corrected<M::Discrete>, f64),
    copts: &ContinuationOptions,
) -> Result<Option<Bifurcation>, StudyError> {
    let (ua, jxa, nda, taua, d, ga) = a;
    let (pb, gb) = b;
    let va = ua[ua.len() - 1];
    let sb = taua.dot(&(&pb.u - ua));
    // Brackets: (σ, g, speed, dv/dσ, measures).
    let dvds = |t: &DVector<f64>| t[t.len() - 1] / t.dot(taua).max(1e-12);
    let tau_b = tangent(&pb.jx, &pb.nd, taua)?;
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
        let Some(p) = c.point(pred, taua, jxa, nda, d, copts.max_corrector + 2)? else {
            break;
        };
        let tau_p = tangent(&p.jx, &p.nd, taua)?;
        let g = test_value(test, &tau_p, &p.orbit.floquet);
        let entry = (
            sigma,
            g,
            p.orbit.speed_mph,
            dvds(&tau_p),
            Some(p.orbit.measures),
        );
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
