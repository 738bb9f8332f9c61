//! The iteration on the element σ's (Fig. 7.1): Anderson acceleration with an adaptive
//! relaxation, Newton's method when it stalls, and restarts from larger and smaller σ's.

use nalgebra::{DMatrix, DVector};

use crate::params::VehicleParams;
use crate::scm::elements_of;
use crate::track_psd::TrackPsd;

use super::equivalent::is_rate;
use super::map::{element_rows, Eval, EvalFailure, Setup};
use super::solution::{finish, Solution};
use super::{LinearizeOptions, StochasticError};

/// Smallest relaxation the adaptive iteration halves to when the residual grows.
const MIN_RELAXATION: f64 = 1.0 / 4096.0;

/// Largest change of one log σ in one step (a factor e² ≈ 7.4).
const MAX_LOG_STEP: f64 = 2.0;

/// Relaxation below which a rejected step hands over to Newton's method.
const NEWTON_SWITCH: f64 = 1.0 / 64.0;

/// The iterate Newton's method works on.
struct NewtonState {
    sigma: Vec<f64>,
    cur: Eval,
    residual: f64,
    evaluations: usize,
}

/// Newton's method on F(x) = (g − σ)/(g + floor), x = log σ, with a forward-difference
/// Jacobian (one evaluation per element), a least-squares step (SVD, so that directions the
/// σ's do not influence drop out) and an Armijo line search on ‖F‖₂ that also rejects
/// unusable iterates. Returns once the residual of [`Setup::residual`] is below the
/// tolerance.
fn newton(setup: &Setup, opts: &LinearizeOptions, st: &mut NewtonState) -> Result<(), String> {
    let n = st.sigma.len();
    // Floors as in Setup::residual, frozen so that F is smooth.
    let floor_of = |g: &[f64]| -> Vec<f64> {
        let mut m = [0.0f64; 2];
        for (e, s) in setup.elements.iter().zip(g) {
            let i = usize::from(is_rate(e.law));
            m[i] = m[i].max(*s);
        }
        setup
            .elements
            .iter()
            .map(|e| (1e-3 * m[usize::from(is_rate(e.law))]).max(1e-12))
            .collect()
    };
    let floors = floor_of(&st.cur.g);
    let f_of = |sigma: &[f64], g: &[f64]| -> DVector<f64> {
        DVector::from_fn(n, |k, _| (g[k] - sigma[k]) / (g[k] + floors[k]))
    };
    let mut f = f_of(&st.sigma, &st.cur.g);
    let eps = 1e-6;
    while st.residual >= opts.tolerance {
        if st.evaluations + n + 1 > opts.max_iterations {
            return Err(format!(
                "max_iterations ({}) would be exceeded by another Jacobian",
                opts.max_iterations
            ));
        }
        let x: Vec<f64> = st.sigma.iter().map(|s| s.max(1e-15).ln()).collect();
        let mut jac = DMatrix::<f64>::zeros(n, n);
        for j in 0..n {
            let mut sp = st.sigma.clone();
            sp[j] = (x[j] + eps).exp();
            st.evaluations += 1;
            let e = setup
                .evaluate(&sp, st.cur.mean)
                .map_err(|e| format!("a Jacobian column is unusable: {}", e.describe()))?;
            let fj = f_of(&sp, &e.g);
            for i in 0..n {
                jac[(i, j)] = (fj[i] - f[i]) / eps;
            }
        }
        let dx = jac
            .svd(true, true)
            .solve(&(-&f), 1e-12)
            .map_err(|e| format!("the Jacobian could not be factored: {e}"))?;
        let scale = dx.amax().max(1e-300);
        let dx = if scale > MAX_LOG_STEP {
            dx * (MAX_LOG_STEP / scale)
        } else {
            dx
        };
        let f_norm = f.norm();
        let mut alpha = 1.0;
        let mut accepted = false;
        while alpha >= 1.0 / 64.0 {
            let trial: Vec<f64> = (0..n).map(|k| (x[k] + alpha * dx[k]).exp()).collect();
            st.evaluations += 1;
            if let Ok(e) = setup.evaluate(&trial, st.cur.mean) {
                let ft = f_of(&trial, &e.g);
                if ft.norm() <= (1.0 - 1e-4 * alpha) * f_norm {
                    st.residual = setup.residual(&trial, &e.g);
                    st.sigma = trial;
                    st.cur = e;
                    f = ft;
                    accepted = true;
                    break;
                }
            }
            alpha *= 0.5;
        }
        if !accepted {
            return Err("the line search found no step that lowers the residual".into());
        }
    }
    Ok(())
}

