//! Criterion benchmarks of the simulation core and studies (BENCHMARKS.md quotes medians).
//! Run: `cargo bench --bench core`.

use std::sync::atomic::AtomicBool;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use rockstudy::study::{self, RunContext};
use rockstudy::{StudySpec, ValidSpec};
use serde_json::json;

fn spec(v: serde_json::Value) -> ValidSpec {
    StudySpec::from_value(v).expect("valid bench spec")
}

fn run(s: &ValidSpec) {
    let cancel = AtomicBool::new(false);
    let progress = |_: u64, _: u64| {};
    study::run(
        s,
        &RunContext {
            progress: &progress,
            cancel: &cancel,
        },
    )
    .expect("study runs");
}

fn single_runs(c: &mut Criterion) {
    // The defaults (exact stick–slip, RK4, convergence check on) and the run alone.
    let mut g = c.benchmark_group("run_15s");
    for model in ["mcm", "scm"] {
        for speed in [10, 15, 20] {
            for verify in [false, true] {
                let s = spec(
                    json!({"kind": "simulate", "model": model, "speed_mph": speed,
                    "duration_s": 15, "time_series": false, "solver": {"verify": verify}}),
                );
                let name = format!("{model}_{speed}mph{}", if verify { "_checked" } else { "" });
                g.bench_function(name, |b| b.iter(|| run(&s)));
            }
        }
    }
    g.finish();
    // The references the defaults are compared with (docs/MODEL.md §6).
    let mut g = c.benchmark_group("reference_15s_15mph");
    g.sample_size(10);
    for model in ["mcm", "scm"] {
        let s = spec(
            json!({"kind": "simulate", "model": model, "speed_mph": 15, "duration_s": 15,
            "time_series": false, "solver": {"method": "dopri5", "rtol": 1e-9, "atol": 1e-12, "verify": false}}),
        );
        g.bench_function(format!("{model}_dopri5_1e-9"), |b| b.iter(|| run(&s)));
        let s = spec(
            json!({"kind": "simulate", "model": model, "speed_mph": 15, "duration_s": 15,
            "time_series": false, "solver": {"friction": "regularized", "verify": false}}),
        );
        g.bench_function(format!("{model}_regularized_rk4"), |b| b.iter(|| run(&s)));
        let s = spec(
            json!({"kind": "simulate", "model": model, "speed_mph": 15, "duration_s": 15,
            "time_series": false, "solver": {"friction": "regularized", "method": "dopri5", "verify": false}}),
        );
        g.bench_function(format!("{model}_regularized_dopri5_1e-6"), |b| {
            b.iter(|| run(&s))
        });
    }
    g.finish();
}

fn duration_scaling(c: &mut Criterion) {
    let mut g = c.benchmark_group("mcm_duration_scaling");
    for d in [5.0, 15.0, 45.0] {
        let s = spec(
            json!({"kind": "simulate", "model": "mcm", "speed_mph": 15, "duration_s": d, "time_series": false}),
        );
        g.bench_with_input(BenchmarkId::from_parameter(d), &s, |b, s| b.iter(|| run(s)));
    }
    g.finish();
}

fn sweeps(c: &mut Criterion) {
    let mut g = c.benchmark_group("sweep");
    g.sample_size(10).measurement_time(Duration::from_secs(10));
    let transient = spec(
        json!({"kind": "sweep", "model": "mcm", "speeds_mph": {"from": 8, "to": 25, "step": 0.5}}),
    );
    g.bench_function("mcm_transient_35_speeds", |b| b.iter(|| run(&transient)));
    let steady = spec(
        json!({"kind": "sweep", "model": "scm", "mode": "steady_state", "speeds_mph": {"from": 8, "to": 25, "step": 0.5}}),
    );
    g.bench_function("scm_steady_state_35_speeds_up_down", |b| {
        b.iter(|| run(&steady))
    });
    g.finish();
}

