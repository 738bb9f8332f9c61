//! The Nelder–Mead simplex, bounded by projection ([`super::OptMethod::NelderMead`]).

use super::run::{Halt, Run};
use super::space::{max_distance, unit};

/// Nelder–Mead reflection, expansion, contraction and shrink coefficients.
const NM_REFLECT: f64 = 1.0;
const NM_EXPAND: f64 = 2.0;
const NM_CONTRACT: f64 = 0.5;
const NM_SHRINK: f64 = 0.5;

/// Nelder–Mead in normalized coordinates, every trial point projected into the box.
pub(super) fn nelder_mead<E>(
    run: &mut Run<'_, '_, E>,
    u0: Vec<f64>,
    step: f64,
    tol: f64,
) -> Result<(), Halt<E>> {
    let n = u0.len();
    // Initial simplex: x0 plus one step along each axis, towards the side with room.
    let mut points = Vec::with_capacity(n + 1);
    for i in 0..n {
        let mut v = u0.clone();
        v[i] = if u0[i] + step <= 1.0 || u0[i] < 0.5 {
            unit(u0[i] + step)
        } else {
            unit(u0[i] - step)
        };
        points.push(v);
    }
    points.insert(0, u0);
    let values = run.eval(&points)?;
    let mut simplex: Vec<(Vec<f64>, f64)> = points.into_iter().zip(values).collect();
    loop {
        // Stable sort: among equal values the older vertex ranks better.
        simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
        let size = simplex[1..]
            .iter()
            .map(|(v, _)| max_distance(v, &simplex[0].0))
            .fold(0.0, f64::max);
        if size < tol {
            return Ok(());
        }
        let f_best = simplex[0].1;
        let f_second = simplex[n - 1].1;
        let (worst, f_worst) = simplex[n].clone();
        let mut centroid = vec![0.0; n];
        for (v, _) in &simplex[..n] {
            for (c, vk) in centroid.iter_mut().zip(v) {
                *c += vk / n as f64;
            }
        }
        // c + t·(c − worst), projected.
        let along = |t: f64| -> Vec<f64> {
            centroid
                .iter()
                .zip(&worst)
                .map(|(c, w)| unit(c + t * (c - w)))
                .collect()
        };
        let reflected = along(NM_REFLECT);
        let f_reflected = run.eval1(&reflected)?;
        if f_reflected < f_best {
            let expanded = along(NM_REFLECT * NM_EXPAND);
            let f_expanded = run.eval1(&expanded)?;
            simplex[n] = if f_expanded < f_reflected {
                (expanded, f_expanded)
            } else {
                (reflected, f_reflected)
            };
            continue;
        }
        if f_reflected < f_second {
            simplex[n] = (reflected, f_reflected);
            continue;
        }
        let (contracted, accept) = if f_reflected < f_worst {
            let outside = along(NM_REFLECT * NM_CONTRACT);
            let f_outside = run.eval1(&outside)?;
            ((outside, f_outside), f_outside <= f_reflected)
        } else {
            let inside = along(-NM_CONTRACT);
            let f_inside = run.eval1(&inside)?;
            ((inside, f_inside), f_inside < f_worst)
        };
        if accept {
            simplex[n] = contracted;
            continue;
        }
        // Shrink towards the best vertex: n independent points, one batch.
        let best = simplex[0].0.clone();
        let shrunk: Vec<Vec<f64>> = simplex[1..]
            .iter()
            .map(|(v, _)| {
                v.iter()
                    .zip(&best)
                    .map(|(vk, bk)| unit(bk + NM_SHRINK * (vk - bk)))
                    .collect()
            })
            .collect();
        let values = run.eval(&shrunk)?;
        for (slot, (v, fv)) in simplex[1..].iter_mut().zip(shrunk.into_iter().zip(values)) {
            *slot = (v, fv);
        }
    }
}
