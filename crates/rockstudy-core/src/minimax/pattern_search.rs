//! Hooke–Jeeves pattern search ([`super::OptMethod::PatternSearch`]).

use super::run::{Halt, Run};
use super::space::{max_distance, unit};

/// Hooke–Jeeves pattern search in normalized coordinates, one step for all variables.
pub(super) fn pattern_search<E>(
    run: &mut Run<'_, '_, E>,
    u0: Vec<f64>,
    step0: f64,
    tol: f64,
) -> Result<(), Halt<E>> {
    let mut base = u0;
    let mut f_base = run.eval1(&base)?;
    let mut step = step0;
    while step >= tol {
        let (mut x, mut fx) = explore(run, &base, f_base, step)?;
        if fx >= f_base {
            step *= 0.5;
            continue;
        }
        // Accept the improvement and keep moving along it while exploring around the
        // pattern point beats the base; a failure falls back to exploring around the base.
        loop {
            let pattern: Vec<f64> = x
                .iter()
                .zip(&base)
                .map(|(new, old)| unit(2.0 * new - old))
                .collect();
            base = x;
            f_base = fx;
            let f_pattern = run.eval1(&pattern)?;
            (x, fx) = explore(run, &pattern, f_pattern, step)?;
            // In exact arithmetic the points lie on a mesh of the current step, so a
            // result closer than half a step to the base is the base plus rounding error
            // (or a move shortened by the bounds, which exploring around the base finds
            // again): accepting it could let the search creep by ulps for ever.
            if fx >= f_base || max_distance(&x, &base) < 0.5 * step {
                break;
            }
        }
    }
    Ok(())
}

/// Exploratory moves around `center`: for each coordinate in turn, the `+step` and
/// `−step` trials (projected) are evaluated as one batch and the better one is kept if it
/// improves on the current point.
fn explore<E>(
    run: &mut Run<'_, '_, E>,
    center: &[f64],
    f_center: f64,
    step: f64,
) -> Result<(Vec<f64>, f64), Halt<E>> {
    let mut x = center.to_vec();
    let mut fx = f_center;
    for i in 0..x.len() {
        let trials: Vec<Vec<f64>> = [step, -step]
            .iter()
            .filter_map(|d| {
                let mut t = x.clone();
                t[i] = unit(t[i] + d);
                // A trial projected back onto the current point is no trial.
                (t[i] != x[i]).then_some(t)
            })
            .collect();
        if trials.is_empty() {
            continue;
        }
        let values = run.eval(&trials)?;
        let best = values.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1));
        if let Some((k, &v)) = best {
            if v < fx {
                x.clone_from(&trials[k]);
                fx = v;
            }
        }
    }
    Ok((x, fx))
}
