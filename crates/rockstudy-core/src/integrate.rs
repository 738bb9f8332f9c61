//! Time integration of hybrid (piecewise-smooth, mode-switching) systems:
//! fixed-step classical RK4 (the seed's method) and adaptive Dormand–Prince 5(4)
//! with error control and location of switching events in time.
//!
//! A model exposes its right-hand side, event functions whose sign changes mark
//! contact switches, and a discrete `update` that applies a switch (possibly
//! changing the state dimension). The integrator knows nothing about vehicles.

use std::sync::atomic::{AtomicBool, Ordering};

use crate::error::StudyError;

/// A piecewise-smooth ODE y' = f(t, y) with discrete mode switches.
pub trait HybridSystem {
    /// Right-hand side in the current mode; `dy.len() == y.len()`.
    fn rhs(&self, t: f64, y: &[f64], dy: &mut [f64]);
    /// Event functions in the current mode; a sign change over a step is a switch to locate.
    fn events(&self, t: f64, y: &[f64], out: &mut Vec<f64>);
    /// Apply discrete updates at the end of a step or at a located event.
    /// May change the mode and map (and resize) `y`. Returns true if anything changed.
    fn update(&mut self, t: f64, y: &mut Vec<f64>) -> bool;
    /// The first instant after `t` at which the input is not smooth (a rail-velocity kink
    /// at a joint); steps end there so that no stage straddles it. None = no such instant.
    fn next_stop(&self, _t: f64) -> Option<f64> {
        None
    }
}

/// Integration settings.
#[derive(Debug, Clone, Copy)]
pub enum Scheme {
    /// Classical RK4 with fixed step `h` [s]; switching events are located inside the step
    /// to [`rk4_event_tol`]`(h)` (a step to the event, then back onto the grid) and steps end
    /// at input kinks.
    Rk4 { h: f64 },
    /// Dormand–Prince 5(4) with tolerances; switches located to `event_tol` [s].
    Dopri5 {
        rtol: f64,
        atol: f64,
        h_max: f64,
        event_tol: f64,
    },
}

/// Statistics of one integration.
#[derive(
    Debug, Clone, Copy, Default, serde::Serialize, serde::Deserialize, schemars::JsonSchema,
)]
pub struct Stats {
    pub steps: u64,
    pub rejected: u64,
    pub rhs_evaluations: u64,
    pub events_located: u64,
}

/// Work space of one integrator, reused between steps.
struct Work {
    k: Vec<Vec<f64>>,
    tmp: Vec<f64>,
    y_new: Vec<f64>,
    err: Vec<f64>,
}

impl Work {
    fn new(n: usize, stages: usize) -> Self {
        Self {
            k: vec![vec![0.0; n]; stages],
            tmp: vec![0.0; n],
            y_new: vec![0.0; n],
            err: vec![0.0; n],
        }
    }

    fn resize(&mut self, n: usize) {
        for k in &mut self.k {
            k.resize(n, 0.0);
        }
        self.tmp.resize(n, 0.0);
        self.y_new.resize(n, 0.0);
        self.err.resize(n, 0.0);
    }
}

fn rk4_step<S: HybridSystem>(sys: &S, t: f64, y: &[f64], h: f64, w: &mut Work) {
    let [k1, k2, k3, k4, ..] = &mut w.k[..] else {
        unreachable!("the work space has seven stages")
    };
    let tmp = &mut w.tmp;
    sys.rhs(t, y, k1);
    for ((o, yi), ki) in tmp.iter_mut().zip(y).zip(k1.iter()) {
        *o = yi + 0.5 * h * ki;
    }
    sys.rhs(t + 0.5 * h, tmp, k2);
    for ((o, yi), ki) in tmp.iter_mut().zip(y).zip(k2.iter()) {
        *o = yi + 0.5 * h * ki;
    }
    sys.rhs(t + 0.5 * h, tmp, k3);
    for ((o, yi), ki) in tmp.iter_mut().zip(y).zip(k3.iter()) {
        *o = yi + h * ki;
    }
    sys.rhs(t + h, tmp, k4);
    let h6 = h / 6.0;
    for (i, o) in w.y_new.iter_mut().enumerate() {
        *o = y[i] + h6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
}

// Dormand–Prince 5(4) tableau.
const C: [f64; 7] = [0.0, 0.2, 0.3, 0.8, 8.0 / 9.0, 1.0, 1.0];
const A: [[f64; 6]; 7] = [
    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.2, 0.0, 0.0, 0.0, 0.0, 0.0],
    [3.0 / 40.0, 9.0 / 40.0, 0.0, 0.0, 0.0, 0.0],
    [44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0, 0.0, 0.0, 0.0],
    [
        19372.0 / 6561.0,
        -25360.0 / 2187.0,
        64448.0 / 6561.0,
        -212.0 / 729.0,
        0.0,
        0.0,
    ],
    [
        9017.0 / 3168.0,
        -355.0 / 33.0,
        46732.0 / 5247.0,
        49.0 / 176.0,
        -5103.0 / 18656.0,
        0.0,
    ],
    [
        35.0 / 384.0,
        0.0,
        500.0 / 1113.0,
        125.0 / 192.0,
        -2187.0 / 6784.0,
        11.0 / 84.0,
    ],
];
// 5th-order weights = A[6]; error = 5th − 4th order.
const E: [f64; 7] = [
    71.0 / 57600.0,
    0.0,
    -71.0 / 16695.0,
    71.0 / 1920.0,
    -17253.0 / 339200.0,
    22.0 / 525.0,
    -1.0 / 40.0,
];

