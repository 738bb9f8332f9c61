//! Pseudo-arclength continuation of the periodic response in speed.

use std::sync::atomic::AtomicBool;

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::error::StudyError;

use super::bifurcation::{locate, locate_fold, test_value, Test};
use super::corrector::{neutral_of, tangent, Continuer, Scale};
use super::monodromy::floquet_with;
use super::shooting::{settle_from, steady_orbit, ModelAt, Orbit};
use super::{PeriodicModel, ShootingOptions};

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
    /// Runs of one period the corrector may make (trial steps included) before the step
    /// is cut.
    pub max_corrector: u32,
    /// Bifurcations are located until the bracket's speeds are this close [mph].
    pub locate_tol_mph: f64,
    /// Forcing periods of the start run at `from`.
    pub start_periods: u32,
    /// Forward-difference increment of the continuation's Jacobians [weighted in]: a
    /// secant scale, far above the shooting's 1e-7 (see `continue_curve`).
    pub jacobian_step_in: f64,
    /// The corrector accepts a point when its weighted shooting residual is below this
    /// [in] (see `continue_curve`).
    pub corrector_tol_in: f64,
    /// `stable_branches`: trace the unstable middle branch by edge tracking too.
    pub middle_branch: bool,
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
            max_corrector: 20,
            locate_tol_mph: 0.02,
            start_periods: 40,
            jacobian_step_in: 1e-4,
            corrector_tol_in: 1e-4,
            middle_branch: true,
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

/// What a bifurcation is (the JSON names are snake_case).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum BifurcationKind {
    /// A branch ends: the speed turns on the curve, or (non-smooth) the stable branch
    /// followed in speed has no orbit beyond the bracket.
    Fold,
    PeriodDoubling,
    NeimarkSacker,
    /// A real multiplier through +1 where the speed keeps its direction.
    BranchPoint,
}

/// A bifurcation located between two points of the curve.
#[derive(Debug, Clone, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Bifurcation {
    /// "fold", "period_doubling", "neimark_sacker" or "branch_point" (a real multiplier
    /// through +1 where the speed keeps its direction).
    #[serde(rename = "type")]
    pub kind: BifurcationKind,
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

/// Speed step [mph] between the friction-locked responses below the curve's start.
pub const LOCKED_STEP_MPH: f64 = 0.5;

/// Forcing periods run from the previous friction-locked orbit before shooting at the next
/// speed (the shooting does the rest; the sweep carries its state from speed to speed the
/// same way).
const LOCKED_SETTLE_PERIODS: u32 = 4;

/// Corrector runs of a step at or below which the next step grows.
const EASY_RUNS: u32 = 5;

/// What the loop keeps of each point besides the reported orbit.
pub(super) struct Local<D> {
    pub(super) u: DVector<f64>,
    pub(super) jx: DMatrix<f64>,
    pub(super) nd: Vec<DVector<f64>>,
    pub(super) tau: DVector<f64>,
    pub(super) d: D,
}

