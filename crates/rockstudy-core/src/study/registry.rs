//! The registry of study kinds: [`StudySpec`] is one variant per registered [`Study`]
//! and only dispatches to it. Parsing turns raw JSON into a [`ValidSpec`], the only input
//! [`run`](super::run) takes, whose errors carry the JSON path of every offending field.
//!
//! **Adding a kind** is its module (a spec type implementing [`Study`]) and one line of
//! the `studies!` list below.

use std::ops::Deref;

use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::error::{FieldError, SpecError, StudyError, Validator};
use crate::params::{VehicleParams, VehiclePreset};
use crate::simulate::SimulateSpec;
use crate::study::fanout::{Batches, Task, TaskOutput};
use crate::study::fleet::FleetSpec;
use crate::study::kind::{self, Study};
use crate::study::monte_carlo::MonteCarloSpec;
use crate::study::periodic::PeriodicSpec;
use crate::study::sobol::SobolSpec;
use crate::study::stochastic::{StochasticOptimizeSpec, StochasticSpec};
use crate::study::{OptimizeSpec, RunContext, SensitivitySpec, SweepSpec};

/// The object-safe face of [`Study`] the registry dispatches through.
pub(crate) trait AnyStudy: Sync {
    fn kind(&self) -> &'static str;
    fn validate(&self, v: &mut Validator);
    fn total_simulations(&self) -> u64;
    fn size_field(&self) -> &'static str;
    fn vehicle(&self) -> &VehicleParams;
    fn whole_value(&self, ctx: &RunContext) -> Result<Value, StudyError>;
    fn drive_value(&self, b: &Batches) -> Result<Value, StudyError>;
    fn task(&self, task: &Task, ctx: &RunContext) -> Option<Result<TaskOutput, StudyError>>;
    fn has_table(&self) -> bool;
    fn table(&self, result: &Value) -> Result<Option<String>, StudyError>;
    fn reencode(&self, result: &Value) -> Result<Value, StudyError>;
    fn plots(&self) -> Vec<&'static str>;
    fn warnings(&self, result: &Value) -> Result<Vec<String>, StudyError>;
}

impl<S: Study + Sync> AnyStudy for S {
    fn kind(&self) -> &'static str {
        S::KIND
    }
    fn validate(&self, v: &mut Validator) {
        Study::validate(self, v)
    }
    fn total_simulations(&self) -> u64 {
        Study::total_simulations(self)
    }
    fn size_field(&self) -> &'static str {
        Study::size_field(self)
    }
    fn vehicle(&self) -> &VehicleParams {
        Study::vehicle(self)
    }
    fn whole_value(&self, ctx: &RunContext) -> Result<Value, StudyError> {
        kind::encode(&Study::whole(self, ctx)?)
    }
    fn drive_value(&self, b: &Batches) -> Result<Value, StudyError> {
        kind::drive_value(self, b)
    }
    fn task(&self, task: &Task, ctx: &RunContext) -> Option<Result<TaskOutput, StudyError>> {
        Study::task(self, task, ctx)
    }
    fn has_table(&self) -> bool {
        Study::has_table(self)
    }
    fn table(&self, result: &Value) -> Result<Option<String>, StudyError> {
        let out: S::Output = kind::decode(S::KIND, result)?;
        Ok(Study::table(self, &out))
    }
    fn reencode(&self, result: &Value) -> Result<Value, StudyError> {
        let out: S::Output = kind::decode(S::KIND, result)?;
        kind::encode(&out)
    }
    fn plots(&self) -> Vec<&'static str> {
        Study::plots(self)
    }
    fn warnings(&self, result: &Value) -> Result<Vec<String>, StudyError> {
        let out: S::Output = kind::decode(S::KIND, result)?;
        Ok(Study::warnings(self, &out))
    }
}

