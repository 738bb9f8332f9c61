//! Test functions of bifurcations and their location between two points of the curve.

use nalgebra::{DMatrix, DVector};

use crate::error::StudyError;

use super::continuation::{Bifurcation, BifurcationKind, ContinuationOptions, Local};
use super::corrector::Continuer;
use super::monodromy::Floquet;
use super::{OrbitMeasures, PeriodicModel};

/// Test functions whose sign changes mark bifurcations between neighbouring points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Test {
    /// Largest |μ| − 1 over real multipliers > 0 / < 0 / complex pairs.
    RealPositive,
    RealNegative,
    Complex,
}

pub(super) fn test_value(t: Test, fl: &Floquet) -> f64 {
    let pick = |f: &dyn Fn(&[f64; 2]) -> bool| {
        fl.multipliers
            .iter()
            .zip(&fl.neutral)
            .filter(|(z, neutral)| !**neutral && f(z))
            .map(|(z, _)| z)
            .map(|z| z[0].hypot(z[1]) - 1.0)
            .fold(-1.0, f64::max)
    };
    let tiny = 1e-8;
    match t {
        Test::RealPositive => pick(&|z| z[1].abs() <= tiny && z[0] > 0.0),
        Test::RealNegative => pick(&|z| z[1].abs() <= tiny && z[0] < 0.0),
        Test::Complex => pick(&|z| z[1].abs() > tiny),
    }
}

/// Trials of the secant location of a multiplier test's sign change.
const LOCATE_TRIALS: usize = 6;

/// Trials of the parabolic location of a fold.
const FOLD_TRIALS: usize = 8;

/// Locate a sign change of `test` between point A (u, jx, nd, τ, d, g_A) and B (u, speed,
/// measures, g_B) by secant
/// (Illinois) on the distance σ along τ_A, correcting on the hyperplane τ_Aᵀ(u − u_A) = σ.
#[allow(clippy::type_complexity)]
pub(super) fn locate<M: PeriodicModel>(
    c: &mut Continuer<M>,
    test: Test,
    a: (
        &DVector<f64>,
        &DMatrix<f64>,
        &[DVector<f64>],
        &DVector<f64>,
        M::Discrete,
        f64,
    ),
    b: (&DVector<f64>, f64, OrbitMeasures, f64),
    copts: &ContinuationOptions,
) -> Result<Option<Bifurcation>, StudyError> {
    let (ua, jxa, nda, taua, d, ga) = a;
    let (ub, vb, mb, gb) = b;
    let va = ua[ua.len() - 1];
    let sb = taua.dot(&(ub - ua));
    // Brackets: (σ, g, speed, measures).
    let mut lo = (0.0, ga, va, None::<OrbitMeasures>);
    let mut hi = (sb, gb, vb, Some(mb));
    let (mut w_lo, mut w_hi) = (1.0, 1.0);
    let mut side = 0;
    let estimate = |lo: &(f64, f64, f64, Option<OrbitMeasures>),
                    hi: &(f64, f64, f64, Option<OrbitMeasures>)| {
        let f = lo.1 / (lo.1 - hi.1);
        lo.2 + f * (hi.2 - lo.2)
    };
    let mut located = false;
    // Every trial is a corrected point and a finite-difference linearization (~n + 6 runs).
    for _ in 0..LOCATE_TRIALS {
        let est = estimate(&lo, &hi);
        let spread = (lo.2 - est).abs().max((hi.2 - est).abs());
        if spread < copts.locate_tol_mph {
            located = true;
            break;
        }
        let (a1, b1) = (lo.1 * w_lo, hi.1 * w_hi);
        let mut sigma = lo.0 + (hi.0 - lo.0) * a1 / (a1 - b1);
        let span = hi.0 - lo.0;
        if !(sigma.is_finite()) {
            sigma = lo.0 + 0.5 * span;
        }
        sigma = sigma.clamp(lo.0 + 0.05 * span, hi.0 - 0.05 * span);
        let pred = ua + taua * sigma;
        // The hyperplane through the prediction, orthogonal to τ_A.
        let Some(p) = c.point(pred, taua, jxa, nda, d, copts.max_corrector + 2)? else {
            break;
        };
        let g = test_value(test, &p.orbit.floquet);
        let entry = (sigma, g, p.orbit.speed_mph, Some(p.orbit.measures));
        if g * lo.1 > 0.0 {
            lo = entry;
            w_hi = if side == -1 { w_hi * 0.5 } else { 1.0 };
            w_lo = 1.0;
            side = -1;
        } else {
            hi = entry;
            w_lo = if side == 1 { w_lo * 0.5 } else { 1.0 };
            w_hi = 1.0;
            side = 1;
        }
    }
    let est = estimate(&lo, &hi);
    let m = if lo.1.abs() < hi.1.abs() && lo.3.is_some() {
        lo.3
    } else {
        hi.3
    }
    .unwrap_or_default();
    let kind = match test {
        Test::RealPositive => BifurcationKind::BranchPoint,
        Test::RealNegative => BifurcationKind::PeriodDoubling,
        Test::Complex => BifurcationKind::NeimarkSacker,
    };
    let (b0, b1) = if lo.2 <= hi.2 {
        (lo.2, hi.2)
    } else {
        (hi.2, lo.2)
    };
    Ok(Some(Bifurcation {
        kind,
        speed_mph: est,
        amplitude_deg: m.amplitude_deg,
        max_abs_rock_angle_deg: m.max_abs_rock_angle_deg,
        bracket_mph: [b0, b1],
        located,
        after: 0,
    }))
}

