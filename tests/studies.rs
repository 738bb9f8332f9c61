//! Deterministic studies: the seed's one-at-a-time trends (§6.3), the Group-1 minimax
//! optimization (§6.4), cancellation and progress.

mod common;

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use rockstudy::study::{self, RunContext};
use rockstudy::StudySpec;
use serde_json::{json, Value};

use common::run;

fn sensitivity(parameters: Value) -> Value {
    run(json!({
        "kind": "sensitivity", "model": "mcm",
        "speeds_mph": {"from": 12, "to": 22, "step": 0.5},
        "parameters": parameters
    }))
}

fn change(result: &Value, name: &str, value: f64) -> f64 {
    result["rows"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["parameter"] == name && (r["value"].as_f64().unwrap() - value).abs() < 1e-9)
        .unwrap()["change_pct"]
        .as_f64()
        .unwrap()
}

#[test]
fn the_seeds_one_at_a_time_trends_hold() {
    // §6.3. Tolerance: signs and ordering only (magnitudes in docs/MODEL.md § Validation).
    let r = sensitivity(json!({
        "f_t": [10000, 12000], "c_t": [400, 800], "cross_level_in": [0.5],
        "k": [35000, 60000]
    }));
    // F_t 8000 → 10000 → 12000 lowers the peak monotonically.
    let (f10, f12) = (change(&r, "f_t", 10000.0), change(&r, "f_t", 12000.0));
    assert!(f10 < 0.0 && f12 < f10, "f_t: {f10} {f12}");
    // Soft and hard shock absorbers lower it, hard more.
    let (soft, hard) = (change(&r, "c_t", 400.0), change(&r, "c_t", 800.0));
    assert!(soft < 0.0 && hard < soft, "c_t: {soft} {hard}");
    // 0.5 in cross level lowers it.
    assert!(change(&r, "cross_level_in", 0.5) < -20.0);
    // Stiffer springs worsen, softer improve.
    assert!(change(&r, "k", 60000.0) > 0.0);
    assert!(change(&r, "k", 35000.0) < 0.0);
}

#[test]
fn morris_screening_ranks_parameters_deterministically() {
    let spec = json!({
        "kind": "sensitivity", "model": "mcm",
        "speeds_mph": {"from": 14, "to": 20, "step": 2}, "duration_s": 8,
        "morris": {"ranges": {"k": [35000, 60000], "f_t": [6000, 12000], "i_t": [3000, 3800]},
                   "trajectories": 4, "levels": 4, "seed": 7}
    });
    let a = run(spec.clone());
    let b = run(spec);
    assert_eq!(a["morris"], b["morris"], "same seed, same screening");
    let effects = a["morris"]["effects"].as_array().unwrap();
    assert_eq!(effects.len(), 3);
    // The bolster inertia barely matters next to the spring and friction.
    assert_eq!(effects[2]["name"], "i_t", "{effects:?}");
}

#[test]
fn a_group_1_pattern_search_cuts_the_worst_rocking_by_40_percent() {
    // Table 6.1: PS on Z1 = [K, K_h, F_t] reduced E by 55–63 %. Tolerance: ≥ 40 %.
    let r = run(json!({
        "kind": "optimize", "model": "mcm", "preset": "group1",
        "speeds_mph": {"from": 12, "to": 22, "step": 1},
        "method": "pattern_search", "max_evaluations": 60
    }));
    let reduction = r["reduction_pct"].as_f64().unwrap();
    assert!(reduction >= 40.0, "reduction {reduction} %");
    let best = r["best"]["objective"].as_f64().unwrap();
    let history = r["history"].as_array().unwrap();
    assert!(history.len() <= 60 && !history.is_empty());
    let last_best = history.last().unwrap()["best_so_far"].as_f64().unwrap();
    assert!((last_best - best).abs() < 1e-12);
    assert_eq!(r["before"].as_array().unwrap().len(), 11);
    assert_eq!(r["after"].as_array().unwrap().len(), 11);
}

