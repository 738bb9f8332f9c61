//! The `fleet` study (issue 17): exceedance probabilities against a case with a known
//! answer, the seed's friction trend, and clear errors for bad distributions.

mod common;

use rockstudy::uq::dist::std_normal_cdf;
use rockstudy::StudySpec;
use serde_json::{json, Value};

use common::run;

/// A linear case: no Coulomb friction and a small cross level, so the MCM stays in
/// configuration 1 and the roll is proportional to the cross level.
fn linear_car() -> Value {
    json!({"f_t": 0.0, "f_c": 0.0})
}

#[test]
fn exceedance_of_a_linear_response_to_a_gaussian_input_lies_in_its_interval() {
    // p2p = c · cross level exactly (linear system, start on the rails as they are at
    // t = 0, which scales with the input too). With cross level ~ N(μ, σ) and the limit
    // set at c (μ + σ): P(exceed) = 1 − Φ(1) = 0.1587. Tolerance: the 95 % Wilson interval
    // of 400 cars must hold it (it fails by chance 5 % of the seeds; seed fixed).
    let (mu, sigma) = (0.1, 0.02);
    let nominal = run(json!({"kind": "simulate", "model": "mcm", "speed_mph": 15,
                             "vehicle": linear_car(), "track": {"cross_level_in": mu},
                             "time_series": false}));
    let c = nominal["peak_to_peak_rock_angle_deg"].as_f64().unwrap() / mu;
    // Linearity first (else the answer is not known): twice the input, twice the roll.
    let double = run(json!({"kind": "simulate", "model": "mcm", "speed_mph": 15,
                            "vehicle": linear_car(), "track": {"cross_level_in": 2.0 * mu},
                            "time_series": false}));
    let c2 = double["peak_to_peak_rock_angle_deg"].as_f64().unwrap() / (2.0 * mu);
    assert!((c2 / c - 1.0).abs() < 1e-3, "not linear: {c} vs {c2}");
    let limit = c * (mu + sigma);
    let r = run(json!({"kind": "fleet", "model": "mcm",
                       "speeds_mph": {"from": 15, "to": 15, "step": 1},
                       "vehicle": linear_car(), "track": {"cross_level_in": mu},
                       "criteria": {"max_roll_peak_to_peak_deg": limit},
                       "uncertain": {"cross_level_in": {"dist": "normal", "sd": sigma}},
                       "samples": 400, "sampling": "random", "seed": 3}));
    let p = &r["points"][0];
    let want = 1.0 - std_normal_cdf(1.0);
    let ci = p["p_roll_exceed_ci"].as_array().unwrap();
    let (lo, hi) = (ci[0].as_f64().unwrap(), ci[1].as_f64().unwrap());
    assert!(
        lo <= want && want <= hi,
        "P = {want:.4} not in [{lo:.4}, {hi:.4}]: {p}"
    );
    assert!(hi - lo < 0.08, "interval too wide: [{lo}, {hi}]");
    // The median car is the nominal one.
    let p50 = p["roll_p2p_quantiles_deg"]["p50"].as_f64().unwrap();
    assert!(
        (p50 / (c * mu) - 1.0).abs() < 0.03,
        "median {p50} vs nominal {}",
        c * mu
    );
    assert_eq!(r["cars"]["cross_level_in"].as_array().unwrap().len(), 400);
}

#[test]
fn worn_wedges_raise_the_fleets_exceedance_near_resonance() {
    // The seed's trend (§6.3): less friction damping, more rocking. Two fleets that
    // differ only in the mean wedge friction; a 2° p-p limit so both have exceedances.
    let fleet = |lo: f64, hi: f64| {
        run(json!({"kind": "fleet", "model": "mcm",
                   "speeds_mph": {"from": 16, "to": 22, "step": 2},
                   "criteria": {"max_roll_peak_to_peak_deg": 2.0},
                   "uncertain": {"f_t": {"dist": "uniform", "low": lo, "high": hi},
                                 "k": {"dist": "uniform", "low": 40680, "high": 49720}},
                   "samples": 40, "seed": 5}))
    };
    let worn = fleet(4000.0, 7000.0);
    let new = fleet(9000.0, 12000.0);
    let max_p = |r: &Value| {
        r["points"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| p["p_roll_exceed"].as_f64().unwrap())
            .fold(0.0, f64::max)
    };
    assert!(
        max_p(&worn) > max_p(&new),
        "worn {} vs new {}",
        max_p(&worn),
        max_p(&new)
    );
    assert!(worn["highest_risk"]["p"].as_f64().unwrap() > 0.0);
}

