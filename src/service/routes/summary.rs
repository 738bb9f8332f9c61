//! What a reviewer compares and reports of a study: its effective inputs, key numbers,
//! criteria and numerics verdicts (read from the stored result without its time
//! series), and the spec leaves in which studies differ.

use std::fmt;

use serde::de::{self, DeserializeSeed, IgnoredAny, MapAccess, Visitor};
use serde::Serialize;
use serde_json::{Map, Value};

use crate::service::lookup::succeeded_result;
use crate::service::problem::ApiError;
use crate::service::store::{Status, StudyRow};
use crate::service::AppState;
use crate::StudySpec;

/// One key number.
#[derive(Debug, Clone, Serialize, schemars::JsonSchema)]
pub struct KeyNumber {
    /// With its unit, e.g. `peak max |θc| [deg]`.
    pub label: String,
    #[schemars(schema_with = "crate::service::openapi::schema::any")]
    pub value: Value,
}

/// A verdict: `pass`/`converged` is `null` when the result does not say.
#[derive(Debug, Clone, Serialize, schemars::JsonSchema)]
pub struct Verdict {
    /// Pass / converged; null when the result does not say.
    pub ok: Option<bool>,
    pub detail: String,
}

/// A study as compared and reported.
#[derive(Debug, Clone, Serialize, schemars::JsonSchema)]
#[schemars(rename = "StudySummary")]
pub struct Summary {
    #[schemars(schema_with = "crate::service::openapi::schema::uuid")]
    pub id: String,
    pub name: Option<String>,
    pub tags: Vec<String>,
    pub notes: Option<String>,
    #[schemars(schema_with = "crate::service::openapi::schema::kind")]
    pub kind: String,
    pub status: Status,
    #[schemars(schema_with = "crate::service::openapi::schema::date_time")]
    pub created_at: String,
    /// The effective spec: the stored one with every default spelled out (vehicle,
    /// track, solver, criteria, …).
    #[schemars(schema_with = "crate::service::openapi::schema::effective_spec")]
    pub inputs: Value,
    pub key_numbers: Vec<KeyNumber>,
    pub criteria: Verdict,
    pub numerics: Verdict,
}

impl Summary {
    /// `name` or `kind short-id`.
    pub fn label(&self) -> String {
        let short: String = self.id.chars().take(8).collect();
        match &self.name {
            Some(n) => format!("{n} ({short})"),
            None => format!("{} {short}", self.kind),
        }
    }
}

/// The effective spec of a stored spec text. A stored spec this version no longer
/// reads (an old study after a change of the spec format) is shown as stored, with a
/// warning in the log, rather than failing the comparison or report.
pub fn effective_spec(stored: &str) -> Result<Value, ApiError> {
    let v: Value = serde_json::from_str(stored)
        .map_err(|e| ApiError::Internal(format!("stored spec: {e}")))?;
    match StudySpec::from_value(v.clone()) {
        Ok(spec) => serde_json::to_value(spec)
            .map_err(|e| ApiError::Internal(format!("effective spec: {e}"))),
        Err(e) => {
            tracing::warn!(error = %e, "a stored spec no longer parses; shown as stored");
            Ok(v)
        }
    }
}

/// The summary of a study (its result is read under a heavy-read permit, without the
/// time series; a study that has not succeeded has no key numbers).
pub async fn summarize(state: &AppState, row: &StudyRow) -> Result<Summary, ApiError> {
    let status = row.status;
    let inputs = effective_spec(&row.spec)?;
    let result = if status == Status::Succeeded {
        let _permit = state.reads.permit().await?;
        let body = succeeded_result(state, row).await?;
        let v = tokio::task::spawn_blocking(move || without_time_series(&body))
            .await
            .map_err(|e| ApiError::Internal(format!("summary task: {e}")))?
            .map_err(|e| ApiError::Internal(format!("stored result: {e}")))?;
        Some(v)
    } else {
        None
    };
    let meta = row.meta();
    let none = |what: &str| Verdict {
        ok: None,
        detail: format!("no result ({status}): {what} unknown"),
    };
    let (key_numbers, criteria, numerics) = match &result {
        Some(r) => (
            key_numbers(&row.kind, r),
            criteria(&row.kind, r),
            numerics(r),
        ),
        None => (Vec::new(), none("criteria"), none("numerics")),
    };
    Ok(Summary {
        id: row.id.clone(),
        name: meta.name,
        tags: meta.tags,
        notes: meta.notes,
        kind: row.kind.clone(),
        status,
        created_at: row.created_at.clone(),
        inputs,
        key_numbers,
        criteria,
        numerics,
    })
}