#[test]
fn a_cancelled_study_stops_within_a_second_and_says_so() {
    let spec = StudySpec::from_value(json!({
        "kind": "sweep", "model": "scm",
        "speeds_mph": {"from": 8, "to": 25, "step": 0.01}, "duration_s": 60
    }))
    .unwrap();
    let cancel = AtomicBool::new(false);
    let done = AtomicU64::new(0);
    let progress = |d: u64, _t: u64| {
        done.store(d, Ordering::Relaxed);
    };
    std::thread::scope(|s| {
        let h = s.spawn(|| {
            study::run(
                &spec,
                &RunContext {
                    progress: &progress,
                    cancel: &cancel,
                },
            )
        });
        std::thread::sleep(Duration::from_millis(300));
        let t0 = Instant::now();
        cancel.store(true, Ordering::Relaxed);
        let r = h.join().unwrap();
        assert!(
            t0.elapsed() < Duration::from_secs(1),
            "took {:?}",
            t0.elapsed()
        );
        assert!(matches!(r, Err(rockstudy::StudyError::Cancelled)), "{r:?}");
    });
    assert!(done.load(Ordering::Relaxed) < spec.total_simulations());
}

#[test]
fn progress_counts_are_exact() {
    for spec in [
        json!({"kind": "sweep", "model": "mcm", "speeds_mph": {"from": 10, "to": 20, "step": 1}, "duration_s": 2}),
        json!({"kind": "sweep", "model": "scm", "mode": "steady_state", "speeds_mph": {"from": 10, "to": 14, "step": 1},
               "steady": {"min_duration_s": 2, "max_duration_s": 4}}),
        json!({"kind": "sensitivity", "model": "mcm", "speeds_mph": {"from": 10, "to": 14, "step": 1}, "duration_s": 2,
               "parameters": {"k": [40000, 50000], "c_t": [300]}}),
    ] {
        let spec = StudySpec::from_value(spec).unwrap();
        let cancel = AtomicBool::new(false);
        let calls = AtomicU64::new(0);
        let last = std::sync::Mutex::new((0u64, 0u64));
        let progress = |d: u64, t: u64| {
            calls.fetch_add(1, Ordering::Relaxed);
            let mut l = last.lock().unwrap();
            assert!(d <= t);
            *l = (l.0.max(d), t);
        };
        study::run(
            &spec,
            &RunContext {
                progress: &progress,
                cancel: &cancel,
            },
        )
        .unwrap();
        let (d, t) = *last.lock().unwrap();
        assert_eq!(t, spec.total_simulations());
        assert_eq!(d, t);
        // One tick per simulation, plus the start and finish reports.
        assert_eq!(calls.load(Ordering::Relaxed), t + 2);
    }
}

#[test]
fn the_same_spec_gives_the_same_result() {
    let spec = json!({"kind": "sweep", "model": "mcm", "speeds_mph": {"from": 14, "to": 18, "step": 1}, "duration_s": 5});
    assert_eq!(run(spec.clone()), run(spec));
}

/// A remote executor built from the public API only: every task and output crosses JSON.
struct JsonExecutor<'a>(&'a StudySpec);

impl study::Executor for JsonExecutor<'_> {
    fn execute(
        &self,
        tasks: Vec<study::Task>,
        ctx: &RunContext,
    ) -> Result<Vec<study::TaskOutput>, rockstudy::StudyError> {
        let quiet = |_: u64, _: u64| {};
        let worker = RunContext {
            progress: &quiet,
            cancel: ctx.cancel,
        };
        tasks
            .iter()
            .map(|t| {
                let t: study::Task =
                    serde_json::from_str(&serde_json::to_string(t).unwrap()).unwrap();
                let out = study::run_task(self.0, &t, &worker)?;
                Ok(serde_json::from_str(&serde_json::to_string(&out).unwrap()).unwrap())
            })
            .collect()
    }
}

