//! The stable branches by natural-parameter continuation in speed, each orbit settled from
//! its neighbour and polished by shooting, and the folds that end them located by
//! bisection on the speed (docs/MODEL.md §13 on why: the baseline's map is too rough for
//! a Newton corrector at the scale of an arclength step).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::error::StudyError;

use super::continuation::{Bifurcation, BifurcationKind, ContinuationOptions, LOCKED_STEP_MPH};
use super::corrector::{neutral_of, tangent, Continuer, Scale, CORRECTOR_TOL_FACTOR};

use super::middle::middle_branch;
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

/// Forcing periods of the run that carries the response over a fold onto the other
/// branch (what the steady sweep does at its jump; it stops early once the section state
/// repeats).
pub const JUMP_PERIODS: u32 = 200;

/// Which branch a run of orbits belongs to (`direction` in the result, snake_case).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Direction {
    /// The pseudo-arclength curve.
    Curve,
    /// The stable branch up from `from` (the sweep's up branch).
    Up,
    /// The stable branch down from `to`.
    Down,
    /// The severe branch: the response past the up fold, followed both ways in speed (the
    /// steady sweep's down branch below the up jump).
    Severe,
    /// The unstable middle branch between the light and severe responses (saddles, by
    /// edge tracking).
    Middle,
    /// Another stable branch: where the response lands one step past the end (a fold
    /// inside the range) of the down, severe or another such branch, followed both ways.
    Jump,
}

/// A stable branch followed in one direction of speed.
#[derive(Debug, Clone)]
pub struct StableBranch<D> {
    pub direction: Direction,
    pub orbits: Vec<Orbit<D>>,
    /// Per orbit: its Jacobian straddles a kink of the map, its multipliers are not
    /// trusted and `stable` is its neighbour's.
    pub at_kink: Vec<bool>,
}

/// Where the basin boundary crosses the segment from the light orbit's section state to
/// the severe one's, at one speed of the middle branch.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, schemars::JsonSchema)]
pub struct BasinBoundary {
    pub speed_mph: f64,
    /// λ* on y_L + λ (y_S − y_L): starts below go to the light response, above to the
    /// severe one.
    pub lambda: f64,
    /// λ* |W(y_S − y_L)|: how far a disturbance of the light orbit's section state along the
    /// segment must push the car before it jumps [weighted in: angles × 40 in, rates / ω].
    pub distance_in: f64,
    /// The same in θ_c at the section: λ* |θ_c,S − θ_c,L| [deg].
    pub distance_deg: f64,
    /// |W(y_S − y_L)| [weighted in].
    pub segment_in: f64,
    /// Width of the λ bracket.
    pub bracket: f64,
}

/// The unstable middle branch: saddle orbits and the basin boundary per speed.
#[derive(Debug, Clone)]
pub struct MiddleBranch<D> {
    pub orbits: Vec<Orbit<D>>,
    pub boundary: Vec<BasinBoundary>,
    /// Speeds where the saddle was found by edge tracking (elsewhere: Newton from the
    /// neighbouring speed's saddle).
    pub edge_tracked: Vec<f64>,
    /// Starts a little either side of the first edge state: (λ, went severe).
    pub either_side: Vec<(f64, bool)>,
}

/// The stable branches, the severe branch and the middle branch, and the folds that end
/// them.
#[derive(Debug, Clone)]
pub struct StableCurves<D> {
    pub up: StableBranch<D>,
    pub down: StableBranch<D>,
    /// The severe branch, if a jump past the up branch's end found it.
    pub severe: Option<StableBranch<D>>,
    /// Further stable branches found by jumps past the ends of the others (by increasing
    /// speed of their first orbit).
    pub jumps: Vec<StableBranch<D>>,
    /// The unstable middle branch over the speeds where the light and severe orbits
    /// coexist, if edge tracking found a saddle.
    pub middle: Option<MiddleBranch<D>>,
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

/// Two neighbouring orbits a continued branch runs through.
type Seam<D> = (Orbit<D>, Orbit<D>);

struct Follower<'a, M: PeriodicModel> {
    c: Continuer<'a, M>,
    /// Told the number of branch orbits found so far.
    progress: &'a (dyn Fn(usize) + Sync),
    /// Branch orbits found so far, shared by the forks that follow branches in parallel
    /// (locked while `progress` is told, so it hears a rising count).
    found: &'a Mutex<usize>,
    /// Shooting settings of the fallback (settle and shoot).
    opts: ShootingOptions,
    max_corrector: u32,
}

