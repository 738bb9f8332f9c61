//! Stochastic response by statistical linearization (ch. 7–8): properties that must hold,
//! and the seed's trends. Tolerances are stated with each assertion.

mod common;

use nalgebra::DMatrix;
use rockstudy::linearize::{self, LinearizeOptions};
use rockstudy::lyapunov::{
    solve_continuous_lyapunov, solve_continuous_lyapunov_doubling, DoublingOptions,
};
use rockstudy::params::VehicleParams;
use rockstudy::scm::Scm;
use rockstudy::study::stochastic::TrackPsdSpec;
use rockstudy::track::RailState;
use serde_json::{json, Value};

use common::run;

fn solve(vehicle: &VehicleParams, track: &TrackPsdSpec, speed: f64) -> linearize::Solution {
    linearize::solve(
        vehicle,
        &track.at_speed(speed),
        &LinearizeOptions::default(),
    )
    .unwrap()
}

#[test]
fn the_covariance_solves_the_lyapunov_equation_and_a_second_method_agrees() {
    for (vehicle, h) in [
        (VehicleParams::appendix_viii(), 1.0),
        (VehicleParams::appendix_viii(), 0.05),
        (VehicleParams::default(), 0.05),
    ] {
        let track = TrackPsdSpec {
            h,
            ..Default::default()
        };
        let s = solve(&vehicle, &track, 17.0);
        assert!(s.converged, "h = {h}: did not converge");
        // Tolerance from the issue: ‖A0 P + P A0ᵀ + Q‖/‖Q‖ < 1e-10.
        assert!(
            s.lyapunov_residual < 1e-10,
            "h = {h}: residual {}",
            s.lyapunov_residual
        );
        // Smith doubling after a Cayley transform: variances agree to 1e-6 relative.
        let q = &s.b0 * &s.d * s.b0.transpose();
        let p2 =
            solve_continuous_lyapunov_doubling(&s.a0, &q, &DoublingOptions::default()).unwrap();
        for i in 0..9 {
            let (a, b) = (s.p[(i, i)], p2[(i, i)]);
            assert!(
                (a - b).abs() <= 1e-6 * a.abs().max(1e-30),
                "h = {h}, state {i}: {a} vs {b}"
            );
        }
    }
}

#[test]
fn the_rocking_psd_integrates_to_the_lyapunov_variance() {
    // One-sided per rad/s: ∫₀^∞ G dω = σ². Log grid 1e-3…1e3 rad/s, trapezoid; tolerance 1 %.
    for h in [1.0, 0.05] {
        let track = TrackPsdSpec {
            h,
            ..Default::default()
        };
        let s = solve(&VehicleParams::appendix_viii(), &track, 17.0);
        let n = 20_000;
        let w: Vec<f64> = (0..n)
            .map(|i| 1e-3 * 1e6f64.powf(i as f64 / (n - 1) as f64))
            .collect();
        let psd = s.psd(&[2, 1], &w).unwrap();
        let mut integral = [0.0; 2];
        for i in 1..n {
            for c in 0..2 {
                integral[c] += 0.5 * (psd[(i, c)] + psd[(i - 1, c)]) / std::f64::consts::PI
                    * (w[i] - w[i - 1]);
            }
        }
        for (c, idx) in [(0, 2), (1, 1)] {
            let var = s.variance(idx);
            assert!(
                (integral[c] - var).abs() / var < 0.01,
                "h = {h}: ∫PSD {} vs σ² {var}",
                integral[c]
            );
        }
    }
}

