//! The continuation's building blocks: scaled coordinates, the extended Jacobian and its
//! tangent, and the Newton–Broyden corrector that accepts kinks of the map.

use std::sync::atomic::AtomicBool;

use nalgebra::{DMatrix, DVector};

use crate::error::StudyError;

use super::map::PoincareMap;
use super::monodromy::{
    floquet_with, linearize, lstsq, neutral_directions, with_rows, Linearization,
};
use super::shooting::{ModelAt, Orbit};
use super::{OrbitMeasures, PeriodicModel, ShootingOptions};

/// Corrector tolerance on the curve, in units of the shooting tolerance.
pub const CORRECTOR_TOL_FACTOR: f64 = 100.0;

/// Relative difference of the Jacobians from increments ε and 10ε above which a point is
/// taken to straddle a kink of the map (a change of the event sequence within 10ε), and a
/// sign change of a test function there is not a bifurcation.
pub const KINK_TOL: f64 = 0.05;

/// Scaled coordinates u = (W y, v) and back.
pub(super) struct Scale {
    pub(super) w: Vec<f64>,
}

impl Scale {
    pub(super) fn up(&self, y: &[f64], v: f64) -> DVector<f64> {
        let n = y.len();
        DVector::from_iterator(n + 1, y.iter().zip(&self.w).map(|(a, b)| a * b).chain([v]))
    }

    pub(super) fn down(&self, u: &DVector<f64>) -> (Vec<f64>, f64) {
        let n = self.w.len();
        ((0..n).map(|i| u[i] / self.w[i]).collect(), u[n])
    }
}

/// The extended Jacobian [W(M − I)W⁻¹ | W ∂φ/∂v] (n × (n+1)) in scaled coordinates.
fn extended(lin: &Linearization<impl Copy>, w: &[f64]) -> Result<DMatrix<f64>, StudyError> {
    let dv = lin
        .dphi_dv
        .as_ref()
        .ok_or_else(|| StudyError::Numerical("speed derivative missing".into()))?;
    Ok(extended_of(&lin.monodromy, dv, w))
}

/// [`extended`] from the monodromy `m` and the speed derivative `dv` [state units per mph].
fn extended_of(m: &DMatrix<f64>, dv: &DVector<f64>, w: &[f64]) -> DMatrix<f64> {
    let n = w.len();
    DMatrix::from_fn(n, n + 1, |i, j| {
        if j < n {
            w[i] * (m[(i, j)] - if i == j { 1.0 } else { 0.0 }) / w[j]
        } else {
            w[i] * dv[i]
        }
    })
}

/// Unit tangent of the curve: the null vector of `jx` orthogonal to the neutral
/// directions `nd` (a family of orbits at each speed), oriented along `prev`.
pub(super) fn tangent(
    jx: &DMatrix<f64>,
    nd: &[DVector<f64>],
    prev: &DVector<f64>,
) -> Result<DVector<f64>, StudyError> {
    let n = jx.nrows();
    let mut rows: Vec<DVector<f64>> = nd.to_vec();
    rows.push(prev.clone());
    let mut rhs = vec![0.0; nd.len()];
    rhs.push(1.0);
    let (big, b) = with_rows(jx, &DVector::zeros(n), &rows, &rhs);
    let t = lstsq(big, &b)?;
    let norm = t.norm();
    if !(norm > 0.0 && norm.is_finite()) {
        return Err(StudyError::Numerical("degenerate tangent".into()));
    }
    Ok(t / norm)
}

/// The neutral directions of an extended Jacobian [A | b], as (n+1)-vectors with no speed
/// component.
pub(super) fn neutral_of(jx: &DMatrix<f64>) -> Vec<DVector<f64>> {
    let n = jx.nrows();
    let a = jx.columns(0, n).into_owned();
    let b = jx.column(n).into_owned();
    neutral_directions(&a, Some(&b))
        .column_iter()
        .map(|c| DVector::from_iterator(n + 1, c.iter().copied().chain([0.0])))
        .collect()
}

