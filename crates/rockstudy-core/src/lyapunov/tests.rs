//! Tests of the solvers against each other, residuals, and PSDs integrated to variances.

use super::schur::RealSchur;
use super::*;
use crate::rng::Rng;
use nalgebra::Complex;

/// Uniform in [-1, 1) from the crate's seeded generator.
fn symmetric_uniform(rng: &mut Rng) -> f64 {
    rng.uniform() * 2.0 - 1.0
}

fn random_matrix(rng: &mut Rng, r: usize, c: usize) -> DMatrix<f64> {
    DMatrix::from_fn(r, c, |_, _| symmetric_uniform(rng))
}

fn max_real_eig(a: &DMatrix<f64>) -> f64 {
    let s = RealSchur::new(a).expect("schur");
    s.max_real_part()
}

fn complex_pairs(a: &DMatrix<f64>) -> usize {
    let s = RealSchur::new(a).expect("schur");
    s.blocks.iter().filter(|b| b.1 == 2).count()
}

/// Random stable A: a random matrix shifted left so its rightmost eigenvalue is at
/// −`margin`, and a random positive semidefinite Q = G Gᵀ.
fn random_stable_system(rng: &mut Rng, n: usize, margin: f64) -> (DMatrix<f64>, DMatrix<f64>) {
    let m = random_matrix(rng, n, n) * 2.0;
    let shift = max_real_eig(&m) + margin;
    let a = m - DMatrix::identity(n, n) * shift;
    let g = random_matrix(rng, n, n);
    let q = &g * g.transpose();
    (a, q)
}

fn rel_diff(x: &DMatrix<f64>, y: &DMatrix<f64>) -> f64 {
    (x - y).norm() / y.norm()
}

#[test]
fn a_one_state_system_matches_the_closed_form() {
    let a = DMatrix::from_element(1, 1, -2.5);
    let q = DMatrix::from_element(1, 1, 3.0);
    let p = solve_continuous_lyapunov(&a, &q).expect("solve");
    assert!((p[(0, 0)] - 3.0 / 5.0).abs() < 1e-15);
    let pd =
        solve_continuous_lyapunov_doubling(&a, &q, &DoublingOptions::default()).expect("doubling");
    assert!((pd[(0, 0)] - 0.6).abs() < 1e-14);
}

#[test]
fn random_stable_systems_of_size_3_9_27_have_tiny_residuals_and_both_solvers_agree() {
    let mut rng = Rng::new(0x5EED_0001);
    let mut pairs_seen = 0;
    for &n in &[3usize, 9, 27] {
        for trial in 0..6 {
            // Margins from comfortable to close to the imaginary axis.
            let margin = [1.0, 0.3, 0.1, 0.05, 0.5, 0.02][trial];
            let (a, q) = random_stable_system(&mut rng, n, margin);
            pairs_seen += complex_pairs(&a);
            let p = solve_continuous_lyapunov(&a, &q).expect("bartels-stewart");
            let res = relative_residual(&a, &p, &q);
            assert!(res < 1e-10, "n={n} trial={trial}: residual {res:e}");
            assert!((&p - p.transpose()).norm() == 0.0);
            let pd = solve_continuous_lyapunov_doubling(&a, &q, &DoublingOptions::default())
                .expect("doubling");
            let d = rel_diff(&pd, &p);
            assert!(d < 1e-8, "n={n} trial={trial}: methods differ by {d:e}");
        }
    }
    assert!(
        pairs_seen > 10,
        "want complex-eigenvalue (2x2 Schur block) cases"
    );
}

