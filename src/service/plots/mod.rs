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
mod handler;
mod monte_carlo;
mod optimize;
mod render;
mod sensitivity;
mod simulate;
mod stochastic;
mod stochastic_optimize;
mod sweep;

pub use catalog::{links_for, names_for_spec, PlotLink, PLOTS};
pub use handler::plot;
pub use render::{render, PlotError};

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::Value;

    #[test]
    fn names_follow_the_spec() {
        let s = serde_json::json!({"kind":"sweep","mode":"steady_state"});
        assert_eq!(names_for_spec(&s), vec!["sweep", "branches"]);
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
}