/// One Dormand–Prince step; returns the scaled error norm (≤ 1 accepts).
fn dopri_step<S: HybridSystem>(
    sys: &S,
    t: f64,
    y: &[f64],
    h: f64,
    rtol: f64,
    atol: f64,
    w: &mut Work,
) -> f64 {
    let n = y.len();
    for s in 0..7 {
        for i in 0..n {
            let mut acc = y[i];
            for j in 0..s {
                acc += h * A[s][j] * w.k[j][i];
            }
            w.tmp[i] = acc;
        }
        // Stage 7 is evaluated at the 5th-order solution (A[6] are its weights).
        sys.rhs(t + C[s] * h, &w.tmp, &mut w.k[s]);
    }
    for i in 0..n {
        let mut acc = y[i];
        for j in 0..6 {
            acc += h * A[6][j] * w.k[j][i];
        }
        w.y_new[i] = acc;
        let mut e = 0.0;
        for j in 0..7 {
            e += h * E[j] * w.k[j][i];
        }
        w.err[i] = e;
    }
    let mut sum = 0.0;
    for i in 0..n {
        let sc = atol + rtol * y[i].abs().max(w.y_new[i].abs());
        let r = w.err[i] / sc;
        sum += r * r;
    }
    (sum / n.max(1) as f64).sqrt()
}

/// Time tolerance of event location in an RK4 step of length `h`.
pub fn rk4_event_tol(h: f64) -> f64 {
    (1e-4 * h).max(1e-10)
}

/// Sign change between two event values (a value exactly 0 belongs to neither side, so a
/// function that starts a phase at 0 does not re-trigger at once).
#[inline]
fn crossed(a: f64, b: f64) -> bool {
    (a > 0.0 && b < 0.0) || (a < 0.0 && b > 0.0)
}

fn any_crossed(old: &[f64], new: &[f64]) -> bool {
    old.len() == new.len() && old.iter().zip(new).any(|(a, b)| crossed(*a, *b))
}

/// Locate the earliest sign change of the event functions in a step of length `h`:
/// `probe(τ, out)` integrates the step to length τ and writes the event values there.
/// Illinois-modified regula falsi on the earliest crossing function, bracketing every
/// function (a function crossing earlier takes the lead). Returns the step length just
/// past the first crossing, within `tol`, and whether the last probe was taken there (then
/// the caller's step state is already the one at that length).
fn locate(
    mut probe: impl FnMut(f64, &mut Vec<f64>),
    h: f64,
    ev_start: &[f64],
    ev_end: &[f64],
    tol: f64,
) -> (f64, bool) {
    let (mut lo, mut hi) = (0.0, h);
    let mut f_lo = ev_start.to_vec();
    let mut f_hi = ev_end.to_vec();
    let (mut w_lo, mut w_hi) = (1.0, 1.0);
    let mut side = 0i8;
    let mut buf = Vec::with_capacity(f_lo.len());
    let mut iters = 0;
    while hi - lo > tol && iters < 100 {
        iters += 1;
        let mut est = hi;
        for (a, b) in f_lo.iter().zip(&f_hi) {
            if crossed(*a, *b) {
                let (a, b) = (a * w_lo, b * w_hi);
                let x = lo + (hi - lo) * a / (a - b);
                if x.is_finite() {
                    est = est.min(x);
                }
            }
        }
        // Stay inside the bracket; bisect when the secant makes no progress.
        let c = if iters > 30 || !(est > lo && est < hi) {
            0.5 * (lo + hi)
        } else {
            est.clamp(lo + 0.25 * tol, hi - 0.25 * tol)
        };
        probe(c, &mut buf);
        if any_crossed(&f_lo, &buf) {
            hi = c;
            f_hi.clone_from(&buf);
            // `lo` kept twice: halve its weight (Illinois), so the bracket closes from both sides.
            w_lo = if side == 1 { w_lo * 0.5 } else { 1.0 };
            w_hi = 1.0;
            side = 1;
        } else {
            lo = c;
            f_lo.clone_from(&buf);
            w_hi = if side == -1 { w_hi * 0.5 } else { 1.0 };
            w_lo = 1.0;
            side = -1;
        }
    }
    (hi, side == 1)
}