/// An orbit of a branch with the extended Jacobian the next speed's corrector starts from.
#[derive(Clone)]
struct Node<D> {
    orbit: Orbit<D>,
    jx: DMatrix<f64>,
    /// Its Jacobian straddles a kink: `stable` is the neighbour's.
    at_kink: bool,
}

impl<M: PeriodicModel> Follower<'_, M> {
    /// A follower for an independent branch, run alongside this one (its runs are added
    /// back by [`Self::join`]).
    fn fork(&self) -> Self {
        Follower {
            c: self.c.fork(),
            progress: self.progress,
            found: self.found,
            opts: self.opts,
            max_corrector: self.max_corrector,
        }
    }

    /// Count a fork's runs as this follower's.
    fn join(&mut self, fork: Self) {
        self.c.runs += fork.c.runs;
    }

    /// The branch's first node: the response settled at `v` from the start state over at
    /// most `periods`, then shooting.
    fn start(&mut self, v: f64, periods: u32) -> Result<Node<M::Discrete>, StudyError> {
        let o = steady_orbit(self.c.at, v, periods, &self.opts, self.c.cancel)?;
        let n = o.y0.len() as u64;
        self.c.runs += periods as u64 + (n + 1) * (o.iterations as u64 + 1);
        self.node(o)
    }

    /// Tell `progress` that `k` more branch orbits were found.
    fn found(&self, k: usize) {
        let mut n = self.found.lock().unwrap_or_else(|e| e.into_inner());
        *n += k;
        (self.progress)(*n);
    }

    /// Follow two branches at once (both cores busy even where a branch's own work is
    /// sequential: settling, Broyden and bisection runs), each from its start with its
    /// step; the same results as one after the other.
    fn follow_both(
        &mut self,
        a: (Node<M::Discrete>, f64),
        b: (Node<M::Discrete>, f64),
        range: (f64, f64),
        tol: f64,
    ) -> Result<[Followed<M::Discrete>; 2], StudyError> {
        let (mut fa, mut fb) = (self.fork(), self.fork());
        let (ra, rb) = rayon::join(
            || fa.follow(a.0, a.1, range, tol, &|_| false),
            || fb.follow(b.0, b.1, range, tol, &|_| false),
        );
        self.join(fa);
        self.join(fb);
        Ok([ra?, rb?])
    }

    /// A node from an orbit found by shooting (its monodromy and the speed column).
    fn node(&mut self, o: Orbit<M::Discrete>) -> Result<Node<M::Discrete>, StudyError> {
        let jx = self.c.jx_of(&o)?;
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

    /// Where the response lands at `v` from `from`'s orbit: a run of [`JUMP_PERIODS`], then
    /// shooting (`None`: shooting did not converge).
    fn jump(
        &mut self,
        from: &Orbit<M::Discrete>,
        v: f64,
    ) -> Result<Option<Orbit<M::Discrete>>, StudyError> {
        let n = from.y0.len() as u64;
        let got = settle_from(
            self.c.at,
            v,
            from.y0.clone(),
            from.discrete,
            JUMP_PERIODS,
            &self.opts,
            self.c.cancel,
        );
        match got {
            Ok(o) => {
                self.c.runs += JUMP_PERIODS as u64 + (n + 1) * (o.iterations as u64 + 1);
                Ok(Some(o))
            }
            Err(StudyError::Cancelled) => Err(StudyError::Cancelled),
            Err(_) => {
                self.c.runs += JUMP_PERIODS as u64 + (n + 1) * self.opts.max_iter as u64;
                Ok(None)
            }
        }
    }

    /// Follow the branch from `start` in steps of `step` [mph] (signed) while the speed
    /// stays within [lo, hi]; where it ends, bisect the speed until the bracket is
    /// `tol` wide: the fold (the last orbit of the branch and the first speed without one).
    /// An orbit for which `joins` holds (one of a known branch) ends the branch there
    /// without a fold: it is the last orbit returned.
    fn follow(
        &mut self,
        start: Node<M::Discrete>,
        step: f64,
        (lo, hi): (f64, f64),
        tol: f64,
        joins: &dyn Fn(&Orbit<M::Discrete>) -> bool,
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
                Some(o) => {
                    let joined = joins(&o.orbit);
                    nodes.push(o);
                    self.found(1);
                    if joined {
                        return Ok((orbits(nodes), None));
                    }
                }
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
            kind: BifurcationKind::Fold,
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
///
/// `progress` is told the number of branch orbits found so far (the middle branch's
/// saddles counted when edge tracking ends).
pub fn stable_branches<M: PeriodicModel>(
    at: &dyn ModelAt<M>,
    opts: &ShootingOptions,
    copts: &ContinuationOptions,
    step_mph: f64,
    progress: &(dyn Fn(usize) + Sync),
    cancel: &AtomicBool,
) -> Result<StableCurves<M::Discrete>, StudyError> {
    let step = if step_mph > 0.0 {
        step_mph
    } else {
        LOCKED_STEP_MPH
    };
    let (m0, om0) = at.at(copts.from)?;
    let n = m0.initial_state().len();
    let found = Mutex::new(0);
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
        progress,
        found: &found,
    };
    let range = (copts.from, copts.to);
    let tol = copts.locate_tol_mph;
    // Side by side (independent; the same results as one after the other): the light
    // branch up from `from` and the severe branch past its end, and the light branch down
    // from `to`.
    let (mut fa, mut fb) = (f.fork(), f.fork());
    let periods = copts.start_periods;
    let (light_up, light_down) = rayon::join(
        || -> Result<_, StudyError> {
            let start = fa.start(copts.from, periods)?;
            let ((up, up_kinks), fold) = fa.follow(start, step, range, tol, &|_| false)?;
            let mut folds: Vec<Bifurcation> = fold.into_iter().collect();
            let severe = severe_branch(&mut fa, &up, step, range, tol, &mut folds)?;
            Ok((up, up_kinks, severe, folds))
        },
        || -> Result<_, StudyError> {
            let start = fb.start(copts.to, periods)?;
            fb.follow(start, -step, range, tol, &|_| false)
        },
    );
    f.join(fa);
    f.join(fb);
    let (up, up_kinks, severe, mut folds) = light_up?;
    let ((down, down_kinks), fold_down) = light_down?;
    folds.extend(fold_down);
    let middle = match &severe {
        Some(sev) if copts.middle_branch => middle_branch(&mut f.c, &up, sev, step)?,
        _ => None,
    };
    if let Some(m) = &middle {
        f.found(m.orbits.len());
    }
    let jumps = {
        let down_b = StableBranch {
            direction: Direction::Down,
            orbits: down.clone(),
            at_kink: Vec::new(),
        };
        let mut known = vec![&down_b];
        known.extend(severe.as_ref());
        jump_branches(&mut f, &up, known, step, range, tol, &mut folds)?
    };
    folds.sort_by(|a, b| a.speed_mph.total_cmp(&b.speed_mph));
    Ok(StableCurves {
        up: StableBranch {
            direction: Direction::Up,
            orbits: up,
            at_kink: up_kinks,
        },
        down: StableBranch {
            direction: Direction::Down,
            orbits: down,
            at_kink: down_kinks,
        },
        severe,
        jumps,
        middle,
        folds,
        flow_runs: f.c.runs,
    })
}

/// The severe branch: one step past the up branch's last orbit the response there jumps
/// (the branch ended in a fold); a run of [`JUMP_PERIODS`] from the last orbit lands on
/// the other branch — the steady sweep's up jump — and shooting polishes it. From that
/// seed the branch is followed down and up in speed with the same steps and end bisection
/// as the others; its ends are folds.
fn severe_branch<M: PeriodicModel>(
    f: &mut Follower<'_, M>,
    up: &[Orbit<M::Discrete>],
    step: f64,
    (lo, hi): (f64, f64),
    tol: f64,
    folds: &mut Vec<Bifurcation>,
) -> Result<Option<StableBranch<M::Discrete>>, StudyError> {
    let Some(last) = up.last() else {
        return Ok(None);
    };
    let v = last.speed_mph + step;
    if v > hi + 1e-9 {
        return Ok(None);
    }
    let Some(seed) = f.jump(last, v)? else {
        return Ok(None);
    };
    // Only a response that jumped up is another branch (else the up branch's end was not
    // a fold but a failed step). Not the ×1.5 of [`jumped`]: just past the baseline's up
    // fold the severe orbit has 4.46° against the light one's last 3.16°, the sweep's
    // settled max |θ_c| there oscillates 3.3–5.4° before it settles.
    let a = last.measures.max_abs_rock_angle_deg;
    if seed.measures.max_abs_rock_angle_deg < a + JUMP_MIN_DEG {
        return Ok(None);
    }
    let seed = f.node(seed)?;
    let [((down, down_k), fold_down), ((upper, upper_k), fold_up)] =
        f.follow_both((seed.clone(), -step), (seed, step), (lo, hi), tol)?;
    folds.extend(fold_down);
    folds.extend(fold_up);
    // By increasing speed: the down part reversed, then the up part without the seed.
    let mut orbits: Vec<_> = down.into_iter().rev().collect();
    let mut at_kink: Vec<_> = down_k.into_iter().rev().collect();
    orbits.extend(upper.into_iter().skip(1));
    at_kink.extend(upper_k.into_iter().skip(1));
    Ok(Some(StableBranch {
        direction: Direction::Severe,
        orbits,
        at_kink,
    }))
}

/// Most branches [`jump_branches`] adds (each jump costs [`JUMP_PERIODS`] runs and a follow).
const MAX_JUMP_BRANCHES: usize = 4;

/// Two orbits at the same speed are one when their max |θ_c| agree to this fraction.
const SAME_ORBIT: f64 = 0.02;

/// The stable branches the response jumps to past the other branches' ends: one step past
/// each end of the down and severe branches that lies inside the range (the up branch's
/// end is the severe branch's seed), a run of [`JUMP_PERIODS`] from the end's orbit lands on
/// the stable response there, which shooting polishes.
/// - If a step back from it reaches the end's own orbit, the end was no fold but a step
///   the follower could not make (shooting from the neighbour did not converge): the
///   branch goes on, its fold there is withdrawn, and the piece beyond is followed and
///   returned under the end's branch's direction.
/// - Else, if no known branch has that response, it is a new branch ([`Direction::Jump`]),
///   followed both ways.
///
/// The ends of what is found are tried in turn. On the baseline the severe branch's "fold"
/// at 17 mph is such a failed step: the branch goes on above it.
fn jump_branches<M: PeriodicModel>(
    f: &mut Follower<'_, M>,
    up: &[Orbit<M::Discrete>],
    known: Vec<&StableBranch<M::Discrete>>,
    step: f64,
    (lo, hi): (f64, f64),
    tol: f64,
    folds: &mut Vec<Bifurcation>,
) -> Result<Vec<StableBranch<M::Discrete>>, StudyError> {
    // Ends to try: the lowest and highest orbit of a branch, the signed step beyond, and
    // the branch's direction.
    type End<D> = (Orbit<D>, f64, Direction);
    let ends_of = |b: &[Orbit<M::Discrete>], dir: Direction, ends: &mut Vec<End<M::Discrete>>| {
        let by_speed =
            |x: &&Orbit<M::Discrete>, y: &&Orbit<M::Discrete>| x.speed_mph.total_cmp(&y.speed_mph);
        if let (Some(low), Some(high)) = (b.iter().min_by(by_speed), b.iter().max_by(by_speed)) {
            ends.push((low.clone(), -step, dir));
            ends.push((high.clone(), step, dir));
        }
    };
    let mut ends: Vec<End<M::Discrete>> = Vec::new();
    for b in &known {
        ends_of(&b.orbits, b.direction, &mut ends);
    }
    let mut all: Vec<Vec<Orbit<M::Discrete>>> = std::iter::once(up.to_vec())
        .chain(known.iter().map(|b| b.orbits.clone()))
        .collect();
    let same = |o: &Orbit<M::Discrete>, s: &Orbit<M::Discrete>| {
        let (a, b) = (
            o.measures.max_abs_rock_angle_deg,
            s.measures.max_abs_rock_angle_deg,
        );
        (o.speed_mph - s.speed_mph).abs() < 1e-6 && (a - b).abs() <= SAME_ORBIT * a.max(b)
    };
    let on_known = |o: &Orbit<M::Discrete>, all: &[Vec<Orbit<M::Discrete>>]| {
        all.iter().flatten().any(|k| same(o, k))
    };
    // Neighbouring orbits a continued branch runs through (an end that was a failed step
    // and the orbit one step on; the last new orbit and the known one it met): no branch
    // ends between them any more, so no jump is tried across them.
    let mut seams: Vec<Seam<M::Discrete>> = Vec::new();
    let across_seam = |o: &Orbit<M::Discrete>, v: f64, seams: &[Seam<M::Discrete>]| {
        seams.iter().any(|(a, b)| {
            (same(o, a) && (b.speed_mph - v).abs() < 1e-6)
                || (same(o, b) && (a.speed_mph - v).abs() < 1e-6)
        })
    };
    let mut found = Vec::new();
    let mut i = 0;
    while i < ends.len() && found.len() < MAX_JUMP_BRANCHES {
        let (end, dv, dir) = ends[i].clone();
        i += 1;
        let v = end.speed_mph + dv;
        if v < lo - 1e-9 || v > hi + 1e-9 || across_seam(&end, v, &seams) {
            continue;
        }
        let Some(seed) = f.jump(&end, v)? else {
            continue;
        };
        if !seed.floquet.stable || on_known(&seed, &all) {
            continue;
        }
        let seed = f.node(seed)?;
        let back = f.next(&seed, end.speed_mph)?;
        let continues = back.as_ref().is_some_and(|b| same(&b.orbit, &end));
        // Followed until it meets a known branch (its first orbit there is the last).
        let meets = |o: &Orbit<M::Discrete>| on_known(o, &all);
        let ((mut away, mut away_k), mut fold_away) =
            f.follow(seed.clone(), dv, (lo, hi), tol, &meets)?;
        if continues {
            // Followed on into another known branch (the down branch into the severe one):
            // one branch; the other's end fold between them was a failed step too, and
            // the far fold is the other's.
            if let Some(k) = away.iter().position(|o| on_known(o, &all)) {
                if k == 0 {
                    continue;
                }
                withdraw_folds(folds, away[k - 1].speed_mph, away[k].speed_mph);
                seams.push((away[k - 1].clone(), away[k].clone()));
                away.truncate(k);
                away_k.truncate(k);
                fold_away = None;
            }
        }
        let (mut orbits, mut at_kink, fold_back) = if continues {
            // The end's fold was a failed step: withdraw it.
            withdraw_folds(folds, end.speed_mph, v);
            seams.push((end.clone(), seed.orbit.clone()));
            (Vec::new(), Vec::new(), None)
        } else {
            let ((back, back_k), fold_back) = f.follow(seed, -dv, (lo, hi), tol, &meets)?;
            (
                back.into_iter().skip(1).rev().collect::<Vec<_>>(),
                back_k.into_iter().skip(1).rev().collect::<Vec<_>>(),
                fold_back,
            )
        };
        orbits.extend(away);
        at_kink.extend(away_k);
        if dv < 0.0 {
            orbits.reverse();
            at_kink.reverse();
        }
        // Followed onto a known branch (the seed's speed is none of its grid's): the same.
        if !continues && orbits.iter().any(|o| on_known(o, &all)) {
            continue;
        }
        folds.extend(fold_away);
        folds.extend(fold_back);
        let direction = if continues { dir } else { Direction::Jump };
        ends_of(&orbits, direction, &mut ends);
        all.push(orbits.clone());
        found.push(StableBranch {
            direction,
            orbits,
            at_kink,
        });
    }
    found.sort_by(|a, b| {
        let s = |x: &StableBranch<M::Discrete>| x.orbits.first().map_or(0.0, |o| o.speed_mph);
        s(a).total_cmp(&s(b))
    });
    Ok(found)
}

/// Withdraw the folds whose bracket lies between speeds `a` and `b` (a branch end that was
/// a failed step, the branch being continued across it).
fn withdraw_folds(folds: &mut Vec<Bifurcation>, a: f64, b: f64) {
    let (a, b) = (a.min(b), a.max(b));
    folds.retain(|fd| {
        !(fd.kind == BifurcationKind::Fold
            && fd.bracket_mph[0] >= a - 1e-9
            && fd.bracket_mph[1] <= b + 1e-9)
    });
}
