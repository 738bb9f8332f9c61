//! The OpenAPI 3.1 document, generated: the schemas of the study specs and results are
//! derived from the core's types (`schemars::JsonSchema`, JSON Schema 2020-12, which
//! OpenAPI 3.1 uses as it is), and so are the service's own bodies (the study, its page,
//! chunks, nodes, problems, comparisons, events; [`components::schemas`]); the operations
//! are described in [`paths`]. Served at `GET /openapi.json`; checked in as
//! `openapi/openapi.json` (a test fails when that file is stale; `ROCKSTUDY_BLESS=1 cargo
//! test --release --lib openapi` rewrites it).
//!
//! Specs are described as they are read (the deserialize contract: fields with a default
//! are optional), results as they are written (the serialize contract: every field that is
//! always written is required). A type used both ways whose two schemas differ is named
//! `{Name}Output` on the result side.

mod components;
mod paths;
pub(crate) mod schema;

use std::collections::BTreeSet;
use std::sync::OnceLock;

use rockstudy_core::params::VehicleParams;
use rockstudy_core::study::{self, StudySpec};
use schemars::generate::{Contract, SchemaSettings};
use serde_json::{json, Map, Value};

/// Where the document is checked in, relative to the workspace root.
pub const CHECKED_IN: &str = "openapi/openapi.json";

/// Prefix of a schema reference.
const SCHEMAS: &str = "#/components/schemas/";

/// The document (generated once); an error names a schema defined twice.
pub fn document() -> Result<&'static Value, &'static str> {
    static DOC: OnceLock<Result<Value, String>> = OnceLock::new();
    DOC.get_or_init(generate).as_ref().map_err(String::as_str)
}

/// The document as the checked-in file holds it: pretty JSON and a final newline.
pub fn document_text() -> String {
    let doc = document().unwrap_or(&Value::Null);
    let mut s = serde_json::to_string_pretty(doc).unwrap_or_default();
    s.push('\n');
    s
}

fn generator(contract: Contract) -> schemars::SchemaGenerator {
    SchemaSettings::draft2020_12()
        .with(|s| {
            s.definitions_path = "/components/schemas".into();
            s.meta_schema = None;
            s.contract = contract;
        })
        .into_generator()
}

/// The bounds `VehicleParams::validate` checks, on its schema's properties (the lists are
/// the validator's, so the two cannot drift).
fn vehicle_bounds(defs: &mut Map<String, Value>) {
    let Some(props) = defs
        .get_mut("VehicleParams")
        .and_then(|s| s.get_mut("properties"))
        .and_then(Value::as_object_mut)
    else {
        return;
    };
    for (names, key) in [
        (VehicleParams::POSITIVE, "exclusiveMinimum"),
        (VehicleParams::NON_NEGATIVE, "minimum"),
    ] {
        for name in names {
            if let Some(p) = props.get_mut(*name).and_then(Value::as_object_mut) {
                p.insert(key.into(), json!(0));
            }
        }
    }
}

/// Build the document from the types and the operations. A service body with the name of
/// a core schema is an error (one would silently replace the other); the checked-in
/// document's test fails on it.
pub fn generate() -> Result<Value, String> {
    // Specs as they are read.
    let mut specs = generator(Contract::Deserialize);
    let _ = specs.subschema_for::<StudySpec>();
    let _ = specs.subschema_for::<VehicleParams>();
    let mut spec_defs = specs.take_definitions(true);
    vehicle_bounds(&mut spec_defs);
    let mapping = spec_defs["StudySpec"]["discriminator"]["mapping"].clone();

    // Results as they are written.
    let mut outs = generator(Contract::Serialize);
    let outputs: Vec<(&str, Value)> = study::output_schemas(&mut outs)
        .into_iter()
        .map(|(kind, s)| (kind, s.to_value()))
        .collect();
    let mut out_defs = outs.take_definitions(true);
    vehicle_bounds(&mut out_defs);
    let renamed: BTreeSet<String> = out_defs
        .iter()
        .filter(|(name, s)| spec_defs.get(*name).is_some_and(|d| d != *s))
        .map(|(name, _)| name.clone())
        .collect();

    // The service's own bodies, as they are written; a name must not collide with one
    // of the core's.
    let mut schemas = components::schemas(&mut generator(Contract::Serialize));
    if let Some(name) = schemas
        .keys()
        .find(|n| spec_defs.contains_key(*n) || out_defs.contains_key(*n))
    {
        return Err(format!(
            "the service body schema `{name}` has the name of a core type's"
        ));
    }
    schemas.insert(
        "Kind".into(),
        json!({ "type": "string", "enum": study::KINDS }),
    );
    let (result, per_kind) = result_schemas(&outputs, &mapping, &renamed);
    schemas.insert("Result".into(), result);
    schemas.extend(per_kind);
    schemas.extend(spec_defs.clone());
    for (name, mut s) in out_defs {
        rename_refs(&mut s, &renamed);
        let name = if renamed.contains(&name) {
            format!("{name}Output")
        } else {
            name
        };
        schemas.entry(name).or_insert(s);
    }

    let mut doc = components::head();
    doc["paths"] = Value::Object(paths::paths());
    doc["components"] = json!({
        "securitySchemes": components::security_schemes(),
        "parameters": components::parameters(),
        "responses": components::responses(),
        "schemas": schemas,
    });
    Ok(doc)
}

