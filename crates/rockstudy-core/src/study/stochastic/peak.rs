//! The peak of the rocking PSD: the objective E of eq. 8.1, found exactly (Brent) rather
//! than read off an output grid.

use serde::Serialize;

use crate::error::StudyError;
use crate::linearize::Solution;
use crate::lyapunov::PsdConvention;

/// A PSD value in every convention (`PsdConvention`; per Hz at f = ω/2π).
#[derive(Debug, Clone, Copy, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct InEveryConvention {
    /// Two-sided per rad/s, variance = (1/2π)∫S dω (the seed's eqs. 3.8–3.9).
    pub seed: f64,
    pub two_sided_per_rad_s: f64,
    pub one_sided_per_rad_s: f64,
    pub one_sided_per_hz: f64,
}

impl InEveryConvention {
    pub(super) fn of_seed(s: f64) -> Self {
        Self {
            seed: s,
            two_sided_per_rad_s: s * PsdConvention::TwoSidedPerRadS.scale_from_seed(),
            one_sided_per_rad_s: s * PsdConvention::OneSidedPerRadS.scale_from_seed(),
            one_sided_per_hz: s * PsdConvention::OneSidedPerHz.scale_from_seed(),
        }
    }
}

/// Peak of the rocking PSD: the exact maximum of the analytic PSD over the frequency
/// range (see [`rocking_peak`]), with the largest output-grid sample beside it.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct PsdPeak {
    pub omega_rad_s: f64,
    pub frequency_hz: f64,
    /// In the result's convention.
    pub rock_angle: f64,
    /// One-sided per Hz (the unit of the seed's Fig. 7.3, rad²/Hz).
    pub rock_angle_one_sided_per_hz: f64,
    /// The peak value in every convention.
    pub rock_angle_in: InEveryConvention,
    /// The maximum lies on an end of `peak_range_rad_s` (no resonance peak inside it).
    pub at_range_end: bool,
    /// The largest output-grid value inside `peak_range_rad_s` (result's convention) and
    /// where: the peak as a grid sample, before refinement (`null` if no grid point is in
    /// the range).
    pub grid_rock_angle: Option<f64>,
    pub grid_omega_rad_s: Option<f64>,
}

/// Points of the fixed log-spaced search grid of [`rocking_peak`].
const PEAK_SEARCH_POINTS: usize = 160;

/// Brent's minimization (golden section with parabolic steps) of −f on [a, b] from the
/// interior point x0 (f(x0) = fx0 ≥ f(a), f(b)); returns the maximizer and the maximum.
pub(super) fn brent_max(
    f: &mut impl FnMut(f64) -> Result<f64, StudyError>,
    bracket: (f64, f64),
    x0: f64,
    fx0: f64,
) -> Result<(f64, f64), StudyError> {
    const CGOLD: f64 = 0.381_966_011_250_105;
    let (mut a, mut b) = bracket;
    let (mut x, mut w, mut v) = (x0, x0, x0);
    let (mut fx, mut fw, mut fv) = (-fx0, -fx0, -fx0);
    let (mut d, mut e) = (0.0f64, 0.0f64);
    for _ in 0..200 {
        let xm = 0.5 * (a + b);
        let tol1 = 1e-10 * x.abs() + 1e-300;
        let tol2 = 2.0 * tol1;
        if (x - xm).abs() <= tol2 - 0.5 * (b - a) {
            break;
        }
        let golden = |x: f64| if x >= xm { a - x } else { b - x };
        if e.abs() > tol1 {
            let r = (x - w) * (fx - fv);
            let mut q = (x - v) * (fx - fw);
            let mut p = (x - v) * q - (x - w) * r;
            q = 2.0 * (q - r);
            if q > 0.0 {
                p = -p;
            }
            q = q.abs();
            let e_old = e;
            e = d;
            if p.abs() >= (0.5 * q * e_old).abs() || p <= q * (a - x) || p >= q * (b - x) {
                e = golden(x);
                d = CGOLD * e;
            } else {
                d = p / q;
                let u = x + d;
                if u - a < tol2 || b - u < tol2 {
                    d = tol1.copysign(xm - x);
                }
            }
        } else {
            e = golden(x);
            d = CGOLD * e;
        }
        let u = if d.abs() >= tol1 {
            x + d
        } else {
            x + tol1.copysign(d)
        };
        let fu = -f(u)?;
        if fu <= fx {
            if u >= x {
                a = x;
            } else {
                b = x;
            }
            (v, fv, w, fw, x, fx) = (w, fw, x, fx, u, fu);
        } else {
            if u < x {
                a = u;
            } else {
                b = u;
            }
            if fu <= fw || w == x {
                (v, fv, w, fw) = (w, fw, u, fu);
            } else if fu <= fv || v == x || v == w {
                (v, fv) = (u, fu);
            }
        }
    }
    Ok((x, -fx))
}

/// The maximum of the rocking PSD S_θc(ω) = |H(jω)|² S_u (seed convention) over
/// [lo, hi] rad/s — the objective E of eq. 8.1 — independent of any output grid. S_θc is
/// evaluated on a fixed log-spaced grid merged with `extra` frequencies and the pole
/// frequencies |Im λ(A0)| in the range (so a resonance narrower than the grid is not
/// missed); each local maximum is refined by Brent's method between its neighbours, and the
/// largest refined value wins. Returns (ω [rad/s], S).
pub fn rocking_peak(
    sol: &Solution,
    lo: f64,
    hi: f64,
    extra: &[f64],
) -> Result<(f64, f64), StudyError> {
    let rp = sol.response(&[2]).map_err(|e| e.into_study(""))?;
    let mut f = |w: f64| -> Result<f64, StudyError> {
        rp.auto_psd(w)
            .map(|v| v[0])
            .map_err(|e| crate::linearize::StochasticError::from(e).into_study(""))
    };
    let n = PEAK_SEARCH_POINTS;
    let mut ws: Vec<f64> = (0..n)
        .map(|i| lo * (hi / lo).powf(i as f64 / (n - 1) as f64))
        .collect();
    ws.extend(
        rp.poles()
            .iter()
            .map(|l| l.im.abs())
            .chain(extra.iter().copied())
            .filter(|w| *w > lo && *w < hi),
    );
    ws.sort_by(f64::total_cmp);
    ws.dedup();
    let vals: Vec<f64> = ws.iter().map(|&w| f(w)).collect::<Result<_, _>>()?;
    let mut best = (ws[0], vals[0]);
    for i in 0..ws.len() {
        let left = if i > 0 {
            vals[i - 1]
        } else {
            f64::NEG_INFINITY
        };
        let right = vals.get(i + 1).copied().unwrap_or(f64::NEG_INFINITY);
        if !(vals[i] >= left && vals[i] >= right) {
            continue;
        }
        let cand = if i == 0 || i + 1 == ws.len() {
            (ws[i], vals[i])
        } else {
            brent_max(&mut f, (ws[i - 1], ws[i + 1]), ws[i], vals[i])?
        };
        if cand.1 > best.1 {
            best = cand;
        }
    }
    Ok(best)
}
