//! Server-side SVG plots of study results (`GET /v1/studies/{id}/plots/{name}.svg`).
//!
//! Plots are drawn from the stored result document (JSON) with `plotters`' SVG backend;
//! text is written as SVG `<text>` (no font files are read). Which plots a study has is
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
pub use render::{render, PlotError};

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::Value;

    #[test]
    fn names_follow_the_spec() {
        let s = serde_json::json!({"kind":"sweep","mode":"steady_state"});
        assert_eq!(names_for_spec(&s), vec!["sweep", "branches", "wheel_load"]);
        let s = serde_json::json!({"kind":"stochastic","speeds_mph":{"from":5,"to":6,"step":1}});
        assert_eq!(names_for_spec(&s), vec!["rms_vs_speed"]);
        assert!(matches!(
            render("nope", &Value::Null),
            Err(PlotError::Unknown(_))
        ));
    }

    #[test]
    fn a_sweep_plot_is_an_svg() {
        let r = serde_json::json!({"points":[
            {"speed_mph":10.0,"omega_rad_s":2.36,"max_abs_rock_angle_deg":1.0},
            {"speed_mph":12.0,"omega_rad_s":2.83,"max_abs_rock_angle_deg":2.0}],
            "peak":{"speed_mph":12.0,"max_abs_rock_angle_deg":2.0}});
        let svg = render("sweep", &r).unwrap();
        assert!(svg.starts_with("<svg"), "{svg}");
        assert!(svg.contains("<polyline"));
        assert!(svg.contains("rad/s"));
    }

    #[test]
    fn a_fleet_plot_shows_its_rare_event_estimate_and_a_sobol_plot_its_morris_check() {
        let pt = |s: f64| {
            serde_json::json!({"speed_mph": s, "p_roll_exceed": 0.0, "p_roll_exceed_ci": [0.0, 0.05],
                "p_wheel_load_exceed": 0.0, "p_wheel_load_exceed_ci": [0.0, 0.05]})
        };
        let mut r = serde_json::json!({"points": [pt(16.0), pt(18.0)],
            "highest_risk": {"speed_mph": 16.0, "p": 0.0}});
        let plain = render("exceedance", &r).unwrap();
        assert!(!plain.contains("subset simulation"));
        r["rare_event"] =
            serde_json::json!({"criterion": "roll_peak_to_peak", "p": 5.4e-4, "cv": 0.5});
        let svg = render("exceedance", &r).unwrap();
        assert!(
            svg.contains("subset simulation: P(roll exceeded at some speed) = 5.40e-4 (cv 0.50)"),
            "{svg}"
        );
        let idx = |p: &str, f: f64, t: f64| {
            serde_json::json!({"parameter": p, "first_order": f, "first_order_ci": [f - 0.1, f + 0.1],
                "total": t, "total_ci": [t - 0.1, t + 0.1]})
        };
        let mut r = serde_json::json!({"indices": [idx("f_t", 0.6, 0.7), idx("k", 0.2, 0.3)]});
        assert!(!render("sobol", &r).unwrap().contains("Morris"));
        r["morris"] = serde_json::json!({"effects": [
            {"name": "f_t", "mu_star": 2.0}, {"name": "k", "mu_star": 1.0}]});
        let svg = render("sobol", &r).unwrap();
        assert!(svg.contains("Morris μ* (scaled)"), "{svg}");
    }

    #[test]
    fn a_response_curve_draws_stable_solid_unstable_dashed_and_its_folds() {
        let p = |s: f64, a: f64, stable: bool| serde_json::json!({"speed_mph": s, "max_abs_rock_angle_deg": a, "stable": stable});
        let r = serde_json::json!({
            "branches": [{"stable": false, "friction_locked": false, "points": [
                p(12.0, 1.0, true), p(13.0, 1.5, true), p(14.0, 2.0, true),
                p(13.5, 3.0, false), p(13.0, 4.0, false), p(14.0, 5.0, true), p(15.0, 5.5, true)
            ]}],
            "bifurcations": [
                {"type": "fold", "speed_mph": 14.05, "max_abs_rock_angle_deg": 2.2},
                {"type": "fold", "speed_mph": 12.95, "max_abs_rock_angle_deg": 4.2}
            ],
            "worst_stable": {"speed_mph": 15.0, "max_abs_rock_angle_deg": 5.5}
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
