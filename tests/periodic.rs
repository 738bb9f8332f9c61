//! Periodic responses (issue 15): the finite-difference monodromy against the linear
//! limit, the shooting orbit against a long run, the Jacobian against central differences,
//! the continuation's folds against the steady-state sweep's jumps, and spec errors.

use std::sync::atomic::AtomicBool;
use std::time::Instant;

use nalgebra::DMatrix;
use rockstudy::model::VehicleModel;
use rockstudy::params::VehicleParams;
use rockstudy::periodic::{
    self, floquet, linearize, ContinuationOptions, ModelAt, PeriodicModel, PoincareMap, ScmAt,
    ShootingOptions,
};
use rockstudy::simulate::SimulateSpec;
use rockstudy::spec::ModelKind;
use rockstudy::track::{RailState, TrackSpec};
use rockstudy::StudySpec;
use serde_json::Value;

fn never() -> AtomicBool {
    AtomicBool::new(false)
}

fn baseline() -> ScmAt {
    ScmAt {
        vehicle: VehicleParams::default(),
        track: TrackSpec::default(),
    }
}

/// W M W⁻¹ for the model's weights (every entry in comparable units).
fn weighted(m: &DMatrix<f64>, w: &[f64]) -> DMatrix<f64> {
    DMatrix::from_fn(m.nrows(), m.ncols(), |i, j| w[i] * m[(i, j)] / w[j])
}

/// With friction off and an input so small that no contact changes state, the SCM is the
/// linear system ẏ = A y + g(t): the monodromy from finite differences of the flow must be
/// RK4's propagator R(hA)^N to round-off, and its Floquet multipliers exp(λ T) for the
/// eigenvalues λ of A.
#[test]
fn in_the_linear_limit_the_monodromy_is_the_matrix_exponential() {
    let vehicle = VehicleParams {
        f_t: 0.0,
        f_c: 0.0,
        ..VehicleParams::default()
    };
    let track = TrackSpec {
        cross_level_in: 0.01,
        ..TrackSpec::default()
    };
    let at = ScmAt {
        vehicle,
        track: track.clone(),
    };
    let v = 15.0;
    let (scm, omega) = at.at(v).unwrap();
    // A from the generalized forces about static equilibrium (exact: piecewise linear).
    let mut y_s = vec![0.0; 18];
    y_s[..9].copy_from_slice(&scm.static_state());
    let level = RailState::default();
    let f0 = scm.generalized_forces(&y_s, &level);
    let mass = scm.mass();
    let mut a = DMatrix::zeros(18, 18);
    for j in 0..18 {
        let mut y = y_s.clone();
        let h = 1e-6;
        y[j] += h;
        let f = scm.generalized_forces(&y, &level);
        for i in 0..9 {
            a[(9 + i, j)] = (f[i] - f0[i]) / h / mass[i];
        }
    }
    for i in 0..9 {
        a[(i, 9 + i)] = 1.0;
    }
    let lam = a.clone().complex_eigenvalues();
    let fastest = lam.iter().map(|z| z.norm()).fold(0.0, f64::max);
    let opts = ShootingOptions {
        step_s: (0.15 / fastest).min(2.5e-4),
        ..ShootingOptions::default()
    };
    let map = PoincareMap::new(scm.clone(), omega, &opts);
    let y0 = scm.initial_state();
    let lin = linearize(&map, &y0, scm.discrete(), None, &opts, &never()).unwrap();
    // The contacts kept their state over the orbit: still the linear system.
    assert!(
        lin.measures.max_abs_rock_angle_deg < 0.5,
        "{:?}",
        lin.measures
    );
    let n_steps = (map.span_s / opts.step_s / 2.0).ceil() * 2.0;
    let h = map.span_s / n_steps;
    let ha = &a * h;
    let ha2 = &ha * &ha;
    let ha3 = &ha2 * &ha;
    let ha4 = &ha3 * &ha;
    let r = DMatrix::identity(18, 18) + &ha + &ha2 / 2.0 + &ha3 / 6.0 + &ha4 / 24.0;
    let propagator = r.pow(n_steps as u32);
    let w = scm.weights(18, omega);
    let (mw, pw) = (weighted(&lin.monodromy, &w), weighted(&propagator, &w));
    let err = (&mw - &pw).amax() / pw.amax();
    assert!(err < 1e-6, "monodromy vs R(hA)^N: relative error {err:e}");
    // Floquet multipliers against exp(λ T).
    let t = 2.0 * std::f64::consts::PI / omega;
    let fl = floquet(&lin.monodromy);
    let mut worst: f64 = 0.0;
    for l in lam.iter() {
        let want = (l * t).exp();
        let d = fl
            .multipliers
            .iter()
            .map(|z| (nalgebra::Complex::new(z[0], z[1]) - want).norm())
            .fold(f64::INFINITY, f64::min);
        worst = worst.max(d);
    }
    assert!(
        worst < 5e-3,
        "multipliers vs exp(λT): worst distance {worst:e}"
    );
    let max_exact = lam.iter().map(|l| (l * t).exp().norm()).fold(0.0, f64::max);
    assert!(
        (fl.max_abs_multiplier - max_exact).abs() < 1e-3 * max_exact.max(1e-3),
        "{} vs {max_exact}",
        fl.max_abs_multiplier
    );
    assert!(fl.stable && max_exact < 1.0);
}

