//! Test functions of bifurcations and their location between two points of the curve.

use nalgebra::{DMatrix, DVector};

use crate::error::StudyError;

use super::continuation::{tangent, Bifurcation, ContinuationOptions, Continuer, Corrected};
use super::monodromy::Floquet;
use super::{OrbitMeasures, PeriodicModel};

/// Test functions whose sign changes mark bifurcations between neighbouring points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Test {
    /// Speed component of the tangent.
    Fold,
    /// Largest |μ| − 1 over real multipliers > 0 / < 0 / complex pairs.
    RealPositive,
    RealNegative,
    Complex,
}

pub(super) fn test_value(t: Test, tau: &DVector<f64>, fl: &Floquet) -> f64 {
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
        Test::Fold => tau[tau.len() - 1],
        Test::RealPositive => pick(&|z| z[1].abs() <= tiny && z[0] > 0.0),
        Test::RealNegative => pick(&|z| z[1].abs() <= tiny && z[0] < 0.0),
        Test::Complex => pick(&|z| z[1].abs() > tiny),
    }
}

/// Locate a sign change of `test` between point A (u, jx, τ, d, g_A) and B by secant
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
    b: (&Corrected<M::Discrete>, f64),
    copts: &ContinuationOptions,
) -> Result<Option<Bifurcation>, StudyError> {
    let (ua, jxa, nda, taua, d, ga) = a;
    let (pb, gb) = b;
    let va = ua[ua.len() - 1];
    let sb = taua.dot(&(&pb.u - ua));
    // Brackets: (σ, g, speed, dv/dσ, measures).
    let dvds = |t: &DVector<f64>| t[t.len() - 1] / t.dot(taua).max(1e-12);
    let tau_b = tangent(&pb.jx, &pb.nd, taua)?;
    let mut lo = (0.0, ga, va, dvds(taua), None::<OrbitMeasures>);
    let mut hi = (
        sb,
        gb,
        pb.orbit.speed_mph,
        dvds(&tau_b),
        Some(pb.orbit.measures),
    );
    let (mut w_lo, mut w_hi) = (1.0, 1.0);
    let mut side = 0;
    let estimate = |lo: &(f64, f64, f64, f64, Option<OrbitMeasures>),
                    hi: &(f64, f64, f64, f64, Option<OrbitMeasures>)| {
        if test == Test::Fold {
            // v(σ) ≈ v_f + ½c(σ − σ_f)² near the fold: from the two slopes.
            let cc = (hi.3 - lo.3) / (hi.0 - lo.0);
            if cc.is_finite() && cc != 0.0 {
                return lo.2 - lo.3 * lo.3 / (2.0 * cc);
            }
        }
        let f = lo.1 / (lo.1 - hi.1);
        lo.2 + f * (hi.2 - lo.2)
    };
    let mut located = false;
    for _ in 0..10 {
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
        let tau_p = tangent(&p.jx, &p.nd, taua)?;
        let g = test_value(test, &tau_p, &p.orbit.floquet);
        let entry = (
            sigma,
            g,
            p.orbit.speed_mph,
            dvds(&tau_p),
            Some(p.orbit.measures),
        );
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
    let m = if lo.1.abs() < hi.1.abs() && lo.4.is_some() {
        lo.4
    } else {
        hi.4
    }
    .unwrap_or_default();
    let kind = match test {
        Test::Fold => "fold",
        Test::RealPositive => "branch_point",
        Test::RealNegative => "period_doubling",
        Test::Complex => "neimark_sacker",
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