/// Linearize the SCM for `vehicle` on `track` and solve its stationary response.
///
/// The iteration of Fig. 7.1 runs on the element σ's (in log σ, so they stay positive) with
/// Anderson acceleration and an adaptive relaxation β: it starts at `opts.relaxation`, is
/// halved (and the Anderson history restarted) when the fixed-point residual grows, and a
/// step is retried with half the relaxation when its iterate is unstable, has no mean
/// solution, or does not lower the residual below the largest of the last five accepted
/// ones; after a step that lowers the residual β is doubled again, up to
/// `opts.relaxation`. When a step is still rejected at β = 1/64, Newton's method on the
/// residual takes over; when that fails, the iteration restarts from larger and smaller
/// σ's (two solutions coexist where the RMS jumps with speed, docs/MODEL.md §11).
/// Non-convergence (`converged: false`, with the reason) is reported only when every start
/// fails or its budget of `max_iterations` evaluations ends.
pub fn solve(
    vehicle: &VehicleParams,
    track: &TrackPsd,
    opts: &LinearizeOptions,
) -> Result<Solution, StochasticError> {
    solve_from(vehicle, track, opts, None)
}

/// [`solve`] started from the element σ's and the mean of `start` (a solution for the same
/// vehicle, e.g. at a neighbouring speed: continuation) instead of the default start.
pub fn solve_from(
    vehicle: &VehicleParams,
    track: &TrackPsd,
    opts: &LinearizeOptions,
    start: Option<&Solution>,
) -> Result<Solution, StochasticError> {
    let elements = elements_of(vehicle);
    let filter = track.stacked_filter();
    let scm = crate::scm::Scm::new(
        vehicle.clone(),
        crate::track::TrackSpec {
            cross_level_in: 0.0,
            ..Default::default()
        }
        .at_speed(10.0),
        0.05,
    );
    let static_x = scm.static_state();
    let mut b0 = DMatrix::<f64>::zeros(27, 3);
    for i in 0..9 {
        for j in 0..3 {
            b0[(18 + i, j)] = filter.b_f[(i, j)];
        }
    }
    let q = &b0 * &filter.noise_intensity * b0.transpose();
    let setup = Setup {
        rows: elements
            .iter()
            .map(|e| element_rows(e, &filter.c_f, &filter.a_f))
            .collect(),
        dense: elements.iter().map(|e| e.row.dense()).collect(),
        mass: scm.mass(),
        gravity: scm.gravity(),
        elements,
        filter,
        b0,
        q,
        width: opts.friction_width_in_s,
    };

    // Starts: the given one, then σ = 0.1 in (deflections), 1 in/s (rates) at static
    // equilibrium, then that scaled ×3, ×10 and ×0.1. Where the RMS jumps with speed two
    // solutions coexist (docs/MODEL.md §11) and the default start can lie in the basin of
    // one that has just ceased to exist; a larger start finds the other.
    let default_sigma: Vec<f64> = setup
        .elements
        .iter()
        .map(|e| if is_rate(e.law) { 1.0 } else { 0.1 })
        .collect();
    let mut starts: Vec<(Vec<f64>, [f64; 9])> = Vec::new();
    if let Some(s) = start.filter(|s| s.elements.len() == setup.elements.len()) {
        starts.push((
            s.elements.iter().map(|e| e.sigma.max(1e-12)).collect(),
            s.mean_x,
        ));
    }
    for factor in [1.0, 3.0, 10.0, 0.1] {
        starts.push((default_sigma.iter().map(|v| v * factor).collect(), static_x));
    }
    // The first unconverged attempt (for its reason) or, failing any, the first error.
    let mut fallback: Option<(Eval, Progress)> = None;
    let mut first_err: Option<StochasticError> = None;
    let mut evaluations = 0;
    for (restarts, (sigma0, mean0)) in starts.into_iter().enumerate() {
        match iterate(&setup, opts, sigma0, mean0) {
            Ok((cur, mut p)) => {
                evaluations += p.evaluations;
                if p.converged {
                    p.evaluations = evaluations;
                    p.restarts = restarts;
                    return finish(&setup, cur, static_x, p);
                }
                if fallback.is_none() {
                    fallback = Some((cur, p));
                }
            }
            Err(e) => {
                first_err.get_or_insert(e);
            }
        }
        if !opts.adaptive {
            break;
        }
    }
    match (fallback, first_err) {
        (Some((cur, mut p)), _) => {
            p.evaluations = evaluations;
            finish(&setup, cur, static_x, p)
        }
        (None, Some(e)) => Err(e),
        (None, None) => Err(StochasticError::Lyapunov("no start was tried".into())),
    }
}