/// The orbit found by shooting is the response a long run settles into (light rocking at
/// 12 mph, below the up jump), and its forward-difference monodromy agrees with central
/// differences although the orbit sticks and slips.
#[test]
fn a_shooting_orbit_is_the_settled_long_run_and_its_jacobian_matches_central_differences() {
    let opts = ShootingOptions::default();
    let at = baseline();
    let v = 12.0;
    let orbit = periodic::steady_orbit(&at, v, 40, &opts, &never()).unwrap();
    assert!(orbit.residual_in < opts.tol_in);
    assert!(orbit.floquet.stable, "{:?}", orbit.floquet);
    // A long ordinary run (independent step grid, 1 ms not fitted to T).
    let spec = SimulateSpec {
        model: ModelKind::Scm,
        speed_mph: v,
        duration_s: 60.0,
        vehicle: VehicleParams::default(),
        track: TrackSpec::default(),
        solver: rockstudy::spec::SolverSpec {
            verify: false,
            ..Default::default()
        },
        criteria: rockstudy::spec::CriteriaSpec {
            settle_s: 30.0,
            ..Default::default()
        },
        initial: None,
        time_series: false,
    };
    let run = rockstudy::simulate::run(&spec, &never()).unwrap();
    let long_max = run.measures.max_abs_rock_angle_deg;
    let long_amp = run
        .steady_state
        .as_ref()
        .unwrap()
        .amplitude_rad
        .to_degrees();
    let m = &orbit.measures;
    eprintln!(
        "12 mph: orbit max {:.4}° amp {:.4}°, long run max {long_max:.4}° amp {long_amp:.4}°, \
         max|μ| {:.4}, zero multipliers {}",
        m.max_abs_rock_angle_deg,
        m.amplitude_deg,
        orbit.floquet.max_abs_multiplier,
        orbit.floquet.constrained_directions
    );
    assert!(
        (m.max_abs_rock_angle_deg - long_max).abs() < 0.01 * long_max,
        "max |θ_c|: orbit {} vs long run {long_max}",
        m.max_abs_rock_angle_deg
    );
    assert!(
        (m.amplitude_deg - long_amp).abs() < 0.01 * long_amp,
        "amplitude: orbit {} vs long run {long_amp}",
        m.amplitude_deg
    );
    // Central differences at the orbit, in the same weighted increments.
    let (model, omega) = at.at(v).unwrap();
    let map = PoincareMap::new(model.clone(), omega, &opts);
    let w = model.weights(18, omega);
    let eps = 1e-6;
    let mut central = DMatrix::zeros(18, 18);
    for j in 0..18 {
        let mut yp = orbit.y0.clone();
        let mut ym = orbit.y0.clone();
        yp[j] += eps / w[j];
        ym[j] -= eps / w[j];
        let (p, _, _) = map.apply(&yp, orbit.discrete, false, &never()).unwrap();
        let (q, _, _) = map.apply(&ym, orbit.discrete, false, &never()).unwrap();
        for i in 0..18 {
            central[(i, j)] = (p[i] - q[i]) / (2.0 * eps / w[j]);
        }
    }
    let (fw, cw) = (weighted(&orbit.monodromy, &w), weighted(&central, &w));
    let err = (&fw - &cw).norm() / cw.norm();
    eprintln!("forward vs central monodromy: relative error {err:e}");
    assert!(err < 1e-3, "forward vs central: {err:e}");
    let fc = floquet(&central);
    assert!((fc.max_abs_multiplier - orbit.floquet.max_abs_multiplier).abs() < 1e-3);
}

/// On the baseline SCM the continuation from the light response at 8 mph passes the up
/// fold inside the sweep's up-jump interval (14.5–15 mph, docs/MODEL.md §8), runs back along
/// the unstable branch to the down fold inside the down-jump interval (9–9.5 mph), and
/// both are located to 0.05 mph.
#[test]
#[ignore = "issue 15, open: the baseline's Poincaré map is rough at the scale of an \
            arclength step (its 1e-7 linearization is off by 0.6–2.4 ε at ε = 2.5e-4 in, \
            docs/MODEL.md §13); the arclength curve still stops near 11.5–12.3 mph. The \
            stable branches and their ends are tested by \
            the_stable_branches_end_inside_the_steady_sweeps_jump_intervals. Run with --ignored."]
fn the_continuation_finds_the_folds_the_steady_sweep_brackets() {
    let at = baseline();
    let copts = ContinuationOptions::default();
    let t0 = Instant::now();
    let curve =
        periodic::continue_curve(&at, &ShootingOptions::default(), &copts, &|_| {}, &never())
            .unwrap();
    let secs = t0.elapsed().as_secs_f64();
    eprintln!(
        "8–25 mph curve: {} points, {} runs, {secs:.2} s, stop: {}",
        curve.points.len(),
        curve.flow_runs,
        curve.stop
    );
    for p in &curve.points {
        eprintln!(
            "  v {:7.3}  amp {:7.3}°  max {:7.3}°  |μ| {:.4} {}",
            p.orbit.speed_mph,
            p.orbit.measures.amplitude_deg,
            p.orbit.measures.max_abs_rock_angle_deg,
            p.orbit.floquet.max_abs_multiplier,
            if p.orbit.floquet.stable {
                "stable"
            } else {
                "unstable"
            }
        );
    }
    for b in &curve.bifurcations {
        eprintln!("  {b:?}");
    }
    let folds: Vec<_> = curve
        .bifurcations
        .iter()
        .filter(|b| b.kind == periodic::BifurcationKind::Fold)
        .collect();
    let up = folds
        .iter()
        .find(|b| (14.5..=15.0).contains(&b.speed_mph))
        .unwrap_or_else(|| panic!("no fold in 14.5–15 mph: {folds:?}"));
    let down = folds
        .iter()
        .find(|b| (9.0..=9.5).contains(&b.speed_mph))
        .unwrap_or_else(|| panic!("no fold in 9–9.5 mph: {folds:?}"));
    for f in [up, down] {
        assert!(
            f.located && f.bracket_mph[1] - f.bracket_mph[0] <= 0.1,
            "{f:?}"
        );
        assert!((f.bracket_mph[0] - f.speed_mph).abs() <= 0.05, "{f:?}");
        assert!((f.bracket_mph[1] - f.speed_mph).abs() <= 0.05, "{f:?}");
    }
    // Between the folds the middle branch is unstable.
    let mid = curve
        .points
        .iter()
        .skip_while(|p| p.orbit.speed_mph < up.speed_mph - 0.5)
        .find(|p| p.orbit.speed_mph < 12.0 && p.orbit.measures.max_abs_rock_angle_deg > 2.0)
        .expect("a point of the middle branch");
    assert!(!mid.orbit.floquet.stable, "{:?}", mid.orbit.floquet);
}

#[test]
fn a_bad_periodic_spec_names_the_field() {
    for (spec, field) in [
        (
            r#"{"kind":"periodic_response","speeds_mph":{"from":20,"to":10}}"#,
            "speeds_mph.to",
        ),
        (
            r#"{"kind":"periodic_response","shooting":{"period_multiple":0}}"#,
            "shooting.period_multiple",
        ),
        (
            r#"{"kind":"periodic_response","continuation":{"max_step":100}}"#,
            "continuation.max_step",
        ),
        (
            r#"{"kind":"periodic_response","model":"mcm",
                "continuation":{"method":"stable_branches"}}"#,
            "continuation.method",
        ),
        (
            r#"{"kind":"periodic_response","shooting":{"harmonics":3}}"#,
            "shooting.harmonics",
        ),
    ] {
        let e = StudySpec::from_json_str(spec).unwrap_err();
        assert_eq!(e.fields()[0].field, field, "{spec}: {e}");
    }
    let e = StudySpec::from_json_str(
        r#"{"kind":"periodic_response","shooting":{"period_multiple":0}}"#,
    )
    .unwrap_err();
    assert!(e.fields()[0].message.contains("between 1 and 8"), "{e}");
    let ok = StudySpec::from_json_str(include_str!("../examples/periodic-response-scm.json"));
    assert!(ok.is_ok(), "{ok:?}");
}

