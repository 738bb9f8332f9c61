use crate::params::VehicleParams;
use crate::scm::{Channel, Element, Law};

use super::equivalent::{equivalent, phi_pdf};

/// Numerical Gaussian expectation of g(δ) for δ ~ N(μ, σ²).
fn expect(mu: f64, sigma: f64, g: impl Fn(f64) -> f64) -> f64 {
    let n = 20_000;
    let (lo, hi) = (mu - 10.0 * sigma, mu + 10.0 * sigma);
    let h = (hi - lo) / n as f64;
    (0..=n)
        .map(|i| {
            let x = lo + i as f64 * h;
            let w = if i == 0 || i == n { 0.5 } else { 1.0 };
            w * g(x) * phi_pdf((x - mu) / sigma) / sigma * h
        })
        .sum()
}

#[test]
fn equivalent_stiffness_matches_numerical_gaussian_integrals_of_the_actual_forces() {
    // η = −E[F(δ)(δ − μ)]/σ² and E[F] against quadrature (tolerance 1e-6 relative).
    let e = Element {
        name: "t",
        row: crate::scm::elements_of(&VehicleParams::default())[0].row,
        input: Channel::None,
        input_sign: 0.0,
        law: Law::Compression {
            k: 1e6,
            clearance: 0.25,
        },
        slot: crate::scm::Slot::None,
    };
    for law in [
        Law::Compression {
            k: 1e6,
            clearance: 0.25,
        },
        Law::Compression {
            k: 1e6,
            clearance: 0.0,
        },
        Law::Gap {
            k: 2e5,
            clearance: 0.375,
        },
        Law::Linear { k: 4e4 },
    ] {
        let el = Element { law, ..e };
        for (mu, sigma) in [(-0.09, 0.05), (0.1, 0.3), (-0.3, 0.2), (0.5, 0.1)] {
            let eq = equivalent(law, mu, sigma, 1.0, 0.0);
            let f = |d: f64| el.force(d, 0.0, 1.0);
            let mean = expect(mu, sigma, f);
            let eta = -expect(mu, sigma, |d| f(d) * (d - mu)) / (sigma * sigma);
            let scale = 1e6 * sigma;
            assert!(
                (eq.mean_force - mean).abs() < 1e-6 * scale,
                "{law:?} {mu} {sigma}: {} vs {mean}",
                eq.mean_force
            );
            assert!(
                (eq.coefficient - eta).abs() < 1e-6 * 1e6,
                "{law:?} {mu} {sigma}: {} vs {eta}",
                eq.coefficient
            );
        }
    }
}

#[test]
fn coulomb_friction_gives_the_seed_equivalent_damping() {
    // eq. 7.32 against quadrature of F₀ sgn(v) v.
    let (f0, s) = (8000.0, 2.5);
    let gamma = equivalent(Law::Friction { f: f0 }, 0.0, 0.0, s, 0.0).coefficient;
    // With a regularization width the exact Gaussian expectation of F₀ sat(v/w) v.
    let w = 0.7;
    let gw = equivalent(Law::Friction { f: f0 }, 0.0, 0.0, s, w).coefficient;
    let numw = expect(0.0, s, |v| f0 * (v / w).clamp(-1.0, 1.0) * v) / (s * s);
    assert!((gw - numw).abs() / numw < 1e-6, "{gw} vs {numw}");
    let num = expect(0.0, s, |v| f0 * v.signum() * v) / (s * s);
    assert!((gamma - num).abs() / num < 1e-6);
    assert!((gamma - (2.0 / std::f64::consts::PI).sqrt() * f0 / s).abs() < 1e-9);
}

#[test]
fn zero_mean_contacts_reduce_to_the_seed_eq_7_40() {
    // η = K/2 [1 + erf(−z0/(√2 σ))] for μ = 0.
    let (k, z0, s) = (1.32e6, 0.25, 0.2);
    let eta = equivalent(Law::Compression { k, clearance: z0 }, 0.0, s, 1.0, 0.0).coefficient;
    let seed = k / 2.0 * (1.0 + libm::erf(-z0 / (std::f64::consts::SQRT_2 * s)));
    assert!((eta - seed).abs() / seed < 1e-12);
}

#[test]
fn a_shape_error_of_the_lyapunov_solve_is_internal_and_ends_a_study() {
    // A wrongly shaped matrix is our defect, not the design's: it must not become the
    // +∞ score of a numerical failure (issue 14, defect 5).
    use crate::lyapunov::LyapunovError;
    use crate::StudyError;
    let shape = super::StochasticError::from(LyapunovError::NotSquare {
        what: "A",
        rows: 2,
        cols: 3,
    });
    assert!(
        matches!(shape.into_study("at 17 mph"), StudyError::Internal(m) if m.starts_with("at 17 mph: "))
    );
    let unstable = super::StochasticError::from(LyapunovError::Unstable { max_real_part: 0.0 });
    assert!(matches!(unstable.into_study(""), StudyError::Numerical(_)));
}
