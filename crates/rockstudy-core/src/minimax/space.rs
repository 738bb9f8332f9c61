//! The search box in normalized coordinates and the repaired options.

use super::types::OptOptions;

/// Replacement for an unusable `initial_step`.
const DEFAULT_STEP: f64 = 0.1;
/// Smallest tolerance used, so step halving cannot go on for ever.
const MIN_TOLERANCE: f64 = 1e-12;

/// Options after repair of unusable values.
pub(super) struct Settings {
    pub(super) budget: usize,
    pub(super) step: f64,
    pub(super) tol: f64,
}

impl Settings {
    pub(super) fn new(opts: &OptOptions) -> Self {
        let step = if opts.initial_step.is_finite() && opts.initial_step > 0.0 {
            opts.initial_step.min(1.0)
        } else {
            DEFAULT_STEP
        };
        // `f64::max` ignores NaN, so a NaN tolerance also becomes the floor.
        let tol = opts.tolerance.max(MIN_TOLERANCE);
        Self {
            budget: opts.max_evaluations,
            step,
            tol,
        }
    }
}

/// The search box: maps normalized coordinates of the free variables to full points.
pub(super) struct Space {
    bounds: Vec<(f64, f64)>,
    /// Indices of the variables with `lo < hi`; only these are searched.
    free: Vec<usize>,
    /// Per free variable, the normalized and the exact caller's coordinate of `x0`, so
    /// that `x0` (and every point sharing a coordinate with it) is evaluated exactly as
    /// given rather than after a round trip through `u`.
    anchor: Vec<(f64, f64)>,
}

impl Space {
    /// The box of the repaired `bounds`, anchored at `x0` (repaired and clamped).
    pub(super) fn new(bounds: &[(f64, f64)], x0: &[f64]) -> Self {
        let bounds: Vec<(f64, f64)> = bounds
            .iter()
            .map(|&(lo, hi)| match (lo.is_finite(), hi.is_finite()) {
                (true, true) => (lo.min(hi), lo.max(hi)),
                (true, false) => (lo, lo),
                (false, true) => (hi, hi),
                (false, false) => (0.0, 0.0),
            })
            .collect();
        let free: Vec<usize> = (0..bounds.len())
            .filter(|&i| bounds[i].0 < bounds[i].1)
            .collect();
        let anchor = free
            .iter()
            .map(|&i| {
                let (lo, hi) = bounds[i];
                match x0.get(i) {
                    Some(&xi) if xi.is_finite() => (unit((xi - lo) / (hi - lo)), xi.clamp(lo, hi)),
                    _ => (0.5, lerp(lo, hi, 0.5)),
                }
            })
            .collect();
        Self {
            bounds,
            free,
            anchor,
        }
    }

    pub(super) fn dim(&self) -> usize {
        self.free.len()
    }

    /// Normalized coordinates of `x0`.
    pub(super) fn origin(&self) -> Vec<f64> {
        self.anchor.iter().map(|a| a.0).collect()
    }

    /// The full point of `u`; exact bounds at `u = 0` and `u = 1`, never outside them.
    pub(super) fn to_x(&self, u: &[f64]) -> Vec<f64> {
        let mut x: Vec<f64> = self.bounds.iter().map(|b| b.0).collect();
        for ((&i, &ui), &(ua, xa)) in self.free.iter().zip(u).zip(&self.anchor) {
            let (lo, hi) = self.bounds[i];
            x[i] = if ui == ua { xa } else { lerp(lo, hi, ui) };
        }
        x
    }
}

/// `lo + u·(hi − lo)`, exactly `lo` at `u ≤ 0` (and NaN) and `hi` at `u ≥ 1`.
fn lerp(lo: f64, hi: f64, u: f64) -> f64 {
    if u >= 1.0 {
        hi
    } else if u > 0.0 {
        (lo + u * (hi - lo)).clamp(lo, hi)
    } else {
        lo
    }
}

/// Projection onto `[0, 1]` (NaN → 0).
pub(super) fn unit(v: f64) -> f64 {
    if v >= 1.0 {
        1.0
    } else if v > 0.0 {
        v
    } else {
        0.0
    }
}

/// Max-norm distance of two points.
pub(super) fn max_distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}
