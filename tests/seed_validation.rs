//! Validation against the seed's published results (docs/MODEL.md § Validation records the
//! numbers and the known differences). Each assertion states its tolerance.

use std::sync::atomic::AtomicBool;

use rockstudy::params::VehicleParams;
use rockstudy::simulate;
use rockstudy::simulate::SimulateSpec;
use rockstudy::spec::ModelKind;
use rockstudy::study::sweep::{self, SpeedRange, SweepMode, SweepSpec};
use rockstudy::study::RunContext;

fn ctx_run<T>(f: impl FnOnce(&RunContext) -> T) -> T {
    let cancel = AtomicBool::new(false);
    let progress = |_: u64, _: u64| {};
    f(&RunContext {
        progress: &progress,
        cancel: &cancel,
    })
}

fn run(model: ModelKind, speed: f64, duration: f64) -> simulate::SimulateResult {
    let s = SimulateSpec {
        model,
        speed_mph: speed,
        duration_s: duration,
        vehicle: VehicleParams::default(),
        track: Default::default(),
        solver: Default::default(),
        criteria: Default::default(),
        initial: None,
        time_series: true,
    };
    simulate::run(&s, &AtomicBool::new(false)).unwrap()
}

/// A sweep of the baseline car on the baseline track (0.75 in, 15 s per speed).
fn baseline_sweep(model: ModelKind, mode: SweepMode, speeds_mph: SpeedRange) -> SweepSpec {
    SweepSpec {
        model,
        mode,
        speeds_mph,
        duration_s: 15.0,
        vehicle: Default::default(),
        track: Default::default(),
        solver: Default::default(),
        criteria: Default::default(),
        steady: Default::default(),
        initial: None,
    }
}

#[test]
fn mcm_transient_sweep_peaks_between_12_and_20_mph() {
    // Fig. 4.10 / §6.3: resonance between 12 and 20 mph for 0.75 in cross level.
    // Tolerance: our peak is at least 1.5× the 8 mph and 25 mph values (the seed's is ~5×;
    // docs/MODEL.md § Validation explains the weaker MCM response).
    let spec = baseline_sweep(ModelKind::Mcm, SweepMode::Transient, SpeedRange::default());
    let r = ctx_run(|c| sweep::run(&spec, c)).unwrap();
    let at = |v: f64| {
        r.points
            .iter()
            .find(|p| (p.speed_mph - v).abs() < 1e-9)
            .unwrap()
            .max_abs_rock_angle_deg
    };
    assert!(
        (12.0..=20.0).contains(&r.peak.speed_mph),
        "peak at {}",
        r.peak.speed_mph
    );
    assert!(
        r.peak.max_abs_rock_angle_deg >= 1.5 * at(8.0),
        "{} vs {}",
        r.peak.max_abs_rock_angle_deg,
        at(8.0)
    );
    assert!(r.peak.max_abs_rock_angle_deg >= 1.5 * at(25.0));
}

/// The App. II "at resonance" case (OS = 3.9 rad/s, t_f = 13.1 s, the listing's 3-harmonic
/// Fourier rails), whole run (no settling time), with start `initial` and alignment.
fn appendix_ii_case(initial: &str, alignment: &str) -> f64 {
    let track = rockstudy::track::TrackSpec::default();
    let spec = rockstudy::StudySpec::from_value(serde_json::json!({
        "kind": "simulate", "model": "mcm", "speed_mph": track.speed_mph(3.9),
        "duration_s": 13.1, "initial": initial, "time_series": false,
        "criteria": {"settle_s": 0},
        "track": {"shape": "fourier", "harmonics": 3, "alignment": alignment}}))
    .unwrap();
    let rockstudy::StudySpec::Simulate(s) = spec.into_inner() else {
        unreachable!()
    };
    let r = simulate::run(&s, &AtomicBool::new(false)).unwrap();
    assert!(r.numerics.converged, "{:?}", r.numerics);
    r.measures.max_abs_rock_angle_rad
}

#[test]
fn mcm_at_the_listing_frequency_compared_with_appendix_ii() {
    // App. II "at resonance": peak |θ_c| 0.0734 rad in the listing's output
    // (../shared/reference/mcm-rock-angle-appendix-ii.csv). What we get (docs/MODEL.md §8):
    //   free-fall start, the listing's alignment input: 0.033 rad (tolerance ±10 %);
    //   free-fall start without it: 0.017 rad (±25 %), so the alignment doubles it;
    //   start consistent with the track: 0.009–0.011 rad, friction-locked: the seed's
    //   transient maximum is a property of its start.
    // The rest of the gap to 0.073 is the listing's departures we do not copy (35 000-lbf
    // centre-plate threshold, previous-step friction, a force-only configuration search).
    let reference: f64 = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/mcm-rock-angle-appendix-ii.csv"
    ))
    .unwrap()
    .lines()
    .filter(|l| l.starts_with("at_resonance"))
    .filter_map(|l| l.split(',').nth(2)?.parse::<f64>().ok())
    .fold(0.0, |a, b| a.max(b.abs()));
    assert!((reference - 0.0734).abs() < 1e-3);
    let listing = appendix_ii_case("unloaded", "listing_app2");
    assert!(
        (listing - 0.033).abs() < 0.1 * 0.033,
        "with alignment {listing}"
    );
    let plain = appendix_ii_case("unloaded", "none");
    assert!(
        (plain - 0.017).abs() < 0.25 * 0.017,
        "without alignment {plain}"
    );
    assert!(listing > 1.6 * plain);
    let locked = appendix_ii_case("static_equilibrium", "listing_app2");
    assert!(locked < 0.6 * listing, "consistent start {locked}");
    assert!(listing < reference, "ours {listing}, seed {reference}");
}

