//! Trust in the defaults: convergence against tight references, exact stick, start states
//! consistent with the track, criteria on the settled response, and the convergence
//! verdict every result carries (issue: trustworthy results by default).

mod common;

use std::sync::atomic::AtomicBool;

use rockstudy::integrate::{integrate, Scheme};
use rockstudy::model::VehicleModel;
use rockstudy::params::VehicleParams;
use rockstudy::scm::Scm;
use rockstudy::simulate::SimulateSpec;
use rockstudy::simulate::{self, SimulateResult};
use rockstudy::stick_slip::{FrictionLaw, Phase};
use rockstudy::track::TrackSpec;
use rockstudy::StudySpec;
use serde_json::{json, Value};

fn never() -> AtomicBool {
    AtomicBool::new(false)
}

fn simulate(v: Value) -> SimulateResult {
    let spec = match StudySpec::from_value(v).expect("valid spec").into_inner() {
        StudySpec::Simulate(s) => s,
        _ => unreachable!(),
    };
    simulate::run(&spec, &never()).expect("run")
}

fn simulate_spec(v: Value) -> SimulateSpec {
    match StudySpec::from_value(v).expect("valid spec").into_inner() {
        StudySpec::Simulate(s) => s,
        _ => unreachable!(),
    }
}

/// Run the SCM with `law` for 10 s at 10 mph with RK4 at step `h`; returns the largest
/// relative velocity of the friction elements, whether every element stayed stuck (exact
/// law), the stick–slip switches, and the right wheel load every millisecond.
fn stick_run(track: &TrackSpec, law: FrictionLaw, h: f64) -> (f64, bool, u32, Vec<f64>) {
    let input = track.at_speed(10.0);
    let mut model = Scm::with_law(VehicleParams::default(), input, law);
    let rows: Vec<_> = Scm::new(VehicleParams::default(), track.at_speed(10.0), 0.05)
        .elements_list()
        .iter()
        .filter(|e| matches!(e.law, rockstudy::scm::Law::Friction { .. }))
        .map(|e| e.row)
        .collect();
    let y0 = model.initial_state();
    let mut worst_v: f64 = 0.0;
    let mut all_stuck = true;
    let mut wheel = Vec::new();
    integrate(
        &mut model,
        y0,
        0.0,
        10.0,
        Scheme::Rk4 { h },
        &never(),
        |t, y, m: &Scm| {
            let p = m.phases();
            all_stuck &= p.phase[..p.n].iter().all(|ph| *ph == Phase::Stuck);
            for r in &rows {
                worst_v = worst_v.max(r.dot(&y[9..18]).abs());
            }
            // Every millisecond of the grid (located events and joints add steps off it).
            let ms = t * 1e3;
            if (ms - ms.round()).abs() < 1e-6 && ms.round() as usize == wheel.len() {
                wheel.push(m.sample(t, y).r_r);
            }
        },
    )
    .unwrap();
    (worst_v, all_stuck, model.friction_switches, wheel)
}

/// Largest difference of two wheel-load histories, as a fraction of the static load.
fn history_gap(a: &[f64], b: &[f64]) -> f64 {
    let stat = VehicleParams::default().static_wheel_load();
    a.iter()
        .zip(b)
        .fold(0.0_f64, |m, (x, y)| m.max((x - y).abs()))
        / stat
}