fn at<'a>(v: &'a Value, path: &str) -> &'a Value {
    path.split('.')
        .fold(v, |v, k| v.get(k).unwrap_or(&Value::Null))
}

fn max_by<'a>(items: &'a [Value], key: &str) -> Option<&'a Value> {
    items.iter().fold(None, |b: Option<&Value>, p| {
        let pv = p
            .get(key)
            .and_then(Value::as_f64)
            .unwrap_or(f64::NEG_INFINITY);
        match b {
            Some(b)
                if b.get(key)
                    .and_then(Value::as_f64)
                    .unwrap_or(f64::NEG_INFINITY)
                    >= pv =>
            {
                Some(b)
            }
            _ => Some(p),
        }
    })
}

/// The key numbers of a result, labelled with their units (degrees, mph, rad/s, …).
pub fn key_numbers(kind: &str, r: &Value) -> Vec<KeyNumber> {
    let mut out = Vec::new();
    let mut add = |label: &str, v: &Value| {
        if !v.is_null() {
            out.push(KeyNumber {
                label: label.into(),
                value: v.clone(),
            });
        }
    };
    let empty = Vec::new();
    match kind {
        "simulate" => {
            add("speed [mph]", at(r, "speed_mph"));
            add("max |θc| [deg]", at(r, "max_abs_rock_angle_deg"));
            add(
                "peak-to-peak θc [deg]",
                at(r, "peak_to_peak_rock_angle_deg"),
            );
            add("min wheel-load fraction", at(r, "min_wheel_load_fraction"));
            add("wheel lift", at(r, "wheel_lift"));
            add(
                "max side-bearing force [lbf]",
                at(r, "max_side_bearing_force_lbf"),
            );
        }
        "sweep" => {
            add("peak max |θc| [deg]", at(r, "peak.max_abs_rock_angle_deg"));
            add("peak at speed [mph]", at(r, "peak.speed_mph"));
            add("ω at peak [rad/s]", at(r, "peak.omega_rad_s"));
            add("mode", at(r, "mode"));
            add("hysteresis [mph]", at(r, "hysteresis_mph"));
            if let Some(j) = r.get("jumps").and_then(Value::as_array) {
                add("jumps", &Value::from(j.len()));
            }
            if let Some(b) = r.get("branches") {
                let down = b.get("down").and_then(Value::as_array).unwrap_or(&empty);
                if let Some(p) = max_by(down, "max_abs_rock_angle_deg") {
                    add("down-branch peak [deg]", at(p, "max_abs_rock_angle_deg"));
                    add("down-branch peak at [mph]", at(p, "speed_mph"));
                }
            }
        }
        "sensitivity" => {
            add(
                "baseline peak [deg]",
                at(r, "baseline.peak.max_abs_rock_angle_deg"),
            );
            add("baseline peak at [mph]", at(r, "baseline.peak.speed_mph"));
        }
        "optimize" | "stochastic_optimize" => {
            add("reduction [%]", at(r, "reduction_pct"));
            add("best objective", at(r, "best.objective"));
            add("baseline objective", at(r, "baseline_objective"));
            add("evaluations", at(r, "evaluations"));
            add("stopped", at(r, "stopped"));
        }
        "stochastic" => {
            if let Some(points) = r.get("points").and_then(Value::as_array) {
                if let Some(p) = max_by(points, "rms_rock_angle_deg") {
                    add("max RMS θc [deg]", at(p, "rms_rock_angle_deg"));
                    add("max RMS at [mph]", at(p, "speed_mph"));
                }
            } else {
                add("speed [mph]", at(r, "speed_mph"));
                add("RMS θc [deg]", at(r, "rms_rock_angle_deg"));
                add("PSD peak ω [rad/s]", at(r, "peak.omega_rad_s"));
                add("P(wheel lift)", at(r, "probability.wheel_lift"));
            }
        }
        "monte_carlo" => {
            add(
                "RMS θc Monte Carlo [rad]",
                at(r, "rms_rock_angle_rad.monte_carlo.value"),
            );
            add(
                "RMS θc linearization [rad]",
                at(r, "rms_rock_angle_rad.linearization"),
            );
            add(
                "ratio MC / linearization",
                at(r, "rms_rock_angle_rad.ratio.value"),
            );
            add("realizations", at(r, "realizations"));
        }
        _ => {
            add(
                "worst stable max |θc| [deg]",
                at(r, "worst_stable.max_abs_rock_angle_deg"),
            );
        }
    }
    out
}