/// Cubic Hermite interpolant of one step from its end values and slopes (local error
/// O(h⁴), enough to place a switch within the RK4 event tolerance).
struct Hermite {
    h: f64,
    y0: Vec<f64>,
    f0: Vec<f64>,
    y1: Vec<f64>,
    f1: Vec<f64>,
}

impl Hermite {
    fn new<S: HybridSystem>(sys: &S, t: f64, y0: &[f64], f0: &[f64], h: f64, y1: &[f64]) -> Self {
        let mut f1 = vec![0.0; y1.len()];
        sys.rhs(t + h, y1, &mut f1);
        Self {
            h,
            y0: y0.to_vec(),
            f0: f0.to_vec(),
            y1: y1.to_vec(),
            f1,
        }
    }

    fn at(&self, tau: f64, out: &mut [f64]) {
        let s = tau / self.h;
        let (s2, s3) = (s * s, s * s * s);
        let h00 = 2.0 * s3 - 3.0 * s2 + 1.0;
        let h10 = (s3 - 2.0 * s2 + s) * self.h;
        let h01 = -2.0 * s3 + 3.0 * s2;
        let h11 = (s3 - s2) * self.h;
        for (i, o) in out.iter_mut().enumerate() {
            *o = h00 * self.y0[i] + h10 * self.f0[i] + h01 * self.y1[i] + h11 * self.f1[i];
        }
    }
}

/// Upper bound on events located in a row without the time moving by more than the event
/// tolerance; past it the integrator takes whole steps (a Zeno guard).
const MAX_STALLED_EVENTS: u32 = 64;

