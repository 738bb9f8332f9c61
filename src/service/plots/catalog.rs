//! Which plots a study has (decided from its spec, so listing them costs no result read)
//! and their titles.

use serde::Serialize;
use serde_json::Value;

/// One entry of a study's `plots` list.
#[derive(Debug, Clone, Serialize, PartialEq, schemars::JsonSchema)]
pub struct PlotLink {
    #[schemars(extend("examples" = ["sweep"]))]
    pub name: String,
    pub title: String,
    #[schemars(extend("examples" = ["/v1/studies/3f0c.../plots/sweep.svg"]))]
    pub url: String,
}

/// Every plot name with its title.
pub const PLOTS: &[(&str, &str)] = &[
    (
        "rock_angle",
        "Rock angle θc and cross-level input vs time, with the roll criterion",
    ),
    (
        "wheel_loads",
        "Wheel loads vs time, with the wheel-load criterion",
    ),
    ("sweep", "Roll vs speed, with the roll criterion"),
    ("branches", "Steady-state branches (up / down) with jumps"),
    (
        "wheel_load",
        "Minimum wheel load vs speed, with the wheel-load criterion",
    ),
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
        "exceedance",
        "Fleet: cars exceeding each criterion vs speed, with 95 % intervals",
    ),
    (
        "fleet_quantiles",
        "Fleet: roll peak to peak quantiles vs speed",
    ),
    (
        "sobol",
        "Sobol indices (first order, total) with 95 % bootstrap intervals",
    ),
    (
        "response_curve",
        "Periodic response vs speed: stable solid, unstable dashed, bifurcations",
    ),
    (
        "psd_comparison",
        "Monte Carlo PSD vs statistical linearization",
    ),
];

pub fn title_of(name: &str) -> &'static str {
    PLOTS
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, t)| *t)
        .unwrap_or("")
}

/// The plot names a study of this (stored, valid) spec offers: its kind's
/// [`Study::plots`](crate::study::Study::plots); none for a spec that does not parse.
pub fn names_for_spec(spec: &Value) -> Vec<&'static str> {
    crate::StudySpec::parse(spec.clone())
        .map(|s| s.plots())
        .unwrap_or_default()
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
