//! Drawing a plot by name: the stored result document is decoded once into its kind's
//! typed output (the core's `Study::Output`) and the echoed inputs the plots read, then
//! the kind's renderer draws it on a fresh SVG canvas.

use plotters::coord::Shift;
use plotters::prelude::*;
use serde::de::DeserializeOwned;
use serde::Deserialize;
use serde_json::Value;

use super::axes::{Res, H, W};
use super::data::{Echo, Inputs};
use super::{
    fleet, monte_carlo, optimize, periodic, sensitivity, simulate, sobol, stochastic,
    stochastic_optimize, sweep,
};
use crate::simulate::{SimulateResult, SimulateSpec};
use crate::study::fleet::{FleetResult, FleetSpec};
use crate::study::monte_carlo::{MonteCarloResult, MonteCarloSpec};
use crate::study::optimize::OptimizeResult;
use crate::study::periodic::{PeriodicResult, PeriodicSpec};
use crate::study::sensitivity::SensitivityResult;
use crate::study::sobol::{SobolResult, SobolSpec};
use crate::study::stochastic::{
    StochasticOptimizeResult, StochasticOptimizeSpec, StochasticResult, StochasticSpec,
};
use crate::study::sweep::SweepResult;
use crate::study::{OptimizeSpec, SensitivitySpec, Study, SweepSpec, KINDS};
use crate::StudyError;

/// Why a plot cannot be drawn.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("this study has no plot `{0}`")]
    Unknown(String),
    /// The result does not decode into its kind's output, or drawing it failed.
    #[error("cannot draw `{0}`: {1}")]
    Draw(String, String),
}

/// A renderer: one plot of a kind's typed output.
type Drawer<T> = fn(&DrawingArea<SVGBackend, Shift>, &T, &Inputs) -> Res;

/// A decoded result with its renderer, ready to draw on a canvas.
pub(super) type Job = Box<dyn FnOnce(&DrawingArea<SVGBackend, Shift>) -> Res>;

/// Decode a document and bind it to its renderer.
type Prepare = fn(&Source, &str) -> Result<Job, String>;

/// A stored result document: its text as stored (decoded straight into the typed output,
/// never into a `Value` tree), or a document already parsed.
pub(super) enum Source<'a> {
    Text(&'a str),
    Value(&'a Value),
}

impl Source<'_> {
    /// The typed output of kind `kind` and the echoed inputs the plots read (the
    /// document's other members are skipped).
    pub(super) fn decode<T: DeserializeOwned>(&self, kind: &str) -> Result<(T, Inputs), String> {
        let inputs_err = |e: serde_json::Error| format!("the inputs of a `{kind}` result: {e}");
        match self {
            Source::Text(t) => {
                let out = serde_json::from_str::<T>(t)
                    .map_err(|e| format!("a `{kind}` result does not decode: {e}"))?;
                let echo: Echo = serde_json::from_str(t).map_err(inputs_err)?;
                Ok((out, echo.into_inputs()))
            }
            Source::Value(v) => {
                let out = crate::study::kind::decode::<T>(kind, v).map_err(|e| match e {
                    StudyError::Internal(m) => m,
                    e => e.to_string(),
                })?;
                let echo = Echo::deserialize(*v).map_err(inputs_err)?;
                Ok((out, echo.into_inputs()))
            }
        }
    }
}

fn job<T: DeserializeOwned + 'static>(
    src: &Source,
    kind: &str,
    f: Drawer<T>,
) -> Result<Job, String> {
    let (out, inputs) = src.decode::<T>(kind)?;
    Ok(Box::new(move |root| f(root, &out, &inputs)))
}

const SIMULATE: &str = <SimulateSpec as Study>::KIND;
pub(super) const SWEEP: &str = <SweepSpec as Study>::KIND;
const SENSITIVITY: &str = <SensitivitySpec as Study>::KIND;
const OPTIMIZE: &str = <OptimizeSpec as Study>::KIND;
const STOCHASTIC: &str = <StochasticSpec as Study>::KIND;
const STOCHASTIC_OPTIMIZE: &str = <StochasticOptimizeSpec as Study>::KIND;
const MONTE_CARLO: &str = <MonteCarloSpec as Study>::KIND;
pub(super) const PERIODIC: &str = <PeriodicSpec as Study>::KIND;
const FLEET: &str = <FleetSpec as Study>::KIND;
const SOBOL: &str = <SobolSpec as Study>::KIND;