fn optimization(c: &mut Criterion) {
    let mut g = c.benchmark_group("optimize");
    g.sample_size(10).measurement_time(Duration::from_secs(30));
    let ps = spec(
        json!({"kind": "optimize", "model": "mcm", "preset": "group1", "method": "pattern_search",
                          "speeds_mph": {"from": 8, "to": 25, "step": 0.5}, "max_evaluations": 10}),
    );
    g.bench_function("group1_ps_10_evaluations", |b| b.iter(|| run(&ps)));
    g.finish();
}

fn lyapunov(c: &mut Criterion) {
    use nalgebra::DMatrix;
    // A stable 27-state system of the stochastic model's size (seeded, deterministic).
    let n = 27;
    let mut state = 12345u64;
    let mut rnd = || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((state >> 11) as f64 / (1u64 << 53) as f64) - 0.5
    };
    let mut a = DMatrix::from_fn(n, n, |_, _| rnd());
    for i in 0..n {
        a[(i, i)] -= 4.0;
    }
    let b = DMatrix::from_fn(n, 3, |_, _| rnd());
    let q = &b * b.transpose();
    c.bench_function("lyapunov_bartels_stewart_27", |bch| {
        bch.iter(|| rockstudy::lyapunov::solve_continuous_lyapunov(&a, &q).expect("stable"))
    });
}

fn stochastic(c: &mut Criterion) {
    let mut g = c.benchmark_group("stochastic");
    g.sample_size(20);
    // One statistical linearization (iterated to convergence) + Lyapunov + 500-point PSD.
    let lin = spec(json!({"kind": "stochastic", "speed_mph": 17, "frequency": {"points": 500}}));
    g.bench_function("linearize_lyapunov_psd500_17mph", |b| b.iter(|| run(&lin)));
    g.finish();
    let mut g = c.benchmark_group("monte_carlo");
    g.sample_size(10).measurement_time(Duration::from_secs(20));
    let mc = spec(
        json!({"kind": "monte_carlo", "speed_mph": 17, "realizations": 10, "duration_s": 60, "seed": 1}),
    );
    g.bench_function("10_realizations_60s", |b| b.iter(|| run(&mc)));
    g.finish();
}

fn uq(c: &mut Criterion) {
    use rockstudy::uq::design::{points, Sampling};
    use rockstudy::uq::rare::{subset_simulation, SubsetOptions};
    // The designs of a 6-input Sobol study at N = 1024 (A and B: 12 dimensions).
    let mut g = c.benchmark_group("uq");
    for (name, s) in [
        ("design_1024x12_latin_hypercube", Sampling::LatinHypercube),
        ("design_1024x12_sobol", Sampling::Sobol),
    ] {
        g.bench_function(name, |b| b.iter(|| points(s, 1024, 12, 1)));
    }
    // Subset simulation's own cost (chains, sorting, γ) on an analytic g: P = 1e-4 in 10
    // dimensions, N = 1000 per level; on a car the runs dominate it.
    let opts = SubsetOptions::default();
    g.bench_function("subset_simulation_1e-4_d10_n1000", |b| {
        b.iter(|| {
            subset_simulation(10, 3.719, &opts, 1, |z: &[Vec<f64>]| {
                Ok::<_, ()>(
                    z.iter()
                        .map(|x| x.iter().sum::<f64>() / 10f64.sqrt())
                        .collect(),
                )
            })
            .expect("analytic g")
        })
    });
    g.finish();
}

fn sweep_scaling(c: &mut Criterion) {
    let mut g = c.benchmark_group("mcm_sweep_speeds");
    g.sample_size(10);
    for n in [9usize, 18, 35] {
        let step = 17.0 / (n as f64 - 1.0);
        let s = spec(
            json!({"kind": "sweep", "model": "mcm", "speeds_mph": {"from": 8, "to": 25, "step": step}}),
        );
        g.bench_with_input(BenchmarkId::from_parameter(n), &s, |b, s| b.iter(|| run(s)));
    }
    g.finish();
}

criterion_group!(
    benches,
    single_runs,
    duration_scaling,
    sweeps,
    sweep_scaling,
    optimization,
    lyapunov,
    stochastic,
    uq
);
criterion_main!(benches);
