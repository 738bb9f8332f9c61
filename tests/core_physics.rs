//! Physics checks of the simulation core: properties that must hold whatever the seed says.

use std::sync::atomic::AtomicBool;

use nalgebra::{DMatrix, SymmetricEigen};
use rockstudy::integrate::{integrate, Scheme};
use rockstudy::mcm::Mcm;
use rockstudy::model::VehicleModel;
use rockstudy::params::VehicleParams;
use rockstudy::scm::Scm;
use rockstudy::simulate;
use rockstudy::simulate::SimulateSpec;
use rockstudy::spec::{FrictionModel, InitialCondition, Method, ModelKind, SolverSpec};
use rockstudy::track::TrackSpec;

fn never() -> AtomicBool {
    AtomicBool::new(false)
}

fn frictionless() -> VehicleParams {
    VehicleParams {
        f_t: 0.0,
        f_c: 0.0,
        c_t: 0.0,
        c_c: 0.0,
        ..Default::default()
    }
}

fn level_track() -> TrackSpec {
    TrackSpec {
        cross_level_in: 0.0,
        ..Default::default()
    }
}

fn spec(model: ModelKind) -> SimulateSpec {
    SimulateSpec {
        model,
        speed_mph: 15.0,
        duration_s: 5.0,
        vehicle: VehicleParams::default(),
        track: TrackSpec::default(),
        solver: SolverSpec::default(),
        criteria: Default::default(),
        initial: Some(InitialCondition::STATIC),
        time_series: true,
    }
}

/// Generalized eigenfrequencies [rad/s] of K φ = ω² M φ, ascending, with mode shapes.
fn modes(m: &DMatrix<f64>, k: &DMatrix<f64>) -> Vec<(f64, nalgebra::DVector<f64>)> {
    let l = m
        .clone()
        .cholesky()
        .expect("mass matrix is positive definite")
        .l();
    let l_inv = l.clone().try_inverse().unwrap();
    let a = &l_inv * k * l_inv.transpose();
    let a = (&a + a.transpose()) * 0.5;
    let eig = SymmetricEigen::new(a);
    let mut out: Vec<(f64, nalgebra::DVector<f64>)> = (0..eig.eigenvalues.len())
        .map(|i| {
            let phi = l_inv.transpose() * eig.eigenvectors.column(i);
            (eig.eigenvalues[i].max(0.0).sqrt(), phi)
        })
        .collect();
    out.sort_by(|a, b| a.0.total_cmp(&b.0));
    out
}

/// Mean angular frequency of a signal from its zero crossings.
fn crossing_frequency(t: &[f64], x: &[f64]) -> f64 {
    let mut crossings = Vec::new();
    for i in 1..x.len() {
        if (x[i - 1] < 0.0) != (x[i] < 0.0) {
            let a = x[i - 1] / (x[i - 1] - x[i]);
            crossings.push(t[i - 1] + a * (t[i] - t[i - 1]));
        }
    }
    assert!(crossings.len() >= 4, "too few crossings");
    let n = crossings.len() - 1;
    let period = 2.0 * (crossings[n] - crossings[0]) / n as f64;
    2.0 * std::f64::consts::PI / period
}

#[test]
fn zero_track_input_keeps_both_models_at_static_equilibrium() {
    for model in [ModelKind::Mcm, ModelKind::Scm] {
        let s = SimulateSpec {
            track: level_track(),
            ..spec(model)
        };
        let r = simulate::run(&s, &never()).unwrap();
        // Tolerance 1e-9 rad / 1e-9 in for both models: stuck friction is exact (the
        // regularized law's chatter of ~5e-5 in is gone, docs/MODEL.md §6).
        assert!(
            r.measures.max_abs_rock_angle_rad < 1e-9,
            "{model:?}: {}",
            r.measures.max_abs_rock_angle_rad
        );
        let ts = r.time_series.unwrap();
        let zmax = ts.z_c_in.iter().fold(0.0f64, |a, b| a.max(b.abs()));
        assert!(zmax < 1e-9, "{model:?}: bounce {zmax}");
        // Static loads: the centre plate carries the car body's weight, wheels their share.
        let p = VehicleParams::default();
        let cp = ts.l1_lbf[10] + ts.l2_lbf[10];
        let load_tol = 1e-6;
        assert!(
            (cp - p.m_c * p.g).abs() / (p.m_c * p.g) < load_tol,
            "{model:?}: centre plate {cp}"
        );
        let rr = ts.r_r_lbf[10];
        assert!(
            (rr - p.static_wheel_load()).abs() / p.static_wheel_load() < load_tol,
            "{rr}"
        );
    }
}