/// The iteration of Fig. 7.1 from one start (see [`solve`]).
fn iterate(
    setup: &Setup,
    opts: &LinearizeOptions,
    start_sigma: Vec<f64>,
    start_mean: [f64; 9],
) -> Result<(Eval, Progress), StochasticError> {
    let n_el = setup.elements.len();
    // If the start has no stationary response, smaller σ's (closer to the static
    // stiffnesses).
    let mut start_sigma = start_sigma;
    let mut first = setup.evaluate(&start_sigma, start_mean);
    for _ in 0..3 {
        if first.is_ok() {
            break;
        }
        start_sigma.iter_mut().for_each(|s| *s *= 0.1);
        first = setup.evaluate(&start_sigma, start_mean);
    }
    let mut cur = match first {
        Ok(e) => e,
        Err(EvalFailure::System(e)) => return Err(e),
        Err(f) => return Err(StochasticError::Mean(f.describe())),
    };
    let mut sigma = start_sigma;
    let mut r = setup.residual(&sigma, &cur.g);
    let max_relax = opts.relaxation;
    let mut relax = max_relax;
    let logs = |v: &[f64]| -> Vec<f64> { v.iter().map(|s| s.max(1e-15).ln()).collect() };
    let mut history: Vec<(Vec<f64>, Vec<f64>)> = vec![(logs(&sigma), logs(&cur.g))];
    let mut recent: Vec<f64> = vec![r];
    let mut evaluations = 1usize;
    let mut rejected = 0usize;
    let mut converged = r < opts.tolerance;
    let mut reason: Option<String> = None;
    let mut stalled: Option<String> = None;
    while !converged {
        if evaluations >= opts.max_iterations {
            reason = Some(format!(
                "max_iterations ({}) reached with the σ residual at {r:e} (tolerance {:e})",
                opts.max_iterations, opts.tolerance
            ));
            break;
        }
        // Propose: Anderson on the history (plain relaxed step while it is one point long),
        // each log σ moved by at most MAX_LOG_STEP.
        let (x, _) = &history[history.len() - 1];
        let mut next = if opts.anderson_depth > 0 {
            anderson(&history, relax)
        } else {
            let (x, gx) = &history[history.len() - 1];
            (0..n_el).map(|i| x[i] + relax * (gx[i] - x[i])).collect()
        };
        for (nx, xv) in next.iter_mut().zip(x) {
            *nx = xv + (*nx - xv).clamp(-MAX_LOG_STEP, MAX_LOG_STEP);
        }
        let trial_sigma: Vec<f64> = next.iter().map(|v| v.exp()).collect();
        evaluations += 1;
        let step: Result<(Eval, f64), String> = match setup.evaluate(&trial_sigma, cur.mean) {
            Ok(e) => {
                let rt = setup.residual(&trial_sigma, &e.g);
                let worst = recent.iter().fold(0.0f64, |m, v| m.max(*v));
                if rt < worst || (!opts.adaptive && rt.is_finite()) {
                    Ok((e, rt))
                } else {
                    Err(format!("the σ residual grew from {r:e} to {rt:e}"))
                }
            }
            Err(f) => Err(f.describe()),
        };
        match step {
            Ok((e, rt)) => {
                if opts.adaptive {
                    if rt > r {
                        // The update grew: damp more, restart the acceleration from here.
                        relax = (relax * 0.5).max(MIN_RELAXATION);
                        history.clear();
                    } else {
                        relax = (relax * 2.0).min(max_relax);
                    }
                }
                sigma = trial_sigma;
                cur = e;
                r = rt;
                history.push((logs(&sigma), logs(&cur.g)));
                let keep = opts.anderson_depth.max(1) + 1;
                if history.len() > keep {
                    history.drain(..history.len() - keep);
                }
                recent.push(r);
                if recent.len() > 5 {
                    recent.remove(0);
                }
                converged = r < opts.tolerance;
            }
            Err(why) if !opts.adaptive => {
                reason = Some(format!("at the fixed relaxation {relax}: {why}"));
                break;
            }
            Err(why) => {
                rejected += 1;
                history = vec![(logs(&sigma), logs(&cur.g))];
                if relax <= NEWTON_SWITCH {
                    stalled = Some(why);
                    break;
                }
                relax = (relax * 0.5).max(MIN_RELAXATION);
            }
        }
    }
    if let Some(why) = stalled {
        // No relaxation makes progress: the fixed point repels the iteration along some
        // direction (e.g. near a jump of the RMS with speed). Newton's method on the residual
        // does not care.
        let mut state = NewtonState {
            sigma,
            cur,
            residual: r,
            evaluations,
        };
        match newton(setup, opts, &mut state) {
            Ok(()) => converged = true,
            Err(newton_why) => {
                reason = Some(format!(
                    "no relaxation down to {NEWTON_SWITCH} made progress from the σ residual \
                     {r:e} (last attempt: {why}), and Newton's method stopped at the residual \
                     {:e}: {newton_why}",
                    state.residual
                ))
            }
        }
        NewtonState {
            sigma: _,
            cur,
            residual: r,
            evaluations,
        } = state;
    }
    Ok((
        cur,
        Progress {
            evaluations,
            rejected,
            restarts: 0,
            converged,
            residual: r,
            relaxation: relax,
            reason,
        },
    ))
}