/// The study kind end to end through `study::run`: a short piece of the curve from a
/// speed whose response slips, with the result's shape.
#[test]
fn a_periodic_response_study_runs_end_to_end() {
    let spec = StudySpec::from_json_str(
        r#"{"kind":"periodic_response","speeds_mph":{"from":11.5,"to":25},
            "continuation":{"method":"arclength","max_points":6}}"#,
    )
    .unwrap();
    let cancel = never();
    let last = std::sync::Mutex::new((0u64, 0u64));
    let progress = |d: u64, t: u64| *last.lock().unwrap() = (d, t);
    let ctx = rockstudy::study::RunContext {
        progress: &progress,
        cancel: &cancel,
    };
    let v = rockstudy::study::run(&spec, &ctx).unwrap();
    assert_eq!(v["kind"], "periodic_response");
    assert_eq!(v["points"], 6, "{v}");
    let branches = v["branches"].as_array().unwrap();
    assert!(!branches.is_empty());
    let p = &branches[0]["points"][0];
    assert!(
        (p["speed_mph"].as_f64().unwrap() - 11.5).abs() < 1e-9,
        "{p}"
    );
    for key in [
        "omega_rad_s",
        "amplitude_deg",
        "max_abs_rock_angle_deg",
        "max_abs_multiplier",
    ] {
        assert!(p[key].as_f64().is_some_and(f64::is_finite), "{key}: {p}");
    }
    assert!(p["stable"].is_boolean() && p["configuration_time_s"].is_object());
    let ws = &v["worst_stable"];
    assert!(
        ws["max_abs_rock_angle_deg"].as_f64().unwrap() >= 1.0,
        "{ws}"
    );
    let (d, t) = *last.lock().unwrap();
    assert_eq!(d, t);
    // Six points do not reach 25 mph: the reviewer is told the curve is partial.
    assert_eq!(v["reached_to"], false, "{v}");
    let w = v["warnings"][0].as_str().unwrap_or_default();
    assert!(
        w.contains("stopped before speeds_mph.to") && w.contains("stable_branches"),
        "{}",
        v["warnings"]
    );
    // The result reads back as its typed form (plots read typed results), and writes the
    // same JSON again.
    let typed: rockstudy::study::periodic::PeriodicResult =
        serde_json::from_value(v.clone()).unwrap();
    let again = serde_json::to_value(&typed).unwrap();
    for key in ["branches", "bifurcations", "worst_stable", "basin_boundary"] {
        assert_eq!(again[key], v[key], "{key}");
    }
}

/// Floquet verdicts against the flow, both ways: at 11.716 mph (where a kink once faked an
/// unstable point) the settled run converges onto the period-1 orbit and shooting calls it
/// stable; at 12.33 mph, inside the Neimark–Sacker interval the continuation located
/// (12.32–12.34 mph), the period-1 orbit has a complex pair outside the unit circle and the
/// run does not settle onto it (it drifts on a torus around it).
#[test]
fn floquet_stability_agrees_with_long_runs_either_side_of_the_neimark_sacker_interval() {
    let at = baseline();
    let opts = ShootingOptions::default();
    for (v, want_stable) in [(11.716, true), (12.33, false)] {
        let (model, omega) = at.at(v).unwrap();
        let w = model.weights(18, omega);
        let map = PoincareMap::new(model.clone(), omega, &opts);
        let (mut y, mut d) = (model.initial_state(), model.discrete());
        let mut res = f64::INFINITY;
        for _ in 0..80 {
            let (y1, d1, _) = map.apply(&y, d, false, &never()).unwrap();
            res = y1
                .iter()
                .zip(&y)
                .zip(&w)
                .map(|((a, b), w)| ((a - b) * w).powi(2))
                .sum::<f64>()
                .sqrt();
            (y, d) = (y1, d1);
        }
        let orbit = periodic::shoot(&map, v, y, d, &opts, &never()).unwrap();
        eprintln!(
            "{v} mph: section residual after 80 periods {res:.2e} in, orbit max|μ| {:.4}",
            orbit.floquet.max_abs_multiplier
        );
        assert_eq!(orbit.floquet.stable, want_stable, "{:?}", orbit.floquet);
        if want_stable {
            assert!(res < 1e-9, "{res}");
        } else {
            assert!(res > 1e-2, "{res}");
            let z = orbit.floquet.multipliers[0];
            assert!(z[1].abs() > 0.1 && z[0].hypot(z[1]) > 1.1, "{z:?}");
        }
    }
}

fn run_json(spec: &str) -> Value {
    let spec = StudySpec::from_json_str(spec).unwrap();
    let cancel = never();
    let progress = |_: u64, _: u64| {};
    let ctx = rockstudy::study::RunContext {
        progress: &progress,
        cancel: &cancel,
    };
    rockstudy::study::run(&spec, &ctx).unwrap()
}

/// (speed, max |θ_c|, fundamental amplitude [deg]) of a steady sweep branch.
fn sweep_branch(sweep: &Value, which: &str) -> Vec<(f64, f64, f64)> {
    sweep["branches"][which]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            (
                p["speed_mph"].as_f64().unwrap(),
                p["max_abs_rock_angle_deg"].as_f64().unwrap(),
                p["amplitude_rad"].as_f64().unwrap().to_degrees(),
            )
        })
        .collect()
}

/// The baseline's response curve by `method: "stable_branches"` (8–25 mph, 0.5-mph steps,
/// ends located to 0.05 mph) and the 0.5-mph steady-state sweep (examples/fig-5.11-…),
/// each computed once for the tests below.
/// The progress reports of the baseline curve's run.
type Reports = Vec<(u64, u64)>;

