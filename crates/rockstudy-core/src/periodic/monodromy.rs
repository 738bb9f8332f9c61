//! The monodromy by forward differences of the flow, its Floquet multipliers and
//! neutral directions, and the least-squares helpers shooting and continuation share.

use std::sync::atomic::AtomicBool;

use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;
use serde::Serialize;

use crate::error::StudyError;

use super::map::PoincareMap;
use super::{OrbitMeasures, PeriodicModel, ShootingOptions};

/// φ(y₀) and its Jacobian by forward differences (weighted increments), optionally with the
/// derivative in speed (`speed`: the map at v + δv and δv [mph]). Columns run in parallel.
pub struct Linearization<D> {
    pub phi: Vec<f64>,
    pub d_end: D,
    pub measures: OrbitMeasures,
    /// ∂φ/∂y (n × n): the monodromy matrix.
    pub monodromy: DMatrix<f64>,
    /// ∂φ/∂v [state units per mph], if asked for.
    pub dphi_dv: Option<DVector<f64>>,
}

/// The monodromy of `map` at (y, d) by forward differences; with `speed` also ∂φ/∂v.
pub fn linearize<M: PeriodicModel>(
    map: &PoincareMap<M>,
    y: &[f64],
    d: M::Discrete,
    speed: Option<(&PoincareMap<M>, f64)>,
    opts: &ShootingOptions,
    cancel: &AtomicBool,
) -> Result<Linearization<M::Discrete>, StudyError> {
    let n = y.len();
    let w = map.model.weights(n, map.omega);
    // Column j < n perturbs y_j, column n is the speed column, n + 1 the base run. The
    // models hold caches (not Sync): every job gets its own copy of its map.
    let jobs: Vec<(usize, Vec<f64>, PoincareMap<M>)> = (0..=n + 1)
        .filter(|&j| j != n || speed.is_some())
        .map(|j| {
            let mut yj = y.to_vec();
            let which = match speed {
                Some((m, _)) if j == n => m,
                _ => map,
            };
            if j < n {
                yj[j] += opts.fd_step_in / w[j];
            }
            (j, yj, which.clone())
        })
        .collect();
    let runs: Vec<_> = jobs
        .into_par_iter()
        .map(|(j, yj, which)| Ok((j, which.apply(&yj, d, j == n + 1, cancel)?)))
        .collect::<Result<Vec<_>, StudyError>>()?;
    let mut base = None;
    let mut dv = None;
    let mut mono = DMatrix::zeros(n, n);
    let mut pending = Vec::new();
    for (j, out) in runs {
        if j == n + 1 {
            base = Some(out);
        } else {
            pending.push((j, out.0));
        }
    }
    let (phi, d_end, measures) =
        base.ok_or_else(|| StudyError::Numerical("the base run of a Jacobian is missing".into()))?;
    for (j, yj) in pending {
        if j < n {
            let hj = opts.fd_step_in / w[j];
            for i in 0..n {
                mono[(i, j)] = (yj[i] - phi[i]) / hj;
            }
        } else if let Some((_, dvs)) = speed {
            dv = Some(DVector::from_iterator(
                n,
                (0..n).map(|i| (yj[i] - phi[i]) / dvs),
            ));
        }
    }
    Ok(Linearization {
        phi,
        d_end,
        measures: measures.unwrap_or_default(),
        monodromy: mono,
        dphi_dv: dv,
    })
}

/// Floquet multipliers of a monodromy matrix and what they say.
#[derive(Debug, Clone, Serialize, schemars::JsonSchema)]
pub struct Floquet {
    /// Multipliers as [re, im], by decreasing modulus (neutral ones included).
    pub multipliers: Vec<[f64; 2]>,
    /// Largest |μ| over the multipliers that are not neutral.
    pub max_abs_multiplier: f64,
    /// Every multiplier that is not neutral lies inside the unit circle (by
    /// [`STABILITY_MARGIN`]).
    pub stable: bool,
    /// Multipliers of modulus below 1e-9: directions the section's constraints (stuck
    /// friction, whose rates are projected out) remove from the flow.
    pub constrained_directions: usize,
    /// Multipliers at +1 of a continuum of orbits: friction stuck over the whole period
    /// holds any constant deflection it is given (within its stick range), so the orbit is
    /// one of a family; the multiplier is neither growth nor decay.
    pub neutral_directions: usize,
    /// Which of `multipliers` are neutral.
    #[serde(skip)]
    pub neutral: Vec<bool>,
}

/// A multiplier counts as outside the unit circle above 1 + this margin (the forward
/// differences are good to ~1e-6).
pub const STABILITY_MARGIN: f64 = 1e-5;