#[test]
fn bad_distributions_are_rejected_naming_the_field() {
    let base = |uncertain: Value, extra: Value| {
        let mut s = json!({"kind": "fleet", "uncertain": uncertain});
        for (k, v) in extra.as_object().unwrap() {
            s[k] = v.clone();
        }
        StudySpec::from_value(s).unwrap_err()
    };
    let cases = [
        (
            json!({"f_t": {"dist": "normal", "sd": 0}}),
            json!({}),
            "uncertain.f_t.sd",
        ),
        (
            json!({"f_t": {"dist": "uniform", "low": 5, "high": 5}}),
            json!({}),
            "uncertain.f_t.high",
        ),
        (
            json!({"f_t": {"dist": "uniform", "low": -5, "high": 5}}),
            json!({}),
            "uncertain.f_t.low",
        ),
        (
            json!({"mass": {"dist": "normal", "sd": 1}}),
            json!({}),
            "uncertain.mass",
        ),
        (
            json!({"f_t": {"dist": "gamma", "sd": 1}}),
            json!({}),
            "uncertain.f_t",
        ),
        (
            json!({"f_t": {"dist": "triangular", "low": 1, "high": 2}}),
            json!({}),
            "uncertain.f_t.mode",
        ),
        (
            json!({"f_t": {"dist": "normal", "sd": 1}, "k": {"dist": "normal", "sd": 1},
                   "c_t": {"dist": "normal", "sd": 1}}),
            json!({"correlations": [{"between": ["f_t", "k"], "rho": 0.9},
                                    {"between": ["k", "c_t"], "rho": 0.9},
                                    {"between": ["f_t", "c_t"], "rho": -0.9}]}),
            "correlations",
        ),
        (
            json!({"f_t": {"dist": "normal", "sd": 1}}),
            json!({"samples": 1}),
            "samples",
        ),
    ];
    for (uncertain, extra, field) in cases {
        let e = base(uncertain.clone(), extra);
        assert!(
            e.fields().iter().any(|f| f.field.starts_with(field)),
            "{uncertain}: want {field}, got {e}"
        );
    }
}

#[test]
fn sobol_indices_of_a_car_single_out_the_friction_and_zero_an_inert_input() {
    // The MCM's wheelsets are massless (ch. 4), so i_w cannot change its response: its
    // Saltelli rows equal A's and both indices are exactly 0. The wedge friction drives
    // the rocking near resonance (§6.3): a total index well above 0.
    let r = run(json!({"kind": "sobol", "model": "mcm",
                       "speeds_mph": {"from": 16, "to": 20, "step": 2},
                       "uncertain": {"f_t": {"dist": "uniform", "low": 5000, "high": 11000},
                                     "i_w": {"dist": "uniform", "low": 100, "high": 200}},
                       "base_samples": 32, "seed": 2}));
    let idx = r["indices"].as_array().unwrap();
    let of = |name: &str| idx.iter().find(|i| i["parameter"] == name).unwrap().clone();
    let (f_t, i_w) = (of("f_t"), of("i_w"));
    assert_eq!(i_w["total"].as_f64(), Some(0.0), "{i_w}");
    assert_eq!(i_w["first_order"].as_f64(), Some(0.0), "{i_w}");
    assert!(f_t["total"].as_f64().unwrap() > 0.5, "{f_t}");
    assert_eq!(r["evaluations"].as_u64(), Some(32 * 4));
    assert_eq!(idx[0]["parameter"], "f_t", "sorted by total index");
    assert_eq!(r["convergence"].as_array().unwrap().len(), 3);
}