fn baseline_curve() -> &'static (Value, Value, Reports) {
    static CURVE: std::sync::OnceLock<(Value, Value, Reports)> = std::sync::OnceLock::new();
    CURVE.get_or_init(|| {
        let sweep = run_json(include_str!(
            "../examples/fig-5.11-scm-steady-state-sweep.json"
        ));
        let t0 = Instant::now();
        let spec = StudySpec::from_json_str(
            r#"{"kind":"periodic_response","speeds_mph":{"from":8,"to":25},
                "track":{"cross_level_in":0.75},
                "continuation":{"method":"stable_branches","step_mph":0.5,
                                "locate_tolerance_mph":0.05}}"#,
        )
        .unwrap();
        let cancel = never();
        let reports = std::sync::Mutex::new(Vec::new());
        let progress = |d: u64, t: u64| reports.lock().unwrap().push((d, t));
        let ctx = rockstudy::study::RunContext {
            progress: &progress,
            cancel: &cancel,
        };
        let r = rockstudy::study::run(&spec, &ctx).unwrap();
        let reports = reports.into_inner().unwrap();
        eprintln!(
            "stable branches: {:.1} s, {} runs, stop: {}",
            t0.elapsed().as_secs_f64(),
            r["flow_runs"],
            r["stop"]
        );
        (sweep, r, reports)
    })
}

/// The sweep's jump on `branch` as a speed interval [lo, hi].
fn sweep_jump(sweep: &Value, branch: &str) -> (f64, f64) {
    let j = sweep["jumps"]
        .as_array()
        .unwrap()
        .iter()
        .find(|j| j["branch"] == branch)
        .unwrap_or_else(|| panic!("the sweep's {branch} jump: {}", sweep["jumps"]));
    let (a, b) = (
        j["from_speed_mph"].as_f64().unwrap(),
        j["to_speed_mph"].as_f64().unwrap(),
    );
    (a.min(b), a.max(b))
}

/// The baseline's branches against the sweep: the up branch ends (its response jumps)
/// inside the sweep's up-jump interval and the severe branch inside its down-jump
/// interval, both located to a bracket of 0.05 mph; every stable orbit off a kink and not
/// friction-locked lies within 5 % of the sweep's settled fundamental amplitude at the same
/// speed on the same branch (up from 8 mph; down from 25, which below the up jump is the
/// severe branch); the worst stable response is the severe branch's.
#[test]
fn the_stable_branches_end_inside_the_steady_sweeps_jump_intervals() {
    let (sweep, r, reports) = baseline_curve();
    // The progress moves while the branches are followed (one report per orbit found),
    // never back, and reaches its total only at the end.
    assert!(reports.windows(2).all(|w| w[1].0 >= w[0].0), "{reports:?}");
    let &(done, total) = reports.last().unwrap();
    assert_eq!(done, total);
    let end = reports.iter().position(|r| r.0 == total).unwrap();
    let before_end = &reports[..end];
    assert!(
        before_end.iter().all(|&(d, t)| d < t && t == total),
        "{reports:?}"
    );
    assert!(
        before_end.iter().filter(|r| r.0 > 0).count() >= 40,
        "{reports:?}"
    );
    let folds = r["bifurcations"].as_array().unwrap();
    for f in folds {
        eprintln!("  {f}");
    }
    for branch in ["up", "down"] {
        let (j0, j1) = sweep_jump(sweep, branch);
        let f = folds
            .iter()
            .find(|f| (j0..=j1).contains(&f["speed_mph"].as_f64().unwrap()))
            .unwrap_or_else(|| panic!("no fold in the sweep's {branch} jump {j0}–{j1}"));
        assert_eq!(f["type"], "fold", "{f}");
        let b = f["bracket_mph"].as_array().unwrap();
        let (b0, b1) = (b[0].as_f64().unwrap(), b[1].as_f64().unwrap());
        assert!(
            b1 - b0 <= 0.05 + 1e-9 && (j0..=j1).contains(&b0) && (j0..=j1).contains(&b1),
            "{branch} fold {f} against the sweep's {j0}–{j1}"
        );
    }
    // No branch ends elsewhere: the former ends at 16.98 mph (severe) and 22.52 mph (down)
    // were steps the follower could not make; the jumps past them continue the branch, so
    // the down branch covers 17–22.5 mph, where stable orbits exist (docs/MODEL.md §13).
    let fold_speeds: Vec<f64> = folds
        .iter()
        .filter(|f| f["type"] == "fold")
        .map(|f| f["speed_mph"].as_f64().unwrap())
        .collect();
    assert_eq!(fold_speeds.len(), 2, "folds {fold_speeds:?}");
    for v in [17.0, 17.5, 19.0, 21.0, 22.5] {
        let on_down = r["branches"].as_array().unwrap().iter().any(|b| {
            b["direction"] == "down"
                && b["points"].as_array().unwrap().iter().any(|p| {
                    (p["speed_mph"].as_f64().unwrap() - v).abs() < 1e-9 && p["stable"] == true
                })
        });
        assert!(on_down, "no stable down-branch orbit at {v} mph");
    }
    // Stable orbits against the sweep, branch by branch, at the sweep's speeds.
    let mut compared = 0;
    let mut severe_compared = 0;
    for branch in r["branches"].as_array().unwrap() {
        // A friction-locked orbit is one of a family (any constant deflection within the
        // stick range): which member a run ends on depends on its history, not a value to
        // compare (the sweep's differ by up to 5 % from ours at 8–11 mph).
        if branch["friction_locked"] == true {
            continue;
        }
        let dir = branch["direction"].as_str().unwrap();
        // The severe branch is the sweep's down branch below the up jump; the middle
        // branch is unstable, no sweep sees it.
        let reference = match dir {
            "up" | "down" => sweep_branch(sweep, dir),
            "severe" => sweep_branch(sweep, "down"),
            _ => continue,
        };
        for p in branch["points"].as_array().unwrap() {
            let (v, max, amp) = (
                p["speed_mph"].as_f64().unwrap(),
                p["max_abs_rock_angle_deg"].as_f64().unwrap(),
                p["amplitude_deg"].as_f64().unwrap(),
            );
            if !(p["stable"] == true && p["at_kink"] == false) {
                continue;
            }
            let Some(&(_, s_max, want)) = reference.iter().find(|(s, _, _)| (s - v).abs() < 1e-9)
            else {
                continue;
            };
            eprintln!(
                "  {dir} {v:5.2} mph: orbit {amp:.3}° (max {max:.3}°), sweep {want:.3}° \
                 (max {s_max:.3}°)"
            );
            // The fundamental: the sweep's max |θ_c| is over its last blocks and keeps
            // what is left of the transient near the jump (2.55° against the orbit's 2.41°
            // at 14 mph, where the fundamentals are 2.43° and 2.37°).
            assert!(
                (amp - want).abs() <= 0.05 * want,
                "{dir} branch at {v} mph: orbit {amp}° vs sweep {want}°"
            );
            compared += 1;
            if dir == "severe" {
                severe_compared += 1;
            }
        }
    }
    assert!(compared >= 20, "only {compared} speeds compared");
    assert!(
        severe_compared >= 8,
        "only {severe_compared} severe speeds compared"
    );
    // The design measure: the largest stable response is on the severe branch, just above
    // the down fold.
    let ws = &r["worst_stable"];
    let (wv, wa) = (
        ws["speed_mph"].as_f64().unwrap(),
        ws["max_abs_rock_angle_deg"].as_f64().unwrap(),
    );
    let (d0, d1) = sweep_jump(sweep, "down");
    assert!(
        wa > 10.0 && (d1..d1 + 1.0).contains(&wv),
        "{ws} (down jump {d0}–{d1})"
    );
}

