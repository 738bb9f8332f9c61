//! Gaussian-equivalent coefficients of one element law (eqs. 7.32, 7.39–7.40): the
//! expected force and the equivalent stiffness or damping for δ ~ N(μ, σ²).

use crate::scm::Law;

/// Standard normal CDF Φ.
pub fn phi_cdf(x: f64) -> f64 {
    0.5 * libm::erfc(-x / std::f64::consts::SQRT_2)
}

/// Standard normal density φ.
pub fn phi_pdf(x: f64) -> f64 {
    (-0.5 * x * x).exp() / (2.0 * std::f64::consts::PI).sqrt()
}

/// Gaussian expectation of an element's force and its equivalent coefficient.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Equivalent {
    /// E[F(δ)] (0 for rate laws, whose rates have zero mean).
    pub mean_force: f64,
    /// η (displacement laws) or γ (rate laws), ≥ 0.
    pub coefficient: f64,
    /// Probability that the element acts (contact closed / stop engaged); 1 for linear laws.
    pub p_active: f64,
}

/// Equivalent linearization of one law for δ ~ N(μ, σ²) (displacement laws) or
/// δ̇ ~ N(0, σ_v²) (rate laws). Friction is the time-domain model's F₀ sat(v/w); `width`
/// w = 0 is pure Coulomb (the seed's eq. 7.32).
pub fn equivalent(law: Law, mu: f64, sigma: f64, sigma_v: f64, width: f64) -> Equivalent {
    let s = sigma.max(1e-15);
    match law {
        Law::Linear { k } => Equivalent {
            mean_force: -k * mu,
            coefficient: k,
            p_active: 1.0,
        },
        Law::Viscous { c } => Equivalent {
            mean_force: 0.0,
            coefficient: c,
            p_active: 1.0,
        },
        Law::Friction { f } => {
            let sv = sigma_v.max(1e-12);
            // γ = E[F₀ sat(v/w) v]/σ_v² = F₀[(2Φ(a) − 1 − 2aφ(a))/w + 2φ(a)/σ_v], a = w/σ_v;
            // → √(2/π) F₀/σ_v as w → 0 (eq. 7.32) and → F₀/w when the element sticks.
            let coefficient = if width <= 0.0 {
                (2.0 / std::f64::consts::PI).sqrt() * f / sv
            } else {
                let a = width / sv;
                f * ((2.0 * phi_cdf(a) - 1.0 - 2.0 * a * phi_pdf(a)) / width
                    + 2.0 * phi_pdf(a) / sv)
            };
            Equivalent {
                mean_force: 0.0,
                coefficient,
                p_active: 1.0,
            }
        }
        Law::Compression { k, clearance } => {
            // F = −k min(u, 0), u = δ + clearance ~ N(m, σ²).
            let m = mu + clearance;
            let a = -m / s;
            let e_min = m * phi_cdf(a) - s * phi_pdf(a);
            Equivalent {
                mean_force: -k * e_min,
                coefficient: k * phi_cdf(a),
                p_active: phi_cdf(a),
            }
        }
        Law::Gap { k, clearance } => {
            // F = −k (|δ| − c)₊ sgn δ.
            let up = (mu - clearance) / s;
            let dn = (-mu - clearance) / s;
            let e_up = (mu - clearance) * phi_cdf(up) + s * phi_pdf(up);
            let e_dn = (-mu - clearance) * phi_cdf(dn) + s * phi_pdf(dn);
            let p = phi_cdf(up) + phi_cdf(dn);
            Equivalent {
                mean_force: -k * (e_up - e_dn),
                coefficient: k * p,
                p_active: p,
            }
        }
    }
}

pub(super) fn is_rate(law: Law) -> bool {
    matches!(law, Law::Viscous { .. } | Law::Friction { .. })
}

pub(super) fn law_name(law: Law) -> &'static str {
    match law {
        Law::Linear { .. } => "linear",
        Law::Viscous { .. } => "viscous",
        Law::Friction { .. } => "friction",
        Law::Compression { .. } => "compression",
        Law::Gap { .. } => "gap",
    }
}