#[test]
fn without_friction_the_scm_stays_exactly_at_static_equilibrium() {
    let s = SimulateSpec {
        track: level_track(),
        vehicle: frictionless(),
        ..spec(ModelKind::Scm)
    };
    let r = simulate::run(&s, &never()).unwrap();
    let ts = r.time_series.unwrap();
    let zmax = ts.z_c_in.iter().fold(0.0f64, |a, b| a.max(b.abs()));
    assert!(
        zmax < 1e-9 && r.measures.max_abs_rock_angle_rad < 1e-12,
        "{zmax}"
    );
}

/// Free vibration of `model` released from `y0`: the angular frequency of the modal
/// coordinate Σ (y_i − y_ref_i) w_i over the first `n` coordinates, from its zero crossings.
fn free_vibration_frequency<S: rockstudy::integrate::HybridSystem>(
    model: &mut S,
    y0: Vec<f64>,
    y_ref: &[f64],
    w: &nalgebra::DVector<f64>,
    omega: f64,
    h_max: f64,
) -> f64 {
    let n = w.len();
    let (mut t, mut x) = (Vec::new(), Vec::new());
    let h = ((2.0 * std::f64::consts::PI / omega) / 400.0).min(h_max);
    let dur = 6.0 * 2.0 * std::f64::consts::PI / omega;
    integrate(
        model,
        y0,
        0.0,
        dur,
        Scheme::Rk4 { h },
        &never(),
        |tt, y, _| {
            t.push(tt);
            x.push((0..n).map(|i| (y[i] - y_ref[i]) * w[i]).sum());
        },
    )
    .unwrap();
    crossing_frequency(&t, &x)
}

#[test]
fn mcm_free_vibration_in_configuration_1_matches_the_eigenvalues_of_m_and_k() {
    // Contacts held closed, friction and damping off: the reduced linear model of App. I.
    let input = level_track().at_speed(15.0);
    let base = Mcm::new(frictionless(), input, 0.05)
        .unwrap()
        .hold_configuration(true);
    let m = base.reduced_mass(0);
    let k = base.reduced_stiffness(0);
    let y_static = base.initial_state();
    for (omega, phi) in modes(&m, &k) {
        let mut y0 = y_static.clone();
        let scale = 1e-3 / phi.amax();
        for i in 0..3 {
            y0[i] += scale * phi[i];
        }
        let measured =
            free_vibration_frequency(&mut base.clone(), y0, &y_static, &(&m * &phi), omega, 1.0);
        // Tolerance 0.1 %: RK4 at 400 steps per period is far more accurate than that.
        assert!(
            (measured - omega).abs() / omega < 1e-3,
            "mode {omega}: measured {measured}"
        );
    }
}

#[test]
fn scm_small_free_rocking_matches_the_eigenvalues_of_its_linearization() {
    let input = level_track().at_speed(15.0);
    let model0 = Scm::new(frictionless(), input, 0.05);
    let (m, k) = model0.linear_mk();
    let x_static = model0.static_state();
    // Check the three lowest modes (sway/rocking and bounce of the car body).
    for (omega, phi) in modes(&m, &k).into_iter().take(3) {
        let mut y0 = model0.initial_state();
        // Small enough that no contact opens (static centre plate compression ~ 0.09 in).
        let scale = 1e-4 / phi.amax();
        for i in 0..9 {
            y0[i] += scale * phi[i];
        }
        let measured = free_vibration_frequency(
            &mut model0.clone(),
            y0,
            &x_static,
            &(&m * &phi),
            omega,
            2e-4,
        );
        assert!(
            (measured - omega).abs() / omega < 2e-3,
            "mode {omega}: measured {measured}"
        );
    }
}