/// A badly scaled 27-state system shaped like the seed's (eq. 7.49): a 9-DOF
/// mass-spring-damper chain with masses 5…1.9e6 and springs 4e4…6e6, driven through its
/// stiffness by a 9-state block of third-order shaping filters, like the track input.
fn seed_like_27_state() -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
    let masses = [
        615.0, 1.86e6, 5.12, 3400.0, 40.0, 24000.0, 615.0, 5.12, 40.0,
    ];
    let springs = [
        45200.0, 1.32e6, 6.0e6, 40000.0, 550000.0, 1.32e6, 55000.0, 6.0e6, 45200.0,
    ];
    let nd = 9;
    let mut k = DMatrix::<f64>::zeros(nd, nd);
    for i in 0..nd {
        // Spring i ties mass i to ground, spring i also ties masses i and i+1.
        k[(i, i)] += springs[i];
        if i + 1 < nd {
            let kc = 0.3 * springs[i].min(springs[i + 1]);
            k[(i, i)] += kc;
            k[(i + 1, i + 1)] += kc;
            k[(i, i + 1)] -= kc;
            k[(i + 1, i)] -= kc;
        }
    }
    let m_inv = DMatrix::from_fn(nd, nd, |i, j| if i == j { 1.0 / masses[i] } else { 0.0 });
    let c =
        &k * 2e-3 + DMatrix::from_fn(nd, nd, |i, j| if i == j { masses[i] * 0.05 } else { 0.0 });
    let n = 27;
    let mut a = DMatrix::<f64>::zeros(n, n);
    a.view_mut((0, 0), (nd, nd)).copy_from(&(-(&m_inv * &c)));
    a.view_mut((0, nd), (nd, nd)).copy_from(&(-(&m_inv * &k)));
    a.view_mut((nd, 0), (nd, nd))
        .copy_from(&DMatrix::identity(nd, nd));
    // Filter blocks (observable canonical, eq. 3.12 shape) at 17 mph, h = 0.05.
    let (wc, ws, h) = (0.2513 * 17.0, 0.134 * 17.0, 0.05);
    let coeffs = [wc * wc * ws, wc * wc + 2.0 * h * wc * ws, 2.0 * h * wc + ws];
    let mut b = DMatrix::<f64>::zeros(n, 3);
    for ch in 0..3 {
        let o = 18 + 3 * ch;
        a[(o + 1, o)] = 1.0;
        a[(o + 2, o + 1)] = 1.0;
        for (r, cf) in coeffs.iter().enumerate() {
            a[(o + r, o + 2)] = -cf;
        }
        b[(o, ch)] = wc;
        b[(o + 1, ch)] = 1.0;
        // Filter output u_ch = ψ_{o+2} forces wheel-like masses through a rail spring.
        let dof = [4usize, 7, 8][ch];
        a[(dof, o + 2)] = springs[dof] / masses[dof];
    }
    let w = DMatrix::from_fn(3, 3, |i, j| if i == j { [2.9, 2.2, 2.2][i] } else { 0.0 });
    (a, b, w)
}

#[test]
fn a_badly_scaled_seed_like_27_state_system_is_solved_by_both_methods() {
    let (a, b, w) = seed_like_27_state();
    assert!(max_real_eig(&a) < 0.0);
    let q = &b * &w * b.transpose();
    let p = solve_continuous_lyapunov(&a, &q).expect("bartels-stewart");
    let res = relative_residual(&a, &p, &q);
    assert!(res < 1e-10, "residual {res:e}");
    let pd =
        solve_continuous_lyapunov_doubling(&a, &q, &DoublingOptions::default()).expect("doubling");
    let d = rel_diff(&pd, &p);
    assert!(d < 1e-8, "methods differ by {d:e}");
    // Reference: the n²×n² Kronecker system (I ⊗ A + A ⊗ I) vec P = −vec Q.
    let n = 27;
    let eye = DMatrix::<f64>::identity(n, n);
    let kron = eye.kronecker(&a) + a.kronecker(&eye);
    let rhs = DMatrix::from_column_slice(n * n, 1, (-&q).as_slice());
    let x = kron.lu().solve(&rhs).expect("kronecker");
    let pk = DMatrix::from_column_slice(n, n, x.as_slice());
    assert!(rel_diff(&pk, &p) < 1e-8);
    // Entries of states of very different sizes agree relative to √(P_ii P_jj), thanks
    // to the equilibration pass.
    for i in 0..n {
        for j in 0..n {
            let scale = (p[(i, i)] * p[(j, j)]).sqrt();
            let e = (pd[(i, j)] - p[(i, j)]).abs() / scale;
            assert!(e < 1e-8, "entry ({i},{j}): {e:e}");
        }
    }
}