/// A weighted residual, the discrete state at the period's end and the measures if asked.
pub(super) type Residual<D> = (DVector<f64>, D, Option<OrbitMeasures>);

/// Continuation state for one model family: the flow, the scaling and the run count.
pub(super) struct Continuer<'a, M: PeriodicModel> {
    pub(super) at: &'a dyn ModelAt<M>,
    pub(super) opts: ShootingOptions,
    pub(super) scale: Scale,
    pub(super) cancel: &'a AtomicBool,
    pub(super) runs: u64,
    /// Speed increment of the ∂φ/∂v column [mph].
    pub(super) dv: f64,
    /// Corrector tolerance on the weighted residual [in].
    pub(super) tol: f64,
}

/// A corrected point with its finite-difference linearization.
pub(super) struct Corrected<D> {
    pub(super) orbit: Orbit<D>,
    pub(super) jx: DMatrix<f64>,
    pub(super) nd: Vec<DVector<f64>>,
    pub(super) u: DVector<f64>,
}

/// What the Broyden corrector returns: the point, its discrete state and the residual runs
/// it took.
pub(super) struct Solution<D> {
    pub(super) u: DVector<f64>,
    pub(super) d: D,
    pub(super) runs: u32,
}

impl<M: PeriodicModel> Continuer<'_, M> {
    /// The same continuation state with no runs counted (for work alongside this one).
    pub(super) fn fork(&self) -> Self {
        Continuer {
            at: self.at,
            opts: self.opts,
            scale: Scale {
                w: self.scale.w.clone(),
            },
            cancel: self.cancel,
            runs: 0,
            dv: self.dv,
            tol: self.tol,
        }
    }

    fn maps(&self, v: f64) -> Result<(PoincareMap<M>, PoincareMap<M>), StudyError> {
        let (m, om) = self.at.at(v)?;
        let (m2, om2) = self.at.at(v + self.dv)?;
        Ok((
            PoincareMap::new(m, om, &self.opts),
            PoincareMap::new(m2, om2, &self.opts),
        ))
    }

    /// u with its state put on the constraints of `d`.
    fn on_section(&self, u: &mut DVector<f64>, d: M::Discrete) -> Result<(), StudyError> {
        let (mut y, v) = self.scale.down(u);
        let (m, _) = self.at.at(v)?;
        m.project(d, &mut y);
        *u = self.scale.up(&y, v);
        Ok(())
    }

    /// Whether the extended Jacobian `jx` at u is the map's derivative and not a slope
    /// across a kink: the same differences with a 10× increment agree within
    /// [`KINK_TOL`] (n + 2 runs).
    pub(super) fn smooth_at(
        &mut self,
        u: &DVector<f64>,
        d: M::Discrete,
        jx: &DMatrix<f64>,
    ) -> Result<bool, StudyError> {
        let fd = self.opts.fd_step_in;
        self.opts.fd_step_in = 10.0 * fd;
        let other = self.lin_at(u, d);
        self.opts.fd_step_in = fd;
        let (_, j2) = other?;
        Ok((&j2 - jx).norm() <= KINK_TOL * jx.norm())
    }

    /// Linearize at u with discrete state d (n + 2 runs, the columns in parallel).
    pub(super) fn lin_at(
        &mut self,
        u: &DVector<f64>,
        d: M::Discrete,
    ) -> Result<(Linearization<M::Discrete>, DMatrix<f64>), StudyError> {
        let (y, v) = self.scale.down(u);
        let (map, map2) = self.maps(v)?;
        let lin = linearize(&map, &y, d, Some((&map2, self.dv)), &self.opts, self.cancel)?;
        self.runs += y.len() as u64 + 2;
        let jx = extended(&lin, &self.scale.w)?;
        Ok((lin, jx))
    }

    /// The extended Jacobian at an orbit found by shooting: its monodromy is the last
    /// Newton iteration's, taken at y₀ itself with these differences, so only the speed
    /// column is new (2 runs, against n + 2 for [`Self::lin_at`]; the same numbers).
    pub(super) fn jx_of(&mut self, o: &Orbit<M::Discrete>) -> Result<DMatrix<f64>, StudyError> {
        let (map, map2) = self.maps(o.speed_mph)?;
        let (y, d, cancel) = (&o.y0, o.discrete, self.cancel);
        let (base, moved) = rayon::join(
            move || map.apply(y, d, false, cancel),
            move || map2.apply(y, d, false, cancel),
        );
        let (phi, phi2) = (base?.0, moved?.0);
        self.runs += 2;
        let n = y.len();
        let dv = DVector::from_iterator(n, (0..n).map(|i| (phi2[i] - phi[i]) / self.dv));
        Ok(extended_of(&o.monodromy, &dv, &self.scale.w))
    }

    /// Residual W(φ(y) − y) at u (one run), with the end discrete state and, if asked
    /// for, the orbit's measures.
    pub(super) fn residual(
        &mut self,
        u: &DVector<f64>,
        d: M::Discrete,
        measure: bool,
    ) -> Result<Residual<M::Discrete>, StudyError> {
        let (y, v) = self.scale.down(u);
        let (m, om) = self.at.at(v)?;
        let map = PoincareMap::new(m, om, &self.opts);
        let (phi, d_end, meas) = map.apply(&y, d, measure, self.cancel)?;
        self.runs += 1;
        let n = y.len();
        Ok((
            DVector::from_iterator(n, (0..n).map(|i| self.scale.w[i] * (phi[i] - y[i]))),
            d_end,
            meas,
        ))
    }

    /// Newton–Broyden corrector on the hyperplane hᵀ(u − u_p) = 0 (h = `normal`) from the
    /// prediction u_p, starting from the Jacobian `jac` (a finite-difference one from an
    /// earlier point) and improving it by Broyden's rank-one update after every step —
    /// one run per iteration instead of n + 2 for a fresh Jacobian. The map is piecewise
    /// smooth (every change of the stick–slip sequence is a kink), so a step is damped by
    /// backtracking when the residual does not fall, and the point is accepted as soon as
    /// the residual is small, whatever the Jacobian's quality; `None` when it stalls.
    pub(super) fn broyden(
        &mut self,
        u_pred: &DVector<f64>,
        normal: &DVector<f64>,
        jac: &DMatrix<f64>,
        nd: &[DVector<f64>],
        d: M::Discrete,
        max_iter: u32,
    ) -> Result<Option<Solution<M::Discrete>>, StudyError> {
        // A trial state far off the curve can make the flow itself fail (a diverged
        // integration): that is a failed correction, not a failed study.
        match self.broyden_inner(u_pred, normal, jac, nd, d, max_iter) {
            Err(StudyError::Numerical(_)) => Ok(None),
            other => other,
        }
    }

    fn broyden_inner(
        &mut self,
        u_pred: &DVector<f64>,
        normal: &DVector<f64>,
        jac: &DMatrix<f64>,
        nd: &[DVector<f64>],
        mut d: M::Discrete,
        max_iter: u32,
    ) -> Result<Option<Solution<M::Discrete>>, StudyError> {
        let tol = self.tol;
        let mut jac = jac.clone();
        let mut u = u_pred.clone();
        self.on_section(&mut u, d)?;
        let mut runs = 0u32;
        let (mut r, mut d_end, _) = self.residual(&u, d, false)?;
        runs += 1;
        let mut switches = 0;
        while d_end != d && switches < 3 {
            // The section's discrete state is the flow's: take it and start again.
            d = d_end;
            self.on_section(&mut u, d)?;
            (r, d_end, _) = self.residual(&u, d, false)?;
            runs += 1;
            switches += 1;
        }
        if d_end != d {
            return Ok(None);
        }
        let mut stalls = 0;
        while runs < max_iter {
            let res = r.norm();
            if !res.is_finite() {
                return Ok(None);
            }
            if res < tol {
                return Ok(Some(Solution { u, d, runs }));
            }
            // Rows: the residual, no step along a family's neutral directions, the
            // hyperplane.
            let mut rows = nd.to_vec();
            rows.push(normal.clone());
            let mut extra = vec![0.0; nd.len()];
            extra.push(-normal.dot(&(&u - u_pred)));
            let (big, rhs) = with_rows(&jac, &(-&r), &rows, &extra);
            let du = lstsq(big, &rhs)?;
            // Backtracking on the residual norm: halve up to twice.
            let mut lambda = 1.0;
            let (u_new, r_new) = loop {
                let mut u_try = &u + &du * lambda;
                self.on_section(&mut u_try, d)?;
                let (r_try, d_try, _) = self.residual(&u_try, d, false)?;
                runs += 1;
                if d_try != d {
                    // A different discrete state at the section: restart there.
                    d = d_try;
                    self.on_section(&mut u_try, d)?;
                    let (r2, d2, _) = self.residual(&u_try, d, false)?;
                    runs += 1;
                    if d2 != d {
                        return Ok(None);
                    }
                    break (u_try, r2);
                }
                if r_try.norm() < res || lambda < 0.3 || runs >= max_iter {
                    break (u_try, r_try);
                }
                // The rejected trial still tells the Jacobian something.
                broyden_update(&mut jac, &(&u_try - &u), &(&r_try - &r));
                lambda *= 0.5;
            };
            broyden_update(&mut jac, &(&u_new - &u), &(&r_new - &r));
            // Across kinks the convergence is linear; give up only when the residual has
            // not fallen by a third over three iterations.
            if r_new.norm() > 0.9 * res {
                stalls += 1;
                if stalls >= 3 {
                    return Ok(None);
                }
            } else {
                stalls = 0;
            }
            u = u_new;
            r = r_new;
        }
        Ok(if r.norm() < tol {
            Some(Solution { u, d, runs })
        } else {
            None
        })
    }

    /// A full curve point at u (corrected, discrete state d): its finite-difference
    /// linearization, multipliers and measures.
    pub(super) fn point_at(
        &mut self,
        u: DVector<f64>,
        d: M::Discrete,
        iterations: u32,
    ) -> Result<Option<Corrected<M::Discrete>>, StudyError> {
        let (lin, jx) = match self.lin_at(&u, d) {
            Err(StudyError::Numerical(_)) => return Ok(None),
            other => other?,
        };
        if lin.d_end != d {
            return Ok(None);
        }
        let (y, v) = self.scale.down(&u);
        let res: Vec<f64> = lin
            .phi
            .iter()
            .zip(&y)
            .zip(&self.scale.w)
            .map(|((a, b), w)| (a - b) * w)
            .collect();
        let nd = neutral_of(&jx);
        let floquet = floquet_with(&lin.monodromy, nd.len());
        Ok(Some(Corrected {
            orbit: Orbit {
                speed_mph: v,
                y0: y,
                discrete: d,
                measures: lin.measures,
                monodromy: lin.monodromy,
                floquet,
                residual_in: res.iter().map(|x| x * x).sum::<f64>().sqrt(),
                iterations,
            },
            jx,
            nd,
            u,
        }))
    }

    /// Correct from u_pred on the hyperplane normal to `normal` and linearize there.
    pub(super) fn point(
        &mut self,
        u_pred: DVector<f64>,
        normal: &DVector<f64>,
        jx: &DMatrix<f64>,
        nd: &[DVector<f64>],
        d: M::Discrete,
        max_iter: u32,
    ) -> Result<Option<Corrected<M::Discrete>>, StudyError> {
        let Some(s) = self.broyden(&u_pred, normal, jx, nd, d, max_iter)? else {
            return Ok(None);
        };
        self.point_at(s.u, s.d, s.runs)
    }
}

/// Broyden's ("good") rank-one update J ← J + (Δr − J Δu) Δuᵀ / ΔuᵀΔu: the least change of
/// J that maps the step taken onto the residual change seen.
pub(super) fn broyden_update(jac: &mut DMatrix<f64>, du: &DVector<f64>, dr: &DVector<f64>) {
    let ss = du.dot(du);
    if !(ss > 1e-30 && ss.is_finite()) {
        return;
    }
    let corr = (dr - &*jac * du) * du.transpose() / ss;
    if corr.iter().all(|x| x.is_finite()) {
        *jac += corr;
    }
}