#[test]
fn subset_simulation_finds_a_1e_4_exceedance_of_a_linear_response_within_its_cv() {
    // The linear car of the test above (roll p-p = c · cross level), cross level ~ N(μ, σ)
    // and the limit at c (μ + β σ) with β = 3.719: P = 1 − Φ(β) = 1.0e-4, about 10^4 cars
    // per exceedance, out of reach of the fleet's own N. Subset simulation with N = 1000
    // per level, p0 = 0.1: four levels, ~3700 cars. Tolerance: |p̂ − p| / p < 3 cv (the
    // reported cv ~0.3; a wrong estimator, or a cv that understates its error, fails it).
    let (mu, sigma, beta) = (0.1, 0.02, 3.719);
    let nominal = run(json!({"kind": "simulate", "model": "mcm", "speed_mph": 15,
                             "vehicle": linear_car(), "track": {"cross_level_in": mu},
                             "time_series": false}));
    let c = nominal["peak_to_peak_rock_angle_deg"].as_f64().unwrap() / mu;
    let limit = c * (mu + beta * sigma);
    let r = run(json!({"kind": "fleet", "model": "mcm",
                       "speeds_mph": {"from": 15, "to": 15, "step": 1},
                       "vehicle": linear_car(), "track": {"cross_level_in": mu},
                       "criteria": {"max_roll_peak_to_peak_deg": limit},
                       "uncertain": {"cross_level_in": {"dist": "normal", "sd": sigma}},
                       "samples": 50, "seed": 3,
                       "rare_event": {"method": "subset_simulation",
                                      "samples_per_level": 1000, "p0": 0.1}}));
    let want = 1.0 - std_normal_cdf(beta);
    let re = &r["rare_event"];
    let (p, cv) = (re["p"].as_f64().unwrap(), re["cv"].as_f64().unwrap());
    assert!(
        (p - want).abs() / want < 3.0 * cv,
        "p̂ = {p:.3e} vs {want:.3e}, cv {cv:.3}: {re}"
    );
    assert!(cv > 0.1 && cv < 0.5, "cv {cv}: {re}");
    assert_eq!(re["converged"], true);
    assert!(re["levels"].as_array().unwrap().len() >= 4);
    assert!(re["evaluations"].as_u64().unwrap() <= 1000 + 5 * 900);
    // The fleet's own 50 cars see none of it.
    assert_eq!(r["points"][0]["p_roll_exceed"].as_f64(), Some(0.0));
}

#[test]
fn sobol_sampling_draws_the_same_fleet_per_seed_and_another_for_another_seed() {
    let fleet = |seed: u64| {
        run(json!({"kind": "fleet", "model": "mcm",
                   "speeds_mph": {"from": 18, "to": 18, "step": 1},
                   "uncertain": {"f_t": {"dist": "uniform", "low": 6000, "high": 10000},
                                 "k": {"dist": "normal", "sd": 2000}},
                   "samples": 16, "sampling": "sobol", "seed": seed}))
    };
    let (a, b, c) = (fleet(4), fleet(4), fleet(5));
    assert_eq!(a["cars"], b["cars"]);
    assert_eq!(a["points"], b["points"]);
    assert_ne!(a["cars"], c["cars"]);
    assert_eq!(a["sampling"], "sobol");
    // 16 = 2^4 Sobol' points: each sixteenth of F_t's range holds one car.
    let mut strata: Vec<usize> = a["cars"]["f_t"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| ((v.as_f64().unwrap() - 6000.0) / 250.0) as usize)
        .collect();
    strata.sort();
    assert_eq!(strata, (0..16).collect::<Vec<_>>());
}

#[test]
fn morris_on_the_same_inputs_agrees_with_the_sobol_total_indices_on_the_top_parameter() {
    // The baseline fleet near resonance, F_t ± 25 % and K ± 10 %, with the inert i_w (the
    // MCM's wheelsets are massless): the wedge friction dominates (§6.3, MODEL.md §14);
    // Morris μ* on the same distributions must rank it first too, and i_w last with
    // μ* = 0 exactly.
    let r = run(json!({"kind": "sobol", "model": "mcm",
                       "speeds_mph": {"from": 16, "to": 22, "step": 2},
                       "uncertain": {"f_t": {"dist": "uniform", "low": 6000, "high": 10000},
                                     "i_w": {"dist": "uniform", "low": 100, "high": 200},
                                     "k": {"dist": "uniform", "low": 40680, "high": 49720}},
                       "base_samples": 64, "sampling": "sobol", "seed": 1,
                       "morris": {"trajectories": 10, "levels": 4, "seed": 2}}));
    let m = &r["morris"];
    assert_eq!(r["indices"][0]["parameter"], "f_t", "{}", r["indices"]);
    assert_eq!(m["ranking_morris"][0], "f_t", "{m}");
    assert_eq!(m["top_agrees"], true);
    assert_eq!(m["ranking_morris"][2], "i_w", "{m}");
    assert_eq!(m["effects"][2]["mu_star"].as_f64(), Some(0.0), "{m}");
    assert_eq!(m["effects"].as_array().unwrap().len(), 3);
    assert_eq!(r["evaluations"].as_u64(), Some(64 * 5));
    let rho = m["rank_correlation"].as_f64().unwrap();
    assert!((-1.0..=1.0).contains(&rho));
}

