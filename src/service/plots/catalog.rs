//! Which plots a study has (decided from its spec, so listing them costs no result read)
//! and their titles.

use serde::Serialize;
use serde_json::Value;

/// One entry of a study's `plots` list.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct PlotLink {
    pub name: String,
    pub title: String,
    pub url: String,
}

/// Every plot name with its title.
pub const PLOTS: &[(&str, &str)] = &[
    ("rock_angle", "Rock angle θc and cross-level input vs time"),
    ("sweep", "Peak rock angle vs speed"),
    ("branches", "Steady-state branches (up / down) with jumps"),
    ("families", "Sensitivity families: peak rock angle vs speed"),
    (
        "peak_change",
        "Change of peak rock angle per parameter value",
    ),
    ("morris", "Morris screening: μ* vs σ"),
    ("history", "Optimization history"),
    ("before_after", "Sweep before / after optimization"),
    ("psd", "Response PSD of the rock angle"),
    ("rms_vs_speed", "RMS rock angle vs speed"),
    (
        "psd_before_after",
        "Rock-angle PSD before / after optimization",
    ),
    (
        "psd_comparison",
        "Monte Carlo PSD vs statistical linearization",
    ),
];

pub(super) fn title_of(name: &str) -> &'static str {
    PLOTS
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, t)| *t)
        .unwrap_or("")
}

/// The plot names a study of this spec offers.
pub fn names_for_spec(spec: &Value) -> Vec<&'static str> {
    let kind = spec.get("kind").and_then(Value::as_str).unwrap_or("");
    match kind {
        "simulate" => vec!["rock_angle"],
        "sweep" => {
            if spec.get("mode").and_then(Value::as_str) == Some("steady_state") {
                vec!["sweep", "branches"]
            } else {
                vec!["sweep"]
            }
        }
        "sensitivity" => {
            let mut v = Vec::new();
            let has_params = spec
                .get("parameters")
                .and_then(Value::as_object)
                .is_some_and(|o| !o.is_empty());
            if has_params {
                v.extend(["families", "peak_change"]);
            }
            if spec.get("morris").is_some_and(|m| !m.is_null()) {
                v.push("morris");
            }
            v
        }
        "optimize" => vec!["history", "before_after"],
        "stochastic" => {
            if spec.get("speeds_mph").is_some_and(|s| !s.is_null()) {
                vec!["rms_vs_speed"]
            } else {
                vec!["psd"]
            }
        }
        "stochastic_optimize" => vec!["psd_before_after", "history"],
        "monte_carlo" => vec!["psd_comparison"],
        _ => vec![],
    }
}

/// The `plots` list of a study.
pub fn links_for(id: &str, spec: &Value) -> Vec<PlotLink> {
    names_for_spec(spec)
        .into_iter()
        .map(|n| PlotLink {
            name: n.to_string(),
            title: title_of(n).to_string(),
            url: format!("/v1/studies/{id}/plots/{n}.svg"),
        })
        .collect()
}
