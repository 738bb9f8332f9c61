//! Pseudo-arclength continuation of the periodic response in speed.

use std::sync::atomic::AtomicBool;

use nalgebra::{DMatrix, DVector};
use serde::Serialize;

use crate::error::StudyError;

use super::bifurcation::{locate, test_value, Test};
use super::map::PoincareMap;
use super::monodromy::{
    floquet_with, linearize, lstsq, neutral_directions, with_rows, Linearization,
};
use super::shooting::{steady_orbit, ModelAt, Orbit};
use super::{PeriodicModel, ShootingOptions, Solved};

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
pub(super) fn tangent(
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
pub(super) struct Continuer<'a, M: PeriodicModel> {
    at: &'a dyn ModelAt<M>,
    opts: ShootingOptions,
    scale: Scale,
    cancel: &'a AtomicBool,
    runs: u64,
    /// Speed increment of the ∂φ/∂v column [mph].
    dv: f64,
}

/// A corrected point with its linearization.
pub(super) struct Corrected<D> {
    pub(super) orbit: Orbit<D>,
    pub(super) jx: DMatrix<f64>,
    pub(super) nd: Vec<DVector<f64>>,
    pub(super) u: DVector<f64>,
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
    pub(super) fn point(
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
