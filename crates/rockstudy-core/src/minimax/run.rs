//! The evaluation bookkeeping of one start (budget, cache, best point, history) that every
//! method drives, and the restart loop shared by the restarting methods.

use std::collections::HashMap;

use super::space::{unit, Space};
use super::types::Evaluation;

/// Why a method stopped before converging.
pub(super) enum Halt<E> {
    /// The start's evaluation budget is used up.
    Budget,
    /// The objective failed.
    Failed(E),
}

/// The caller's batch objective.
pub(super) type BatchFn<'f, E> = dyn FnMut(&[Vec<f64>]) -> Result<Vec<f64>, E> + 'f;

/// The evaluation bookkeeping of one start: budget, cache, best point and history.
pub(super) struct Run<'a, 'f, E> {
    pub(super) f: &'a mut BatchFn<'f, E>,
    pub(super) space: &'a Space,
    pub(super) start: usize,
    pub(super) budget: usize,
    pub(super) used: usize,
    pub(super) batches: usize,
    /// Objective values by the bit pattern of the evaluated point.
    pub(super) cache: HashMap<Vec<u64>, f64>,
    /// Best normalized point and its value.
    pub(super) best: Option<(Vec<f64>, f64)>,
    pub(super) history: &'a mut Vec<Evaluation>,
}

impl<E> Run<'_, '_, E> {
    /// Values of the normalized points `us` (projected into the box), evaluating the ones
    /// not seen before in one call of the objective. If the budget cannot cover them all,
    /// as many as it allows are evaluated (and recorded) and `Halt::Budget` is returned.
    pub(super) fn eval(&mut self, us: &[Vec<f64>]) -> Result<Vec<f64>, Halt<E>> {
        let us: Vec<Vec<f64>> = us
            .iter()
            .map(|u| u.iter().copied().map(unit).collect())
            .collect();
        let xs: Vec<Vec<f64>> = us.iter().map(|u| self.space.to_x(u)).collect();
        let keys: Vec<Vec<u64>> = xs.iter().map(|x| point_key(x)).collect();
        // First occurrence of every point not in the cache, in order.
        let mut fresh: Vec<usize> = Vec::new();
        for (i, key) in keys.iter().enumerate() {
            if !self.cache.contains_key(key) && !fresh.iter().any(|&j| keys[j] == *key) {
                fresh.push(i);
            }
        }
        let room = self.budget.saturating_sub(self.used);
        let truncated = fresh.len() > room;
        fresh.truncate(room);
        if !fresh.is_empty() {
            let batch: Vec<Vec<f64>> = fresh.iter().map(|&i| xs[i].clone()).collect();
            let values = (self.f)(&batch).map_err(Halt::Failed)?;
            for (slot, &i) in fresh.iter().enumerate() {
                let value = values
                    .get(slot)
                    .copied()
                    .filter(|v| v.is_finite())
                    .unwrap_or(f64::INFINITY);
                self.cache.insert(keys[i].clone(), value);
                self.record(&us[i], xs[i].clone(), value);
            }
            self.batches += 1;
        }
        if truncated {
            return Err(Halt::Budget);
        }
        Ok(keys
            .iter()
            .map(|k| self.cache.get(k).copied().unwrap_or(f64::INFINITY))
            .collect())
    }

    /// Value of a single normalized point.
    pub(super) fn eval1(&mut self, u: &[f64]) -> Result<f64, Halt<E>> {
        let values = self.eval(&[u.to_vec()])?;
        Ok(values.first().copied().unwrap_or(f64::INFINITY))
    }

    /// Best value so far (`+∞` before the first evaluation).
    pub(super) fn best_value(&self) -> f64 {
        self.best.as_ref().map_or(f64::INFINITY, |(_, b)| *b)
    }

    fn record(&mut self, u: &[f64], x: Vec<f64>, objective: f64) {
        // (Written as a match: `Option::is_none_or` needs Rust 1.82.)
        let improved = match &self.best {
            Some((_, best)) => objective < *best,
            None => true,
        };
        if improved {
            self.best = Some((u.to_vec(), objective));
        }
        let best_so_far = self.best.as_ref().map_or(objective, |(_, b)| *b);
        self.history.push(Evaluation {
            start: self.start,
            evaluation: self.used,
            batch: self.batches,
            x,
            objective,
            best_so_far,
        });
        self.used += 1;
    }
}

/// Exact identity of a point for the cache (`-0.0` and `0.0` are the same point).
pub(super) fn point_key(x: &[f64]) -> Vec<u64> {
    x.iter()
        .map(|&v| if v == 0.0 { 0 } else { v.to_bits() })
        .collect()
}

/// One local search: normalized start point, initial step, tolerance.
pub(super) type LocalSearch<E> = fn(&mut Run<'_, '_, E>, Vec<f64>, f64, f64) -> Result<(), Halt<E>>;

/// Runs `search` from `u0`, then restarts it from the best point with fresh state and a
/// smaller step `√(step·tol)` for as long as a run improves the best value.
///
/// Why: a rotated direction set or a simplex flattened against a bound can stall on a
/// kink or a face of the box far from the optimum, and the convergence test cannot tell.
/// A fresh axis-aligned start is the cheap check; the small step grows again (×3 per
/// rotating-coordinates success, ×2 per Nelder–Mead expansion) if there is room to move.
pub(super) fn with_restarts<E>(
    run: &mut Run<'_, '_, E>,
    u0: Vec<f64>,
    step: f64,
    tol: f64,
    search: LocalSearch<E>,
) -> Result<(), Halt<E>> {
    let restart_step = (step * tol).sqrt();
    let mut u = u0;
    let mut step = step;
    loop {
        let before = run.best_value();
        search(run, u, step, tol)?;
        match &run.best {
            Some((best_u, best_f)) if *best_f < before => u = best_u.clone(),
            _ => return Ok(()),
        }
        step = restart_step;
    }
}