#[test]
fn stuck_friction_is_exact_and_the_wheel_loads_do_not_chatter() {
    // A cross level too small to break friction (0.02 in at 10 mph): every friction element
    // stays stuck from the consistent start and its relative velocity stays below 1e-9 in/s;
    // the regularized law on the same input creeps (the negative control).
    let small = TrackSpec {
        cross_level_in: 0.02,
        ..Default::default()
    };
    let (v, stuck, switches, w1) = stick_run(&small, FrictionLaw::Coulomb, 1e-3);
    assert!(
        stuck && switches == 0,
        "an element slipped on a 0.02-in input"
    );
    assert!(v < 1e-9, "stuck relative velocity {v} in/s");
    let reg = FrictionLaw::Regularized { width: 0.05 };
    let (v_reg, _, _, _) = stick_run(&small, reg, 1e-3);
    assert!(
        v_reg > 1e-6,
        "the regularized law should creep: {v_reg} in/s"
    );
    // No chatter: the wheel-load history does not depend on the step (chatter is an
    // oscillation of the integrator, so it changes with the step; the lightly excited
    // wheel-hop mode, which stuck friction leaves undamped, is physics and converges).
    // Tolerance 1 % of the static wheel load on the small input (the undamped ring's phase
    // drifts by 0.3 %), 2 % on the baseline; the regularized law at the old default (RK4,
    // 1 ms) differs by 15 %.
    let (_, _, _, w2) = stick_run(&small, FrictionLaw::Coulomb, 5e-4);
    assert!(history_gap(&w1, &w2) < 1e-2, "{}", history_gap(&w1, &w2));
    let base = TrackSpec::default();
    let (_, _, _, b1) = stick_run(&base, FrictionLaw::Coulomb, 1e-3);
    let (_, _, _, b2) = stick_run(&base, FrictionLaw::Coulomb, 5e-4);
    let gap = history_gap(&b1, &b2);
    let (_, _, _, r1) = stick_run(&base, reg, 1e-3);
    let (_, _, _, r2) = stick_run(&base, reg, 5e-4);
    let gap_reg = history_gap(&r1, &r2);
    eprintln!("wheel-load history gap h vs h/2: exact {gap}, regularized {gap_reg}");
    assert!(gap < 2e-2, "exact law at the baseline input: {gap}");
    assert!(
        gap_reg > 5.0 * gap,
        "the regularized law should chatter: {gap_reg} vs {gap}"
    );
}

fn reference(model: &str, speed: f64) -> SimulateResult {
    simulate(
        json!({"kind": "simulate", "model": model, "speed_mph": speed, "time_series": false,
        "solver": {"method": "dopri5", "rtol": 1e-9, "atol": 1e-12, "verify": false}}),
    )
}

#[test]
fn default_runs_are_within_1_percent_of_the_tight_dopri5_reference() {
    // "Converged": steady amplitude and max |θ_c| of the defaults (exact stick–slip, RK4
    // at 2.5 / 1 ms) within 1 % of Dormand–Prince at rtol 1e-9 on the same model, at 10,
    // 15 and 20 mph; and the default's own check agrees that it converged.
    for model in ["scm", "mcm"] {
        for speed in [10.0, 15.0, 20.0] {
            let d = simulate(
                json!({"kind": "simulate", "model": model, "speed_mph": speed,
                "time_series": false}),
            );
            let r = reference(model, speed);
            let rel = |a: f64, b: f64| (a - b).abs() / b.abs();
            let max = rel(
                d.measures.max_abs_rock_angle_rad,
                r.measures.max_abs_rock_angle_rad,
            );
            let amp = rel(
                d.steady_state.as_ref().unwrap().amplitude_rad,
                r.steady_state.as_ref().unwrap().amplitude_rad,
            );
            assert!(
                max < 0.01 && amp < 0.01,
                "{model} {speed} mph: max {max}, amplitude {amp}"
            );
            assert!(
                d.numerics.converged,
                "{model} {speed} mph: {:?}",
                d.numerics
            );
        }
    }
}

#[test]
fn default_transient_sweeps_converge_at_every_point() {
    for model in ["scm", "mcm"] {
        let r = common::run(json!({"kind": "sweep", "model": model}));
        let numerics = &r["numerics"];
        assert_eq!(numerics["points"], 35, "{model}");
        assert_eq!(numerics["converged"], true, "{model}: {numerics}");
        for p in r["points"].as_array().unwrap() {
            assert_eq!(p["numerics"]["converged"], true, "{model}: {p}");
        }
    }
}

