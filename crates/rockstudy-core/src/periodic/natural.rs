//! The stable branches by natural-parameter continuation in speed, each orbit settled from
//! its neighbour and polished by shooting, and the folds that end them located by
//! bisection on the speed (docs/MODEL.md §13 on why: the baseline's map is too rough for
//! a Newton corrector at the scale of an arclength step).

use std::sync::atomic::{AtomicBool, Ordering};

use nalgebra::{DMatrix, DVector};

use crate::error::StudyError;

use super::continuation::{Bifurcation, ContinuationOptions, LOCKED_STEP_MPH};
use super::corrector::{neutral_of, tangent, Continuer, Scale, CORRECTOR_TOL_FACTOR};
use super::shooting::{settle_from, steady_orbit, ModelAt, Orbit};
use super::{PeriodicModel, ShootingOptions};

/// Speed steps [mph] up to which the Newton–Broyden corrector is tried before shooting.
const BROYDEN_MAX_STEP_MPH: f64 = 0.1;

/// Forcing periods run from the neighbouring orbit before shooting at the next speed.
pub const SETTLE_PERIODS: u32 = 6;

/// A response changes branch between neighbouring speeds when its max |θ_c| changes by
/// more than this ratio and [`JUMP_MIN_DEG`] (the steady sweep's criterion).
pub const JUMP_RATIO: f64 = 1.5;
pub const JUMP_MIN_DEG: f64 = 0.5;

/// A stable branch followed in one direction of speed.
#[derive(Debug, Clone)]
pub struct StableBranch<D> {
    /// "up" (from `from`, speed rising) or "down" (from `to`, speed falling).
    pub direction: &'static str,
    pub orbits: Vec<Orbit<D>>,
    /// Per orbit: its Jacobian straddles a kink of the map, its multipliers are not
    /// trusted and `stable` is its neighbour's.
    pub at_kink: Vec<bool>,
}

/// Both stable branches and the folds that end them.
#[derive(Debug, Clone)]
pub struct StableCurves<D> {
    pub up: StableBranch<D>,
    pub down: StableBranch<D>,
    pub folds: Vec<Bifurcation>,
    /// One-period runs made (every finite-difference column counts).
    pub flow_runs: u64,
}

/// An unstable orbit continues its stable neighbour's branch only if its max |θ_c| is
/// within this fraction of the neighbour's.
pub const UNSTABLE_CONTINUITY: f64 = 0.1;

fn jumped(a: f64, b: f64, ratio: f64) -> bool {
    let (lo, hi) = if a < b { (a, b) } else { (b, a) };
    hi - lo > JUMP_MIN_DEG && hi > ratio * lo.max(1e-9)
}

/// A followed branch: its orbits, their kink flags, and the fold that ends it.
type Followed<D> = ((Vec<Orbit<D>>, Vec<bool>), Option<Bifurcation>);

struct Follower<'a, M: PeriodicModel> {
    c: Continuer<'a, M>,
    /// Shooting settings of the fallback (settle and shoot).
    opts: ShootingOptions,
    max_corrector: u32,
}

/// An orbit of a branch with the extended Jacobian the next speed's corrector starts from.
struct Node<D> {
    orbit: Orbit<D>,
    jx: DMatrix<f64>,
    /// Its Jacobian straddles a kink: `stable` is the neighbour's.
    at_kink: bool,
}