/// The unstable middle branch of the result: every orbit a converged fixed point of the map
/// with exactly one real multiplier or one complex pair outside the unit circle, its max
/// |θ_c| between the light (up) and severe orbits' at the same speed; the basin boundary
/// reported per speed lies strictly inside the segment between them.
#[test]
fn the_middle_branch_is_unstable_and_lies_between_the_stable_responses() {
    let (_, r, _) = baseline_curve();
    let branches = r["branches"].as_array().unwrap();
    let at = |dir: &str, v: f64| {
        branches
            .iter()
            .filter(|b| b["direction"] == dir && b["stable"] == true)
            .flat_map(|b| b["points"].as_array().unwrap())
            .find(|p| (p["speed_mph"].as_f64().unwrap() - v).abs() < 1e-9)
            .map(|p| p["max_abs_rock_angle_deg"].as_f64().unwrap())
    };
    let middle: Vec<&Value> = branches
        .iter()
        .filter(|b| b["direction"] == "middle")
        .flat_map(|b| b["points"].as_array().unwrap())
        .collect();
    assert!(middle.len() >= 3, "middle branch: {} orbits", middle.len());
    for p in &middle {
        let v = p["speed_mph"].as_f64().unwrap();
        let a = p["max_abs_rock_angle_deg"].as_f64().unwrap();
        assert_eq!(p["stable"], false, "{p}");
        assert!(p["residual_in"].as_f64().unwrap() < 1e-7, "{p}");
        let outside: Vec<[f64; 2]> = p["multipliers"]
            .as_array()
            .unwrap()
            .iter()
            .map(|z| [z[0].as_f64().unwrap(), z[1].as_f64().unwrap()])
            .filter(|z| z[0].hypot(z[1]) > 1.0 + 1e-5)
            .collect();
        let one = outside.len() == 1 && outside[0][1].abs() < 1e-8
            || outside.len() == 2 && outside[0][1].abs() > 1e-8;
        assert!(
            one,
            "{v} mph: multipliers outside the unit circle {outside:?}"
        );
        let (l, s) = (at("up", v).unwrap(), at("severe", v).unwrap());
        eprintln!("  {v} mph: light {l:.3}°, saddle {a:.3}°, severe {s:.3}°, {outside:?}");
        // Near the severe orbit's max |θ_c|, up to 0.7 % above it on the baseline
        // (`periodic::SADDLE_ABOVE_SEVERE`).
        assert!(
            l < a && a < s * (1.0 + periodic::SADDLE_ABOVE_SEVERE),
            "{v} mph: {l} < {a} < {s}"
        );
    }
    // A saddle at every grid speed where the light and severe orbits are both stable.
    let bistable: Vec<f64> = (0..=34)
        .map(|k| 8.0 + 0.5 * k as f64)
        .filter(|&v| at("up", v).is_some() && at("severe", v).is_some())
        .collect();
    let speeds: Vec<f64> = middle
        .iter()
        .map(|p| p["speed_mph"].as_f64().unwrap())
        .collect();
    assert_eq!(
        speeds, bistable,
        "saddles at {speeds:?}, bistable {bistable:?}"
    );
    let bounds = r["basin_boundary"].as_array().unwrap();
    assert_eq!(bounds.len(), middle.len());
    for b in bounds {
        let lam = b["lambda"].as_f64().unwrap();
        assert!(lam > 0.01 && lam < 0.99, "{b}");
        assert!(
            b["distance_in"].as_f64().unwrap() > 0.0 && b["distance_deg"].as_f64().unwrap() > 0.0
        );
    }
}

/// The baseline's severe orbit at `v` (≤ 15 mph, on the 0.5-mph grid): the jump past the up
/// fold at 15 mph (200 periods from the light orbit at 14.5 mph), carried down in 0.5-mph
/// steps as the sweep does.
fn severe_orbit_at(at: &ScmAt, v: f64) -> periodic::Orbit<rockstudy::stick_slip::Phases> {
    let opts = ShootingOptions::default();
    let c = never();
    let light_145 = periodic::steady_orbit(at, 14.5, 40, &opts, &c).unwrap();
    let mut sev = periodic::settle_from(
        at,
        15.0,
        light_145.y0.clone(),
        light_145.discrete,
        200,
        &opts,
        &c,
    )
    .unwrap();
    let steps = ((15.0 - v) / 0.5).round() as usize;
    for k in 1..=steps {
        let v = 15.0 - 0.5 * k as f64;
        sev = periodic::settle_from(at, v, sev.y0.clone(), sev.discrete, 6, &opts, &c).unwrap();
    }
    sev
}