/// Declares [`StudySpec`] over the registered kinds, in order.
macro_rules! studies {
    ($($variant:ident($spec:ty)),+ $(,)?) => {

        /// A study spec: one of the registered kinds (tagged by `kind` in JSON).
        #[derive(Debug, Clone, PartialEq)]
        pub enum StudySpec {
            $($variant($spec)),+
        }

        /// Kinds a spec may name, in registration order.
        pub const KINDS: &[&str] = &[$(<$spec as Study>::KIND),+];

        impl StudySpec {
            pub(crate) fn as_study(&self) -> &dyn AnyStudy {
                match self {
                    $(StudySpec::$variant(s) => s),+
                }
            }

            /// Decode the fields of kind `kind` (`None`: no such kind).
            fn decode(kind: &str, rest: Value) -> Option<(Option<Self>, Vec<FieldError>)> {
                $(
                    if kind == <$spec as Study>::KIND {
                        let (s, errors) = decode_all::<$spec>(rest);
                        return Some((s.map(StudySpec::$variant), errors));
                    }
                )+
                None
            }

            fn preset_of(kind: &str) -> Option<VehiclePreset> {
                $(
                    if kind == <$spec as Study>::KIND {
                        return Some(<$spec as Study>::PRESET);
                    }
                )+
                None
            }

            fn serialize_inner<Z: serde::Serializer>(&self, z: Z) -> Result<Z::Ok, Z::Error> {
                match self {
                    $(StudySpec::$variant(s) => Tagged { kind: <$spec as Study>::KIND, spec: s }.serialize(z)),+
                }
            }
        }

        /// One schema per kind (`oneOf`, told apart by the `kind` discriminator), each the
        /// kind's spec with its `kind` tag and `vehicle_preset` (taken out before the
        /// fields are decoded).
        impl schemars::JsonSchema for StudySpec {
            fn schema_name() -> std::borrow::Cow<'static, str> {
                "StudySpec".into()
            }

            fn json_schema(g: &mut schemars::SchemaGenerator) -> schemars::Schema {
                let kinds = vec![$((
                    <$spec as Study>::KIND,
                    <$spec as Study>::PRESET,
                    g.subschema_for::<$spec>(),
                )),+];
                spec_one_of(g, kinds)
            }
        }

        /// The schema of each kind's output (its result document without the `kind`,
        /// `inputs` and `warnings` the run adds), in registration order.
        pub fn output_schemas(g: &mut schemars::SchemaGenerator) -> Vec<(&'static str, schemars::Schema)> {
            vec![$((
                <$spec as Study>::KIND,
                g.subschema_for::<<$spec as Study>::Output>(),
            )),+]
        }

        $(
            impl From<$spec> for StudySpec {
                fn from(s: $spec) -> Self {
                    StudySpec::$variant(s)
                }
            }
        )+
    };
}

studies! {
    Simulate(SimulateSpec),
    Sweep(SweepSpec),
    Sensitivity(SensitivitySpec),
    Optimize(OptimizeSpec),
    Stochastic(StochasticSpec),
    StochasticOptimize(StochasticOptimizeSpec),
    MonteCarlo(MonteCarloSpec),
    // Not typed yet: its output does not derive `Deserialize` (see `codec!`).
    PeriodicResponse(PeriodicSpec),
    Fleet(FleetSpec),
    Sobol(SobolSpec),
}

/// The `StudySpec` schema: `oneOf` the kinds' spec schemas with a `kind` discriminator.
/// Each kind's definition gets its `kind` (a constant, required) and `vehicle_preset`.
fn spec_one_of(
    g: &mut schemars::SchemaGenerator,
    kinds: Vec<(&'static str, VehiclePreset, schemars::Schema)>,
) -> schemars::Schema {
    let preset = g.subschema_for::<VehiclePreset>().to_value();
    let mut one_of = Vec::new();
    let mut mapping = serde_json::Map::new();
    for (kind, default, sub) in kinds {
        let Some(r) = sub.get("$ref").and_then(Value::as_str).map(str::to_string) else {
            one_of.push(sub.to_value());
            continue;
        };
        let name = r.rsplit('/').next().unwrap_or_default().to_string();
        if let Some(Value::Object(def)) = g.definitions_mut().get_mut(&name) {
            tag_kind(def, kind, default, &preset);
        }
        one_of.push(serde_json::json!({ "$ref": r }));
        mapping.insert(kind.to_string(), Value::String(r));
    }
    schemars::json_schema!({
        "description": "A study, tagged by `kind`.",
        "oneOf": one_of,
        "discriminator": { "propertyName": "kind", "mapping": mapping },
    })
}

/// Put `kind` (first, required) and `vehicle_preset` (after `vehicle`) into a kind's spec
/// schema.
fn tag_kind(
    def: &mut serde_json::Map<String, Value>,
    kind: &'static str,
    default: VehiclePreset,
    preset: &Value,
) {
    if def.get("properties").and_then(|p| p.get("kind")).is_some() {
        return;
    }
    let mut props = serde_json::Map::new();
    props.insert(
        "kind".into(),
        serde_json::json!({ "type": "string", "const": kind }),
    );
    let mut preset_schema = serde_json::json!({
        "description": format!(
            "Parameter set the `vehicle` fields override (default {}).",
            default.name()
        ),
    });
    if let (Some(obj), Value::Object(p)) = (preset_schema.as_object_mut(), preset) {
        obj.extend(p.clone());
    }
    let old = match def.remove("properties") {
        Some(Value::Object(m)) => m,
        _ => serde_json::Map::new(),
    };
    let has_vehicle = old.contains_key("vehicle");
    for (k, v) in old {
        let after_vehicle = k == "vehicle";
        props.insert(k, v);
        if after_vehicle {
            props.insert("vehicle_preset".into(), preset_schema.clone());
        }
    }
    if !has_vehicle {
        props.insert("vehicle_preset".into(), preset_schema);
    }
    def.insert("properties".into(), Value::Object(props));
    let mut required = vec![Value::from("kind")];
    if let Some(Value::Array(r)) = def.remove("required") {
        required.extend(r);
    }
    def.insert("required".into(), Value::Array(required));
}

/// Upper bound of simulations in one study (each at most
/// [`MAX_DURATION_S`](crate::spec::MAX_DURATION_S)).
pub const MAX_SIMULATIONS: u64 = 2_000_000;

#[derive(Serialize)]
struct Tagged<'a, T: Serialize> {
    kind: &'static str,
    #[serde(flatten)]
    spec: &'a T,
}