impl<M: PeriodicModel> Follower<'_, M> {
    /// A node from an orbit found by shooting (one finite-difference linearization).
    fn node(&mut self, o: Orbit<M::Discrete>) -> Result<Node<M::Discrete>, StudyError> {
        let u = self.c.scale.up(&o.y0, o.speed_mph);
        let (_, jx) = self.c.lin_at(&u, o.discrete)?;
        Ok(Node {
            orbit: o,
            jx,
            at_kink: false,
        })
    }

    /// The orbit at v from `prev`: the speed-derivative predictor y + (∂y/∂v) δv from
    /// prev's Jacobian, the Newton–Broyden corrector at fixed speed (one run per
    /// iteration), one finite-difference linearization at the result for its multipliers;
    /// when the corrector does not converge, the robust path: settle from prev and shoot.
    fn orbit_at(
        &mut self,
        prev: &Node<M::Discrete>,
        v: f64,
    ) -> Result<Option<Node<M::Discrete>>, StudyError> {
        let n = prev.orbit.y0.len();
        let u0 = self.c.scale.up(&prev.orbit.y0, prev.orbit.speed_mph);
        let mut e_v = DVector::zeros(n + 1);
        e_v[n] = 1.0;
        // Predictor along the curve's tangent, moved onto the plane of speed v.
        let pred = tangent(&prev.jx, &neutral_of(&prev.jx), &e_v)
            .ok()
            .filter(|t| t[n].abs() > 1e-6)
            .map(|t| &u0 + &t * ((v - u0[n]) / t[n]))
            .unwrap_or_else(|| {
                let mut p = u0.clone();
                p[n] = v;
                p
            });
        let nd = neutral_of(&prev.jx);
        // The corrector's basin on this map is ~1e-3 in (docs/MODEL.md §13): worth a try
        // only for the short steps of the bisection.
        let near = (v - prev.orbit.speed_mph).abs() <= BROYDEN_MAX_STEP_MPH;
        let corrected = if near {
            self.c.broyden(
                &pred,
                &e_v,
                &prev.jx,
                &nd,
                prev.orbit.discrete,
                self.max_corrector,
            )?
        } else {
            None
        };
        if let Some(s) = corrected {
            if let Some(p) = self.c.point_at(s.u, s.d, s.runs)? {
                return Ok(Some(Node {
                    orbit: p.orbit,
                    jx: p.jx,
                    at_kink: false,
                }));
            }
        }
        let got = settle_from(
            self.c.at,
            v,
            prev.orbit.y0.clone(),
            prev.orbit.discrete,
            SETTLE_PERIODS,
            &self.opts,
            self.c.cancel,
        );
        let n = n as u64;
        match got {
            Ok(o) => {
                self.c.runs += SETTLE_PERIODS as u64 + (n + 1) * (o.iterations as u64 + 1);
                Ok(Some(self.node(o)?))
            }
            Err(StudyError::Cancelled) => Err(StudyError::Cancelled),
            // Shooting that does not converge from the neighbour: no orbit of this branch.
            Err(_) => {
                self.c.runs += SETTLE_PERIODS as u64 + (n + 1) * self.opts.max_iter as u64;
                Ok(None)
            }
        }
    }

    /// The stable response at v next to `prev`, or `None` when the response there is not
    /// on `prev`'s branch (it jumped, or the orbit found is unstable, or none was).
    fn next(
        &mut self,
        prev: &Node<M::Discrete>,
        v: f64,
    ) -> Result<Option<Node<M::Discrete>>, StudyError> {
        if self.c.cancel.load(Ordering::Relaxed) {
            return Err(StudyError::Cancelled);
        }
        let Some(o) = self.orbit_at(prev, v)? else {
            return Ok(None);
        };
        let (a, b) = (
            prev.orbit.measures.max_abs_rock_angle_deg,
            o.orbit.measures.max_abs_rock_angle_deg,
        );
        if jumped(a, b, JUMP_RATIO) {
            return Ok(None);
        }
        let mut o = o;
        if !o.orbit.floquet.stable {
            // A multiplier outside the unit circle from a Jacobian that straddles a kink
            // of the map is not an instability (a long run converges there): the verdict
            // counts only if the differences with a 10× increment agree.
            // Counted or not, an unstable orbit whose response is continuous with its
            // neighbour's stays on the branch (an interval of instability, such as the
            // Neimark–Sacker one at 12.32–12.34 mph, is not the branch's end): the
            // branch ends where the response jumps or no orbit is found.
            let u = self.c.scale.up(&o.orbit.y0, o.orbit.speed_mph);
            if !self.c.smooth_at(&u, o.orbit.discrete, &o.jx)? {
                o.orbit.floquet.stable = prev.orbit.floquet.stable;
                o.at_kink = true;
            } else if (b - a).abs() > UNSTABLE_CONTINUITY * a {
                // An unstable orbit well away from the neighbour's response: shooting
                // found another orbit, the branch has ended.
                return Ok(None);
            }
        }
        Ok(Some(o))
    }

    /// Follow the branch from `start` in steps of `step` [mph] (signed) while the speed
    /// stays within [lo, hi]; where it ends, bisect the speed until the bracket is
    /// `tol` wide: the fold (the last orbit of the branch and the first speed without one).
    fn follow(
        &mut self,
        start: Node<M::Discrete>,
        step: f64,
        (lo, hi): (f64, f64),
        tol: f64,
    ) -> Result<Followed<M::Discrete>, StudyError> {
        let mut nodes = vec![start];
        let orbits = |nodes: Vec<Node<M::Discrete>>| {
            nodes
                .into_iter()
                .map(|n| (n.orbit, n.at_kink))
                .unzip::<_, _, Vec<_>, Vec<_>>()
        };
        loop {
            let prev = &nodes[nodes.len() - 1];
            let v = prev.orbit.speed_mph + step;
            if v < lo - 1e-9 || v > hi + 1e-9 {
                return Ok((orbits(nodes), None));
            }
            match self.next(prev, v)? {
                Some(o) => nodes.push(o),
                None => break,
            }
        }
        // The branch ends between the last orbit and one step on: bisect (the bisection's
        // orbits are not points of the branch).
        let last = nodes.len() - 1;
        let mut edge: Option<Node<M::Discrete>> = None;
        let mut beyond = nodes[last].orbit.speed_mph + step;
        loop {
            let e = edge.as_ref().unwrap_or(&nodes[last]);
            if (beyond - e.orbit.speed_mph).abs() <= tol {
                break;
            }
            let mid = 0.5 * (e.orbit.speed_mph + beyond);
            match self.next(e, mid)? {
                Some(o) => edge = Some(o),
                None => beyond = mid,
            }
        }
        let e = edge.as_ref().unwrap_or(&nodes[last]);
        let m = e.orbit.measures;
        let (a, b) = (e.orbit.speed_mph, beyond);
        let fold = Bifurcation {
            kind: "fold",
            speed_mph: 0.5 * (a + b),
            amplitude_deg: m.amplitude_deg,
            max_abs_rock_angle_deg: m.max_abs_rock_angle_deg,
            bracket_mph: [a.min(b), a.max(b)],
            located: true,
            after: 0,
        };
        Ok((orbits(nodes), Some(fold)))
    }
}