/// The criteria verdict: a run's own, or for a sweep whether every point passes (and
/// at which speeds one does not).
pub fn criteria(kind: &str, r: &Value) -> Verdict {
    if let Some(c) = r.get("criteria").filter(|c| c.is_object()) {
        let ok = c.get("pass").and_then(Value::as_bool);
        let mut parts = Vec::new();
        if let (Some(pp), Some(lim)) = (
            c.get("roll_peak_to_peak_deg").and_then(Value::as_f64),
            c.get("max_roll_peak_to_peak_deg").and_then(Value::as_f64),
        ) {
            parts.push(format!("peak-to-peak roll {pp:.2}° (limit {lim}°)"));
        }
        if let (Some(w), Some(lim)) = (
            c.get("min_wheel_load_fraction").and_then(Value::as_f64),
            c.get("min_wheel_load_fraction_limit")
                .and_then(Value::as_f64),
        ) {
            parts.push(format!(
                "min wheel load {:.1} % (limit {:.0} %)",
                100.0 * w,
                100.0 * lim
            ));
        }
        for (k, what) in [
            ("roll_violation_s", "roll limit exceeded at"),
            ("wheel_load_violation_s", "wheel load below limit at"),
        ] {
            if let Some(t) = c.get(k).and_then(Value::as_f64) {
                parts.push(format!("{what} t = {t:.2} s"));
            }
        }
        return Verdict {
            ok,
            detail: parts.join("; "),
        };
    }
    if kind == "sweep" {
        let points = r.get("points").and_then(Value::as_array);
        if let Some(points) = points {
            let failing: Vec<String> = points
                .iter()
                .filter(|p| p.get("criteria_pass").and_then(Value::as_bool) == Some(false))
                .filter_map(|p| p.get("speed_mph").and_then(Value::as_f64))
                .map(|s| format!("{s}"))
                .collect();
            let known = points.iter().any(|p| p.get("criteria_pass").is_some());
            if known {
                return Verdict {
                    ok: Some(failing.is_empty()),
                    detail: if failing.is_empty() {
                        format!("all {} speeds pass", points.len())
                    } else {
                        format!(
                            "{} of {} speeds fail: {} mph",
                            failing.len(),
                            points.len(),
                            failing.join(", ")
                        )
                    },
                };
            }
        }
    }
    Verdict {
        ok: None,
        detail: "no criteria in this result".into(),
    }
}

/// The numerics verdict of a result (`numerics.converged`).
pub fn numerics(r: &Value) -> Verdict {
    let n = r.get("numerics").unwrap_or(&Value::Null);
    let ok = n.get("converged").and_then(Value::as_bool);
    let pct = |k: &str| {
        n.get(k)
            .and_then(Value::as_f64)
            .map(|x| format!("{:.3} %", 100.0 * x))
    };
    let detail = if let Some(e) = pct("error_estimate") {
        format!("error estimate {e}")
    } else if let (Some(0), Some(all)) = (
        n.get("not_converged").and_then(Value::as_u64),
        n.get("points"),
    ) {
        format!(
            "all {all} points converged; largest error estimate {}",
            pct("max_error_estimate").unwrap_or_else(|| "—".into())
        )
    } else if let (Some(bad), Some(all)) = (n.get("not_converged"), n.get("points")) {
        format!(
            "{bad} of {all} points not converged; largest error estimate {}",
            pct("max_error_estimate").unwrap_or_else(|| "—".into())
        )
    } else if ok.is_none() {
        "no convergence check in this result".into()
    } else {
        String::new()
    };
    Verdict { ok, detail }
}

/// One leaf in which studies differ.
#[derive(Debug, Clone, Serialize, schemars::JsonSchema)]
pub struct Difference {
    #[schemars(extend("examples" = ["vehicle.c_t"]))]
    pub path: String,
    /// One value per study (`null` where a study does not have the leaf).
    pub values: Vec<Value>,
}

/// Arrays longer than this are compared (and shown) whole, not element by element.
const MAX_ARRAY_LEAVES: usize = 16;

fn leaves(v: &Value, path: &str, out: &mut Vec<(String, Value)>) {
    match v {
        Value::Object(m) => {
            for (k, x) in m {
                let p = if path.is_empty() {
                    k.clone()
                } else {
                    format!("{path}.{k}")
                };
                leaves(x, &p, out);
            }
        }
        Value::Array(a) if a.len() <= MAX_ARRAY_LEAVES && !a.is_empty() => {
            for (i, x) in a.iter().enumerate() {
                leaves(x, &format!("{path}[{i}]"), out);
            }
        }
        Value::Array(a) if !a.is_empty() => {
            out.push((
                path.to_string(),
                Value::String(format!("[{} values]", a.len())),
            ));
            // The whole array, so that two long arrays that differ are told apart.
            out.push((format!("{path}#digest"), Value::String(digest(v))));
        }
        other => out.push((path.to_string(), other.clone())),
    }
}