/// How the iteration ended.
pub(super) struct Progress {
    pub(super) evaluations: usize,
    pub(super) rejected: usize,
    pub(super) restarts: usize,
    pub(super) converged: bool,
    pub(super) residual: f64,
    pub(super) relaxation: f64,
    pub(super) reason: Option<String>,
}

/// One Anderson step from the history of (x_i, g(x_i)): minimize the mixed residual over the
/// last differences and damp by `relax`.
fn anderson(history: &[(Vec<f64>, Vec<f64>)], relax: f64) -> Vec<f64> {
    let (x, gx) = history
        .last()
        .map(|(a, b)| (a.clone(), b.clone()))
        .unwrap_or_default();
    let n = x.len();
    let f: Vec<f64> = (0..n).map(|i| gx[i] - x[i]).collect();
    let m = history.len().saturating_sub(1);
    let plain: Vec<f64> = (0..n).map(|i| x[i] + relax * f[i]).collect();
    if m == 0 {
        return plain;
    }
    let mut df = DMatrix::<f64>::zeros(n, m);
    let mut dg = DMatrix::<f64>::zeros(n, m);
    for j in 0..m {
        let (x0, g0) = &history[j];
        let (x1, g1) = &history[j + 1];
        for i in 0..n {
            df[(i, j)] = (g1[i] - x1[i]) - (g0[i] - x0[i]);
            dg[(i, j)] = g1[i] - g0[i];
        }
    }
    let fv = DVector::from_row_slice(&f);
    let Ok(gamma) = df.clone().svd(true, true).solve(&fv, 1e-10) else {
        return plain;
    };
    let dx = &df * &gamma;
    let dgg = &dg * &gamma;
    let out: Vec<f64> = (0..n)
        .map(|i| {
            let xg = gx[i] - dgg[i];
            let xa = x[i] - (dgg[i] - dx[i]);
            // Damped Anderson: (1−β)·(x − ΔXγ) + β·(g − ΔGγ), with ΔX = ΔG − ΔF.
            (1.0 - relax) * xa + relax * xg
        })
        .collect();
    if out.iter().all(|v| v.is_finite()) {
        out
    } else {
        plain
    }
}