/// The vertex of the parabola through three points (σ, v): (σ*, v*), or `None` when they
/// are collinear.
fn vertex(p: [(f64, f64); 3]) -> Option<(f64, f64)> {
    let [(x0, y0), (x1, y1), (x2, y2)] = p;
    // Divided differences: v = y0 + a (σ − x0) + b (σ − x0)(σ − x1).
    let a = (y1 - y0) / (x1 - x0);
    let b = ((y2 - y1) / (x2 - x1) - a) / (x2 - x0);
    if !(b.is_finite() && a.is_finite()) || b.abs() < 1e-300 {
        return None;
    }
    let xs = 0.5 * (x0 + x1) - a / (2.0 * b);
    let ys = y0 + a * (xs - x0) + b * (xs - x0) * (xs - x1);
    (xs.is_finite() && ys.is_finite()).then_some((xs, ys))
}

/// Locate the fold at curve point k (the speed turns between k − 1 → k and k → k + 1).
///
/// σ = cᵀ(u − u_{k−1}) along the chord c from point k − 1 to k + 1 is monotone through
/// a fold (there the curve is nearly normal to the speed axis), so v(σ) has an extremum
/// there: successive parabolic interpolation on v(σ), each sample a point corrected on
/// the hyperplane σ = const by the Newton–Broyden corrector from point k's Jacobian
/// (quadratic interpolation of the three nearest samples as its predictor), until the
/// speeds of the extreme sample and its two neighbours lie within `locate_tol_mph` of the
/// parabola's vertex. No finite-difference Jacobian is needed: a few runs per sample.
pub(super) fn locate_fold<M: PeriodicModel>(
    c: &mut Continuer<M>,
    local: &[Local<M::Discrete>],
    k: usize,
    copts: &ContinuationOptions,
) -> Result<Option<Bifurcation>, StudyError> {
    let n = local[k].u.len() - 1;
    let ua = &local[k - 1].u;
    let chord = &local[k + 1].u - ua;
    let len = chord.norm();
    if !(len > 0.0) {
        return Ok(None);
    }
    let normal = chord / len;
    let is_max = local[k].u[n] > ua[n];
    let mut samples: Vec<(f64, DVector<f64>)> = (k - 1..=k + 1)
        .map(|i| (normal.dot(&(&local[i].u - ua)), local[i].u.clone()))
        .collect();
    let jac = &local[k].jx;
    let d = local[k].d;
    let better = |a: f64, b: f64| if is_max { a > b } else { a < b };
    let mut located = false;
    let mut est = local[k].u[n];
    let mut trio = [0usize; 3];
    for trial in 0..=FOLD_TRIALS {
        samples.sort_by(|a, b| a.0.total_cmp(&b.0));
        // The extreme sample and its neighbours in σ.
        let e = (0..samples.len())
            .reduce(|i, j| {
                if better(samples[j].1[n], samples[i].1[n]) {
                    j
                } else {
                    i
                }
            })
            .unwrap_or(0);
        let mid = e.clamp(1, samples.len() - 2);
        trio = [mid - 1, mid, mid + 1];
        let pts = trio.map(|i| (samples[i].0, samples[i].1[n]));
        let Some((xs, vs)) = vertex(pts) else {
            break;
        };
        est = vs;
        let spread = pts.iter().map(|p| (p.1 - vs).abs()).fold(0.0, f64::max);
        if spread < copts.locate_tol_mph {
            located = true;
            break;
        }
        if trial == FOLD_TRIALS {
            break;
        }
        let (lo, hi) = (pts[0].0, pts[2].0);
        let margin = 0.02 * (hi - lo);
        let xs = xs.clamp(lo + margin, hi - margin);
        // Quadratic (Lagrange) interpolation of the state through the trio.
        let l = |i: usize| {
            let (xi, others) = (pts[i].0, [0, 1, 2].map(|j| pts[j].0));
            (0..3)
                .filter(|&j| j != i)
                .map(|j| (xs - others[j]) / (xi - others[j]))
                .product::<f64>()
        };
        let pred = (0..3).fold(DVector::zeros(n + 1), |acc, i| {
            acc + &samples[trio[i]].1 * l(i)
        });
        let plane = ua + &normal * xs;
        // The hyperplane through σ = xs: correct from the prediction moved onto it.
        let pred = &pred - &normal * normal.dot(&(&pred - &plane));
        let Some(s) = c.broyden(&pred, &normal, jac, &local[k].nd, d, copts.max_corrector)? else {
            break;
        };
        samples.push((normal.dot(&(&s.u - ua)), s.u));
    }
    let best = &samples[trio[1]].1;
    let (_, _, meas) = c.residual(best, d, true)?;
    let m = meas.unwrap_or_default();
    let speeds = trio.map(|i| samples[i].1[n]);
    let lo = speeds.iter().copied().fold(est, f64::min);
    let hi = speeds.iter().copied().fold(est, f64::max);
    let after = if samples[trio[1]].0 < normal.dot(&(&local[k].u - ua)) {
        k - 1
    } else {
        k
    };
    Ok(Some(Bifurcation {
        kind: BifurcationKind::Fold,
        speed_mph: est,
        amplitude_deg: m.amplitude_deg,
        max_abs_rock_angle_deg: m.max_abs_rock_angle_deg,
        bracket_mph: [lo, hi],
        located,
        after,
    }))
}