/// The renderer of plot `name` of a result of kind `kind` (`None`: the kind has no such
/// plot).
fn drawer(kind: &str, name: &str) -> Option<Prepare> {
    let p: Prepare = match (kind, name) {
        (SIMULATE, "rock_angle") => |s, k| job::<SimulateResult>(s, k, simulate::rock_angle),
        (SIMULATE, "wheel_loads") => |s, k| job::<SimulateResult>(s, k, simulate::wheel_loads),
        (SWEEP, "sweep") => |s, k| job::<SweepResult>(s, k, sweep::sweep),
        (SWEEP, "branches") => |s, k| job::<SweepResult>(s, k, sweep::branches),
        (SWEEP, "wheel_load") => |s, k| job::<SweepResult>(s, k, sweep::wheel_load),
        (SENSITIVITY, "families") => |s, k| job::<SensitivityResult>(s, k, sensitivity::families),
        (SENSITIVITY, "peak_change") => {
            |s, k| job::<SensitivityResult>(s, k, sensitivity::peak_change)
        }
        (SENSITIVITY, "morris") => |s, k| job::<SensitivityResult>(s, k, sensitivity::morris),
        (OPTIMIZE, "history") => |s, k| job::<OptimizeResult>(s, k, optimize::history),
        (OPTIMIZE, "before_after") => |s, k| job::<OptimizeResult>(s, k, optimize::before_after),
        (STOCHASTIC, "psd") => |s, k| job::<StochasticResult>(s, k, stochastic::psd),
        (STOCHASTIC, "rms_vs_speed") => {
            |s, k| job::<StochasticResult>(s, k, stochastic::rms_vs_speed)
        }
        (STOCHASTIC_OPTIMIZE, "history") => {
            |s, k| job::<StochasticOptimizeResult>(s, k, stochastic_optimize::history)
        }
        (STOCHASTIC_OPTIMIZE, "psd_before_after") => {
            |s, k| job::<StochasticOptimizeResult>(s, k, stochastic_optimize::psd_before_after)
        }
        (MONTE_CARLO, "psd_comparison") => {
            |s, k| job::<MonteCarloResult>(s, k, monte_carlo::psd_comparison)
        }
        (PERIODIC, "response_curve") => {
            |s, k| job::<PeriodicResult>(s, k, periodic::response_curve)
        }
        (FLEET, "exceedance") => |s, k| job::<FleetResult>(s, k, fleet::exceedance),
        (FLEET, "fleet_quantiles") => |s, k| job::<FleetResult>(s, k, fleet::fleet_quantiles),
        (SOBOL, "sobol") => |s, k| job::<SobolResult>(s, k, sobol::sobol),
        _ => return None,
    };
    Some(p)
}

/// Draw plot `name` of a result document as an SVG string; its kind is the document's
/// `kind` member (for a document without one, the first kind that has the plot).
pub fn render(name: &str, result: &Value) -> Result<String, PlotError> {
    let kind = match result.get("kind").and_then(Value::as_str) {
        Some(k) => k,
        None => KINDS
            .iter()
            .copied()
            .find(|k| drawer(k, name).is_some())
            .ok_or_else(|| PlotError::Unknown(name.to_string()))?,
    };
    render_as(kind, name, result)
}

/// Draw plot `name` of a result document of kind `kind` as an SVG string.
pub fn render_as(kind: &str, name: &str, result: &Value) -> Result<String, PlotError> {
    let job = prepare(kind, name, &Source::Value(result))?;
    paint(name, job)
}

/// Draw plot `name` of a stored result of kind `kind` (the document's text) as an SVG
/// string: the text is decoded straight into the kind's output and dropped before the
/// plot is drawn.
pub fn render_text(kind: &str, name: &str, result: String) -> Result<String, PlotError> {
    let job = prepare(kind, name, &Source::Text(&result))?;
    drop(result);
    paint(name, job)
}

/// The decoded result of kind `kind` bound to the renderer of its plot `name`.
fn prepare(kind: &str, name: &str, src: &Source) -> Result<Job, PlotError> {
    let prepare = drawer(kind, name).ok_or_else(|| PlotError::Unknown(name.to_string()))?;
    prepare(src, kind).map_err(|e| PlotError::Draw(name.into(), e))
}

/// Draw a job on a fresh canvas.
pub(super) fn paint(name: &str, f: Job) -> Result<String, PlotError> {
    let fail = |e: String| PlotError::Draw(name.into(), e);
    let mut buf = String::new();
    {
        let root = SVGBackend::with_string(&mut buf, (W, H)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| fail(e.to_string()))?;
        f(&root).map_err(|e| fail(e.to_string()))?;
        root.present().map_err(|e| fail(e.to_string()))?;
    }
    Ok(buf)
}