/// Integrate from `t0` to `t_end`, calling `observe(t, y, sys)` after every accepted step
/// (and once at `t0`). Checks `cancel` every few hundred steps.
pub fn integrate<S: HybridSystem>(
    sys: &mut S,
    y0: Vec<f64>,
    t0: f64,
    t_end: f64,
    scheme: Scheme,
    cancel: &AtomicBool,
    mut observe: impl FnMut(f64, &[f64], &S),
) -> Result<(Vec<f64>, Stats), StudyError> {
    let mut y = y0;
    let mut t = t0;
    let mut stats = Stats::default();
    let mut w = Work::new(y.len(), 7);
    sys.update(t, &mut y);
    w.resize(y.len());
    observe(t, &y, sys);
    let mut ev_old = Vec::new();
    let mut ev_new = Vec::new();
    let mut ev_tau = Vec::new();
    sys.events(t, &y, &mut ev_old);
    let mut stalled = 0u32;
    match scheme {
        Scheme::Rk4 { h } => {
            let event_tol = rk4_event_tol(h);
            let n_steps = ((t_end - t0) / h).round().max(0.0) as u64;
            let mut i = 0u64;
            while i < n_steps {
                if stats.steps % 512 == 0 && cancel.load(Ordering::Relaxed) {
                    return Err(StudyError::Cancelled);
                }
                let grid = t0 + (i + 1) as f64 * h;
                // End the step at an input kink inside it.
                let mut t_next = grid;
                if let Some(s) = sys.next_stop(t) {
                    if s > t + event_tol && s < grid - event_tol {
                        t_next = s;
                    }
                }
                let mut step = t_next - t;
                rk4_step(sys, t, &y, step, &mut w);
                stats.rhs_evaluations += 4;
                sys.events(t_next, &w.y_new, &mut ev_new);
                let mut located = false;
                if any_crossed(&ev_old, &ev_new) && step > event_tol && stalled < MAX_STALLED_EVENTS
                {
                    located = true;
                    let y_start = y.clone();
                    // First on the step's cubic Hermite interpolant (one right-hand side at
                    // the step's end instead of a re-integrated step per probe), then the
                    // true step to the located time; only when that step has not crossed
                    // yet (the interpolant's root late by more than the tolerance) are the
                    // probes re-integrated.
                    let dense = Hermite::new(sys, t, &y_start, &w.k[0], step, &w.y_new);
                    stats.rhs_evaluations += 1;
                    let mut y_tau = y_start.clone();
                    let (mut tau, _) = locate(
                        |tau, out| {
                            dense.at(tau, &mut y_tau);
                            sys.events(t + tau, &y_tau, out);
                        },
                        step,
                        &ev_old,
                        &ev_new,
                        event_tol,
                    );
                    if tau < step {
                        rk4_step(sys, t, &y_start, tau, &mut w);
                        stats.rhs_evaluations += 4;
                        sys.events(t + tau, &w.y_new, &mut ev_tau);
                        if !any_crossed(&ev_old, &ev_tau) {
                            let mut evals = 0u64;
                            let (exact, at_exact) = locate(
                                |tau, out| {
                                    rk4_step(sys, t, &y_start, tau, &mut w);
                                    evals += 4;
                                    sys.events(t + tau, &w.y_new, out);
                                },
                                step,
                                &ev_old,
                                &ev_new,
                                event_tol,
                            );
                            stats.rhs_evaluations += evals;
                            tau = exact;
                            if !at_exact {
                                rk4_step(sys, t, &y_start, tau, &mut w);
                                stats.rhs_evaluations += 4;
                            }
                        }
                        step = tau;
                        t_next = t + tau;
                    }
                    stats.events_located += 1;
                    stalled = if tau <= event_tol { stalled + 1 } else { 0 };
                } else {
                    stalled = 0;
                }
                let on_grid = t_next == grid;
                t = t_next;
                std::mem::swap(&mut y, &mut w.y_new);
                let changed = sys.update(t, &mut y);
                if changed {
                    w.resize(y.len());
                }
                check_finite(t, &y)?;
                stats.steps += 1;
                if changed || located {
                    sys.events(t, &y, &mut ev_old);
                } else {
                    // Nothing switched: the values at the step end still hold.
                    std::mem::swap(&mut ev_old, &mut ev_new);
                }
                observe(t, &y, sys);
                if on_grid || step <= 0.0 {
                    i += 1;
                }
            }
        }
        Scheme::Dopri5 {
            rtol,
            atol,
            h_max,
            event_tol,
        } => {
            let mut h = (h_max * 0.1).min(1e-3);
            let h_min = 1e-12_f64.max((t_end - t0) * 1e-14);
            while t < t_end - h_min {
                if stats.steps % 256 == 0 && cancel.load(Ordering::Relaxed) {
                    return Err(StudyError::Cancelled);
                }
                h = h.min(t_end - t).min(h_max);
                // End the step at an input kink inside it; the proposed step is kept for
                // the step after.
                let h_proposed = h;
                let mut at_stop = false;
                if let Some(s) = sys.next_stop(t) {
                    if s > t + event_tol && s < t + h {
                        h = s - t;
                        at_stop = true;
                    }
                }
                let err = dopri_step(sys, t, &y, h, rtol, atol, &mut w);
                stats.rhs_evaluations += 7;
                if !(err <= 1.0) {
                    stats.rejected += 1;
                    let fac = if err.is_finite() {
                        (0.9 * err.powf(-0.2)).clamp(0.1, 0.9)
                    } else {
                        0.1
                    };
                    h = h.min(h_proposed) * fac;
                    if h < h_min {
                        return Err(StudyError::Numerical(format!(
                            "adaptive step size fell below {h_min:e} s at t = {t:.6} s"
                        )));
                    }
                    continue;
                }
                // Accepted: look for switching events over [t, t + h].
                sys.events(t + h, &w.y_new, &mut ev_new);
                let mut h_taken = h;
                if any_crossed(&ev_old, &ev_new) && h > event_tol && stalled < MAX_STALLED_EVENTS {
                    let y_start = y.clone();
                    let mut evals = 0u64;
                    let (tau, at_tau) = locate(
                        |tau, out| {
                            dopri_step(sys, t, &y_start, tau, rtol, atol, &mut w);
                            evals += 7;
                            sys.events(t + tau, &w.y_new, out);
                        },
                        h,
                        &ev_old,
                        &ev_new,
                        event_tol,
                    );
                    stats.rhs_evaluations += evals;
                    if tau < h {
                        if !at_tau {
                            dopri_step(sys, t, &y_start, tau, rtol, atol, &mut w);
                            stats.rhs_evaluations += 7;
                        }
                        h_taken = tau;
                    }
                    stats.events_located += 1;
                    stalled = if tau <= event_tol { stalled + 1 } else { 0 };
                } else {
                    stalled = 0;
                }
                t += h_taken;
                std::mem::swap(&mut y, &mut w.y_new);
                if sys.update(t, &mut y) {
                    w.resize(y.len());
                }
                check_finite(t, &y)?;
                stats.steps += 1;
                sys.events(t, &y, &mut ev_old);
                observe(t, &y, sys);
                let fac = if err > 0.0 {
                    (0.9 * err.powf(-0.2)).clamp(0.2, 5.0)
                } else {
                    5.0
                };
                if h_taken < h {
                    // After an event the dynamics change: restart cautiously.
                    h = (h * 0.5).max(event_tol * 10.0);
                } else if at_stop {
                    h = h_proposed;
                } else {
                    h *= fac;
                }
            }
        }
    }
    Ok((y, stats))
}

