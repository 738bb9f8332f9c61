//! The unstable (saddle) orbit between two coexisting stable responses, by **edge
//! tracking** (Skufca, Yorke & Eckhardt 2006, PRL 96 174101): bisection between the basins
//! of attraction on the segment from the light orbit's section state to the severe one's.
//!
//! Why not a Newton corrector along the curve: the baseline's map is rough at the scale of
//! an arclength step (docs/MODEL.md §13), so the curve cannot be followed around the folds
//! into the middle branch. Edge tracking needs only the flow: a start is classified by the
//! stable orbit its run goes to. The basin boundary is the stable manifold of the saddle
//! (one multiplier outside the unit circle, the codimension-one edge), so the start on the
//! boundary — the limit of the bisection — runs towards the saddle and lingers there; the
//! point of its run where the map moves least is a guess inside Newton shooting's basin.
//! The bisection parameter λ* also measures how far a disturbance along that segment must
//! push the car from the light response before it jumps.

use std::sync::atomic::AtomicBool;

use crate::error::StudyError;

use super::map::PoincareMap;
use super::natural::BasinBoundary;
use super::shooting::{shoot, Orbit};
use super::{PeriodicModel, ShootingOptions};

/// Which stable response a run settles towards.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fate {
    Light,
    Severe,
}

/// Newton iterations from an edge state's guess.
const EDGE_NEWTON_ITER: u32 = 12;

/// Settings of the edge tracking.
#[derive(Debug, Clone, Copy)]
pub struct EdgeOptions {
    /// A run is classified once its section state lies within this fraction of the
    /// light–severe distance D of one stable orbit.
    pub capture: f64,
    /// Forcing periods a classification run may take (then: the nearer orbit).
    pub max_periods: u32,
    /// Bisection until the bracket on the segment is this short [weighted in].
    pub bracket_in: f64,
    /// Rounds of refinement (a new segment between the bracket's two runs where they
    /// still agree) when Newton does not converge from the edge run's guess.
    pub rounds: u32,
}

impl Default for EdgeOptions {
    fn default() -> Self {
        Self {
            capture: 0.05,
            max_periods: 300,
            // On the baseline 1e-3 loses the saddle at 11.5 mph, 1e-4 and tighter find the
            // same five saddles with λ* the same to 1e-5 (docs/MODEL.md §13); 1e-6 keeps
            // two decades of margin for 35 % fewer runs than 1e-9.
            bracket_in: 1e-6,
            // A second round (on the segment between the bracket's runs) never found a
            // saddle the first had missed on the baseline, at the cost of the first.
            rounds: 1,
        }
    }
}

/// The saddle orbit found between the basins, with the basin boundary's position.
#[derive(Debug, Clone)]
pub struct Edge<D> {
    pub saddle: Orbit<D>,
    /// λ* on the segment y_L + λ (y_S − y_L) of the first round (the boundary).
    pub lambda: f64,
    /// λ* |W(y_S − y_L)|: how far along the segment a disturbance of the light orbit's
    /// section state must go before the run jumps [weighted in].
    pub boundary_distance_in: f64,
    /// The same in θ_c at the section: λ* |θ_c,S − θ_c,L| [deg].
    pub boundary_distance_deg: f64,
    /// |W(y_S − y_L)| [weighted in].
    pub segment_in: f64,
    /// Starts a relative 1e-3 of D either side of the boundary and where they went.
    pub either_side: [(f64, Fate); 2],
    /// One-period runs made.
    pub runs: u64,
}

