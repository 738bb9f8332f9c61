//! Criterion benchmarks of the periodic-response analysis (issue 15; BENCHMARKS.md quotes
//! medians). Run: `cargo bench --bench periodic`.

use std::sync::atomic::AtomicBool;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, Criterion};
use rockstudy::model::VehicleModel;
use rockstudy::params::VehicleParams;
use rockstudy::periodic::{self, ModelAt, PeriodicModel, PoincareMap, ScmAt, ShootingOptions};
use rockstudy::study::{self, RunContext};
use rockstudy::track::TrackSpec;
use rockstudy::StudySpec;

fn baseline() -> ScmAt {
    ScmAt {
        vehicle: VehicleParams::default(),
        track: TrackSpec::default(),
    }
}

fn pieces(c: &mut Criterion) {
    let cancel = AtomicBool::new(false);
    let at = baseline();
    let opts = ShootingOptions::default();
    let mut g = c.benchmark_group("periodic_scm_12mph");
    // One period of the flow (the unit every method counts).
    let (model, omega) = at.at(12.0).expect("model");
    let y0 = model.initial_state();
    let d0 = model.discrete();
    let map = PoincareMap::new(model, omega, &opts);
    g.bench_function("one_period_run", |b| {
        b.iter(|| map.apply(&y0, d0, false, &cancel).expect("run"))
    });
    g.sample_size(10);
    g.bench_function("settle_40_and_shoot", |b| {
        b.iter(|| periodic::steady_orbit(&at, 12.0, 40, &opts, &cancel).expect("orbit"))
    });
    g.finish();
}

fn curve(c: &mut Criterion) {
    // The baseline's response curve 8–25 mph (docs/MODEL.md §13): the light branches up
    // from 8 and down from 25 mph, the severe branch past the up fold, every end bisected
    // to 0.05 mph as a fold, and the unstable middle branch by edge tracking.
    let spec = StudySpec::from_json_str(
        r#"{"kind":"periodic_response","speeds_mph":{"from":8,"to":25},
            "track":{"cross_level_in":0.75},
            "continuation":{"method":"stable_branches","step_mph":0.5,
                            "locate_tolerance_mph":0.05}}"#,
    )
    .expect("valid bench spec");
    // The same without the middle branch: the stable branches and both folds, what the
    // issue's < 1 s target is about (and what `worst_stable_amplitude` runs per design).
    let stable_only = StudySpec::from_json_str(
        r#"{"kind":"periodic_response","speeds_mph":{"from":8,"to":25},
            "track":{"cross_level_in":0.75},
            "continuation":{"method":"stable_branches","step_mph":0.5,
                            "locate_tolerance_mph":0.05,"middle_branch":false}}"#,
    )
    .expect("valid bench spec");
    let mut g = c.benchmark_group("periodic_scm_baseline");
    g.sample_size(10);
    g.measurement_time(Duration::from_secs(60));
    for (name, spec) in [
        ("response_curve_8_25mph", &spec),
        ("stable_branches_and_folds_8_25mph", &stable_only),
    ] {
        g.bench_function(name, |b| {
            b.iter(|| {
                let cancel = AtomicBool::new(false);
                let progress = |_: u64, _: u64| {};
                study::run(
                    spec,
                    &RunContext {
                        progress: &progress,
                        cancel: &cancel,
                    },
                )
                .expect("study runs")
            })
        });
    }
    g.finish();
}

criterion_group!(benches, pieces, curve);
criterion_main!(benches);