#[test]
fn the_mcm_steady_state_sweep_shows_both_branches() {
    // From static equilibrium the MCM stays nearly friction-locked on the rails below
    // ~19 mph; coming down from the rocking branch it keeps rocking to ~15.5 mph. Tolerance:
    // hysteresis reported, and on 16–18 mph the down branch at least twice the up branch.
    let speeds = SpeedRange {
        from: 8.0,
        to: 25.0,
        step: 1.0,
    };
    let spec = baseline_sweep(ModelKind::Mcm, SweepMode::SteadyState, speeds);
    let r = ctx_run(|c| sweep::run(&spec, c)).unwrap();
    let b = r.branches.as_ref().unwrap();
    assert!(r.hysteresis_mph.is_some(), "{:?}", r.jumps);
    for v in [16.0, 17.0, 18.0] {
        let at = |pts: &[sweep::SweepPoint]| {
            pts.iter()
                .find(|p| (p.speed_mph - v).abs() < 1e-9)
                .unwrap()
                .max_abs_rock_angle_deg
        };
        assert!(
            at(&b.down) >= 2.0 * at(&b.up),
            "{v} mph: up {}, down {}",
            at(&b.up),
            at(&b.down)
        );
    }
    assert!(r.numerics.converged, "{:?}", r.numerics);
}

#[test]
fn scm_rocks_lightly_at_10_mph_and_severely_at_15_mph() {
    // §5.4: ±1.4° at 10 mph (light rocking, in phase), ±5.5° at 15 mph, light again at 20.
    // Tolerances: 10 mph within a factor 2 of 1.4°; 15 mph between 3° and 11°; 20 mph < 2.5°.
    let light = run(ModelKind::Scm, 10.0, 20.0);
    let a10 = light
        .steady_state
        .as_ref()
        .unwrap()
        .half_peak_to_peak_rad
        .to_degrees();
    assert!((0.7..=2.8).contains(&a10), "10 mph: ±{a10}°");
    let severe = run(ModelKind::Scm, 15.0, 15.0)
        .measures
        .max_abs_rock_angle_deg;
    assert!((3.0..=11.0).contains(&severe), "15 mph: {severe}°");
    let after = run(ModelKind::Scm, 20.0, 20.0);
    let a20 = after
        .steady_state
        .as_ref()
        .unwrap()
        .half_peak_to_peak_rad
        .to_degrees();
    assert!(a20 < 2.5, "20 mph: ±{a20}°");
    // In phase with the cross level at 10 mph: lag below π/4.
    let lag = light.steady_state.unwrap().phase_lag_rad;
    let lag = lag.min(2.0 * std::f64::consts::PI - lag);
    assert!(lag < std::f64::consts::FRAC_PI_4, "lag {lag}");
}

#[test]
fn scm_steady_state_sweep_shows_jumps_and_hysteresis() {
    // Fig. 5.11: jump up near 3.5 rad/s; on the way down the rocking grows (softening) and
    // drops back near 2.6 rad/s. Tolerance: an up-branch jump between 3.0 and 4.0 rad/s, a
    // down-branch jump between 2.2 and 3.0 rad/s, and the branches differ at some speed.
    let speeds = SpeedRange {
        from: 8.0,
        to: 25.0,
        step: 1.0,
    };
    let spec = baseline_sweep(ModelKind::Scm, SweepMode::SteadyState, speeds);
    let r = ctx_run(|c| sweep::run(&spec, c)).unwrap();
    let up = r
        .jumps
        .iter()
        .find(|j| j.branch == "up" && j.to_deg > j.from_deg)
        .expect("an upward jump on the up branch");
    assert!((3.0..=4.0).contains(&up.to_omega_rad_s), "{up:?}");
    let down = r
        .jumps
        .iter()
        .find(|j| j.branch == "down" && j.to_deg < j.from_deg && j.to_omega_rad_s < 3.2)
        .expect("a downward jump on the down branch");
    assert!((2.2..=3.0).contains(&down.to_omega_rad_s), "{down:?}");
    assert!(r.hysteresis_mph.is_some());
}