#[test]
fn scm_energy_balance_holds_with_viscous_damping_only() {
    // Friction off, C_t and C_c on, level track, released from a rolled state large enough
    // to open centre plate edges and close side bearings: E(0) = E(t) + ∫ P_viscous dt.
    let p = VehicleParams {
        f_t: 0.0,
        f_c: 0.0,
        c_t: 300.0,
        c_c: 100.0,
        ..Default::default()
    };
    let mut model = Scm::new(p, level_track().at_speed(15.0), 0.05);
    let mut y0 = model.initial_state();
    y0[2] += 0.03; // θ_c
    y0[1] -= 2.0; // Y_c
    let e0 = model.energy(&y0);
    let mut dissipated = 0.0;
    let mut last: Option<(f64, f64)> = None;
    let mut worst: f64 = 0.0;
    let mut excess0 = None;
    let scheme = Scheme::Dopri5 {
        rtol: 1e-10,
        atol: 1e-12,
        h_max: 1e-3,
        event_tol: 1e-9,
    };
    let e_static = model.energy(&model.initial_state());
    integrate(
        &mut model,
        y0,
        0.0,
        4.0,
        scheme,
        &never(),
        |t, y, m: &Scm| {
            let pw = m.viscous_power(y);
            if let Some((t0, p0)) = last {
                dissipated += 0.5 * (pw + p0) * (t - t0);
            }
            last = Some((t, pw));
            let excess = *excess0.get_or_insert(e0 - e_static);
            let err = (m.energy(y) + dissipated - e0).abs() / excess;
            worst = worst.max(err);
        },
    )
    .unwrap();
    // Tolerance: 0.2 % of the initial excess energy (trapezoidal quadrature of the power).
    assert!(
        dissipated > 0.1 * excess0.unwrap(),
        "damping must dissipate"
    );
    assert!(worst < 2e-3, "energy balance error {worst}");
}

#[test]
fn mcm_visits_every_configuration_under_heavy_rocking() {
    let s = SimulateSpec {
        speed_mph: 18.0,
        duration_s: 15.0,
        track: TrackSpec {
            cross_level_in: 1.5,
            ..Default::default()
        },
        time_series: false,
        ..spec(ModelKind::Mcm)
    };
    let r = simulate::run(&s, &never()).unwrap();
    for label in ["1", "2a", "2b", "3a", "3b", "4a", "4b"] {
        assert!(
            r.measures
                .configuration_time_s
                .get(label)
                .copied()
                .unwrap_or(0.0)
                > 0.0,
            "configuration {label} never visited: {:?}",
            r.measures.configuration_time_s
        );
    }
    assert!(r.measures.wheel_lift);
    assert!(r.measures.max_side_bearing_force_lbf > 0.0);
}

#[test]
fn rk4_and_the_adaptive_method_agree_on_a_light_rocking_run() {
    for model in [ModelKind::Mcm, ModelKind::Scm] {
        let base = SimulateSpec {
            speed_mph: 10.0,
            duration_s: 4.0,
            vehicle: VehicleParams {
                f_t: 0.0,
                c_t: 400.0,
                ..Default::default()
            },
            time_series: false,
            ..spec(model)
        };
        let a = simulate::run(&base, &never()).unwrap();
        let b = simulate::run(
            &SimulateSpec {
                solver: SolverSpec {
                    method: Method::Dopri5,
                    rtol: 1e-8,
                    atol: 1e-10,
                    ..Default::default()
                },
                ..base.clone()
            },
            &never(),
        )
        .unwrap();
        let (x, y) = (
            a.measures.max_abs_rock_angle_rad,
            b.measures.max_abs_rock_angle_rad,
        );
        // Tolerance: 1 % (RK4 with the seed's step vs an error-controlled solution).
        assert!((x - y).abs() / y < 0.01, "{model:?}: rk4 {x} vs dopri5 {y}");
    }
}

#[test]
fn the_regularized_law_converges_to_exact_coulomb_friction_as_the_width_shrinks() {
    // Dopri5 resolves the regularized law's band; its light-rocking peak must approach
    // the exact stick–slip law's as the width halves. Tolerance: the distance to the exact
    // answer shrinks by at least 30 % per halving until it reaches the measure's noise
    // floor (0.2 % of the value: a maximum over samples) and is below 1 % at the last width.
    let run = |friction: FrictionModel, w: f64| {
        let s = SimulateSpec {
            model: ModelKind::Scm,
            speed_mph: 10.0,
            duration_s: 3.0,
            solver: SolverSpec {
                method: Method::Dopri5,
                friction,
                rtol: 1e-8,
                atol: 1e-10,
                friction_width_in_s: w,
                verify: false,
                ..Default::default()
            },
            time_series: false,
            ..spec(ModelKind::Scm)
        };
        simulate::run(&s, &never())
            .unwrap()
            .measures
            .max_abs_rock_angle_rad
    };
    let exact = run(FrictionModel::Coulomb, 0.0);
    let widths = [0.4, 0.2, 0.1, 0.05];
    let dist: Vec<f64> = widths
        .iter()
        .map(|w| (run(FrictionModel::Regularized, *w) - exact).abs())
        .collect();
    for d in dist.windows(2) {
        assert!(
            d[1] <= 0.7 * d[0] + 2e-3 * exact,
            "no convergence: {dist:?} (exact {exact})"
        );
    }
    assert!(
        dist.last().unwrap() / exact < 0.01,
        "{dist:?} (exact {exact})"
    );
}