#[test]
fn a_block_with_known_complex_eigenvalues_is_solved_exactly() {
    // A = S diag([-0.1, 3; -3, -0.1], -2, [-1, 0.5; -0.5, -1]) S⁻¹ with a fixed S.
    let mut core = DMatrix::<f64>::zeros(5, 5);
    core[(0, 0)] = -0.1;
    core[(0, 1)] = 3.0;
    core[(1, 0)] = -3.0;
    core[(1, 1)] = -0.1;
    core[(2, 2)] = -2.0;
    core[(3, 3)] = -1.0;
    core[(3, 4)] = 0.5;
    core[(4, 3)] = -0.5;
    core[(4, 4)] = -1.0;
    let mut rng = Rng::new(42);
    let s = DMatrix::identity(5, 5) * 2.0 + random_matrix(&mut rng, 5, 5) * 0.5;
    let s_inv = s.clone().try_inverse().expect("invertible");
    let a = &s * core * s_inv;
    assert_eq!(complex_pairs(&a), 2);
    let q = DMatrix::identity(5, 5);
    let p = solve_continuous_lyapunov(&a, &q).expect("solve");
    assert!(relative_residual(&a, &p, &q) < 1e-12);
    let pd =
        solve_continuous_lyapunov_doubling(&a, &q, &DoublingOptions::default()).expect("doubling");
    assert!(rel_diff(&pd, &p) < 1e-10);
    // P of a stable system with Q > 0 is positive definite.
    assert!(p.clone().cholesky().is_some());
}

#[test]
fn an_unstable_matrix_is_rejected_with_its_largest_real_part() {
    let a = DMatrix::from_row_slice(3, 3, &[0.5, 1.0, 0.0, 0.0, -1.0, 2.0, 0.0, 0.0, -3.0]);
    let q = DMatrix::identity(3, 3);
    match solve_continuous_lyapunov(&a, &q) {
        Err(LyapunovError::Unstable { max_real_part }) => {
            assert!((max_real_part - 0.5).abs() < 1e-12)
        }
        other => panic!("expected Unstable, got {other:?}"),
    }
    assert!(matches!(
        solve_continuous_lyapunov_doubling(&a, &q, &DoublingOptions::default()),
        Err(LyapunovError::Unstable { .. })
    ));
    // A marginally stable oscillator (eigenvalues ±j) is rejected too.
    let osc = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -1.0, 0.0]);
    assert!(matches!(
        solve_continuous_lyapunov(&osc, &DMatrix::identity(2, 2)),
        Err(LyapunovError::Unstable { .. })
    ));
    assert!(matches!(
        ResponsePsd::new(
            &a,
            &DMatrix::identity(3, 3),
            &DMatrix::identity(3, 3),
            &DMatrix::identity(3, 3)
        ),
        Err(LyapunovError::Unstable { .. })
    ));
}

#[test]
fn bad_shapes_and_non_finite_inputs_are_typed_errors() {
    let a = DMatrix::from_element(2, 3, -1.0);
    assert!(matches!(
        solve_continuous_lyapunov(&a, &DMatrix::identity(2, 2)),
        Err(LyapunovError::NotSquare { what: "A", .. })
    ));
    let a = DMatrix::identity(2, 2) * -1.0;
    assert!(matches!(
        solve_continuous_lyapunov(&a, &DMatrix::identity(3, 3)),
        Err(LyapunovError::DimensionMismatch { what: "Q", .. })
    ));
    let mut q = DMatrix::identity(2, 2);
    q[(0, 1)] = f64::NAN;
    assert!(matches!(
        solve_continuous_lyapunov(&a, &q),
        Err(LyapunovError::NonFinite { what: "Q" })
    ));
    assert!(relative_residual(&a, &DMatrix::identity(3, 3), &q).is_nan());
    let empty = DMatrix::<f64>::zeros(0, 0);
    assert_eq!(
        solve_continuous_lyapunov(&empty, &empty)
            .expect("empty")
            .shape(),
        (0, 0)
    );
}