/// Singular values of the weighted W(M − I)W⁻¹ below this are neutral directions (when the
/// speed derivative lies in the range, i.e. the orbit is one of a family; at a fold it
/// does not). The forward differences are good to ~1e-6.
pub const NEUTRAL_TOL: f64 = 1e-5;

/// Eigenvalues of `m` (the monodromy): its Floquet multipliers; the `neutral` multipliers
/// nearest +1 are set apart. The matrix is singular in the directions a stuck element's
/// constraint removes (the flow projects them out at the first update): exact zero
/// multipliers, harmless for stability and for Newton (M − I stays regular there).
pub fn floquet_with(m: &DMatrix<f64>, neutral: usize) -> Floquet {
    let ev = m.clone().complex_eigenvalues();
    let mut mult: Vec<[f64; 2]> = ev.iter().map(|z| [z.re, z.im]).collect();
    mult.sort_by(|a, b| b[0].hypot(b[1]).total_cmp(&a[0].hypot(a[1])));
    let mut by_one: Vec<usize> = (0..mult.len()).collect();
    by_one.sort_by(|&i, &j| {
        let d = |z: &[f64; 2]| (z[0] - 1.0).hypot(z[1]);
        d(&mult[i]).total_cmp(&d(&mult[j]))
    });
    let skip: Vec<usize> = by_one.into_iter().take(neutral).collect();
    let max_abs = (0..mult.len())
        .filter(|i| !skip.contains(i))
        .map(|i| mult[i][0].hypot(mult[i][1]))
        .fold(0.0, f64::max);
    Floquet {
        constrained_directions: mult.iter().filter(|z| z[0].hypot(z[1]) < 1e-9).count(),
        stable: max_abs < 1.0 + STABILITY_MARGIN,
        max_abs_multiplier: max_abs,
        neutral_directions: neutral,
        neutral: (0..mult.len()).map(|i| skip.contains(&i)).collect(),
        multipliers: mult,
    }
}

/// [`floquet_with`] no neutral directions.
pub fn floquet(m: &DMatrix<f64>) -> Floquet {
    floquet_with(m, 0)
}

/// The neutral directions of the weighted W(M − I)W⁻¹ (`a`, n × n): right singular vectors
/// with singular value below [`NEUTRAL_TOL`] whose left vector is (nearly) orthogonal to the
/// weighted speed derivative `b` when given (else it is a fold, not a family). Columns.
pub(super) fn neutral_directions(a: &DMatrix<f64>, b: Option<&DVector<f64>>) -> DMatrix<f64> {
    let n = a.nrows();
    let svd = a.clone().svd(true, true);
    let (Some(u), Some(vt)) = (svd.u.as_ref(), svd.v_t.as_ref()) else {
        return DMatrix::zeros(n, 0);
    };
    let cols: Vec<DVector<f64>> = (0..svd.singular_values.len())
        .filter(|&i| svd.singular_values[i] < NEUTRAL_TOL)
        .filter(|&i| match b {
            Some(b) => u.column(i).dot(b).abs() <= 1e-3 * b.norm().max(1e-12),
            None => true,
        })
        .map(|i| vt.row(i).transpose())
        .collect();
    if cols.is_empty() {
        DMatrix::zeros(n, 0)
    } else {
        DMatrix::from_columns(&cols)
    }
}

/// Least-squares solve through the SVD (rank-deficient systems: the minimum-norm solution).
pub(super) fn lstsq(a: DMatrix<f64>, b: &DVector<f64>) -> Result<DVector<f64>, StudyError> {
    let x = a
        .svd(true, true)
        .solve(b, 1e-12)
        .map_err(|e| StudyError::Numerical(format!("singular shooting system: {e}")))?;
    if x.iter().all(|v| v.is_finite()) {
        Ok(x)
    } else {
        Err(StudyError::Numerical("non-finite Newton step".into()))
    }
}

/// Stack `extra` (rows) under `a`, and zeros under `b`.
pub(super) fn with_rows(
    a: &DMatrix<f64>,
    b: &DVector<f64>,
    extra: &[DVector<f64>],
    extra_rhs: &[f64],
) -> (DMatrix<f64>, DVector<f64>) {
    let (n, m) = a.shape();
    let k = extra.len();
    let mut big = DMatrix::zeros(n + k, m);
    big.view_mut((0, 0), (n, m)).copy_from(a);
    let mut rhs = DVector::zeros(n + k);
    rhs.rows_mut(0, n).copy_from(b);
    for (r, (row, v)) in extra.iter().zip(extra_rhs).enumerate() {
        for j in 0..m.min(row.len()) {
            big[(n + r, j)] = row[j];
        }
        rhs[n + r] = *v;
    }
    (big, rhs)
}