#[test]
fn the_convergence_check_flags_a_run_that_is_not_converged() {
    // The old default — regularized friction, RK4 at 1 ms, whose band RK4 cannot resolve
    // (10 mph: 1.58° against the converged 0.93°) — is flagged: neither 2 ms nor 0.5 ms
    // agrees with it.
    let r = simulate(json!({"kind": "simulate", "model": "scm", "speed_mph": 10,
        "time_series": false, "solver": {"friction": "regularized"}}));
    assert!(!r.numerics.converged, "{:?}", r.numerics);
    assert!(r.numerics.error_estimate.unwrap() > 0.05);
    assert_eq!(
        r.numerics.check.as_ref().unwrap().reference,
        "rk4 at half the step"
    );
    // Without the check nothing is claimed.
    let r = simulate(json!({"kind": "simulate", "model": "mcm", "speed_mph": 18,
        "time_series": false, "solver": {"verify": false}}));
    assert!(!r.numerics.converged && r.numerics.error_estimate.is_none());
}

#[test]
fn the_default_scm_start_is_consistent_with_the_track() {
    // At 8, 10, 20 and 25 mph the baseline car rocks lightly: no wheel lift, the criteria
    // pass, and the first sample's wheel loads are within 2 % of static (the old level
    // start began with a 0.75-in rail step and a wheel load 16.5 times static).
    let stat = VehicleParams::default().static_wheel_load();
    for speed in [8.0, 10.0, 20.0, 25.0] {
        let r = simulate(json!({"kind": "simulate", "model": "scm", "speed_mph": speed}));
        let ts = r.time_series.as_ref().unwrap();
        assert!(!r.whole_run.wheel_lift, "{speed} mph lifts a wheel");
        assert!(
            r.criteria.pass && r.criteria.whole_run_pass,
            "{speed} mph: {:?}",
            r.criteria
        );
        for w in [ts.r_r_lbf[0], ts.r_l_lbf[0]] {
            assert!(
                (w - stat).abs() / stat < 0.02,
                "{speed} mph: first wheel load {w}"
            );
        }
    }
    // The level start of before is still there, and is as bad as it was.
    let r = simulate(json!({"kind": "simulate", "model": "scm", "speed_mph": 20,
        "initial": "level_equilibrium", "criteria": {"settle_s": 0}}));
    assert!(r.whole_run.wheel_lift && !r.criteria.pass);
}

#[test]
fn the_track_equilibrium_is_the_level_state_shifted_rigidly() {
    // At t = 0 the rails are Z_R = 0, Z_L = 0.75 in: the car's equilibrium is the level one
    // rolled with the rails (ΔZ = +0.375 in, Δθ = −0.375/28.25 rad = −0.76°, every body
    // shifted laterally by its height times Δθ: ΔY_c = 1.33 in), moving with them.
    let input = TrackSpec::default().at_speed(15.0);
    let m = Scm::with_law(VehicleParams::default(), input, FrictionLaw::Coulomb);
    let (lvl, trk) = (m.level_state(), m.initial_state());
    let dth = -0.375 / 28.25;
    assert!(
        (trk[0] - lvl[0] - 0.375).abs() < 1e-9,
        "ΔZ_c {}",
        trk[0] - lvl[0]
    );
    for i in [2, 5, 8] {
        assert!(
            (trk[i] - lvl[i] - dth).abs() < 1e-9,
            "Δθ[{i}] {}",
            trk[i] - lvl[i]
        );
    }
    assert!(
        (trk[1] - lvl[1] - 1.3274).abs() < 1e-3,
        "ΔY_c {}",
        trk[1] - lvl[1]
    );
    // Every element at its static deflection: the generalized forces vanish on the rails
    // at t = 0, and the velocities leave every element at rest relative to its ends.
    let e0 = m.elements(0.0, &lvl);
    let e1 = m.elements(0.0, &trk);
    assert!((e0.r_r - e1.r_r).abs() < 1e-3 && (e0.l[0] - e1.l[0]).abs() < 1e-3);
    for e in m.elements_list() {
        let rate = e.row.dot(&trk[9..18]);
        let (_, du) = match e.input {
            rockstudy::scm::Channel::None => (0.0, 0.0),
            _ => {
                let r = TrackSpec::default().at_speed(15.0).at(0.0);
                match e.input {
                    rockstudy::scm::Channel::ZR => (r.z_r, r.dz_r),
                    rockstudy::scm::Channel::ZL => (r.z_l, r.dz_l),
                    rockstudy::scm::Channel::YR => (r.y_r, r.dy_r),
                    _ => (r.y_l, r.dy_l),
                }
            }
        };
        assert!(
            (rate - e.input_sign * du).abs() < 1e-6,
            "{}: {rate}",
            e.name
        );
    }
}