#[test]
fn a_study_run_by_a_json_executor_equals_the_in_process_run_bit_for_bit() {
    let spec = StudySpec::from_value(json!({
        "kind": "sensitivity", "model": "mcm",
        "speeds_mph": {"from": 14, "to": 20, "step": 3}, "duration_s": 2,
        "parameters": {"f_t": [10000.7]},
        "morris": {"ranges": {"k": [35000, 60000], "c_t": [200, 600]}, "trajectories": 2, "seed": 3}
    }))
    .unwrap();
    let cancel = AtomicBool::new(false);
    let progress = |_: u64, _: u64| {};
    let ctx = RunContext {
        progress: &progress,
        cancel: &cancel,
    };
    let local = study::run(&spec, &ctx).unwrap();
    let remote = study::run_with(&spec, &ctx, &JsonExecutor(&spec)).unwrap();
    assert_eq!(
        serde_json::to_string(&local).unwrap(),
        serde_json::to_string(&remote).unwrap()
    );
}

#[test]
fn a_multi_start_history_counts_evaluations_over_the_study_with_a_global_best() {
    // Issue 16 bug 5: each start restarted the count, so the best-so-far line wrapped
    // back; `max_evaluations` caps each start (documented), and stays the cap.
    let r = run(json!({
        "kind": "stochastic_optimize", "speed_mph": 17, "starts": 3,
        "max_evaluations": 5, "design": {"k": [20000, 60000], "c_t": [0, 800]}
    }));
    let h = r["history"].as_array().unwrap();
    assert!(h.len() > 5, "several starts ran: {}", h.len());
    assert!(
        h.len() <= 15,
        "at most max_evaluations per start: {}",
        h.len()
    );
    let mut best = f64::INFINITY;
    for (i, e) in h.iter().enumerate() {
        assert_eq!(e["evaluation"].as_u64(), Some(i as u64 + 1), "{e}");
        let k = e["evaluation_in_start"].as_u64().unwrap();
        assert!((1..=5).contains(&k), "{e}");
        let b = e["best_so_far"].as_f64().unwrap();
        assert!(b <= best, "best so far rose at {i}: {b} > {best}");
        best = b;
    }
    assert_eq!(r["evaluations"].as_u64(), Some(h.len() as u64));
}

#[test]
fn a_result_echoes_its_effective_inputs_which_run_again_to_the_same_result() {
    let spec = json!({"kind": "simulate", "model": "mcm", "speed_mph": 15, "duration_s": 2,
                      "vehicle": {"k": 40000}});
    let r = run(spec);
    let inputs = r["inputs"].clone();
    assert_eq!(inputs["kind"], "simulate");
    assert_eq!(inputs["vehicle"]["k"], 40000.0);
    // Every default filled in: the preset's other parameters, the solver and criteria.
    assert!(inputs["vehicle"]["m_c"].is_number(), "{inputs}");
    assert!(
        inputs["criteria"]["max_roll_peak_to_peak_deg"].is_number(),
        "{inputs}"
    );
    let again = run(inputs.clone());
    assert_eq!(again["max_abs_rock_angle_deg"], r["max_abs_rock_angle_deg"]);
    assert_eq!(again["inputs"], inputs);
}

