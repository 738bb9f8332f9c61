//! The unstable middle branch between the light and severe stable branches: a saddle per
//! speed where both are stable, by edge tracking, and natural continuation in speed from a
//! found saddle where edge tracking finds none (docs/MODEL.md §13).

use std::sync::atomic::Ordering;

use rayon::prelude::*;

use crate::error::StudyError;

use super::corrector::Continuer;
use super::edge::{boundary, edge_track, is_saddle, Edge, EdgeOptions, Fate};
use super::map::PoincareMap;
use super::natural::{BasinBoundary, MiddleBranch, StableBranch};
use super::shooting::{shoot, Orbit};
use super::PeriodicModel;

/// Bracket of the basin boundary on the segment at a speed of the middle branch whose
/// saddle came from Newton (edge tracking brackets it to `EdgeOptions::bracket_in`), relative to the
/// segment's length.
const BOUNDARY_BRACKET: f64 = 2e-3;

/// The unstable middle branch over the speeds where the light (up) and severe orbits
/// coexist. Edge tracking at every such speed, the speeds in parallel (they are
/// independent once both stable orbits are known; on the baseline Newton from the
/// neighbouring speed's saddle, 0.5 mph away, lands on the severe orbit, which lies close
/// to the saddle, so the edge is tracked everywhere first); where it finds no saddle,
/// natural continuation: Newton from the neighbouring speed's saddle (its offset from
/// the severe orbit kept; no settling, the saddle repels), sweeping out from the speeds
/// found until nothing changes. The basin boundary per speed is the edge tracking's λ*,
/// or where Newton gave the saddle a bisection to [`BOUNDARY_BRACKET`].
pub(super) fn middle_branch<M: PeriodicModel>(
    c: &mut Continuer<'_, M>,
    up: &[Orbit<M::Discrete>],
    severe: &StableBranch<M::Discrete>,
    step: f64,
) -> Result<Option<MiddleBranch<M::Discrete>>, StudyError> {
    // Pairs of stable orbits at the same speed.
    type Pair<'o, D> = (&'o Orbit<D>, &'o Orbit<D>);
    let pairs: Vec<Pair<M::Discrete>> = up
        .iter()
        .filter(|o| o.floquet.stable)
        .filter_map(|l| {
            severe
                .orbits
                .iter()
                .find(|s| (s.speed_mph - l.speed_mph).abs() < 1e-3 * step && s.floquet.stable)
                .map(|s| (l, s))
        })
        .collect();
    if pairs.is_empty() {
        return Ok(None);
    }
    let eopts = EdgeOptions::default();
    let opts = c.opts;
    let at = c.at;
    let cancel = c.cancel;
    let n = up[0].y0.len() as u64;
    let tracked: Vec<(Option<Edge<M::Discrete>>, u64)> = pairs
        .par_iter()
        .map(|(l, s)| {
            let (model, omega) = at.at(l.speed_mph)?;
            let map = PoincareMap::new(model, omega, &opts);
            edge_track(&map, l, s, &eopts, &opts, cancel)
        })
        .collect::<Result<_, StudyError>>()?;
    let mut found: Vec<Option<Orbit<M::Discrete>>> = Vec::with_capacity(pairs.len());
    let mut bounds: Vec<Option<BasinBoundary>> = Vec::with_capacity(pairs.len());
    let mut edge_tracked = Vec::new();
    let mut either_side = Vec::new();
    for ((l, _), (e, runs)) in pairs.iter().zip(tracked) {
        c.runs += runs;
        match e {
            Some(e) => {
                edge_tracked.push(l.speed_mph);
                if either_side.is_empty() {
                    either_side = e
                        .either_side
                        .iter()
                        .map(|(lam, fate)| (*lam, *fate == Fate::Severe))
                        .collect();
                }
                bounds.push(Some(BasinBoundary {
                    speed_mph: l.speed_mph,
                    lambda: e.lambda,
                    distance_in: e.boundary_distance_in,
                    distance_deg: e.boundary_distance_deg,
                    segment_in: e.segment_in,
                    bracket: eopts.bracket_in / e.segment_in.max(1e-300),
                }));
                found.push(Some(e.saddle));
            }
            None => {
                bounds.push(None);
                found.push(None);
            }
        }
    }
    // Natural continuation into the speeds edge tracking missed, from a found neighbour.
    let mut changed = true;
    let mut tried = vec![false; pairs.len()];
    while changed {
        changed = false;
        for i in 0..pairs.len() {
            if found[i].is_some() || tried[i] {
                continue;
            }
            let from = [i.wrapping_sub(1), i + 1]
                .into_iter()
                .find(|&j| j < pairs.len() && found[j].is_some());
            let Some(j) = from else {
                continue;
            };
            tried[i] = true;
            if cancel.load(Ordering::Relaxed) {
                return Err(StudyError::Cancelled);
            }
            let (l, s) = pairs[i];
            let Some(g) = found[j].as_ref() else {
                continue;
            };
            // The guess keeps the neighbouring saddle's offset from its severe orbit.
            let sj = pairs[j].1;
            let gy: Vec<f64> = (0..g.y0.len())
                .map(|k| s.y0[k] + (g.y0[k] - sj.y0[k]))
                .collect();
            let (model, omega) = at.at(l.speed_mph)?;
            let map = PoincareMap::new(model, omega, &opts);
            match shoot(&map, l.speed_mph, gy, g.discrete, &opts, cancel) {
                Ok(o) => {
                    c.runs += (n + 1) * (o.iterations as u64 + 1);
                    if is_saddle(&o, l, s) {
                        let (b, runs) = boundary(&map, l, s, &o, BOUNDARY_BRACKET, &eopts, cancel)?;
                        c.runs += runs;
                        bounds[i] = Some(b);
                        found[i] = Some(o);
                        changed = true;
                    }
                }
                Err(StudyError::Cancelled) => return Err(StudyError::Cancelled),
                Err(_) => c.runs += (n + 1) * opts.max_iter as u64,
            }
        }
    }
    let (orbits, boundary): (Vec<_>, Vec<_>) = found
        .into_iter()
        .zip(bounds)
        .filter_map(|(o, b)| Some((o?, b?)))
        .unzip();
    if orbits.is_empty() {
        return Ok(None);
    }
    Ok(Some(MiddleBranch {
        orbits,
        boundary,
        edge_tracked,
        either_side,
    }))
}