impl Serialize for StudySpec {
    fn serialize<Z: serde::Serializer>(&self, z: Z) -> Result<Z::Ok, Z::Error> {
        self.serialize_inner(z)
    }
}

/// A study spec that has been parsed and validated: the only input
/// [`study::run`](super::run) takes. It cannot be built any other way than through
/// [`StudySpec::validated`] (or the parsers that call it), so holding one proves the checks
/// passed.
#[derive(Debug, Clone, PartialEq, Serialize, schemars::JsonSchema)]
#[serde(transparent)]
pub struct ValidSpec(StudySpec);

impl Deref for ValidSpec {
    type Target = StudySpec;
    fn deref(&self) -> &StudySpec {
        &self.0
    }
}

impl ValidSpec {
    pub fn into_inner(self) -> StudySpec {
        self.0
    }
}

impl<'de> Deserialize<'de> for ValidSpec {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let v = Value::deserialize(d)?;
        StudySpec::from_value(v).map_err(serde::de::Error::custom)
    }
}

impl StudySpec {
    /// Parse and validate a JSON document.
    pub fn from_json_str(s: &str) -> Result<ValidSpec, SpecError> {
        let value: Value = serde_json::from_str(s).map_err(|e| {
            SpecError::Malformed(vec![FieldError::new("", format!("invalid JSON: {e}"))])
        })?;
        Self::from_value(value)
    }

    /// Parse and validate an already decoded JSON value. Every error is reported at once:
    /// values of the wrong type and unknown fields (each, not only the first), and the
    /// range checks of every field that decoded.
    pub fn from_value(value: Value) -> Result<ValidSpec, SpecError> {
        let (spec, mut errors) = Self::decode_reporting_all(value);
        match spec {
            // Decoded cleanly: the range checks, once.
            Some(spec) if errors.is_empty() => return spec.validated(),
            Some(spec) => {
                let mut v = Validator::new();
                spec.as_study().validate(&mut v);
                // A field that did not decode took its default; its range check says
                // nothing.
                let more: Vec<FieldError> = v
                    .into_errors()
                    .into_iter()
                    .filter(|e| !errors.iter().any(|t| within(&e.field, &t.field)))
                    .collect();
                errors.extend(more);
            }
            None => {}
        }
        Err(SpecError::Malformed(errors))
    }

    /// Decode without range validation (the first decoding errors, all of them).
    pub fn parse(value: Value) -> Result<Self, SpecError> {
        match Self::decode_reporting_all(value) {
            (Some(s), e) if e.is_empty() => Ok(s),
            (_, e) => Err(SpecError::Malformed(e)),
        }
    }

    /// Check every value; all violations are reported at once.
    pub fn validated(self) -> Result<ValidSpec, SpecError> {
        let mut v = Validator::new();
        self.as_study().validate(&mut v);
        if v.is_empty_so_far() {
            let n = self.total_simulations();
            if n > MAX_SIMULATIONS {
                v.error(
                    "",
                    format!("study needs {n} simulations; at most {MAX_SIMULATIONS} are allowed"),
                );
            }
        }
        v.finish()?;
        Ok(ValidSpec(self))
    }