/// The stable branches over [from, to]: up from the settled response at `from`, down
/// from the settled response at `to`, each in steps of `step_mph`, and the folds where
/// they end, located to `copts.locate_tol_mph` (the bracket's width).
pub fn stable_branches<M: PeriodicModel>(
    at: &dyn ModelAt<M>,
    opts: &ShootingOptions,
    copts: &ContinuationOptions,
    step_mph: f64,
    cancel: &AtomicBool,
) -> Result<StableCurves<M::Discrete>, StudyError> {
    let step = if step_mph > 0.0 {
        step_mph
    } else {
        LOCKED_STEP_MPH
    };
    let (m0, om0) = at.at(copts.from)?;
    let n = m0.initial_state().len();
    let mut f = Follower {
        c: Continuer {
            at,
            opts: *opts,
            scale: Scale {
                w: m0.weights(n, om0),
            },
            cancel,
            runs: 0,
            dv: 1e-4,
            tol: CORRECTOR_TOL_FACTOR * opts.tol_in,
        },
        opts: *opts,
        max_corrector: copts.max_corrector,
    };
    let range = (copts.from, copts.to);
    let tol = copts.locate_tol_mph;
    let mut folds = Vec::new();
    let mut follow_from = |v: f64, dir: f64| -> Result<_, StudyError> {
        let start = steady_orbit(at, v, copts.start_periods, opts, cancel)?;
        f.c.runs += copts.start_periods as u64 + (n as u64 + 1) * (start.iterations as u64 + 1);
        let start = f.node(start)?;
        let (orbits, fold) = f.follow(start, dir * step, range, tol)?;
        folds.extend(fold);
        Ok(orbits)
    };
    let (up, up_kinks) = follow_from(copts.from, 1.0)?;
    let (down, down_kinks) = follow_from(copts.to, -1.0)?;
    folds.sort_by(|a, b| a.speed_mph.total_cmp(&b.speed_mph));
    Ok(StableCurves {
        up: StableBranch {
            direction: "up",
            orbits: up,
            at_kink: up_kinks,
        },
        down: StableBranch {
            direction: "down",
            orbits: down,
            at_kink: down_kinks,
        },
        folds,
        flow_runs: f.c.runs,
    })
}
