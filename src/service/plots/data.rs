//! Reading a result document: numbers and arrays by key, tolerant of missing members.

use std::error::Error;

use serde_json::Value;

pub(super) fn nums(v: &Value, key: &str) -> Vec<f64> {
    v.get(key)
        .and_then(Value::as_array)
        .map(|a| a.iter().map(|x| x.as_f64().unwrap_or(f64::NAN)).collect())
        .unwrap_or_default()
}

pub(super) fn num(v: &Value, key: &str) -> Option<f64> {
    v.get(key).and_then(Value::as_f64)
}

pub(super) fn arr<'a>(v: &'a Value, key: &str) -> &'a [Value] {
    v.get(key)
        .and_then(Value::as_array)
        .map(|a| a.as_slice())
        .unwrap_or(&[])
}

/// (speed_mph, max |θc| deg) of a list of sweep points.
pub(super) fn sweep_xy(points: &[Value]) -> Vec<(f64, f64)> {
    points
        .iter()
        .filter_map(|p| Some((num(p, "speed_mph")?, num(p, "max_abs_rock_angle_deg")?)))
        .collect()
}

/// (speed_mph, `key`) of a list of points.
pub(super) fn xy_of(points: &[Value], key: &str) -> Vec<(f64, f64)> {
    points
        .iter()
        .filter_map(|p| Some((num(p, "speed_mph")?, num(p, key)?)))
        .collect()
}

/// The criteria a result was judged by (its echoed `inputs.criteria`; the defaults for a
/// result stored before results echoed their inputs).
pub(super) struct Limits {
    pub roll_p2p_deg: f64,
    pub wheel_load_fraction: f64,
}

pub(super) fn criteria(r: &Value) -> Limits {
    let d = crate::spec::CriteriaSpec::default();
    let c = r.pointer("/inputs/criteria");
    Limits {
        roll_p2p_deg: c
            .and_then(|c| num(c, "max_roll_peak_to_peak_deg"))
            .unwrap_or(d.max_roll_peak_to_peak_deg),
        wheel_load_fraction: c
            .and_then(|c| num(c, "min_wheel_load_fraction"))
            .unwrap_or(d.min_wheel_load_fraction),
    }
}

pub(super) fn missing(what: &str) -> Box<dyn Error> {
    format!("the result has no {what}").into()
}

/// omega [rad/s] per mph of a list of points (a linear map), if the points carry it.
pub(super) fn omega_per_mph(points: &[Value]) -> Option<f64> {
    points.iter().find_map(|p| {
        let s = num(p, "speed_mph")?;
        let w = num(p, "omega_rad_s")?;
        (s > 0.0).then_some(w / s)
    })
}
