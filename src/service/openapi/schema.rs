//! Schema pieces the service's own bodies use through `#[schemars(schema_with = …)]`:
//! string formats and references to the document's named schemas, where the Rust field
//! is a plain `String` or a `serde_json::Value` holding a document described elsewhere.

use schemars::{json_schema, Schema, SchemaGenerator};

/// A study, chunk or node id.
pub fn uuid(_: &mut SchemaGenerator) -> Schema {
    json_schema!({ "type": "string", "format": "uuid" })
}

/// A list of study ids.
pub fn uuids(_: &mut SchemaGenerator) -> Schema {
    json_schema!({ "type": "array", "items": { "type": "string", "format": "uuid" } })
}

/// An RFC 3339 time.
pub fn date_time(_: &mut SchemaGenerator) -> Schema {
    json_schema!({ "type": "string", "format": "date-time" })
}

/// An RFC 3339 time, or null when it has not happened.
pub fn date_time_or_null(_: &mut SchemaGenerator) -> Schema {
    json_schema!({ "type": ["string", "null"], "format": "date-time" })
}

/// A study kind (the spec's `kind` tag).
pub fn kind(_: &mut SchemaGenerator) -> Schema {
    json_schema!({ "$ref": "#/components/schemas/Kind" })
}

/// The spec as submitted.
pub fn study_spec(_: &mut SchemaGenerator) -> Schema {
    json_schema!({ "$ref": "#/components/schemas/StudySpec" })
}

/// The effective spec (every default spelled out): a `StudySpec` document.
pub fn effective_spec(_: &mut SchemaGenerator) -> Schema {
    json_schema!({ "type": "object" })
}

/// Any JSON value (a key number, a spec leaf).
pub fn any(_: &mut SchemaGenerator) -> Schema {
    json_schema!(true)
}