/// Weighted distance of two section states (`w`: `PeriodicModel::weights`).
fn wdist(a: &[f64], b: &[f64], w: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .zip(w)
        .map(|((x, y), w)| ((x - y) * w).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// The baseline's light and severe orbits at a bistable speed `v`, its map and state
/// weights there, and what edge tracking between the two orbits found, with its runs.
struct Bistable {
    light: periodic::Orbit<rockstudy::stick_slip::Phases>,
    sev: periodic::Orbit<rockstudy::stick_slip::Phases>,
    model: rockstudy::scm::Scm,
    w: Vec<f64>,
    map: PoincareMap<rockstudy::scm::Scm>,
    edge: Option<periodic::Edge<rockstudy::stick_slip::Phases>>,
    runs: u64,
}

fn edge_tracked_at(v: f64) -> Bistable {
    let at = baseline();
    let opts = ShootingOptions::default();
    let c = never();
    let sev = severe_orbit_at(&at, v);
    let light = periodic::steady_orbit(&at, v, 40, &opts, &c).unwrap();
    assert!(sev.floquet.stable && light.floquet.stable);
    let (model, omega) = at.at(v).unwrap();
    let w = model.weights(18, omega);
    let map = PoincareMap::new(model.clone(), omega, &opts);
    let (edge, runs) = periodic::edge_track(
        &map,
        &light,
        &sev,
        &periodic::EdgeOptions::default(),
        &opts,
        &c,
    )
    .unwrap();
    Bistable {
        light,
        sev,
        model,
        w,
        map,
        edge,
        runs,
    }
}

/// The saddle edge tracking finds at 13 mph — one whose max |θ_c| is above the severe
/// orbit's, which the middle branch rejected until 2026-12-15 — separates the two basins:
/// starts 1e-3 weighted in either side of it along its unstable eigenvector end, after at
/// most 300 periods, one at the light orbit and one at the severe one (within 5 % of their
/// distance). The same holds at 12 mph in the test below, along the light–severe segment.
#[test]
fn the_saddle_at_13_mph_separates_the_light_and_severe_basins() {
    let Bistable {
        light,
        sev,
        model,
        w,
        map,
        edge,
        ..
    } = edge_tracked_at(13.0);
    let c = never();
    let o = edge.expect("a saddle at 13 mph").saddle;
    assert_eq!(
        periodic::unstable_count(&o),
        1,
        "{:?}",
        o.floquet.multipliers
    );
    let (a, s) = (
        o.measures.max_abs_rock_angle_deg,
        sev.measures.max_abs_rock_angle_deg,
    );
    assert!(
        a > light.measures.max_abs_rock_angle_deg && a < 1.05 * s,
        "{a} vs {s}"
    );
    // The unstable eigenvector: the null vector of M − μI (μ the real multiplier outside).
    let mu = o.floquet.multipliers[0];
    assert!(mu[0] > 1.0 && mu[1].abs() < 1e-8, "{mu:?}");
    let shifted = &o.monodromy - DMatrix::<f64>::identity(18, 18) * mu[0];
    let svd = shifted.svd(false, true);
    let vt = svd.v_t.unwrap();
    let (k, _) = svd
        .singular_values
        .iter()
        .enumerate()
        .min_by(|x, y| x.1.total_cmp(y.1))
        .unwrap();
    let dir: Vec<f64> = vt.row(k).iter().copied().collect();
    let wnorm = wdist(&dir, &vec![0.0; dir.len()], &w);
    let dist = |a: &[f64], b: &[f64]| wdist(a, b, &w);
    let span = dist(&light.y0, &sev.y0);
    let mut fates = Vec::new();
    for sign in [-1.0, 1.0] {
        let mut y: Vec<f64> = (0..18)
            .map(|i| o.y0[i] + sign * 1e-3 * dir[i] / wnorm)
            .collect();
        let mut d = model.discrete_at(&y);
        let (mut dl, mut ds) = (f64::INFINITY, f64::INFINITY);
        for _ in 0..300 {
            (y, d, _) = map.apply(&y, d, false, &c).unwrap();
            (dl, ds) = (dist(&y, &light.y0), dist(&y, &sev.y0));
            if dl.min(ds) < 0.05 * span {
                break;
            }
        }
        eprintln!("  {sign:+}: {dl:.2e} in from light, {ds:.2e} from severe");
        assert!(dl.min(ds) < 0.05 * span, "{dl} {ds}");
        fates.push(dl < ds);
    }
    assert_ne!(fates[0], fates[1], "both sides went the same way");
}

/// Edge tracking at 12 mph, checked against the flow independently of its own bookkeeping:
/// the saddle is a fixed point of the map (one more period from it returns within 1e-6 in),
/// has exactly one multiplier outside the unit circle, and starts 2e-3 of the segment
/// either side of the basin boundary end, after 300 periods, one at the light orbit and
/// one at the severe one.
#[test]
fn runs_either_side_of_the_edge_state_go_to_different_branches() {
    let Bistable {
        light,
        sev,
        model,
        w,
        map,
        edge,
        runs,
    } = edge_tracked_at(12.0);
    let c = never();
    assert!(sev.measures.max_abs_rock_angle_deg > 3.0 * light.measures.max_abs_rock_angle_deg);
    let e = edge.expect("a saddle at 12 mph");
    let dist = |a: &[f64], b: &[f64]| wdist(a, b, &w);
    let o = &e.saddle;
    let (phi, d_end, _) = map.apply(&o.y0, o.discrete, false, &c).unwrap();
    let res = dist(&phi, &o.y0);
    eprintln!(
        "edge at 12 mph: {runs} runs, λ* {:.6}, boundary {:.3} in / {:.3}°, saddle max {:.3}° \
         (light {:.3}°, severe {:.3}°), residual {res:.1e} in, multipliers {:?}",
        e.lambda,
        e.boundary_distance_in,
        e.boundary_distance_deg,
        o.measures.max_abs_rock_angle_deg,
        light.measures.max_abs_rock_angle_deg,
        sev.measures.max_abs_rock_angle_deg,
        &o.floquet.multipliers[..3]
    );
    assert!(res < 1e-6 && d_end == o.discrete, "residual {res}");
    assert_eq!(
        periodic::unstable_count(o),
        1,
        "{:?}",
        o.floquet.multipliers
    );
    let a = o.measures.max_abs_rock_angle_deg;
    assert!(light.measures.max_abs_rock_angle_deg < a && a < sev.measures.max_abs_rock_angle_deg);
    let mut fates = Vec::new();
    for lam in [e.lambda - 2e-3, e.lambda + 2e-3] {
        let mut y: Vec<f64> = (0..18)
            .map(|k| light.y0[k] + lam * (sev.y0[k] - light.y0[k]))
            .collect();
        let mut d = model.discrete_at(&y);
        for _ in 0..300 {
            (y, d, _) = map.apply(&y, d, false, &c).unwrap();
        }
        let (dl, ds) = (dist(&y, &light.y0), dist(&y, &sev.y0));
        eprintln!("  λ {lam:.6}: after 300 periods {dl:.2e} in from light, {ds:.2e} from severe");
        fates.push(dl < ds);
        assert!(dl.min(ds) < 0.05 * dist(&light.y0, &sev.y0), "{dl} {ds}");
    }
    assert_eq!(
        fates,
        vec![true, false],
        "below the edge light, above it severe"
    );
    // The default bracket (1e-6 in) against the tighter reference it replaced (1e-9 in):
    // the same saddle and boundary (docs/MODEL.md §13).
    let tight = periodic::EdgeOptions {
        bracket_in: 1e-9,
        ..periodic::EdgeOptions::default()
    };
    let (t, _) =
        periodic::edge_track(&map, &light, &sev, &tight, &ShootingOptions::default(), &c).unwrap();
    let t = t.expect("a saddle at 12 mph with the 1e-9-in bracket");
    let (dl, dth, dmu) = (
        (t.lambda - e.lambda).abs(),
        (t.saddle.measures.max_abs_rock_angle_deg - o.measures.max_abs_rock_angle_deg).abs(),
        (t.saddle.floquet.max_abs_multiplier - o.floquet.max_abs_multiplier).abs(),
    );
    eprintln!("bracket 1e-9 vs 1e-6 in: Δλ* {dl:.1e}, Δmax|θ_c| {dth:.1e}°, Δ|μ| {dmu:.1e}");
    assert!(dl < 1e-5 && dth < 1e-4 && dmu < 1e-4, "{dl} {dth} {dmu}");
}

/// The Floquet multipliers of a converged orbit do not depend on how tightly it was
/// converged: shooting to 1e-7 in and on to 1e-10 in moves none of them by more than 1e-6
/// (light rocking at 12 mph, sticking and slipping).
#[test]
fn floquet_multipliers_are_invariant_to_the_shooting_tolerance() {
    let at = baseline();
    let v = 12.0;
    let loose = ShootingOptions::default();
    let a = periodic::steady_orbit(&at, v, 40, &loose, &never()).unwrap();
    let tight = ShootingOptions {
        tol_in: 1e-10,
        ..loose
    };
    let (model, omega) = at.at(v).unwrap();
    let map = PoincareMap::new(model, omega, &tight);
    let b = periodic::shoot(&map, v, a.y0.clone(), a.discrete, &tight, &never()).unwrap();
    eprintln!(
        "residuals {:.1e} / {:.1e} in, max|μ| {:.9} / {:.9}",
        a.residual_in, b.residual_in, a.floquet.max_abs_multiplier, b.floquet.max_abs_multiplier
    );
    assert!(b.residual_in < 1e-10);
    // Each multiplier of modulus above 0.05 against its nearest in the other set (the
    // smaller ones are the forward differences' noise, ~1e-5, and sort arbitrarily).
    let worst = a
        .floquet
        .multipliers
        .iter()
        .filter(|x| x[0].hypot(x[1]) > 0.05)
        .map(|x| {
            b.floquet
                .multipliers
                .iter()
                .map(|y| (x[0] - y[0]).hypot(x[1] - y[1]))
                .fold(f64::INFINITY, f64::min)
        })
        .fold(0.0, f64::max);
    eprintln!("largest change of a multiplier above 0.05: {worst:e}");
    assert!(worst <= 1e-6, "multipliers moved by {worst:e}");
    assert!((a.floquet.max_abs_multiplier - b.floquet.max_abs_multiplier).abs() <= 1e-6);
}

/// The MCM held in configuration 1 with friction off (F_t = F_c = 0: no friction force,
/// whatever the law) is the linear system ẏ = A y + g(t) of its reduced coordinates: the
/// shooting orbit's θ_c fundamental must be the frequency response |[(iωI − A)⁻¹ G₁]_θc|,
/// G₁ the fundamental of g. A and g from the model's own right-hand side (exact: linear).
/// Tolerance 1e-4 relative (RK4 at 1 ms and the measures' midpoint quadrature, both
/// O((ωh)²) ≈ 1e-5). The padding slots of the 3-coordinate configuration give exact zero
/// multipliers, not a spurious +1.
#[test]
fn a_held_configuration_mcm_orbit_has_the_frequency_response_amplitude() {
    use nalgebra::{Complex, DVector};
    use rockstudy::integrate::HybridSystem;
    let vehicle = VehicleParams {
        f_t: 0.0,
        f_c: 0.0,
        ..VehicleParams::default()
    };
    let track = TrackSpec {
        cross_level_in: 0.1,
        ..TrackSpec::default()
    };
    for v in [10.0, 17.0] {
        let input = track.at_speed(v);
        let omega = input.omega;
        let model = rockstudy::mcm::Mcm::with_law(
            vehicle.clone(),
            input,
            rockstudy::stick_slip::FrictionLaw::Regularized { width: 0.05 },
        )
        .unwrap()
        .hold_configuration(true);
        let opts = ShootingOptions {
            step_s: 1e-3,
            ..ShootingOptions::default()
        };
        let map = PoincareMap::new(model.clone(), omega, &opts);
        let y = model.initial_state();
        let o = periodic::shoot(&map, v, y.clone(), model.discrete(), &opts, &never()).unwrap();
        // A by differences of the right-hand side at the static state.
        let n = 8;
        let rhs = |t: f64, y: &[f64]| {
            let mut dy = vec![0.0; n];
            model.rhs(t, y, &mut dy);
            dy
        };
        let y_s = model.level_state();
        let f0 = rhs(0.0, &y_s);
        let mut a = DMatrix::zeros(n, n);
        for j in 0..n {
            let mut yj = y_s.clone();
            yj[j] += 1e-4;
            let fj = rhs(0.0, &yj);
            for i in 0..n {
                a[(i, j)] = (fj[i] - f0[i]) / 1e-4;
            }
        }
        // G₁ = (2/T) ∫ g(t) e^{−iωt} dt, g(t) = ẏ(t, y_s) − A y_s (trapezoid, periodic).
        let period = 2.0 * std::f64::consts::PI / omega;
        let m = 20_000;
        let mut g1 = DVector::<Complex<f64>>::zeros(n);
        for k in 0..m {
            let t = period * k as f64 / m as f64;
            let g = rhs(t, &y_s);
            let e = Complex::new(0.0, -omega * t).exp();
            for i in 0..n {
                g1[i] += e * (g[i] - f0[i]) * (2.0 / m as f64);
            }
        }
        let ac = a.map(|x| Complex::new(x, 0.0));
        let z = DMatrix::<Complex<f64>>::identity(n, n) * Complex::new(0.0, omega) - ac;
        let y1 = z.lu().solve(&g1).unwrap();
        let want = y1[2].norm().to_degrees();
        let got = o.measures.amplitude_deg;
        eprintln!(
            "{v} mph held linear MCM: orbit amplitude {got:.6}° vs frequency response \
             {want:.6}° (rel {:.1e}); residual {:.1e} in, multipliers {:?}",
            (got - want).abs() / want,
            o.residual_in,
            o.floquet.multipliers
        );
        assert!(o.residual_in < opts.tol_in);
        assert!((got - want).abs() < 1e-4 * want, "{got} vs {want}");
        // Configuration 1 has 3 coordinates: the two padding slots are exact zeros.
        assert!(o.floquet.constrained_directions >= 2, "{:?}", o.floquet);
        assert!(
            o.floquet
                .multipliers
                .iter()
                .all(|z| (z[0] - 1.0).hypot(z[1]) > 1e-3),
            "a multiplier at +1: {:?}",
            o.floquet
        );
        assert!(o.floquet.stable && o.floquet.neutral_directions == 0);
    }
}

fn mcm_baseline() -> periodic::McmAt {
    periodic::McmAt {
        vehicle: VehicleParams::default(),
        track: TrackSpec::default(),
    }
}

fn mcm_opts() -> ShootingOptions {
    ShootingOptions {
        step_s: rockstudy::mcm::DEFAULT_STEP_S,
        ..ShootingOptions::default()
    }
}

/// A long ordinary MCM run (the simulate path's defaults: RK4 5 ms on a grid not fitted to
/// T, exact friction, static start): max |θ_c| [deg] over its second half.
fn mcm_long_run(v: f64, duration_s: f64) -> f64 {
    let spec = SimulateSpec {
        model: ModelKind::Mcm,
        speed_mph: v,
        duration_s,
        vehicle: VehicleParams::default(),
        track: TrackSpec::default(),
        solver: rockstudy::spec::SolverSpec {
            verify: false,
            ..Default::default()
        },
        criteria: rockstudy::spec::CriteriaSpec {
            settle_s: duration_s / 2.0,
            ..Default::default()
        },
        initial: None,
        time_series: false,
    };
    rockstudy::simulate::run(&spec, &never())
        .unwrap()
        .measures
        .max_abs_rock_angle_deg
}

/// The baseline MCM (exact Coulomb friction) at 12, 16 and 18 mph: the shooting orbit is
/// the response a 120-s run settles into (max |θ_c| within 5 %; measured within 0.02 %),
/// its residual is below the tolerance, and its Floquet multipliers do not depend on the
/// shooting tolerance (1e-7 → 1e-10 in: every multiplier above 0.05 within 1e-6).
#[test]
fn mcm_shooting_orbits_are_the_settled_long_runs_and_their_multipliers_are_invariant() {
    let at = mcm_baseline();
    let loose = mcm_opts();
    let tight = ShootingOptions {
        tol_in: 1e-10,
        ..loose
    };
    for v in [12.0, 16.0, 18.0] {
        let a = periodic::steady_orbit(&at, v, 60, &loose, &never()).unwrap();
        let (model, omega) = at.at(v).unwrap();
        let map = PoincareMap::new(model, omega, &tight);
        let b = periodic::shoot(&map, v, a.y0.clone(), a.discrete, &tight, &never()).unwrap();
        let long = mcm_long_run(v, 120.0);
        let got = a.measures.max_abs_rock_angle_deg;
        let worst = a
            .floquet
            .multipliers
            .iter()
            .filter(|x| x[0].hypot(x[1]) > 0.05)
            .map(|x| {
                b.floquet
                    .multipliers
                    .iter()
                    .map(|y| (x[0] - y[0]).hypot(x[1] - y[1]))
                    .fold(f64::INFINITY, f64::min)
            })
            .fold(0.0, f64::max);
        eprintln!(
            "MCM {v} mph: orbit max {got:.4}° vs long run {long:.4}°; residuals {:.1e} / \
             {:.1e} in; configuration {} at the section; max|μ| {:.6} / {:.6}, stable {}, \
             neutral {}; largest multiplier change {worst:.1e}",
            a.residual_in,
            b.residual_in,
            a.discrete.mode,
            a.floquet.max_abs_multiplier,
            b.floquet.max_abs_multiplier,
            a.floquet.stable,
            a.floquet.neutral_directions
        );
        assert!(a.residual_in < loose.tol_in && b.residual_in < tight.tol_in);
        assert!((got - long).abs() < 0.05 * long, "{got} vs {long}");
        assert!(a.floquet.stable, "{:?}", a.floquet);
        assert!(worst <= 1e-6, "multipliers moved by {worst:e}");
        assert!((a.floquet.max_abs_multiplier - b.floquet.max_abs_multiplier).abs() <= 1e-6);
    }
}

/// `model: "mcm"` end to end through `study::run`: a short arclength curve of the baseline
/// MCM, points at increasing speeds with finite measures and residuals.
#[test]
fn an_mcm_periodic_response_study_runs_end_to_end() {
    let v = run_json(
        r#"{"kind":"periodic_response","model":"mcm","speeds_mph":{"from":16,"to":19},
            "continuation":{"max_points":40}}"#,
    );
    eprintln!(
        "MCM curve: {} points, stop {}, flow runs {}, worst {}",
        v["points"], v["stop"], v["flow_runs"], v["worst_stable"]
    );
    assert_eq!(v["kind"], "periodic_response");
    assert_eq!(v["model"], "mcm");
    let points: Vec<&Value> = v["branches"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|b| b["points"].as_array().unwrap())
        .collect();
    assert!(points.len() >= 2, "{v}");
    assert!((points[0]["speed_mph"].as_f64().unwrap() - 16.0).abs() < 1e-9);
    for p in &points {
        for key in [
            "amplitude_deg",
            "max_abs_rock_angle_deg",
            "max_abs_multiplier",
        ] {
            assert!(p[key].as_f64().is_some_and(f64::is_finite), "{key}: {p}");
        }
        assert!(p["residual_in"].as_f64().unwrap() < 1e-2, "{p}");
    }
    // 16–19 mph is smooth for the MCM (configuration 1 at the section, slipping): the
    // curve gets through, every orbit stable.
    assert_eq!(v["reached_to"], true, "{v}");
    assert!(points.iter().all(|p| p["stable"] == true), "{v}");
    let ws = v["worst_stable"]["max_abs_rock_angle_deg"]
        .as_f64()
        .unwrap();
    assert!(ws > 0.3 && ws < 1.0, "{ws}");
    let typed: rockstudy::study::periodic::PeriodicResult =
        serde_json::from_value(v.clone()).unwrap();
    assert_eq!(typed.model, ModelKind::Mcm);
}
