//! Newton shooting on r(y) = φ(y) − y, and the settled response it starts from.

use std::sync::atomic::AtomicBool;

use nalgebra::{DMatrix, DVector};

use crate::error::StudyError;
use crate::mcm::Mcm;
use crate::params::VehicleParams;
use crate::scm::Scm;
use crate::stick_slip::FrictionLaw;
use crate::track::TrackSpec;

use super::map::PoincareMap;
use super::monodromy::{floquet_with, linearize, lstsq, neutral_directions, with_rows, Floquet};
use super::{OrbitMeasures, PeriodicModel, ShootingOptions};

/// A converged periodic orbit at one speed.
#[derive(Debug, Clone)]
pub struct Orbit<D> {
    pub speed_mph: f64,
    pub y0: Vec<f64>,
    pub discrete: D,
    pub measures: OrbitMeasures,
    pub monodromy: DMatrix<f64>,
    pub floquet: Floquet,
    /// Weighted residual ‖W(φ(y₀) − y₀)‖ [in].
    pub residual_in: f64,
    pub iterations: u32,
}

fn wnorm(v: &[f64], w: &[f64]) -> f64 {
    v.iter()
        .zip(w)
        .map(|(a, b)| (a * b).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// Newton's method on r(y) = φ(y) − y from (y, d): the periodic orbit at the map's speed.
pub fn shoot<M: PeriodicModel>(
    map: &PoincareMap<M>,
    speed_mph: f64,
    mut y: Vec<f64>,
    mut d: M::Discrete,
    opts: &ShootingOptions,
    cancel: &AtomicBool,
) -> Result<Orbit<M::Discrete>, StudyError> {
    let n = y.len();
    let w = map.model.weights(n, map.omega);
    let mut last_res = f64::INFINITY;
    for it in 0..opts.max_iter {
        let lin = linearize(map, &y, d, None, opts, cancel)?;
        let r: Vec<f64> = lin.phi.iter().zip(&y).map(|(a, b)| a - b).collect();
        let res = wnorm(&r, &w);
        if res < opts.tol_in && lin.d_end == d {
            let a = DMatrix::from_fn(n, n, |i, j| {
                w[i] * (lin.monodromy[(i, j)] - if i == j { 1.0 } else { 0.0 }) / w[j]
            });
            let fl = floquet_with(&lin.monodromy, neutral_directions(&a, None).ncols());
            return Ok(Orbit {
                speed_mph,
                y0: y,
                discrete: d,
                measures: lin.measures,
                monodromy: lin.monodromy,
                floquet: fl,
                residual_in: res,
                iterations: it,
            });
        }
        if lin.d_end != d {
            // The discrete state at the section is the flow's: restart from the image.
            y = lin.phi;
            d = lin.d_end;
            continue;
        }
        // Weighted Newton step, orthogonal to the neutral directions (a family's member
        // nearest the iterate).
        let a = DMatrix::from_fn(n, n, |i, j| {
            w[i] * (lin.monodromy[(i, j)] - if i == j { 1.0 } else { 0.0 }) / w[j]
        });
        let nd = neutral_directions(&a, None);
        let rw = DVector::from_iterator(n, (0..n).map(|i| -w[i] * r[i]));
        let extra: Vec<DVector<f64>> = nd.column_iter().map(|c| c.into_owned()).collect();
        let zeros = vec![0.0; extra.len()];
        let (big, rhs) = with_rows(&a, &rw, &extra, &zeros);
        let dxw = lstsq(big, &rhs)?;
        let step = dxw.norm();
        let damp = if res < last_res || step < 10.0 * res {
            1.0
        } else {
            0.5
        };
        last_res = res;
        for i in 0..n {
            y[i] += damp * dxw[i] / w[i];
        }
        map.model.project(d, &mut y);
    }
    Err(StudyError::Numerical(format!(
        "shooting did not converge at {speed_mph} mph in {} iterations",
        opts.max_iter
    )))
}

/// Builds the model at a speed (the study's vehicle and track).
pub trait ModelAt<M>: Sync {
    fn at(&self, speed_mph: f64) -> Result<(M, f64), StudyError>;
}

/// The SCM with the exact friction law on `track`.
pub struct ScmAt {
    pub vehicle: VehicleParams,
    pub track: TrackSpec,
}

impl ModelAt<Scm> for ScmAt {
    fn at(&self, v: f64) -> Result<(Scm, f64), StudyError> {
        let input = self.track.at_speed(v);
        let omega = input.omega;
        Ok((
            Scm::with_law(self.vehicle.clone(), input, FrictionLaw::Coulomb),
            omega,
        ))
    }
}

/// The MCM with the exact friction law on `track`, built as the simulate path builds it
/// (`Mcm::with_law`, configuration 1, all friction stuck: `simulate::run` with its default
/// start).
pub struct McmAt {
    pub vehicle: VehicleParams,
    pub track: TrackSpec,
}

impl ModelAt<Mcm> for McmAt {
    fn at(&self, v: f64) -> Result<(Mcm, f64), StudyError> {
        let input = self.track.at_speed(v);
        let omega = input.omega;
        Ok((
            Mcm::with_law(self.vehicle.clone(), input, FrictionLaw::Coulomb)?,
            omega,
        ))
    }
}

/// The settled response at `speed_mph` from the model's start state consistent with the
/// track: `periods` forcing periods (stopping early once the section state repeats to
/// `tol`), then shooting.
pub fn steady_orbit<M: PeriodicModel>(
    at: &dyn ModelAt<M>,
    speed_mph: f64,
    periods: u32,
    opts: &ShootingOptions,
    cancel: &AtomicBool,
) -> Result<Orbit<M::Discrete>, StudyError> {
    let (model, _) = at.at(speed_mph)?;
    let y = model.initial_state();
    let d = model.discrete();
    settle_from(at, speed_mph, y, d, periods, opts, cancel)
}

/// The response at `speed_mph` settled from (y, d) — a neighbouring speed's orbit, or the
/// start state — over at most `periods` forcing periods, then shooting.
pub fn settle_from<M: PeriodicModel>(
    at: &dyn ModelAt<M>,
    speed_mph: f64,
    mut y: Vec<f64>,
    mut d: M::Discrete,
    periods: u32,
    opts: &ShootingOptions,
    cancel: &AtomicBool,
) -> Result<Orbit<M::Discrete>, StudyError> {
    let (model, omega) = at.at(speed_mph)?;
    let map = PoincareMap::new(model, omega, opts);
    let w = map.model.weights(y.len(), omega);
    for _ in 0..periods {
        let (y1, d1, _) = map.apply(&y, d, false, cancel)?;
        let r: Vec<f64> = y1.iter().zip(&y).map(|(a, b)| a - b).collect();
        y = y1;
        let same = d1 == d;
        d = d1;
        if same && wnorm(&r, &w) < 1e3 * opts.tol_in {
            break;
        }
    }
    shoot(&map, speed_mph, y, d, opts, cancel)
}
