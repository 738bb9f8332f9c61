//! What the renderers share of a decoded result: (x, y) points of its typed members with
//! the non-finite ones left out, the criteria and vehicle its echoed inputs name, and the
//! serde name of a member that is an enum.

use std::error::Error;

use serde::{Deserialize, Deserializer, Serialize};

use crate::params::VehicleParams;
use crate::study::sweep::SweepPoint;

/// Whether both coordinates of a point can be drawn (a NaN or an infinity, e.g. a `null`
/// read back as NaN, would break the axis ranges and the SVG path).
pub(super) fn finite(p: &(f64, f64)) -> bool {
    p.0.is_finite() && p.1.is_finite()
}

/// The drawable points of `xy`.
pub(super) fn finite_xy(xy: impl IntoIterator<Item = (f64, f64)>) -> Vec<(f64, f64)> {
    xy.into_iter().filter(finite).collect()
}

/// (speed_mph, max |θc| deg) of a list of sweep points.
pub(super) fn sweep_xy(points: &[SweepPoint]) -> Vec<(f64, f64)> {
    xy_of(points, |p| p.max_abs_rock_angle_deg)
}

/// (speed_mph, `y` of the point) of a list of sweep points.
pub(super) fn xy_of(points: &[SweepPoint], y: impl Fn(&SweepPoint) -> f64) -> Vec<(f64, f64)> {
    finite_xy(points.iter().map(|p| (p.speed_mph, y(p))))
}

/// omega [rad/s] per mph of a list of points (a linear map), if the points carry it.
pub(super) fn omega_per_mph(points: &[SweepPoint]) -> Option<f64> {
    points.iter().find_map(|p| {
        let k = p.omega_rad_s / p.speed_mph;
        (p.speed_mph > 0.0 && k.is_finite()).then_some(k)
    })
}

/// The criteria a result was judged by (its echoed `inputs.criteria`; the defaults for a
/// result stored before results echoed their inputs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Limits {
    pub roll_p2p_deg: f64,
    pub wheel_load_fraction: f64,
}

impl Default for Limits {
    fn default() -> Self {
        let d = crate::spec::CriteriaSpec::default();
        Limits {
            roll_p2p_deg: d.max_roll_peak_to_peak_deg,
            wheel_load_fraction: d.min_wheel_load_fraction,
        }
    }
}

/// What the plots read of a result document's echoed `inputs` (the effective spec the run
/// adds beside the kind's output): the criteria and the vehicle. Decoded from the same
/// document as the output, every other member skipped.
#[derive(Debug, Clone, Default)]
pub(super) struct Inputs {
    pub limits: Limits,
    /// The effective vehicle (`None`: not echoed, or not a vehicle this build reads).
    pub vehicle: Option<VehicleParams>,
}

impl Inputs {
    /// The static wheel load [lbf] of the effective vehicle (the default car when the
    /// result does not echo one).
    pub fn static_wheel_load(&self) -> f64 {
        self.vehicle.clone().unwrap_or_default().static_wheel_load()
    }
}

/// The document's `inputs` member, tolerant of its absence.
#[derive(Deserialize)]
pub(super) struct Echo {
    #[serde(default)]
    inputs: Option<EchoInputs>,
}

#[derive(Deserialize)]
struct EchoInputs {
    #[serde(default)]
    criteria: Option<EchoCriteria>,
    #[serde(default, deserialize_with = "lenient_vehicle")]
    vehicle: Option<VehicleParams>,
}

/// The two limits the plots draw (each the default when absent).
#[derive(Deserialize)]
struct EchoCriteria {
    #[serde(default)]
    max_roll_peak_to_peak_deg: Option<f64>,
    #[serde(default)]
    min_wheel_load_fraction: Option<f64>,
}

/// The echoed vehicle, or `None` when it does not decode (a member this build does not
/// know): the plot then uses the default car, as it did before it read typed results.
/// The member is buffered as a `Value` to try it (a vehicle: a few dozen numbers), since
/// a failed typed decode cannot be retried on a streaming deserializer.
fn lenient_vehicle<'de, D: Deserializer<'de>>(d: D) -> Result<Option<VehicleParams>, D::Error> {
    let v = serde_json::Value::deserialize(d)?;
    Ok(serde_json::from_value(v).ok())
}

impl Echo {
    pub fn into_inputs(self) -> Inputs {
        let d = Limits::default();
        let Some(i) = self.inputs else {
            return Inputs::default();
        };
        let c = i.criteria;
        Inputs {
            limits: Limits {
                roll_p2p_deg: c
                    .as_ref()
                    .and_then(|c| c.max_roll_peak_to_peak_deg)
                    .unwrap_or(d.roll_p2p_deg),
                wheel_load_fraction: c
                    .as_ref()
                    .and_then(|c| c.min_wheel_load_fraction)
                    .unwrap_or(d.wheel_load_fraction),
            },
            vehicle: i.vehicle,
        }
    }
}

/// The serde name of an enum member of a result (`"max_abs_rock_angle"`, `"fold"`),
/// as the document spells it and the plots' labels show it. Serializing a unit variant
/// to a `Value` is the one way to read the name serde gives it without repeating the
/// `rename_all` rule here.
pub(super) fn tag<T: Serialize>(t: &T) -> String {
    match serde_json::to_value(t) {
        Ok(serde_json::Value::String(s)) => s,
        _ => String::new(),
    }
}

pub(super) fn missing(what: &str) -> Box<dyn Error> {
    format!("the result has no {what}").into()
}