#[test]
fn an_excursion_only_in_the_settling_time_passes_and_says_so() {
    // The seed's free-fall start (MCM, unloaded) drops the wheel loads to 9 % of static in
    // the first instants; after the 5-s settling time the car rocks lightly.
    let r = simulate(json!({"kind": "simulate", "model": "mcm", "speed_mph": 10,
        "initial": "unloaded", "time_series": false}));
    let c = &r.criteria;
    assert!(
        c.pass && !c.whole_run_pass && c.excursion_only_in_settling,
        "{c:?}"
    );
    let w = &r.whole_run.extremes.min_wheel_load;
    assert!(w.in_settling && w.time_s < 1.0 && w.value < 0.1, "{w:?}");
    assert!(c.wheel_load_violation_s.is_none());
}

#[test]
fn an_excursion_after_the_settling_time_fails_and_names_its_time() {
    // 15 mph is the SCM's resonance: wheels lift and the roll exceeds 6° peak to peak.
    let r = simulate(json!({"kind": "simulate", "model": "scm", "speed_mph": 15,
        "time_series": false}));
    let c = &r.criteria;
    assert!(!c.pass && !c.excursion_only_in_settling, "{c:?}");
    let t = c.wheel_load_violation_s.expect("a violation time");
    assert!(t >= c.settle_s && t <= 15.0, "{t}");
    let e = &r.measures.extremes.min_wheel_load;
    assert!(
        !e.in_settling && e.time_s >= c.settle_s && e.value < 0.1,
        "{e:?}"
    );
    assert!(["1", "2a", "2b", "3a", "3b", "4a", "4b", "0"].contains(&e.configuration.as_str()));
}

#[test]
fn an_explicit_start_state_is_taken_as_given() {
    // The SCM's level equilibrium given explicitly reproduces the named start.
    let named = simulate(json!({"kind": "simulate", "model": "scm", "speed_mph": 12,
        "duration_s": 3, "initial": "level_equilibrium", "time_series": false}));
    let lvl = Scm::with_law(
        VehicleParams::default(),
        TrackSpec::default().at_speed(12.0),
        FrictionLaw::Coulomb,
    )
    .level_state();
    let explicit = simulate(json!({"kind": "simulate", "model": "scm", "speed_mph": 12,
        "duration_s": 3, "initial": {"x": lvl[..9].to_vec()}, "time_series": false}));
    assert_eq!(
        named.measures.max_abs_rock_angle_rad,
        explicit.measures.max_abs_rock_angle_rad
    );
    // An MCM state in configuration 4a (car on the right side bearing).
    let r = simulate(
        json!({"kind": "simulate", "model": "mcm", "speed_mph": 12, "duration_s": 2,
        "initial": {"x": [-1.0, 0.0, 0.02, -1.2, 0.0, 0.0], "configuration": "4a"},
        "time_series": false}),
    );
    assert!(
        r.whole_run.configuration_time_s.contains_key("4a")
            || r.whole_run.max_abs_rock_angle_rad > 0.0
    );
}