#[test]
fn with_every_nonlinearity_removed_the_linearization_equals_the_linear_answer() {
    // Friction off, a tiny input so no contact changes state: the equivalent system must be
    // the plain linear model about static equilibrium. The linear answer is built here from
    // finite differences of the SCM's own forces (an independent path), then solved.
    let vehicle = VehicleParams {
        f_t: 0.0,
        f_c: 0.0,
        c_t: 300.0,
        c_c: 150.0,
        ..Default::default()
    };
    let track = TrackPsdSpec {
        h: 0.3,
        a_per_mph: 1e-12,
        ..Default::default()
    };
    let speed = 17.0;
    let s = solve(&vehicle, &track, speed);
    let scm = Scm::new(
        vehicle.clone(),
        rockstudy::track::TrackSpec::default().at_speed(speed),
        0.05,
    );
    let x0 = scm.static_state();
    let mut y0 = [0.0; 18];
    y0[..9].copy_from_slice(&x0);
    let rail0 = RailState::default();
    let f0 = scm.generalized_forces(&y0, &rail0);
    let h = 1e-6;
    let mut k = DMatrix::zeros(9, 9);
    let mut c = DMatrix::zeros(9, 9);
    for j in 0..9 {
        for (mat, off) in [(&mut k, 0), (&mut c, 9)] {
            let mut y = y0;
            y[off + j] += h;
            let f = scm.generalized_forces(&y, &rail0);
            for i in 0..9 {
                mat[(i, j)] = -(f[i] - f0[i]) / h;
            }
        }
    }
    // Input u = [Z_cr, Z_v, Z_A]: Z_R = Z_v + Z_cr, Z_L = Z_v − Z_cr, Y_R = Y_L = Z_A.
    let mut bu = DMatrix::zeros(9, 3);
    for (col, (zr, zl, ya)) in [(1.0, -1.0, 0.0), (1.0, 1.0, 0.0), (0.0, 0.0, 1.0)]
        .into_iter()
        .enumerate()
    {
        let rail = RailState {
            z_r: h * zr,
            z_l: h * zl,
            y_r: h * ya,
            y_l: h * ya,
            ..Default::default()
        };
        let f = scm.generalized_forces(&y0, &rail);
        for i in 0..9 {
            bu[(i, col)] = (f[i] - f0[i]) / h;
        }
    }
    let filter = track.at_speed(speed).stacked_filter();
    let m = scm.mass();
    let mut a = DMatrix::<f64>::zeros(27, 27);
    let bucf = &bu * &filter.c_f;
    for i in 0..9 {
        a[(i, 9 + i)] = 1.0;
        for j in 0..9 {
            a[(9 + i, j)] = -k[(i, j)] / m[i];
            a[(9 + i, 9 + j)] = -c[(i, j)] / m[i];
            a[(9 + i, 18 + j)] = bucf[(i, j)] / m[i];
            a[(18 + i, 18 + j)] = filter.a_f[(i, j)];
        }
    }
    let mut b = DMatrix::<f64>::zeros(27, 3);
    for i in 0..9 {
        for j in 0..3 {
            b[(18 + i, j)] = filter.b_f[(i, j)];
        }
    }
    let p = solve_continuous_lyapunov(&a, &(&b * &filter.noise_intensity * b.transpose())).unwrap();
    // Tolerance 1e-4 relative (finite-difference Jacobians).
    for i in [0, 1, 2, 5, 8] {
        let (lin, eq) = (p[(i, i)], s.variance(i));
        assert!(
            (lin - eq).abs() / lin < 1e-4,
            "state {i}: linear {lin} vs linearized {eq}"
        );
    }
}

fn peak(r: &Value) -> f64 {
    r["peak"]["rock_angle"].as_f64().unwrap()
}

