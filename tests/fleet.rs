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