/// `Result` (one of the kinds' results, by `kind`) and each kind's result: its output with
/// `kind`, the effective `inputs` and the optional `warnings` the run adds.
fn result_schemas(
    outputs: &[(&str, Value)],
    spec_mapping: &Value,
    renamed: &BTreeSet<String>,
) -> (Value, Map<String, Value>) {
    let mut per_kind = Map::new();
    let mut one_of = Vec::new();
    let mut mapping = Map::new();
    for (kind, output) in outputs {
        let mut output = output.clone();
        rename_refs(&mut output, renamed);
        let name = format!("{}StudyResult", camel(kind));
        let r = format!("{SCHEMAS}{name}");
        per_kind.insert(
            name,
            json!({
                "description": format!(
                    "The result of a `{kind}` study: its output, its `kind`, the effective \
                     `inputs` and any `warnings`."
                ),
                "type": "object",
                "allOf": [output],
                "properties": {
                    "kind": { "type": "string", "const": kind },
                    "inputs": {
                        "description": "The effective spec: the preset merged and every \
                            default filled in, which runs again to the same result.",
                        "$ref": spec_mapping[kind],
                    },
                    "warnings": {
                        "description": "What a reviewer must be told beyond the numerics \
                            verdict (an optimum on a bound of the design space, a \
                            linearization outside its range).",
                        "type": "array",
                        "items": { "type": "string" },
                    },
                },
                "required": ["kind", "inputs"],
            }),
        );
        one_of.push(json!({ "$ref": r }));
        mapping.insert(kind.to_string(), Value::String(r));
    }
    let result = json!({
        "description": "The study's result document; `kind` tells which study produced it. \
            Every result echoes its effective `inputs` (the spec with its preset merged and \
            every default filled, which runs again to the same result) and may carry \
            `warnings` (an optimum on a bound of the design space, a linearization outside \
            its range). Sweeps list `violations` of the criteria.",
        "oneOf": one_of,
        "discriminator": { "propertyName": "kind", "mapping": mapping },
    });
    (result, per_kind)
}

/// `periodic_response` → `PeriodicResponse`.
fn camel(kind: &str) -> String {
    kind.split('_')
        .map(|w| {
            let mut c = w.chars();
            c.next()
                .map(|f| f.to_ascii_uppercase().to_string() + c.as_str())
                .unwrap_or_default()
        })
        .collect()
}

/// Point the references to the renamed result-side schemas at their `{Name}Output`.
fn rename_refs(v: &mut Value, renamed: &BTreeSet<String>) {
    match v {
        Value::Object(m) => {
            for (k, x) in m.iter_mut() {
                if k == "$ref" {
                    if let Some(name) = x.as_str().and_then(|r| r.strip_prefix(SCHEMAS)) {
                        if renamed.contains(name) {
                            *x = Value::String(format!("{SCHEMAS}{name}Output"));
                        }
                    }
                } else {
                    rename_refs(x, renamed);
                }
            }
        }
        Value::Array(a) => a.iter_mut().for_each(|x| rename_refs(x, renamed)),
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::service::routes::ROUTES;

    #[test]
    fn the_document_is_openapi_3_1() {
        let doc = document().unwrap();
        assert_eq!(doc["openapi"].as_str().unwrap(), "3.1.0");
    }

    #[test]
    fn the_checked_in_document_is_the_generated_one() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(CHECKED_IN);
        if let Err(e) = document() {
            panic!("the document cannot be generated: {e}");
        }
        let text = document_text();
        if std::env::var_os("ROCKSTUDY_BLESS").is_some() {
            std::fs::write(&path, &text).expect("openapi.json written");
            return;
        }
        let checked_in = std::fs::read_to_string(&path).unwrap_or_default();
        assert!(
            checked_in == text,
            "{CHECKED_IN} is stale: it is not the document the types and \
             src/service/openapi/ generate. Regenerate it with \
             `ROCKSTUDY_BLESS=1 cargo test --release --lib openapi` and commit it."
        );
    }

    #[test]
    fn every_reference_resolves() {
        fn walk(doc: &Value, v: &Value, bad: &mut Vec<String>) {
            match v {
                Value::Object(m) => {
                    for (k, x) in m {
                        if k == "$ref" {
                            let r = x.as_str().unwrap_or_default();
                            if doc.pointer(r.trim_start_matches('#')).is_none() {
                                bad.push(r.to_string());
                            }
                        } else {
                            walk(doc, x, bad);
                        }
                    }
                }
                Value::Array(a) => a.iter().for_each(|x| walk(doc, x, bad)),
                _ => {}
            }
        }
        let doc = document().unwrap();
        let mut bad = Vec::new();
        walk(doc, doc, &mut bad);
        assert!(bad.is_empty(), "dangling references: {bad:?}");
    }

    #[test]
    fn every_route_is_documented_and_every_documented_route_is_served() {
        let doc = document().unwrap();
        let paths = doc["paths"].as_object().unwrap();
        for (method, path) in ROUTES {
            let op = &paths.get(*path).unwrap_or_else(|| panic!("{path} missing"))
                [method.to_lowercase()];
            assert!(op.is_object(), "{method} {path} missing in the document");
            assert!(
                op["responses"].is_object(),
                "{method} {path} has no responses"
            );
        }
        for (path, item) in paths {
            for (method, _) in item.as_object().unwrap() {
                if ["get", "post", "put", "delete", "patch"].contains(&method.as_str()) {
                    assert!(
                        ROUTES
                            .iter()
                            .any(|(m, p)| m.eq_ignore_ascii_case(method) && p == path),
                        "{method} {path} is documented but not served"
                    );
                }
            }
        }
    }
}