#[test]
fn at_17_mph_the_rocking_psd_is_narrow_band_at_the_rocking_frequency() {
    let r = run(
        json!({"kind": "stochastic", "speed_mph": 17, "frequency": {"from_rad_s": 0.05, "to_rad_s": 25, "points": 2000}}),
    );
    let psd = &r["psd"];
    let w: Vec<f64> = psd["omega_rad_s"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let s: Vec<f64> = psd["rock_angle"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let p = peak(&r);
    let w_peak = r["peak"]["omega_rad_s"].as_f64().unwrap();
    // The rocking mode lies near 3–4.5 rad/s (the deterministic SCM resonance is 3.5 rad/s).
    assert!((2.5..5.0).contains(&w_peak), "peak at {w_peak} rad/s");
    // Narrow band: the half-power width is below 40 % of the peak frequency.
    let above: Vec<f64> = w
        .iter()
        .zip(&s)
        .filter(|(_, v)| **v >= 0.5 * p)
        .map(|(w, _)| *w)
        .collect();
    let width = above.last().unwrap() - above.first().unwrap();
    assert!(width < 0.4 * w_peak, "half-power band {width} rad/s");
}

#[test]
fn the_stabilizer_and_a_random_only_track_lower_the_rocking_psd() {
    // §8.2.1: the stabilizer F_c = 8000 with a soft C_c lowers the peak of the unstabilized
    // car (seed −42 %); h = 1 lowers it a lot (seed ≈ −60 %). Tolerance: each lowers the
    // peak by at least 20 %.
    let unstabilized = peak(&run(
        json!({"kind": "stochastic", "speed_mph": 17, "vehicle": {"f_c": 0, "c_c": 0}}),
    ));
    let base = peak(&run(json!({"kind": "stochastic", "speed_mph": 17})));
    let stab = peak(&run(
        json!({"kind": "stochastic", "speed_mph": 17, "vehicle": {"f_c": 8000, "c_c": 100}}),
    ));
    assert!(
        stab < 0.8 * unstabilized,
        "stabilizer: {stab} vs {unstabilized}"
    );
    let random = peak(&run(
        json!({"kind": "stochastic", "speed_mph": 17, "track_psd": {"h": 1.0}}),
    ));
    assert!(stab < 0.8 * base, "stabilizer: {stab} vs {base}");
    assert!(random < 0.8 * base, "h = 1: {random} vs {base}");
}

#[test]
fn rms_rocking_peaks_where_the_deterministic_steady_state_does() {
    // §9.2: RMS vs speed peaks at the deterministic steady-state maximum (our Fig. 5.11
    // up-branch maximum is at 15 mph). Tolerance: within ±2 mph.
    let r = run(json!({"kind": "stochastic", "speeds_mph": {"from": 5, "to": 25, "step": 1}}));
    let best = r["points"]
        .as_array()
        .unwrap()
        .iter()
        .max_by(|a, b| {
            a["rms_rock_angle_rad"]
                .as_f64()
                .unwrap()
                .total_cmp(&b["rms_rock_angle_rad"].as_f64().unwrap())
        })
        .unwrap()["speed_mph"]
        .as_f64()
        .unwrap();
    assert!((13.0..=17.0).contains(&best), "RMS peak at {best} mph");
}

#[test]
fn stochastic_minimax_lowers_the_psd_peak() {
    // §8.3: RC over Z = [K, K_h, C_t, C_c] (seed: 0.00465 → 0.00112). Tolerance: ≥ 20 %.
    let r = run(json!({"kind": "stochastic_optimize", "speed_mph": 17, "max_evaluations": 60}));
    let red = r["reduction_pct"].as_f64().unwrap();
    assert!(red >= 20.0, "reduction {red} %");
    assert!(r["best"]["objective"].as_f64().unwrap() < r["baseline_objective"].as_f64().unwrap());
}

#[test]
fn monte_carlo_agrees_with_the_linearization_in_the_linear_limit() {
    // Friction off and a small input so no contact opens: the nonlinear SCM is then linear
    // and its simulated RMS must match the Lyapunov RMS. Tolerance: ratio within 10 % and its
    // 95 % interval containing 1 (40 realizations of 60 s).
    let r = run(json!({
        "kind": "monte_carlo", "speed_mph": 17, "realizations": 40, "seed": 3,
        "vehicle": {"f_t": 0, "f_c": 0, "c_t": 300, "c_c": 150},
        "track_psd": {"h": 0.3, "a_per_mph": 1e-6}
    }));
    let ratio = &r["rms_rock_angle_rad"]["ratio"];
    let v = ratio["value"].as_f64().unwrap();
    let lo = ratio["ci95"][0].as_f64().unwrap();
    let hi = ratio["ci95"][1].as_f64().unwrap();
    assert!((0.9..1.1).contains(&v), "ratio {v}");
    assert!(lo <= 1.0 && 1.0 <= hi, "CI [{lo}, {hi}]");
    assert_eq!(r["wheel_lift_fraction"].as_f64().unwrap(), 0.0);
}

#[test]
fn monte_carlo_is_reproducible_from_its_seed() {
    // A 1-ms step keeps this fast; reproducibility does not depend on the step.
    let spec = |seed: u64| {
        json!({"kind": "monte_carlo", "speed_mph": 15, "realizations": 4, "duration_s": 20,
               "discard_s": 5, "segment_s": 10, "seed": seed, "solver": {"step_s": 0.001}})
    };
    let a = run(spec(11));
    let b = run(spec(11));
    assert_eq!(a["per_realization_rms_rad"], b["per_realization_rms_rad"]);
    let c = run(spec(12));
    assert_ne!(a["per_realization_rms_rad"], c["per_realization_rms_rad"]);
}

// ---- issue 18: the App. VIII car, a linearization that converges, the exact peak, a
// ---- converged Monte Carlo.

fn num(v: &Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

#[test]
fn the_linearization_converges_for_the_appendix_viii_car_at_every_speed() {
    // App. VIII car, h = 1 and h = 0.05, 5–20 mph: every speed converges with the default
    // options (before the adaptive relaxation, h = 1 at 17 mph stopped with "unstable,
    // max Re λ = 0"). Where the plain iteration at a fixed relaxation 0.5 converges (to a
    // tight 1e-9), the variances of all nine coordinates agree to 1e-6 relative.
    let vehicle = VehicleParams::appendix_viii();
    let fixed = LinearizeOptions {
        relaxation: 0.5,
        adaptive: false,
        anderson_depth: 0,
        tolerance: 1e-9,
        max_iterations: 2000,
        ..Default::default()
    };
    let mut compared = 0;
    for h in [1.0, 0.05] {
        let track = TrackPsdSpec {
            h,
            ..Default::default()
        };
        for speed in 5..=20 {
            let at = track.at_speed(speed as f64);
            let a = linearize::solve(&vehicle, &at, &LinearizeOptions::default())
                .unwrap_or_else(|e| panic!("h = {h}, {speed} mph: {e}"));
            assert!(a.converged, "h = {h}, {speed} mph: {:?}", a.reason);
            let Ok(b) = linearize::solve(&vehicle, &at, &fixed) else {
                continue;
            };
            if !b.converged {
                continue;
            }
            compared += 1;
            for i in 0..9 {
                let (x, y) = (a.variance(i), b.variance(i));
                assert!(
                    (x - y).abs() <= 1e-6 * y.abs(),
                    "h = {h}, {speed} mph, coordinate {i}: {x} vs {y} (fixed 0.5)"
                );
            }
        }
    }
    // The comparison must not be vacuous.
    assert!(compared >= 16, "only {compared} speeds compared");
}

#[test]
fn where_two_solutions_coexist_the_linearization_still_finds_one() {
    // h = 0.05, 14.5 mph: the small-response solution that the default start follows has
    // ended (near 14.1 mph) while the large one, continued down from 15 mph, goes on; the
    // fixed point and Newton stall in the ghost of the first, a larger start finds the
    // second. It equals the continuation from 15 mph (1e-6).
    let vehicle = VehicleParams::appendix_viii();
    let track = TrackPsdSpec::default();
    let opts = LinearizeOptions::default();
    let cold = linearize::solve(&vehicle, &track.at_speed(14.5), &opts).unwrap();
    assert!(cold.converged, "{:?}", cold.reason);
    assert!(cold.restarts > 0);
    let mut prev = linearize::solve(&vehicle, &track.at_speed(15.0), &opts).unwrap();
    for k in 1..=10 {
        let v = 15.0 - 0.05 * k as f64;
        prev = linearize::solve_from(&vehicle, &track.at_speed(v), &opts, Some(&prev)).unwrap();
        assert!(prev.converged, "{v} mph");
    }
    let (a, b) = (cold.variance(2), prev.variance(2));
    assert!((a - b).abs() <= 1e-6 * b, "{a} vs {b}");
    assert!(a.sqrt() > 0.15, "the large-response solution: {}", a.sqrt());
}

#[test]
fn non_convergence_is_reported_with_its_reason() {
    // An iteration budget too small to converge: `converged: false` and the reason.
    let opts = LinearizeOptions {
        max_iterations: 2,
        ..Default::default()
    };
    let track = TrackPsdSpec::default().at_speed(17.0);
    let s = linearize::solve(&VehicleParams::appendix_viii(), &track, &opts).unwrap();
    assert!(!s.converged);
    assert!(
        s.reason
            .as_deref()
            .is_some_and(|r| r.contains("max_iterations")),
        "{:?}",
        s.reason
    );
}

fn stochastic_psd(preset: &str, points: usize) -> Value {
    run(
        json!({"kind": "stochastic", "speed_mph": 17, "vehicle_preset": preset,
               "track_psd": {"h": 0.05}, "frequency": {"points": points}}),
    )
}

#[test]
fn the_psd_peak_is_the_exact_maximum_not_a_grid_sample() {
    // The refined peak is ≥ every grid value in the peak range, and refining the grid ×10
    // changes it by < 1e-6 relative. (The 500-point grid misses the peak by 6 % for the
    // App. VIII car and by 16 % for the Table IV.1 car at 17 mph.)
    let mut off_grid = false;
    for preset in ["appendix_viii", "appendix_iv"] {
        let coarse = stochastic_psd(preset, 500);
        let fine = stochastic_psd(preset, 5000);
        for r in [&coarse, &fine] {
            let p = num(&r["peak"]["rock_angle"]);
            let w = r["psd"]["omega_rad_s"].as_array().unwrap();
            let s = r["psd"]["rock_angle"].as_array().unwrap();
            for (w, s) in w.iter().zip(s) {
                if (1.0..=9.0).contains(&num(w)) {
                    assert!(
                        p >= num(s),
                        "{preset}: peak {p} < grid value {} at {w}",
                        num(s)
                    );
                }
            }
            assert!(p >= num(&r["peak"]["grid_rock_angle"]));
            assert!(!r["peak"]["at_range_end"].as_bool().unwrap());
            // Every convention: per Hz = 2 × seed, one-sided per rad/s = seed / π.
            let inn = &r["peak"]["rock_angle_in"];
            let seed = num(&inn["seed"]);
            assert!((num(&inn["one_sided_per_hz"]) - 2.0 * seed).abs() <= 1e-12 * seed);
            assert!((p - seed / std::f64::consts::PI).abs() <= 1e-12 * seed);
        }
        let (a, b) = (
            num(&coarse["peak"]["rock_angle"]),
            num(&fine["peak"]["rock_angle"]),
        );
        assert!((a - b).abs() <= 1e-6 * b, "{preset}: {a} vs {b}");
        let (wa, wb) = (
            num(&coarse["peak"]["omega_rad_s"]),
            num(&fine["peak"]["omega_rad_s"]),
        );
        assert!(
            (wa - wb).abs() <= 1e-4 * wb,
            "{preset}: at {wa} vs {wb} rad/s"
        );
        // The coarse grid's sample is below the peak; for one car clearly (the refinement
        // matters).
        let grid = num(&coarse["peak"]["grid_rock_angle"]);
        assert!(grid <= a, "{preset}");
        off_grid |= grid < 0.99 * a;
    }
    assert!(
        off_grid,
        "the 500-point grid should miss a peak by more than 1 %"
    );
}

#[test]
fn the_stochastic_optimum_does_not_depend_on_the_output_grid() {
    // E (eq. 8.1) is the exact peak over peak_range_rad_s: the output grid changes the
    // reported PSDs, not the search. Identical results, bit for bit.
    let opt = |points: usize, to: f64| {
        run(
            json!({"kind": "stochastic_optimize", "speed_mph": 17, "max_evaluations": 30,
                   "frequency": {"points": points, "to_rad_s": to}}),
        )
    };
    let a = opt(50, 25.0);
    let b = opt(733, 12.0);
    assert_eq!(a["best"], b["best"]);
    assert_eq!(a["baseline_objective"], b["baseline_objective"]);
    assert_eq!(a["history"], b["history"]);
    assert_eq!(
        num(&a["best"]["objective"]),
        num(&a["after_point"]["peak"]["rock_angle"])
    );
}

#[test]
fn track_parameters_are_rejected_as_stochastic_design_variables() {
    // Issue 14, defect 1: they were accepted and written into a throwaway track, so the
    // optimizer searched a dimension that changed nothing.
    for name in ["cross_level_in", "alignment_in"] {
        let spec = json!({"kind": "stochastic_optimize", "design": {name: [0.25, 1.0], "k": [20000, 60000]}});
        let e = rockstudy::StudySpec::from_value(spec).unwrap_err();
        assert!(
            e.fields()
                .iter()
                .any(|f| f.field == format!("design.{name}")),
            "{name}: {e}"
        );
    }
}

#[test]
fn an_unknown_vehicle_preset_exits_2_naming_the_field() {
    use std::io::Write;
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_rockstudy"))
        .args(["run", "-"])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(br#"{"kind":"stochastic","speed_mph":17,"vehicle_preset":"appendix_ix"}"#)
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("vehicle_preset"), "{err}");
}

fn monte_carlo(n: usize, duration: f64, solver: Value) -> Value {
    run(
        json!({"kind": "monte_carlo", "speed_mph": 17, "realizations": n,
               "duration_s": duration, "discard_s": duration / 4.0, "segment_s": duration / 4.0,
               "seed": 2, "track_psd": {"h": 1.0}, "solver": solver}),
    )
}

#[test]
fn the_default_monte_carlo_needs_no_friction_band_and_the_regularized_one_resolves_its_own() {
    // Default: the exact stick–slip law at the SCM's 1-ms step (no band to resolve), each
    // realization checked against 2 ms. The regularized law (App. VIII car): stuck friction
    // makes the fastest mode decay at ρ ≈ 1.7e5 1/s; its default RK4 step keeps h·ρ ≤ 2.5
    // (RK4 is stable to 2.6 on the left half-disk), a 1-ms step does not, and the verdict
    // says so.
    let d = monte_carlo(2, 4.0, json!({}));
    let nd = &d["numerics"];
    assert_eq!(nd["friction"], "coulomb");
    assert_eq!(num(&nd["step_s"]), 0.001);
    assert_eq!(nd["band_resolved"], true);
    assert_eq!(nd["converged"], true, "{nd}");
    assert_eq!(nd["realizations_converged"], 2);
    let r = monte_carlo(2, 4.0, json!({"friction": "regularized", "verify": false}));
    let nd = &r["numerics"];
    let (h, rate) = (num(&nd["step_s"]), num(&nd["friction_band_rate_1_s"]));
    assert!((1.5e5..2.0e5).contains(&rate), "ρ = {rate}");
    assert!(
        h * rate <= 2.5 && h * rate > 2.3,
        "h = {h}, h·ρ = {}",
        h * rate
    );
    assert_eq!(nd["band_resolved"], true);
    assert_eq!(nd["default_step"], true);
    assert_eq!(nd["realizations_band_resolved"], 2);
    // The grid's steps plus the located contact events (each a step to the event).
    let steps = (4.0 / h).round();
    let (lo, hi) = (num(&nd["steps_min"]), num(&nd["steps_max"]));
    assert!(
        lo >= steps && hi <= 1.01 * steps,
        "{lo}..{hi} steps for {steps}"
    );
    let coarse = monte_carlo(
        2,
        4.0,
        json!({"friction": "regularized", "step_s": 0.001, "verify": false}),
    );
    assert_eq!(coarse["numerics"]["band_resolved"], false);
    assert_eq!(coarse["numerics"]["realizations_band_resolved"], 0);
}

#[test]
fn a_monte_carlo_seed_drives_the_same_track_whatever_the_step() {
    // Paired realizations: in the linear limit (no friction, an input too small to open a
    // contact) the per-realization RMS at 1 ms and 0.25 ms agree to 1e-3, so both steps saw
    // the same rail input (different draws would differ by ~10 %).
    let run_at = |h: f64| {
        run(
            json!({"kind": "monte_carlo", "speed_mph": 17, "realizations": 2, "duration_s": 8,
                   "discard_s": 2, "segment_s": 2, "seed": 4, "vehicle": {"f_t": 0, "f_c": 0},
                   "track_psd": {"h": 0.3, "a_per_mph": 1e-6}, "solver": {"step_s": h}}),
        )
    };
    let (a, b) = (run_at(0.001), run_at(0.00025));
    for (x, y) in a["per_realization_rms_rad"]
        .as_array()
        .unwrap()
        .iter()
        .zip(b["per_realization_rms_rad"].as_array().unwrap())
    {
        assert!((num(x) / num(y) - 1.0).abs() < 1e-3, "{x} vs {y}");
    }
}

/// Default Monte Carlo RMS (exact law, 1 ms) against the same realizations with the
/// regularized law at a 20-µs RK4 step, and the regularized law at the old 1-ms default.
fn default_against_20_us(n: usize, duration: f64) -> (f64, f64, f64) {
    let d = monte_carlo(n, duration, json!({}));
    let r = monte_carlo(
        n,
        duration,
        json!({"friction": "regularized", "step_s": 2e-5, "verify": false}),
    );
    let coarse = monte_carlo(
        n,
        duration,
        json!({"friction": "regularized", "step_s": 0.001, "verify": false}),
    );
    let rms = |v: &Value| num(&v["rms_rock_angle_rad"]["monte_carlo"]["value"]);
    (rms(&d), rms(&r), rms(&coarse))
}

#[test]
fn the_default_monte_carlo_agrees_with_a_20_us_step_on_a_short_run() {
    // h = 1, 17 mph, 2 paired realizations × 12 s: the default within 3 % of the resolved
    // regularized law (their difference is the band's creep, 0.6 %), while the old 1-ms
    // default is far off (+46 %). (The full check is the ignored test below.)
    let (d, r, coarse) = default_against_20_us(2, 12.0);
    assert!((d / r - 1.0).abs() < 0.03, "default {d} vs 20 µs {r}");
    assert!((coarse / r - 1.0).abs() > 0.1, "1 ms {coarse} vs 20 µs {r}");
}

#[test]
#[ignore = "about 1 min: 10 realizations × 60 s at a 20-µs step"]
fn the_default_monte_carlo_rms_is_within_3_percent_of_a_20_us_rk4_step() {
    // The issue's acceptance test: h = 1, 17 mph, default against 20 µs.
    let (d, r, _) = default_against_20_us(10, 60.0);
    assert!((d / r - 1.0).abs() < 0.03, "default {d} vs 20 µs {r}");
}