    /// The `kind` tag dispatched by hand, so that errors inside the variant keep their
    /// JSON path (serde's internally tagged enums buffer the content and lose it).
    fn decode_reporting_all(value: Value) -> (Option<Self>, Vec<FieldError>) {
        let malformed = |field: &str, msg: String| (None, vec![FieldError::new(field, msg)]);
        let Value::Object(mut obj) = value else {
            return malformed(
                "kind",
                format!(
                    "a study spec must be a JSON object with a `kind` (one of {})",
                    KINDS.join(", ")
                ),
            );
        };
        let kind = match obj.remove("kind") {
            Some(Value::String(k)) => k,
            Some(other) => {
                return malformed(
                    "kind",
                    format!("must be a string, one of {}; got {other}", KINDS.join(", ")),
                )
            }
            None => {
                return malformed(
                    "kind",
                    format!("missing field `kind`; one of {}", KINDS.join(", ")),
                )
            }
        };
        let Some(preset) = Self::preset_of(&kind) else {
            return malformed(
                "kind",
                format!(
                    "unknown kind `{kind}`; kind must be one of {}",
                    KINDS.join(", ")
                ),
            );
        };
        if let Err(e) = apply_vehicle_preset(&mut obj, preset) {
            return (None, vec![e]);
        }
        Self::decode(&kind, Value::Object(obj)).unwrap_or_else(|| (None, vec![]))
    }

    /// The `kind` tag.
    pub fn kind(&self) -> &'static str {
        self.as_study().kind()
    }

    /// Check every value; all violations are reported at once.
    pub fn validate(&self) -> Result<(), SpecError> {
        self.clone().validated().map(|_| ())
    }

    /// Number of simulations the study runs (the `total` of its progress).
    pub fn total_simulations(&self) -> u64 {
        self.as_study().total_simulations()
    }

    /// The spec field that sets the study's size.
    pub fn size_field(&self) -> &'static str {
        self.as_study().size_field()
    }

    /// The study's vehicle (its preset merged with the given fields).
    pub fn vehicle(&self) -> &VehicleParams {
        self.as_study().vehicle()
    }

    /// Whether a result of this spec has a CSV table (known before computing).
    pub fn has_table(&self) -> bool {
        self.as_study().has_table()
    }

    /// The CSV table of a result document of this spec (`None`: it has none), built from
    /// the result decoded into the kind's output; an error when the document is not a
    /// result of this kind.
    pub fn table(&self, result: &Value) -> Result<Option<String>, StudyError> {
        self.as_study().table(result)
    }

    /// A result document of this spec decoded into the kind's typed output and encoded
    /// again: the document without `kind`, `inputs` and `warnings` when nothing was lost
    /// on the way (the examples test checks it of every example).
    pub fn reencode(&self, result: &Value) -> Result<Value, StudyError> {
        self.as_study().reencode(result)
    }

    /// The plot names a result of this spec offers.
    pub fn plots(&self) -> Vec<&'static str> {
        self.as_study().plots()
    }

    /// The warnings of a result document of this spec (an error: the document is not
    /// one of this kind's results).
    pub fn warnings(&self, result: &Value) -> Result<Vec<String>, StudyError> {
        self.as_study().warnings(result)
    }
}

/// The vehicle preset a kind starts from when the spec names none: the seed's stochastic
/// chapters 7–8 analyse the App. VIII listing's car, its deterministic chapters 4–6 the
/// Table IV.1 car (docs/MODEL.md §2.1). Unknown kinds get Table IV.1's.
pub fn default_vehicle_preset(kind: &str) -> VehiclePreset {
    StudySpec::preset_of(kind).unwrap_or(VehiclePreset::AppendixIv)
}

/// `field` is `parent` or lies under it.
fn within(field: &str, parent: &str) -> bool {
    field == parent
        || field
            .strip_prefix(parent)
            .is_some_and(|r| r.starts_with('.') || r.starts_with('['))
}