#[test]
fn designing_for_the_fleet_lowers_its_exceedance_below_the_baselines() {
    // Worn-ish wedges (nominal F_t 7000 lbf, sd 1000) exceed a 2° p-p limit near
    // resonance for part of the fleet (all of it at F_t ~ U(4000, 7000), none at
    // U(9000, 12000): the test above); the search over F_t must find a design whose fleet
    // exceeds less. Checked
    // on a fresh fleet (other seed, other design of the cube), not the search's own cars,
    // and the reported objective must be the fleet study's with the search's cars.
    let speeds = json!({"from": 16, "to": 22, "step": 2});
    let criteria = json!({"max_roll_peak_to_peak_deg": 2.0});
    let uncertain = json!({"f_t": {"dist": "normal", "sd": 1000},
                           "k": {"dist": "uniform", "low": 40680, "high": 49720}});
    let r = run(
        json!({"kind": "optimize", "model": "mcm", "speeds_mph": speeds,
                       "criteria": criteria, "vehicle": {"f_t": 7000},
                       "design": {"f_t": [4000, 12000]},
                       "objective": "fleet_exceedance", "uncertain": uncertain,
                       "fleet": {"samples": 16, "sampling": "sobol", "seed": 1},
                       "max_evaluations": 12}),
    );
    let best_f_t = r["best"]["params"]["f_t"].as_f64().unwrap();
    let (best, base) = (
        r["best"]["objective"].as_f64().unwrap(),
        r["baseline_objective"].as_f64().unwrap(),
    );
    assert!(base > 0.2, "the worn baseline exceeds: {base}");
    assert!(best < base, "best {best} vs baseline {base}");
    let worst = |r: &Value| {
        r["points"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| p["p_roll_exceed"].as_f64().unwrap())
            .fold(0.0, f64::max)
    };
    let fleet = |f_t: f64, samples: u64, sampling: &str, seed: u64| {
        run(
            json!({"kind": "fleet", "model": "mcm", "speeds_mph": speeds,
                   "criteria": criteria, "vehicle": {"f_t": f_t}, "uncertain": uncertain,
                   "samples": samples, "sampling": sampling, "seed": seed}),
        )
    };
    // Common random numbers: the fleet study with the search's cars gives its objective.
    assert_eq!(worst(&fleet(best_f_t, 16, "sobol", 1)), best);
    let (fresh_best, fresh_base) = (
        worst(&fleet(best_f_t, 32, "latin_hypercube", 7)),
        worst(&fleet(7000.0, 32, "latin_hypercube", 7)),
    );
    assert!(
        fresh_best < fresh_base,
        "optimum F_t {best_f_t}: {fresh_best} vs baseline {fresh_base}"
    );
    let f = &r["fleet"];
    assert_eq!(f["best"].as_array().unwrap().len(), 4);
    assert_eq!(r["objective_measure"], "fleet_exceedance");
}

#[test]
fn bad_rare_event_and_fleet_objective_options_are_rejected_naming_the_field() {
    let err = |s: Value| StudySpec::from_value(s).unwrap_err();
    let fleet = json!({"kind": "fleet", "uncertain": {"f_t": {"dist": "normal", "sd": 500}},
                       "rare_event": {"samples_per_level": 105, "p0": 0.1}});
    assert!(err(fleet)
        .fields()
        .iter()
        .any(|f| f.field == "rare_event.p0"));
    let no_spread = json!({"kind": "optimize", "design": {"f_t": [6000, 12000]},
                           "objective": "fleet_exceedance"});
    assert!(err(no_spread)
        .fields()
        .iter()
        .any(|f| f.field == "uncertain"));
    // The spread must stay physical wherever the design moves the nominal value.
    let leaves = json!({"kind": "optimize", "design": {"f_t": [1000, 12000]},
                        "objective": "fleet_exceedance",
                        "uncertain": {"f_t": {"dist": "uniform", "low": 6000, "high": 10000}}});
    assert!(err(leaves)
        .fields()
        .iter()
        .any(|f| f.field == "uncertain.f_t.low"));
    let stray = json!({"kind": "optimize", "design": {"f_t": [6000, 12000]},
                       "uncertain": {"f_t": {"dist": "normal", "sd": 500}}});
    assert!(err(stray).fields().iter().any(|f| f.field == "uncertain"));
}