#[test]
fn bad_start_and_gib_options_are_rejected_naming_the_field() {
    for (spec, field) in [
        (
            json!({"kind": "simulate", "speed_mph": 10, "initial": "flying"}),
            "initial",
        ),
        (
            json!({"kind": "simulate", "model": "scm", "speed_mph": 10, "initial": {"x": [0.0, 1.0]}}),
            "initial.x",
        ),
        (
            json!({"kind": "simulate", "model": "scm", "speed_mph": 10,
            "initial": {"x": vec![0.0; 9], "configuration": "2a"}}),
            "initial.configuration",
        ),
        (
            json!({"kind": "simulate", "speed_mph": 10, "initial": {"x": vec![0.0; 6], "configuration": "5c"}}),
            "initial.configuration",
        ),
        (
            json!({"kind": "simulate", "speed_mph": 10, "vehicle": {"scm_gib": "roof"}}),
            "vehicle.scm_gib",
        ),
        (
            json!({"kind": "simulate", "speed_mph": 10, "track": {"alignment": "wavy"}}),
            "track.alignment",
        ),
        (
            json!({"kind": "simulate", "speed_mph": 10, "solver": {"friction": "sticky"}}),
            "solver.friction",
        ),
        (
            json!({"kind": "simulate", "speed_mph": 10, "criteria": {"settle_s": -1}}),
            "criteria.settle_s",
        ),
    ] {
        let e = StudySpec::from_value(spec.clone()).expect_err(&spec.to_string());
        assert_eq!(e.fields()[0].field, field, "{spec}: {e}");
        // The CLI: exit code 2 and the same message.
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_rockstudy"))
            .args(["run", "-"])
            .stdin(std::process::Stdio::piped())
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .and_then(|mut c| {
                use std::io::Write;
                c.stdin
                    .take()
                    .unwrap()
                    .write_all(spec.to_string().as_bytes())?;
                c.wait_with_output()
            })
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{spec}");
        assert!(
            String::from_utf8_lossy(&out.stderr).contains(field),
            "{spec}"
        );
    }
}

#[test]
fn the_seed_scm_gib_between_car_and_bolster_rocks_less_than_the_suspension_gib() {
    // The suspension placement (App. II's) lets the car slide on the centre plate held only
    // by K_pL; the seed SCM's gib at the b2/C2 level stops it. Over 15–22 mph the response
    // is larger with the suspension gib (by 7–40 % here; docs/MODEL.md §5).
    let sweep = |gib: &str| {
        common::run(
            json!({"kind": "sweep", "model": "scm", "speeds_mph": {"from": 15, "to": 22, "step": 1},
            "vehicle": {"scm_gib": gib}}),
        )["points"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| p["max_abs_rock_angle_deg"].as_f64().unwrap())
            .collect::<Vec<f64>>()
    };
    let seed = sweep("car_bolster");
    let susp = sweep("suspension");
    for (a, b) in seed.iter().zip(&susp) {
        assert!(b > a, "{seed:?} vs {susp:?}");
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    assert!(mean(&susp) > 1.1 * mean(&seed), "{seed:?} vs {susp:?}");
}

#[test]
fn the_regularized_reference_still_runs_with_dopri5() {
    let s = simulate_spec(
        json!({"kind": "simulate", "model": "scm", "speed_mph": 20, "duration_s": 3,
        "solver": {"method": "dopri5", "rtol": 1e-9, "atol": 1e-12, "friction": "regularized"}}),
    );
    let r = simulate::run(&s, &never()).unwrap();
    assert!(r.numerics.converged, "{:?}", r.numerics);
}

#[test]
fn the_cli_warns_on_stderr_when_a_result_is_not_shown_to_be_converged() {
    let run = |spec: Value| {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_rockstudy"))
            .args(["run", "-"])
            .stdin(std::process::Stdio::piped())
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .and_then(|mut c| {
                use std::io::Write;
                c.stdin
                    .take()
                    .unwrap()
                    .write_all(spec.to_string().as_bytes())?;
                c.wait_with_output()
            })
            .unwrap();
        assert_eq!(out.status.code(), Some(0));
        String::from_utf8_lossy(&out.stderr).to_string()
    };
    let bad = run(
        json!({"kind": "simulate", "model": "scm", "speed_mph": 10, "duration_s": 6,
        "time_series": false, "solver": {"friction": "regularized"}}),
    );
    assert!(
        bad.contains("warning: not shown to be converged: error estimate"),
        "{bad}"
    );
    let off = run(
        json!({"kind": "simulate", "model": "scm", "speed_mph": 10, "duration_s": 6,
        "time_series": false, "solver": {"verify": false}}),
    );
    assert!(
        off.contains("warning: not checked for convergence"),
        "{off}"
    );
    let good = run(
        json!({"kind": "simulate", "model": "scm", "speed_mph": 10, "duration_s": 6,
        "time_series": false}),
    );
    assert!(good.is_empty(), "{good}");
}