/// Decode `T`, collecting every type error and unknown field: each offending value is
/// taken out (its default applies) and decoding resumes, until it succeeds or an error
/// cannot be taken out (a missing required field, an array element).
fn decode_all<T: serde::de::DeserializeOwned>(mut v: Value) -> (Option<T>, Vec<FieldError>) {
    let mut errors: Vec<FieldError> = Vec::new();
    // Each round removes one value, so the number of rounds is bounded by the document.
    for _ in 0..256 {
        match serde_path_to_error::deserialize::<_, T>(v.clone()) {
            Ok(t) => return (Some(t), errors),
            Err(e) => {
                let missing = e.inner().to_string().starts_with("missing field");
                let syntax = e.inner().is_syntax() || e.inner().is_eof();
                let fe = path_error(e);
                let field = fe.field.clone();
                let seen = errors.iter().any(|t| t.field == field);
                if !seen {
                    errors.push(fe);
                }
                if missing || syntax || seen || !remove_at(&mut v, &field) {
                    return (None, errors);
                }
            }
        }
    }
    (None, errors)
}

/// Remove the object member at dotted `path`; false when there is none (or the path
/// ends in an array index).
fn remove_at(v: &mut Value, path: &str) -> bool {
    if path.is_empty() || path.ends_with(']') {
        return false;
    }
    let mut cur = v;
    let mut parts = path.split('.').peekable();
    while let Some(part) = parts.next() {
        // `name[3]` steps into an array element.
        let (name, index) = match part.find('[') {
            Some(i) => (
                &part[..i],
                part[i + 1..].trim_end_matches(']').parse::<usize>().ok(),
            ),
            None => (part, None),
        };
        let Value::Object(obj) = cur else {
            return false;
        };
        if parts.peek().is_none() && index.is_none() {
            return obj.remove(name).is_some();
        }
        let Some(next) = obj.get_mut(name) else {
            return false;
        };
        cur = match index {
            Some(i) => match next.get_mut(i) {
                Some(x) => x,
                None => return false,
            },
            None => next,
        };
    }
    false
}

/// Take `vehicle_preset` out of a spec object and put the preset's parameters under its
/// `vehicle` object (whose fields win). A `vehicle` that is not an object is left for serde
/// to report. The stored spec is the document as submitted, so it keeps `vehicle_preset`;
/// the parsed spec carries the merged parameters in full.
fn apply_vehicle_preset(
    obj: &mut serde_json::Map<String, Value>,
    default: VehiclePreset,
) -> Result<(), FieldError> {
    let malformed = |msg: String| FieldError::new("vehicle_preset", msg);
    let names = VehiclePreset::NAMES.join(", ");
    let preset = match obj.remove("vehicle_preset") {
        None => default,
        Some(Value::String(name)) => VehiclePreset::from_name(&name)
            .ok_or_else(|| malformed(format!("unknown preset `{name}`; one of {names}")))?,
        Some(other) => {
            return Err(malformed(format!(
                "must be a string, one of {names}; got {other}"
            )))
        }
    };
    let Value::Object(mut merged) = serde_json::to_value(preset.params())
        .map_err(|e| malformed(format!("preset `{}`: {e}", preset.name())))?
    else {
        return Err(malformed(format!(
            "preset `{}` is not an object",
            preset.name()
        )));
    };
    match obj.remove("vehicle") {
        Some(Value::Object(given)) => {
            merged.extend(given);
            obj.insert("vehicle".into(), Value::Object(merged));
        }
        Some(other) => {
            obj.insert("vehicle".into(), other);
        }
        None => {
            obj.insert("vehicle".into(), Value::Object(merged));
        }
    }
    Ok(())
}

fn path_error(e: serde_path_to_error::Error<serde_json::Error>) -> FieldError {
    let path = e.path().to_string();
    let path = if path == "." { String::new() } else { path };
    let inner = e.into_inner();
    let mut msg = inner.to_string();
    // serde_json appends " at line L column C"; keep it only for syntax errors.
    if !inner.is_syntax() && !inner.is_eof() {
        if let Some(i) = msg.rfind(" at line ") {
            msg.truncate(i);
        }
    }
    if inner.is_syntax() || inner.is_eof() {
        msg = format!("invalid JSON: {msg}");
    }
    let named = msg
        .strip_prefix("unknown field `")
        .or_else(|| msg.strip_prefix("missing field `"))
        .and_then(|r| r.split('`').next());
    let field = match named {
        Some(name) if path.is_empty() => name.to_string(),
        Some(name) if path == name || path.ends_with(&format!(".{name}")) => path,
        Some(name) => format!("{path}.{name}"),
        None => path,
    };
    FieldError::new(field, msg)
}

#[cfg(test)]
mod tests;