fn check_finite(t: f64, y: &[f64]) -> Result<(), StudyError> {
    if y.iter().all(|v| v.is_finite() && v.abs() < 1e12) {
        Ok(())
    } else {
        Err(StudyError::Numerical(format!(
            "the solution diverged at t = {t:.4} s (reduce the step or the friction width)"
        )))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Harmonic oscillator x'' = −x.
    struct Osc;
    impl HybridSystem for Osc {
        fn rhs(&self, _t: f64, y: &[f64], dy: &mut [f64]) {
            dy[0] = y[1];
            dy[1] = -y[0];
        }
        fn events(&self, _t: f64, _y: &[f64], out: &mut Vec<f64>) {
            out.clear();
        }
        fn update(&mut self, _t: f64, _y: &mut Vec<f64>) -> bool {
            false
        }
    }

    #[test]
    fn rk4_is_fourth_order() {
        let never = AtomicBool::new(false);
        let err = |h: f64| {
            let (y, _) = integrate(
                &mut Osc,
                vec![1.0, 0.0],
                0.0,
                1.0,
                Scheme::Rk4 { h },
                &never,
                |_, _, _| {},
            )
            .unwrap();
            (y[0] - 1f64.cos()).abs()
        };
        let ratio = err(0.02) / err(0.01);
        assert!((ratio - 16.0).abs() < 1.0, "ratio {ratio}");
    }

    #[test]
    fn dopri5_meets_its_tolerance() {
        let never = AtomicBool::new(false);
        let scheme = Scheme::Dopri5 {
            rtol: 1e-9,
            atol: 1e-12,
            h_max: 0.5,
            event_tol: 1e-9,
        };
        let (y, stats) = integrate(
            &mut Osc,
            vec![1.0, 0.0],
            0.0,
            10.0,
            scheme,
            &never,
            |_, _, _| {},
        )
        .unwrap();
        assert!((y[0] - 10f64.cos()).abs() < 1e-7);
        assert!(stats.steps < 2000);
    }

    /// A ball bouncing on the floor: the event (height crossing zero) must be located.
    struct Ball {
        bounces: u32,
    }
    impl HybridSystem for Ball {
        fn rhs(&self, _t: f64, y: &[f64], dy: &mut [f64]) {
            dy[0] = y[1];
            dy[1] = -9.81;
        }
        fn events(&self, _t: f64, y: &[f64], out: &mut Vec<f64>) {
            out.clear();
            out.push(y[0]);
        }
        fn update(&mut self, _t: f64, y: &mut Vec<f64>) -> bool {
            if y[0] <= 0.0 && y[1] < 0.0 {
                y[0] = 0.0;
                y[1] = -y[1];
                self.bounces += 1;
                true
            } else {
                false
            }
        }
    }

    #[test]
    fn dopri5_locates_events_in_time() {
        let never = AtomicBool::new(false);
        let mut ball = Ball { bounces: 0 };
        let scheme = Scheme::Dopri5 {
            rtol: 1e-9,
            atol: 1e-12,
            h_max: 0.1,
            event_tol: 1e-10,
        };
        let mut first_bounce = None;
        integrate(
            &mut ball,
            vec![1.0, 0.0],
            0.0,
            0.5,
            scheme,
            &never,
            |t, _, s: &Ball| {
                if s.bounces == 1 && first_bounce.is_none() {
                    first_bounce = Some(t);
                }
            },
        )
        .unwrap();
        let exact = (2.0 / 9.81f64).sqrt();
        assert!(
            (first_bounce.unwrap() - exact).abs() < 1e-8,
            "{first_bounce:?}"
        );
    }

    #[test]
    fn a_raised_cancel_flag_stops_the_run() {
        let cancel = AtomicBool::new(true);
        let r = integrate(
            &mut Osc,
            vec![1.0, 0.0],
            0.0,
            100.0,
            Scheme::Rk4 { h: 0.01 },
            &cancel,
            |_, _, _| {},
        );
        assert!(matches!(r, Err(StudyError::Cancelled)));
    }
}