/// Pseudo-arclength continuation of the periodic response in speed, from the settled
/// response at `copts.from` (or the first speed above whose response slips); bifurcations
/// are located after the curve is traced.
///
/// Each step: predictor along the tangent, Newton–Broyden corrector from the last point's
/// finite-difference Jacobian (one run per iteration), then one finite-difference
/// linearization at the accepted point (n + 2 runs, in parallel) for its multipliers and as
/// the next step's Jacobian. A point is accepted whenever the residual converges and the
/// chord keeps the direction — the curve is piecewise smooth, so a turn of the linearized
/// tangent at a kink is not a reason to cut the step.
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
    let mut locked: Vec<Orbit<M::Discrete>> = Vec::new();
    let mut v0 = copts.from;
    let mut o = steady_orbit(at, v0, copts.start_periods, opts, cancel)?;
    let n = o.y0.len();
    let shoot_runs = |o: &Orbit<M::Discrete>| (n as u64 + 1) * (o.iterations as u64 + 1);
    let mut runs = copts.start_periods as u64 + shoot_runs(&o);
    loop {
        progress(locked.len() + 1);
        if o.floquet.neutral_directions == 0 {
            break;
        }
        let (y, d) = (o.y0.clone(), o.discrete);
        locked.push(o);
        v0 += LOCKED_STEP_MPH;
        if v0 > copts.to {
            return Ok(Curve {
                kinks: 0,
                locked,
                points: vec![],
                bifurcations: vec![],
                stop: "friction-locked over the whole range".into(),
                flow_runs: runs,
            });
        }
        o = settle_from(at, v0, y, d, LOCKED_SETTLE_PERIODS, opts, cancel)?;
        runs += LOCKED_SETTLE_PERIODS as u64 + shoot_runs(&o);
    }
    let start = o;
    let (m0, om0) = at.at(v0)?;
    let mut c = Continuer {
        at,
        opts: ShootingOptions {
            fd_step_in: copts.jacobian_step_in,
            ..*opts
        },
        scale: Scale {
            w: m0.weights(n, om0),
        },
        cancel,
        runs,
        dv: 1e-4,
        tol: copts.corrector_tol_in,
    };
    let u0 = c.scale.up(&start.y0, v0);
    let (_, jx0) = c.lin_at(&u0, start.discrete)?;
    let mut e_v = DVector::zeros(n + 1);
    e_v[n] = 1.0;
    let nd0 = neutral_of(&jx0);
    let tau0 = tangent(&jx0, &nd0, &e_v)?;
    let mut start = start;
    start.floquet = floquet_with(&start.monodromy, nd0.len());
    let d0 = start.discrete;
    let mut points = vec![CurvePoint {
        orbit: start,
        tangent: tau0.as_slice().to_vec(),
        s: 0.0,
        at_kink: false,
    }];
    let mut local = vec![Local {
        u: u0,
        jx: jx0,
        nd: nd0,
        tau: tau0,
        d: d0,
    }];
    let mut step = copts.initial_step;
    let stop;
    loop {
        if cancel.load(std::sync::atomic::Ordering::Relaxed) {
            return Err(StudyError::Cancelled);
        }
        if points.len() >= copts.max_points {
            stop = format!("reached max_points ({})", copts.max_points);
            break;
        }
        let last = &local[local.len() - 1];
        let pred = &last.u + &last.tau * step;
        let sol = c.broyden(
            &pred,
            &last.tau,
            &last.jx,
            &last.nd,
            last.d,
            copts.max_corrector,
        )?;
        // The corrected point must lie ahead (the chord within ~75° of the predictor) and
        // not farther from the prediction than twice the step: else the corrector jumped
        // to another part of the curve. Turns below that are accepted: at the scale of
        // 1e-3 the curve is jagged (a kink at every change of the event sequence), so the
        // chord's direction says little about the step's quality.
        let big = step > 2.0 * copts.min_step;
        let sol = sol.filter(|s| {
            let chord = &s.u - &last.u;
            let len = chord.norm();
            let ahead = len > 0.0 && chord.dot(&last.tau) >= 0.25 * len;
            !big || (ahead && (&s.u - &pred).norm() <= 2.0 * step)
        });
        let got = match sol {
            Some(s) => c.point_at(s.u, s.d, s.runs)?,
            None => None,
        };
        let Some(p) = got else {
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
        let chord = &p.u - &last.u;
        let ds = chord.norm();
        let dir = if ds > 0.0 {
            chord / ds
        } else {
            last.tau.clone()
        };
        // The linearized tangent, unless the point sits on a kink where it points
        // elsewhere: then the chord (a secant predictor).
        let t_fd = tangent(&p.jx, &p.nd, &dir)?;
        let tau_new = if t_fd.dot(&dir) > 0.5 { t_fd } else { dir };
        let s_prev = points[points.len() - 1].s;
        let runs_here = p.orbit.iterations;
        let v = p.orbit.speed_mph;
        let locked_here = !p.nd.is_empty();
        points.push(CurvePoint {
            orbit: p.orbit,
            tangent: tau_new.as_slice().to_vec(),
            s: s_prev + ds,
            at_kink: false,
        });
        local.push(Local {
            u: p.u,
            jx: p.jx,
            nd: p.nd,
            tau: tau_new,
            d: points[points.len() - 1].orbit.discrete,
        });
        progress(locked.len() + points.len());
        step = (step
            * match runs_here {
                0..=EASY_RUNS => 1.6,
                6..=8 => 1.2,
                9..=11 => 1.0,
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
    let (bifurcations, kinks) = bifurcations(&mut c, &mut points, &local, copts)?;
    Ok(Curve {
        kinks,
        locked,
        points,
        bifurcations,
        stop,
        flow_runs: c.runs,
    })
}

/// The bifurcations of a traced curve: folds where the speed turns (located by parabolas
/// through corrected points), and sign changes of the multiplier tests between
/// neighbouring points whose Jacobians are both derivatives (located by secant).
fn bifurcations<M: PeriodicModel>(
    c: &mut Continuer<M>,
    points: &mut [CurvePoint<M::Discrete>],
    local: &[Local<M::Discrete>],
    copts: &ContinuationOptions,
) -> Result<(Vec<Bifurcation>, usize), StudyError> {
    let speed = |k: usize| points[k].orbit.speed_mph;
    // A fold at point k: the speed turns between the chords k−1 → k and k → k+1 (robust
    // at kinks, where the linearized tangent may point anywhere).
    let turns: Vec<usize> = (1..points.len().saturating_sub(1))
        .filter(|&k| (speed(k) - speed(k - 1)) * (speed(k + 1) - speed(k)) < 0.0)
        .collect();
    let mut bifs = Vec::new();
    for &k in &turns {
        if let Some(b) = locate_fold(c, local, k, copts)? {
            bifs.push(b);
        }
    }
    // Two folds a few points apart within the location tolerance are a zigzag of the
    // curve across a kink (a change of the event sequence), not turning points: both
    // are dropped.
    let tol = copts.locate_tol_mph.max(0.01);
    let mut keep = vec![true; bifs.len()];
    for i in 0..bifs.len() {
        for j in i + 1..bifs.len() {
            let (a, b) = (&bifs[i], &bifs[j]);
            if keep[i]
                && keep[j]
                && b.after <= a.after + 3
                && (a.speed_mph - b.speed_mph).abs() < 2.0 * tol
            {
                keep[i] = false;
                keep[j] = false;
            }
        }
    }
    let mut kept = keep.iter();
    bifs.retain(|_| *kept.next().unwrap_or(&true));
    let near_fold = |k: usize| turns.iter().any(|&f| f + 1 >= k && f <= k + 2);
    let mut kinks = 0;
    for k in 0..points.len().saturating_sub(1) {
        for test in [Test::RealPositive, Test::RealNegative, Test::Complex] {
            let (la, lb) = (&local[k], &local[k + 1]);
            let a = test_value(test, &points[k].orbit.floquet);
            let b = test_value(test, &points[k + 1].orbit.floquet);
            // At a fold a real multiplier passes +1 too: one event.
            if a * b >= 0.0 || (test == Test::RealPositive && near_fold(k)) {
                continue;
            }
            // A multiplier jump at a kink of the map is not a bifurcation: both ends'
            // Jacobians must be derivatives.
            let smooth_a = c.smooth_at(&la.u, la.d, &la.jx)?;
            let smooth_b = c.smooth_at(&lb.u, lb.d, &lb.jx)?;
            if !smooth_b {
                points[k + 1].at_kink = true;
                points[k + 1].orbit.floquet.stable = points[k].orbit.floquet.stable;
            }
            if !(smooth_a && smooth_b) {
                kinks += 1;
                continue;
            }
            let end_b = (
                &lb.u,
                points[k + 1].orbit.speed_mph,
                points[k + 1].orbit.measures,
                b,
            );
            let end_a = (&la.u, &la.jx, la.nd.as_slice(), &la.tau, la.d, a);
            if let Some(bif) = locate(c, test, end_a, end_b, copts)? {
                bifs.push(Bifurcation { after: k, ..bif });
            }
        }
    }
    bifs.sort_by_key(|b| b.after);
    Ok((bifs, kinks))
}