#[test]
fn doubling_reports_non_convergence_when_given_too_few_iterations() {
    // Lightly damped oscillator: ζ = 0.001 needs ~20 doublings.
    let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -1.0, -0.002]);
    let q = DMatrix::identity(2, 2);
    let opts = DoublingOptions {
        max_iterations: 5,
        ..DoublingOptions::default()
    };
    assert!(matches!(
        solve_continuous_lyapunov_doubling(&a, &q, &opts),
        Err(LyapunovError::NotConverged { iterations: 5, .. })
    ));
    let p = solve_continuous_lyapunov_doubling(&a, &q, &DoublingOptions::default())
        .expect("converges with the default limit");
    assert!(relative_residual(&a, &p, &q) < 1e-10);
}

#[test]
fn doubling_accepts_an_explicit_shift_and_rejects_a_bad_one() {
    let mut rng = Rng::new(7);
    let (a, q) = random_stable_system(&mut rng, 9, 0.2);
    let p = solve_continuous_lyapunov(&a, &q).expect("bs");
    for shift in [0.3, 3.0] {
        let opts = DoublingOptions {
            shift: Some(shift),
            ..DoublingOptions::default()
        };
        let pd = solve_continuous_lyapunov_doubling(&a, &q, &opts).expect("doubling");
        assert!(rel_diff(&pd, &p) < 1e-8, "shift {shift}");
    }
    for bad in [0.0, -1.0, f64::NAN] {
        let opts = DoublingOptions {
            shift: Some(bad),
            ..DoublingOptions::default()
        };
        assert!(matches!(
            solve_continuous_lyapunov_doubling(&a, &q, &opts),
            Err(LyapunovError::InvalidShift { .. })
        ));
    }
}

/// Simpson's rule in u = ln ω over [lo, hi] with `n` (even) panels.
fn integrate_log(f: impl Fn(f64) -> f64, lo: f64, hi: f64, n: usize) -> f64 {
    let (ul, uh) = (lo.ln(), hi.ln());
    let h = (uh - ul) / n as f64;
    let g = |u: f64| {
        let w = u.exp();
        f(w) * w
    };
    let mut s = g(ul) + g(uh);
    for i in 1..n {
        let u = ul + h * i as f64;
        s += if i % 2 == 1 { 4.0 } else { 2.0 } * g(u);
    }
    s * h / 3.0
}

/// Lightly damped 2-DOF oscillator (masses 1 and 0.5, ζ ≈ 1%), two correlated forces.
fn two_dof() -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
    let m = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, 0.5]);
    let k = DMatrix::from_row_slice(2, 2, &[3.0, -1.0, -1.0, 1.0]);
    let c = &m * 0.01 + &k * 0.005;
    let m_inv = m.clone().try_inverse().expect("mass");
    let mut a = DMatrix::zeros(4, 4);
    a.view_mut((0, 2), (2, 2))
        .copy_from(&DMatrix::identity(2, 2));
    a.view_mut((2, 0), (2, 2)).copy_from(&(-(&m_inv * &k)));
    a.view_mut((2, 2), (2, 2)).copy_from(&(-(&m_inv * &c)));
    let mut b = DMatrix::zeros(4, 2);
    b.view_mut((2, 0), (2, 2)).copy_from(&m_inv);
    let mut cm = DMatrix::zeros(2, 4);
    cm.view_mut((0, 0), (2, 2))
        .copy_from(&DMatrix::identity(2, 2));
    let w = DMatrix::from_row_slice(2, 2, &[2.0, 0.5, 0.5, 1.0]);
    (a, b, cm, w)
}

