//! Rosenbrock's rotating-coordinates method ([`super::OptMethod::RotatingCoordinates`]).

use super::run::{Halt, Run};
use super::space::unit;

/// Rotating coordinates: step multiplier after a success.
const RC_EXPAND: f64 = 3.0;
/// Rotating coordinates: step multiplier after a failure (reverses the direction too).
const RC_CONTRACT: f64 = -0.5;

/// Rosenbrock's rotating-coordinates method in normalized coordinates.
pub(super) fn rotating_coordinates<E>(
    run: &mut Run<'_, '_, E>,
    u0: Vec<f64>,
    step0: f64,
    tol: f64,
) -> Result<(), Halt<E>> {
    let n = u0.len();
    // A step longer than the box diagonal cannot land anywhere new.
    let max_step = (n as f64).sqrt();
    let mut x = u0;
    let mut fx = run.eval1(&x)?;
    let mut dirs: Vec<Vec<f64>> = (0..n).map(|i| unit_vector(n, i)).collect();
    let mut steps = vec![step0; n];
    loop {
        // One stage: cycle through the directions until each has succeeded and failed.
        let mut progress = vec![0.0; n]; // total displacement in the current basis
        let mut succeeded = vec![false; n];
        let mut failed = vec![false; n];
        'stage: loop {
            for i in 0..n {
                if steps.iter().all(|s| s.abs() < tol) {
                    return Ok(());
                }
                let trial: Vec<f64> = x
                    .iter()
                    .zip(&dirs[i])
                    .map(|(xk, dk)| unit(xk + steps[i] * dk))
                    .collect();
                let ft = run.eval1(&trial)?;
                if ft < fx {
                    // Projection can bend the move, so book its components on every
                    // direction: the sum then is exactly the stage's displacement.
                    let moved: Vec<f64> = trial.iter().zip(&x).map(|(t, o)| t - o).collect();
                    for (p, d) in progress.iter_mut().zip(&dirs) {
                        *p += dot(&moved, d);
                    }
                    x = trial;
                    fx = ft;
                    succeeded[i] = true;
                    steps[i] = (steps[i] * RC_EXPAND).clamp(-max_step, max_step);
                } else {
                    failed[i] = true;
                    steps[i] *= RC_CONTRACT;
                }
                if succeeded.iter().zip(&failed).all(|(s, f)| *s && *f) {
                    break 'stage;
                }
            }
        }
        dirs = rotate(&dirs, &progress);
        // Keep the learned step lengths, restarting every direction forwards.
        for s in &mut steps {
            *s = s.abs();
        }
    }
}

/// Gram–Schmidt rotation: the new first direction is the stage's total displacement
/// `A_1 = Σ λ_j d_j`, the next ones the orthogonalized partial sums `A_i = Σ_{j≥i} λ_j d_j`.
/// A partial sum that is (nearly) dependent on the earlier ones, e.g. when some `λ_i = 0`,
/// is replaced by the old direction, and that failing by a unit vector, so the result is
/// always an orthonormal basis.
fn rotate(dirs: &[Vec<f64>], lambda: &[f64]) -> Vec<Vec<f64>> {
    let n = dirs.len();
    let mut sums = vec![Vec::new(); n];
    let mut acc = vec![0.0; n];
    for i in (0..n).rev() {
        for (a, d) in acc.iter_mut().zip(&dirs[i]) {
            *a += lambda[i] * d;
        }
        sums[i] = acc.clone();
    }
    let mut basis: Vec<Vec<f64>> = Vec::with_capacity(n);
    for i in 0..n {
        let mut candidates = [sums[i].clone(), dirs[i].clone()]
            .into_iter()
            .chain((0..n).map(|k| unit_vector(n, k)));
        if let Some(v) = candidates.find_map(|c| orthonormalize(&c, &basis)) {
            basis.push(v);
        }
    }
    if basis.len() == n {
        basis
    } else {
        dirs.to_vec()
    }
}

/// `v` made orthogonal to the orthonormal `basis` and normalized, unless (nearly) dependent.
fn orthonormalize(v: &[f64], basis: &[Vec<f64>]) -> Option<Vec<f64>> {
    let norm0 = dot(v, v).sqrt();
    if !(norm0 > 0.0 && norm0.is_finite()) {
        return None;
    }
    let mut w = v.to_vec();
    // Two passes of modified Gram–Schmidt keep the basis orthogonal to rounding level.
    for _ in 0..2 {
        for b in basis {
            let c = dot(&w, b);
            for (wk, bk) in w.iter_mut().zip(b) {
                *wk -= c * bk;
            }
        }
    }
    let norm = dot(&w, &w).sqrt();
    (norm > 1e-10 * norm0).then(|| w.iter().map(|wk| wk / norm).collect())
}

fn unit_vector(n: usize, i: usize) -> Vec<f64> {
    let mut v = vec![0.0; n];
    v[i] = 1.0;
    v
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}