#[test]
fn a_result_warns_of_an_optimum_on_its_bounds_and_of_a_linearization_out_of_range() {
    // Issue 16: the reviewer must be told (sec. 8.3: k and k_h at lower bounds, c_c at
    // upper; a linearization with P(wheel lift) 0.86 at 17 mph).
    let r = run(
        json!({"kind": "stochastic_optimize", "speed_mph": 17, "max_evaluations": 40,
                       "design": {"k": [20000, 60000], "c_c": [0, 800]}}),
    );
    let w: Vec<&str> = r["warnings"]
        .as_array()
        .map_or(vec![], |a| a.iter().filter_map(Value::as_str).collect());
    let best = &r["best"]["params"];
    let on_bound =
        best["k"] == 20000.0 || best["k"] == 60000.0 || best["c_c"] == 0.0 || best["c_c"] == 800.0;
    assert_eq!(!w.is_empty(), on_bound, "{w:?} {best}");
    let lifted = run(json!({"kind": "stochastic", "speed_mph": 17, "track_psd": {"h": 0.05}}));
    assert!(lifted["probability"]["wheel_lift"].as_f64().unwrap() > 0.05);
    assert!(
        lifted["warnings"][0]
            .as_str()
            .unwrap()
            .contains("outside its range"),
        "{}",
        lifted["warnings"]
    );
    let mild = run(json!({"kind": "stochastic", "speed_mph": 17, "track_psd": {"h": 1.0}}));
    assert!(mild.get("warnings").is_none(), "{}", mild["warnings"]);
}

#[test]
fn a_worst_stable_amplitude_optimization_scores_designs_by_their_response_curves() {
    // Issue 15: the objective is the largest stable periodic response over the range (the
    // severe branch included), one curve task per design; through a JSON executor (as a
    // cluster runs it) the result is bit-for-bit the in-process one.
    let spec = StudySpec::from_value(json!({
        "kind": "optimize", "model": "scm", "speeds_mph": {"from": 12, "to": 16, "step": 1},
        "duration_s": 5, "design": {"k": [30000, 60000]},
        "objective": "worst_stable_amplitude", "max_evaluations": 2
    }))
    .unwrap();
    let cancel = AtomicBool::new(false);
    let last = std::sync::Mutex::new((0u64, 0u64));
    let progress = |d: u64, t: u64| {
        let mut l = last.lock().unwrap();
        assert!(d >= l.0, "progress went back: {d} after {}", l.0);
        *l = (d, t);
    };
    let ctx = RunContext {
        progress: &progress,
        cancel: &cancel,
    };
    let local = study::run(&spec, &ctx).unwrap();
    // A curve counts for 100 simulations: the 3 curves (2 evaluations + the baseline's
    // bound) dominate the 2 × 5 points of the before/after sweeps; the run ends at total.
    let (done, total) = *last.lock().unwrap();
    assert_eq!(total, 3 * 100 + 2 * 5);
    assert_eq!(done, total);
    *last.lock().unwrap() = (0, 0);
    let remote = study::run_with(&spec, &ctx, &JsonExecutor(&spec)).unwrap();
    assert_eq!(
        serde_json::to_string(&local).unwrap(),
        serde_json::to_string(&remote).unwrap()
    );
    // The baseline's objective is the worst stable response of its periodic_response curve.
    let curve = run(json!({
        "kind": "periodic_response", "model": "scm", "speeds_mph": {"from": 12, "to": 16},
        "continuation": {"method": "stable_branches", "step_mph": 1,
                         "locate_tolerance_mph": 0.05, "middle_branch": false}
    }));
    let worst = curve["worst_stable"]["max_abs_rock_angle_deg"]
        .as_f64()
        .unwrap();
    let base = &local["curves"]["baseline"];
    assert_eq!(base["worst_stable"], curve["worst_stable"], "{base}");
    assert_eq!(local["baseline_objective"].as_f64(), Some(worst));
    // The baseline car's severe branch (about 7.2° at 12 mph) is the worst stable response
    // here, well above the light branch's 3.2° at its up fold (docs/MODEL.md §13).
    assert!(worst > 5.0, "worst stable {worst}°");
    let best = local["best"]["objective"].as_f64().unwrap();
    assert!(best <= worst, "best {best} > baseline {worst}");
    assert_eq!(
        local["curves"]["best"]["worst_stable"]["max_abs_rock_angle_deg"].as_f64(),
        Some(best)
    );
    assert_eq!(local["objective_measure"], "worst_stable_amplitude");
}