#[test]
fn response_psd_of_a_lightly_damped_two_dof_oscillator_integrates_to_the_lyapunov_variance() {
    let (a, b, c, w) = two_dof();
    let p = stationary_covariance(&a, &b, &w).expect("covariance");
    let cov = &c * &p * c.transpose();
    let psd = ResponsePsd::new(&a, &b, &c, &w).expect("psd");
    for r in 0..2 {
        for col in 0..2 {
            let f = |om: f64| {
                psd.psd_matrix(om)
                    .map(|s| s[(r, col)].re)
                    .unwrap_or(f64::NAN)
            };
            // (1/π) ∫_0^∞: a flat low end below 1e-4 rad/s plus a log grid; the tail
            // beyond 1e4 rad/s (∝ ω⁻⁴) is negligible.
            let integral =
                (f(1e-4) * 1e-4 + integrate_log(f, 1e-4, 1e4, 40_000)) / std::f64::consts::PI;
            let rel = (integral - cov[(r, col)]).abs() / cov[(r, r)].abs();
            assert!(rel < 1e-2, "({r},{col}): {integral} vs {}", cov[(r, col)]);
            assert!(rel < 1e-5, "({r},{col}) only within {rel:e}");
        }
    }
}

#[test]
fn the_psd_matrix_is_hermitian_and_matches_a_direct_complex_solve() {
    let (a, b, c, w) = two_dof();
    let psd = ResponsePsd::new(&a, &b, &c, &w).expect("psd");
    let n = a.nrows();
    for &om in &[0.0, 0.3, 1.0, 1.9, 7.0] {
        let s = psd.psd_matrix(om).expect("eval");
        assert!((&s - s.adjoint()).norm() < 1e-12 * s.norm());
        // Direct: G = C (jωI − A)⁻¹ B with nalgebra's complex LU.
        let mj = DMatrix::from_fn(n, n, |i, j| {
            Complex::new(-a[(i, j)], if i == j { om } else { 0.0 })
        });
        let bc = b.map(|x| Complex::new(x, 0.0));
        let x = mj.lu().solve(&bc).expect("solve");
        let g = c.map(|x| Complex::new(x, 0.0)) * x;
        let direct = &g * w.map(|x| Complex::new(x, 0.0)) * g.adjoint();
        assert!((&s - &direct).norm() < 1e-10 * direct.norm(), "omega {om}");
        let auto = psd.auto_psd(om).expect("auto");
        for i in 0..2 {
            assert!((auto[i] - direct[(i, i)].re).abs() < 1e-10 * direct[(i, i)].re);
        }
    }
}

#[test]
fn psd_conventions_all_integrate_to_the_same_variance() {
    // First-order filter ẋ = −a x + w, E[w w] = W δ: variance W / 2a.
    let (alpha, w) = (1.7f64, 0.9f64);
    let s = |om: f64| w / (alpha * alpha + om * om); // seed convention
    let var = w / (2.0 * alpha);
    let two_pi = 2.0 * std::f64::consts::PI;
    let conv = |c: PsdConvention| {
        let f = |x: f64| c.scale_from_seed() * s(c.omega_of(x));
        match c {
            // Two-sided conventions: integral over the whole line = 2 × half line.
            PsdConvention::Seed => 2.0 * integrate_log(f, 1e-6, 1e6, 20_000) / two_pi,
            PsdConvention::TwoSidedPerRadS => 2.0 * integrate_log(f, 1e-6, 1e6, 20_000),
            PsdConvention::OneSidedPerRadS => integrate_log(f, 1e-6, 1e6, 20_000),
            PsdConvention::OneSidedPerHz => integrate_log(f, 1e-7, 1e5, 20_000),
        }
    };
    for c in [
        PsdConvention::Seed,
        PsdConvention::TwoSidedPerRadS,
        PsdConvention::OneSidedPerRadS,
        PsdConvention::OneSidedPerHz,
    ] {
        let v = conv(c);
        assert!((v - var).abs() < 1e-5 * var, "{c:?}: {v} vs {var}");
    }
    assert_eq!(PsdConvention::OneSidedPerHz.white_noise_level(w), 2.0 * w);
    assert!((PsdConvention::TwoSidedPerRadS.white_noise_level(w) - w / two_pi).abs() < 1e-16);
}