fn digest(v: &Value) -> String {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    v.to_string().hash(&mut h);
    format!("{:016x}", h.finish())
}

/// Every leaf of the effective specs that is not the same in all of them, in the order
/// of the first spec (then the leaves only later ones have).
pub fn differences(specs: &[&Value]) -> Vec<Difference> {
    let flat: Vec<Vec<(String, Value)>> = specs
        .iter()
        .map(|s| {
            let mut out = Vec::new();
            leaves(s, "", &mut out);
            out
        })
        .collect();
    let mut paths: Vec<&str> = Vec::new();
    for f in &flat {
        for (p, _) in f {
            if !paths.contains(&p.as_str()) {
                paths.push(p);
            }
        }
    }
    let mut out = Vec::new();
    for p in paths {
        let values: Vec<Value> = flat
            .iter()
            .map(|f| {
                f.iter()
                    .find(|(q, _)| q == p)
                    .map(|(_, v)| v.clone())
                    .unwrap_or(Value::Null)
            })
            .collect();
        if values.windows(2).any(|w| !same(&w[0], &w[1])) {
            if let Some(base) = p.strip_suffix("#digest") {
                // Shown as the array sizes under the array's own path.
                if out.iter().any(|d: &Difference| d.path == base) {
                    continue;
                }
                let sizes: Vec<Value> = flat
                    .iter()
                    .map(|f| {
                        f.iter()
                            .find(|(q, _)| q == base)
                            .map(|(_, v)| v.clone())
                            .unwrap_or(Value::Null)
                    })
                    .collect();
                out.push(Difference {
                    path: base.to_string(),
                    values: sizes,
                });
                continue;
            }
            out.push(Difference {
                path: p.to_string(),
                values,
            });
        }
    }
    out
}

/// Equal values; numbers by value (`15` and `15.0` are the same).
fn same(a: &Value, b: &Value) -> bool {
    match (a.as_f64(), b.as_f64()) {
        (Some(x), Some(y)) if a.is_number() && b.is_number() => x == y,
        _ => a == b,
    }
}

/// A result document without its `time_series` member (skipped while parsing).
pub fn without_time_series(text: &str) -> Result<Value, serde_json::Error> {
    let mut de = serde_json::Deserializer::from_str(text);
    let v = SkipSeries.deserialize(&mut de)?;
    de.end()?;
    Ok(v)
}

struct SkipSeries;

impl<'de> DeserializeSeed<'de> for SkipSeries {
    type Value = Value;
    fn deserialize<D: de::Deserializer<'de>>(self, d: D) -> Result<Value, D::Error> {
        d.deserialize_map(self)
    }
}

impl<'de> Visitor<'de> for SkipSeries {
    type Value = Value;
    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a result object")
    }
    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Value, A::Error> {
        let mut out = Map::new();
        while let Some(k) = map.next_key::<String>()? {
            if k == "time_series" {
                map.next_value::<IgnoredAny>()?;
            } else {
                out.insert(k, map.next_value()?);
            }
        }
        Ok(Value::Object(out))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn differences_name_every_leaf_that_differs() {
        let a = json!({"kind":"sweep","vehicle":{"k":1.0,"c":2},"speeds":[1,2],"p":vec![0; 20]});
        let b =
            json!({"kind":"sweep","vehicle":{"k":1,"c":3},"speeds":[1,5],"p":vec![1; 20],"x":true});
        let d = differences(&[&a, &b]);
        let paths: Vec<&str> = d.iter().map(|d| d.path.as_str()).collect();
        assert_eq!(paths, vec!["vehicle.c", "speeds[1]", "p", "x"]);
        assert_eq!(d[3].values, vec![Value::Null, json!(true)]);
    }

    #[test]
    fn the_time_series_is_skipped_and_verdicts_read() {
        let r = json!({"criteria":{"pass":false,"roll_peak_to_peak_deg":7.0,
            "max_roll_peak_to_peak_deg":6.0,"roll_violation_s":5.5},
            "numerics":{"converged":true,"error_estimate":0.001},"time_series":{"t_s":[0,1]}});
        let v = without_time_series(&r.to_string()).unwrap();
        assert!(v.get("time_series").is_none());
        let c = criteria("simulate", &v);
        assert_eq!(c.ok, Some(false));
        assert!(c.detail.contains("t = 5.50 s"), "{}", c.detail);
        assert_eq!(numerics(&v).ok, Some(true));
        let s = json!({"points":[{"speed_mph":10.0,"criteria_pass":true},{"speed_mph":11.0,"criteria_pass":false}]});
        assert_eq!(criteria("sweep", &s).ok, Some(false));
        assert!(criteria("sweep", &s).detail.contains("11 mph"));
    }
}