/// Weighted distance.
pub(super) fn wdist(a: &[f64], b: &[f64], w: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .zip(w)
        .map(|((x, y), w)| ((x - y) * w).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// Classifies starts by the stable orbit their runs go to.
pub(super) struct Classifier<'a, M: PeriodicModel> {
    pub(super) map: &'a PoincareMap<M>,
    pub(super) light: &'a [f64],
    pub(super) severe: &'a [f64],
    pub(super) w: Vec<f64>,
    pub(super) opts: EdgeOptions,
    pub(super) cancel: &'a AtomicBool,
    pub(super) runs: u64,
    /// Capture radii of the light and severe orbits [weighted in]. Each must be smaller
    /// than the orbit's distance from the saddle: a run lingering at the saddle must not
    /// count as captured (the baseline's saddle lies close to the severe orbit).
    pub(super) reach: [f64; 2],
}

/// A classified run: its fate and its section states (the start first).
pub(super) type Run<D> = (Fate, Vec<(Vec<f64>, D)>);

impl<'a, M: PeriodicModel> Classifier<'a, M> {
    pub(super) fn new(
        map: &'a PoincareMap<M>,
        light: &'a [f64],
        severe: &'a [f64],
        opts: EdgeOptions,
        cancel: &'a AtomicBool,
    ) -> Self {
        let w = map.model().weights(light.len(), map.omega);
        let r = opts.capture * wdist(light, severe, &w);
        Self {
            map,
            light,
            severe,
            w,
            opts,
            cancel,
            runs: 0,
            reach: [r, r],
        }
    }

    /// Shrink the capture radii to a third of each orbit's distance from `saddle`.
    pub(super) fn around(&mut self, saddle: &[f64]) {
        let dl = wdist(saddle, self.light, &self.w);
        let ds = wdist(saddle, self.severe, &self.w);
        self.reach = [self.reach[0].min(dl / 3.0), self.reach[1].min(ds / 3.0)];
    }

    /// |W(y_S − y_L)|.
    pub(super) fn span(&self) -> f64 {
        wdist(self.light, self.severe, &self.w)
    }

    /// The start λ on the segment, its discrete state from its own rates.
    pub(super) fn start(&self, a: &[f64], b: &[f64], lambda: f64) -> (Vec<f64>, M::Discrete) {
        let y: Vec<f64> = a.iter().zip(b).map(|(p, q)| p + lambda * (q - p)).collect();
        let d = self.map.model().discrete_at(&y);
        (y, d)
    }

    /// Run from (y, d) until the section state is within `capture`·D of a stable orbit.
    pub(super) fn fate(
        &mut self,
        y: Vec<f64>,
        d: M::Discrete,
    ) -> Result<Run<M::Discrete>, StudyError> {
        let [reach_l, reach_s] = self.reach;
        let mut traj = vec![(y, d)];
        for _ in 0..self.opts.max_periods {
            let (y, d) = &traj[traj.len() - 1];
            // A start far from both orbits can make the flow fail (a diverged run): it is
            // not near the light response, so count it severe.
            let next = match self.map.apply(y, *d, false, self.cancel) {
                Ok((y1, d1, _)) => (y1, d1),
                Err(StudyError::Numerical(_)) => return Ok((Fate::Severe, traj)),
                Err(e) => return Err(e),
            };
            self.runs += 1;
            let (dl, ds) = (
                wdist(&next.0, self.light, &self.w),
                wdist(&next.0, self.severe, &self.w),
            );
            traj.push(next);
            if dl < reach_l {
                return Ok((Fate::Light, traj));
            }
            if ds < reach_s {
                return Ok((Fate::Severe, traj));
            }
        }
        let (y, _) = &traj[traj.len() - 1];
        let fate = if wdist(y, self.light, &self.w) <= wdist(y, self.severe, &self.w) {
            Fate::Light
        } else {
            Fate::Severe
        };
        Ok((fate, traj))
    }
}

/// Bisect λ ∈ [0, 1] on the segment a → b (a in the light basin, b in the severe one) to
/// `bracket_in`; returns (λ_lo, λ_hi, the light run from λ_lo, the severe run from λ_hi).
#[allow(clippy::type_complexity)]
fn bisect<M: PeriodicModel>(
    c: &mut Classifier<M>,
    a: &[f64],
    b: &[f64],
    bracket_in: f64,
) -> Result<(f64, f64, Run<M::Discrete>, Run<M::Discrete>), StudyError> {
    let len = wdist(a, b, &c.w).max(1e-300);
    let (mut lo, mut hi) = (0.0, 1.0);
    let mut run_lo = None;
    let mut run_hi = None;
    while (hi - lo) * len > bracket_in && hi - lo > 1e-15 {
        let mid = 0.5 * (lo + hi);
        let (y, d) = c.start(a, b, mid);
        let run = c.fate(y, d)?;
        if run.0 == Fate::Light {
            lo = mid;
            run_lo = Some(run);
        } else {
            hi = mid;
            run_hi = Some(run);
        }
    }
    let mut ends = |lam: f64, r: Option<Run<M::Discrete>>| -> Result<_, StudyError> {
        match r {
            Some(r) => Ok(r),
            None => {
                let (y, d) = c.start(a, b, lam);
                c.fate(y, d)
            }
        }
    };
    let rl = ends(lo, run_lo)?;
    let rh = ends(hi, run_hi)?;
    Ok((lo, hi, rl, rh))
}

/// The section state of a run where the map moves least before the run leaves the edge:
/// the run lingers at the saddle, |φ(y) − y| is smallest there.
fn lingering<D: Copy>(run: &[(Vec<f64>, D)], w: &[f64]) -> (usize, f64) {
    (0..run.len().saturating_sub(1))
        .map(|k| (k, wdist(&run[k + 1].0, &run[k].0, w)))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .unwrap_or((0, f64::INFINITY))
}

/// Number of Floquet multipliers outside the unit circle (neutral ones left out).
pub fn unstable_count(o: &Orbit<impl Copy>) -> usize {
    let fl = &o.floquet;
    fl.multipliers
        .iter()
        .zip(&fl.neutral)
        .filter(|(z, neutral)| {
            !**neutral && z[0].hypot(z[1]) > 1.0 + super::monodromy::STABILITY_MARGIN
        })
        .count()
}

/// A saddle's max |θ_c| may exceed the severe orbit's by this fraction (at most 0.7 % on
/// the baseline).
pub const SADDLE_ABOVE_SEVERE: f64 = 0.05;

/// Whether `o` is a saddle between the `light` and `severe` responses: one real multiplier
/// or one complex pair outside the unit circle, a response larger than the light one's and
/// not more than [`SADDLE_ABOVE_SEVERE`] above the severe one's.
///
/// Not "max |θ_c| strictly between theirs": the baseline's saddles have nearly the severe
/// orbit's max |θ_c| (at another phase: in the section they lie 0.8–1.4 light–severe
/// distances from the severe orbit), and at 10.5, 12.5, 13 and 13.5 mph it exceeds the
/// severe orbit's by 0.1–0.7 % — the strict test rejected four saddles Newton had converged
/// on from the edge state (docs/MODEL.md §13; test
/// `the_saddle_at_13_mph_separates_the_light_and_severe_basins`).
pub fn is_saddle<D: Copy>(o: &Orbit<D>, light: &Orbit<D>, severe: &Orbit<D>) -> bool {
    let k = unstable_count(o);
    let lead = o.floquet.multipliers.first().map_or(0.0, |z| z[1].abs());
    let one = k == 1 || (k == 2 && lead > 1e-8);
    let a = o.measures.max_abs_rock_angle_deg;
    let (l, s) = (
        light.measures.max_abs_rock_angle_deg,
        severe.measures.max_abs_rock_angle_deg,
    );
    one && a > l && a < s * (1.0 + SADDLE_ABOVE_SEVERE)
}

/// What edge tracking returns: the saddle with the boundary if found, and the runs made.
pub type Tracked<D> = (Option<Edge<D>>, u64);

/// Edge tracking at the speed of `map` between the `light` and `severe` stable orbits;
/// `None` when no saddle is found (the rounds exhausted).
pub fn edge_track<M: PeriodicModel>(
    map: &PoincareMap<M>,
    light: &Orbit<M::Discrete>,
    severe: &Orbit<M::Discrete>,
    eopts: &EdgeOptions,
    sopts: &ShootingOptions,
    cancel: &AtomicBool,
) -> Result<Tracked<M::Discrete>, StudyError> {
    let mut c = Classifier::new(map, &light.y0, &severe.y0, *eopts, cancel);
    let span = c.span();
    let n = light.y0.len();
    // A guess that is not in Newton's basin should not cost the default 20 Jacobians.
    let sopts = &ShootingOptions {
        max_iter: sopts.max_iter.min(EDGE_NEWTON_ITER),
        ..*sopts
    };
    let mut a = light.y0.clone();
    let mut b = severe.y0.clone();
    let mut first: Option<f64> = None;
    let mut extra_runs = 0u64;
    for _ in 0..eopts.rounds.max(1) {
        let (lo, hi, rl, rh) = bisect(&mut c, &a, &b, eopts.bracket_in)?;
        let lam = 0.5 * (lo + hi);
        if first.is_none() {
            first = Some(lam);
        }
        let (k, _) = lingering(&rl.1, &c.w);
        let (y, d) = rl.1[k].clone();
        let got = shoot(map, light.speed_mph, y, d, sopts, cancel);
        extra_runs += (n as u64 + 1)
            * match &got {
                Ok(o) => o.iterations as u64 + 1,
                Err(_) => sopts.max_iter as u64,
            };
        match got {
            Ok(o) if is_saddle(&o, light, severe) => {
                let lam = first.unwrap_or(lam);
                // θ_c is the third state component of the SCM ([Z_c, Y_c, θ_c, …]).
                let th = 2;
                c.around(&o.y0);
                let mut either_side = [(0.0, Fate::Light); 2];
                for (slot, l) in either_side.iter_mut().zip([lam - 1e-3, lam + 1e-3]) {
                    let (y, d) = c.start(&light.y0, &severe.y0, l);
                    *slot = (l, c.fate(y, d)?.0);
                }
                let runs = c.runs + extra_runs;
                return Ok((
                    Some(Edge {
                        saddle: o,
                        lambda: lam,
                        boundary_distance_in: lam * span,
                        boundary_distance_deg: (lam * (severe.y0[th] - light.y0[th]))
                            .abs()
                            .to_degrees(),
                        segment_in: span,
                        either_side,
                        runs,
                    }),
                    runs,
                ));
            }
            Err(StudyError::Cancelled) => return Err(StudyError::Cancelled),
            _ => {}
        }
        // The run may have been captured while it lingered (a saddle near one orbit): the
        // lingering point bounds the capture radii of the next round.
        c.around(&rl.1[k].0);
        // Refine: the two runs of the bracket agree while they follow the edge; a new
        // segment between them where they are still close and the map moves least.
        let m = rl.1.len().min(rh.1.len()).saturating_sub(1);
        let k = k.min(m);
        a = rl.1[k].0.clone();
        b = rh.1[k].0.clone();
        if wdist(&a, &b, &c.w) < 1e-12 {
            // The runs have not separated yet: take them further along.
            break;
        }
    }
    Ok((None, c.runs + extra_runs))
}

/// The basin boundary on the segment from the light orbit's section state to the severe
/// one's, bisected until the λ bracket is `rel` wide (the saddle known: it sets the
/// capture radii).
pub(super) fn boundary<M: PeriodicModel>(
    map: &PoincareMap<M>,
    light: &Orbit<M::Discrete>,
    severe: &Orbit<M::Discrete>,
    saddle: &Orbit<M::Discrete>,
    rel: f64,
    eopts: &EdgeOptions,
    cancel: &AtomicBool,
) -> Result<(BasinBoundary, u64), StudyError> {
    let mut c = Classifier::new(map, &light.y0, &severe.y0, *eopts, cancel);
    c.around(&saddle.y0);
    let span = c.span();
    let (lo, hi, _, _) = bisect(&mut c, &light.y0, &severe.y0, rel * span)?;
    let lam = 0.5 * (lo + hi);
    // θ_c is the third state component of the SCM ([Z_c, Y_c, θ_c, …]).
    let th = 2;
    Ok((
        BasinBoundary {
            speed_mph: light.speed_mph,
            lambda: lam,
            distance_in: lam * span,
            distance_deg: (lam * (severe.y0[th] - light.y0[th])).abs().to_degrees(),
            segment_in: span,
            bracket: hi - lo,
        },
        c.runs,
    ))
}
