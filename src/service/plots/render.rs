//! Drawing a plot by name: the renderer of the study kind that has it, on a fresh SVG canvas.

use plotters::coord::Shift;
use plotters::prelude::*;
use serde_json::Value;

use super::axes::{Res, H, W};
use super::{
    fleet, monte_carlo, optimize, periodic, sensitivity, simulate, sobol, stochastic,
    stochastic_optimize, sweep,
};

/// Why a plot cannot be drawn.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("this study has no plot `{0}`")]
    Unknown(String),
    #[error("cannot draw `{0}`: {1}")]
    Draw(String, String),
}

/// Draw plot `name` of a result document as an SVG string.
pub fn render(name: &str, result: &Value) -> Result<String, PlotError> {
    let f: fn(&DrawingArea<SVGBackend, Shift>, &Value) -> Res = match name {
        "rock_angle" => simulate::rock_angle,
        "wheel_loads" => simulate::wheel_loads,
        "sweep" => sweep::sweep,
        "branches" => sweep::branches,
        "wheel_load" => sweep::wheel_load,
        "families" => sensitivity::families,
        "peak_change" => sensitivity::peak_change,
        "morris" => sensitivity::morris,
        "history" => optimize::history,
        "before_after" => optimize::before_after,
        "psd" => stochastic::psd,
        "rms_vs_speed" => stochastic::rms_vs_speed,
        "psd_before_after" => stochastic_optimize::psd_before_after,
        "psd_comparison" => monte_carlo::psd_comparison,
        "response_curve" => periodic::response_curve,
        "exceedance" => fleet::exceedance,
        "fleet_quantiles" => fleet::fleet_quantiles,
        "sobol" => sobol::sobol,
        _ => return Err(PlotError::Unknown(name.to_string())),
    };
    let mut buf = String::new();
    {
        let root = SVGBackend::with_string(&mut buf, (W, H)).into_drawing_area();
        root.fill(&WHITE)
            .map_err(|e| PlotError::Draw(name.into(), e.to_string()))?;
        f(&root, result).map_err(|e| PlotError::Draw(name.into(), e.to_string()))?;
        root.present()
            .map_err(|e| PlotError::Draw(name.into(), e.to_string()))?;
    }
    Ok(buf)
}
