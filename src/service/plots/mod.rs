//! Server-side SVG plots of study results (`GET /v1/studies/{id}/plots/{name}.svg`).
//!
//! Plots are drawn with `plotters`' SVG backend from the stored result document, decoded
//! once into its kind's typed output (`Study::Output`: `SweepResult`, `FleetResult`, …)
//! and the criteria and vehicle its echoed `inputs` name (`render`); a renderer skips the
//! non-finite values it is given. Text is written as SVG `<text>` (no font files are read). Which plots a study has is
//! decided from its spec ([`names_for_spec`]) so listing them costs no result read.
//!
//! One module per study kind draws that kind's plots; `axes` and `data` hold what they
//! share, `catalog` which plots a study has, `handler` the HTTP endpoint.

mod axes;
mod catalog;
pub mod compare;
mod data;
mod fleet;
mod handler;
mod monte_carlo;
mod optimize;
mod periodic;
mod render;
mod sensitivity;
mod simulate;
mod sobol;
mod stochastic;
mod stochastic_optimize;
mod sweep;

pub use catalog::{links_for, names_for_spec, PlotLink, PLOTS};
pub use handler::{plot, titled};
pub use render::{render, render_as, render_text, PlotError};

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::{json, Value};

    /// A converged point's verdicts, and a summary of `n` converged points.
    fn numerics(n: usize) -> Value {
        json!({"converged": true, "points": n, "not_converged": 0,
            "not_converged_speeds_mph": [], "max_error_estimate": null})
    }

    /// A full sweep point (ω = 0.236 rad/s per mph).
    pub(crate) fn sweep_point(speed: f64, deg: f64, p2p: f64) -> Value {
        json!({"speed_mph": speed, "omega_rad_s": 0.236 * speed,
            "max_abs_rock_angle_deg": deg, "max_abs_rock_angle_rad": deg.to_radians(),
            "peak_to_peak_rock_angle_deg": p2p, "max_side_bearing_force_lbf": 1000.0,
            "max_centre_plate_force_lbf": 50000.0, "min_wheel_load_fraction": 0.5,
            "wheel_lift": false, "criteria_pass": p2p <= 6.0,
            "numerics": {"converged": true, "error_estimate": null}})
    }

    /// A transient sweep result document of `(speed, max |θc|)` points.
    pub(crate) fn sweep_doc(points: &[(f64, f64)]) -> Value {
        let pts: Vec<Value> = points
            .iter()
            .map(|&(s, d)| sweep_point(s, d, 2.0 * d))
            .collect();
        let &(s, d) = points
            .iter()
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap_or(&(f64::NAN, 0.0));
        json!({"kind": "sweep", "model": "mcm", "mode": "transient", "points": pts,
            "peak": {"speed_mph": s, "omega_rad_s": 0.236 * s, "max_abs_rock_angle_deg": d,
                "max_abs_rock_angle_rad": d.to_radians()},
            "numerics": numerics(points.len())})
    }

    #[test]
    fn names_follow_the_spec() {
        let s = json!({"kind":"sweep","mode":"steady_state"});
        assert_eq!(names_for_spec(&s), vec!["sweep", "branches", "wheel_load"]);
        let s = json!({"kind":"stochastic","speeds_mph":{"from":5,"to":6,"step":1}});
        assert_eq!(names_for_spec(&s), vec!["rms_vs_speed"]);
        assert!(matches!(
            render("nope", &Value::Null),
            Err(PlotError::Unknown(_))
        ));
        // A plot of another kind is not this study's.
        assert!(matches!(
            render("psd", &sweep_doc(&[(10.0, 1.0)])),
            Err(PlotError::Unknown(_))
        ));
    }

    #[test]
    fn a_sweep_plot_is_an_svg() {
        let r = sweep_doc(&[(10.0, 1.0), (12.0, 2.0)]);
        let svg = render("sweep", &r).unwrap();
        assert!(svg.starts_with("<svg"), "{svg}");
        assert!(svg.contains("<polyline"));
        assert!(svg.contains("rad/s"));
        assert!(svg.contains("peak 2.00° at 12.0 mph"), "{svg}");
        // The same from the stored text, and by the kind the caller names.
        assert_eq!(render_text("sweep", "sweep", r.to_string()).unwrap(), svg);
        assert_eq!(render_as("sweep", "sweep", &r).unwrap(), svg);
    }

    #[test]
    fn a_result_that_does_not_decode_is_a_draw_error_naming_the_member() {
        let mut r = sweep_doc(&[(10.0, 1.0), (12.0, 2.0)]);
        r["points"][1]["max_abs_rock_angle_deg"] = json!("two");
        let Err(PlotError::Draw(name, msg)) = render("sweep", &r) else {
            panic!("decoded");
        };
        assert_eq!(name, "sweep");
        assert!(
            msg.contains("a `sweep` result does not decode")
                && msg.contains("points[1].max_abs_rock_angle_deg"),
            "{msg}"
        );
        let Err(PlotError::Draw(_, msg)) = render_text("sweep", "sweep", "{\"points\": 3}".into())
        else {
            panic!("decoded");
        };
        assert!(msg.contains("a `sweep` result does not decode"), "{msg}");
    }

    #[test]
    fn non_finite_values_are_left_out_not_drawn() {
        // A sweep with no peak (its speed `null`, read back as NaN): no peak marker.
        let mut r = sweep_doc(&[(10.0, 1.0), (12.0, 2.0)]);
        r["peak"]["speed_mph"] = Value::Null;
        let svg = render("sweep", &r).unwrap();
        assert!(!svg.contains("° at "), "{svg}");
        assert!(!svg.contains("NaN"), "{svg}");
        // A typed result holding NaN and infinities: the finite points only.
        let mut typed: crate::study::sweep::SweepResult =
            serde_json::from_value(sweep_doc(&[(10.0, 1.0), (12.0, 2.0), (14.0, 3.0)])).unwrap();
        typed.points[1].max_abs_rock_angle_deg = f64::NAN;
        typed.points[2].peak_to_peak_rock_angle_deg = f64::INFINITY;
        typed.peak.max_abs_rock_angle_deg = f64::NEG_INFINITY;
        let svg = render::paint(
            "sweep",
            Box::new(move |root| sweep::sweep(root, &typed, &data::Inputs::default())),
        )
        .unwrap();
        assert!(svg.contains("<polyline"));
        assert!(!svg.contains("NaN") && !svg.contains("inf"), "{svg}");
    }

    #[test]
    fn the_echoed_criteria_are_drawn() {
        let mut r = sweep_doc(&[(10.0, 1.0), (12.0, 2.0)]);
        r["inputs"] = json!({"kind": "sweep", "criteria": {"max_roll_peak_to_peak_deg": 4.5,
            "min_wheel_load_fraction": 0.2, "settle_s": 1.0}});
        let svg = render("sweep", &r).unwrap();
        assert!(svg.contains("criterion: 4.5 ° peak to peak"), "{svg}");
        let svg = render("wheel_load", &r).unwrap();
        assert!(svg.contains("criterion: 20 % of static"), "{svg}");
    }

    fn fleet_point(s: f64) -> Value {
        let q = json!({"p05": 1.0, "p50": 2.0, "p95": 3.0});
        json!({"speed_mph": s, "p_roll_exceed": 0.0, "p_roll_exceed_ci": [0.0, 0.05],
            "p_wheel_load_exceed": 0.0, "p_wheel_load_exceed_ci": [0.0, 0.05],
            "roll_p2p_quantiles_deg": q, "min_wheel_load_quantiles": q})
    }

    #[test]
    fn a_fleet_plot_shows_its_rare_event_estimate_and_a_sobol_plot_its_morris_check() {
        let mut r = json!({"kind": "fleet", "samples": 2, "sampling": "latin_hypercube",
            "points": [fleet_point(16.0), fleet_point(18.0)],
            "highest_risk": {"speed_mph": 16.0, "p": 0.0, "ci": [0.0, 0.05],
                "criterion": "roll_peak_to_peak"},
            "cars": {}, "floored": {}, "interval": "wilson", "numerics": numerics(4)});
        let plain = render("exceedance", &r).unwrap();
        assert!(!plain.contains("subset simulation"));
        r["rare_event"] = json!({"method": "subset_simulation", "criterion": "roll_peak_to_peak",
            "limit": 6.0, "samples_per_level": 100, "p0": 0.1, "p": 5.4e-4, "cv": 0.5,
            "cv_upper": 0.7, "levels": [], "evaluations": 300, "converged": true,
            "numerics": numerics(300)});
        let svg = render("exceedance", &r).unwrap();
        assert!(
            svg.contains("subset simulation: P(roll exceeded at some speed) = 5.40e-4 (cv 0.50)"),
            "{svg}"
        );
        assert!(render("fleet_quantiles", &r)
            .unwrap()
            .contains("median car"));
        let idx = |p: &str, f: f64, t: f64| {
            json!({"parameter": p, "first_order": f, "first_order_ci": [f - 0.1, f + 0.1],
                "total": t, "total_ci": [t - 0.1, t + 0.1]})
        };
        let mut r = json!({"kind": "sobol", "measure": "max_roll_peak_to_peak",
            "base_samples": 8, "evaluations": 80, "mean": 3.0, "variance": 0.5,
            "indices": [idx("f_t", 0.6, 0.7), idx("k", 0.2, 0.3)], "convergence": [],
            "bootstrap": 100, "numerics": numerics(80)});
        let svg = render("sobol", &r).unwrap();
        assert!(!svg.contains("Morris"));
        assert!(
            svg.contains("Sobol index of max roll peak to peak"),
            "{svg}"
        );
        let effect = |n: &str, m: f64| json!({"name": n, "mu": m, "mu_star": m, "sigma": 0.1});
        r["morris"] = json!({"trajectories": 4, "levels": 4, "seed": 1,
            "effects": [effect("f_t", 2.0), effect("k", 1.0)],
            "ranking_morris": ["f_t", "k"], "ranking_sobol_total": ["f_t", "k"],
            "influential": ["f_t", "k"], "top_agrees": true, "influential_agree": true,
            "rank_correlation": 1.0});
        let svg = render("sobol", &r).unwrap();
        assert!(svg.contains("Morris μ* (scaled)"), "{svg}");
    }

    #[test]
    fn a_response_curve_draws_stable_solid_unstable_dashed_and_its_folds() {
        let p = |s: f64, a: f64, stable: bool| {
            json!({"speed_mph": s, "omega_rad_s": 0.236 * s, "amplitude_deg": a,
                "max_abs_rock_angle_deg": a, "peak_to_peak_rock_angle_deg": 2.0 * a,
                "min_wheel_load_fraction": 0.5, "stable": stable, "max_abs_multiplier": 0.9,
                "multipliers": [[0.9, 0.0]], "constrained_directions": 0,
                "configuration_time_s": {}, "arclength": 0.0, "residual_in": 1e-9,
                "at_kink": false})
        };
        let fold = |s: f64, a: f64| {
            json!({"type": "fold", "speed_mph": s, "amplitude_deg": a,
                "max_abs_rock_angle_deg": a, "bracket_mph": [s - 0.01, s + 0.01],
                "located": true})
        };
        let r = json!({
            "kind": "periodic_response", "model": "scm", "period_multiple": 1,
            "branches": [{"stable": false, "friction_locked": false, "direction": "curve",
                "points": [
                p(12.0, 1.0, true), p(13.0, 1.5, true), p(14.0, 2.0, true),
                p(13.5, 3.0, false), p(13.0, 4.0, false), p(14.0, 5.0, true), p(15.0, 5.5, true)
            ]}],
            "bifurcations": [fold(14.05, 2.2), fold(12.95, 4.2)],
            "worst_stable": {"speed_mph": 15.0, "amplitude_deg": 5.5,
                "max_abs_rock_angle_deg": 5.5},
            "points": 7, "stop": "reached speeds_mph.to", "reached_to": true,
            "flow_runs": 70, "kinks_skipped": 0
        });
        let svg = render("response_curve", &r).unwrap();
        for t in [
            "stable orbits",
            "unstable orbits (dashed)",
            "fold at 14.05 mph",
            "fold at 12.95 mph",
            "worst stable 5.50°",
        ] {
            assert!(svg.contains(t), "{t}");
        }
        assert!(svg.contains("stroke-dasharray") || svg.matches("<polyline").count() > 3);
    }
}
