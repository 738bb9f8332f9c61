//! A study's labels — `name`, `tags`, `notes` — which ride along with a submitted spec
//! but are not part of it: [`split_metadata`] takes them out of the submitted object
//! before the spec is parsed (the spec parser rejects unknown keys), and
//! [`parse_patch`] reads a `PATCH /v1/studies/{id}` merge-patch of them.

use serde::Serialize;
use serde_json::{Map, Value};

use crate::error::FieldError;

/// Longest `name`, in characters.
pub const MAX_NAME: usize = 200;
/// Most `tags`.
pub const MAX_TAGS: usize = 20;
/// Longest tag, in characters.
pub const MAX_TAG: usize = 40;
/// Longest `notes`, in characters.
pub const MAX_NOTES: usize = 10_000;

/// The labels of a study.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct StudyMeta {
    pub name: Option<String>,
    pub tags: Vec<String>,
    pub notes: Option<String>,
}

impl StudyMeta {
    /// The tags as stored (a JSON array).
    pub fn tags_json(&self) -> String {
        serde_json::to_string(&self.tags).unwrap_or_else(|_| "[]".into())
    }

    /// The tags of a stored JSON array (an unreadable value reads as none).
    pub fn tags_from_json(text: &str) -> Vec<String> {
        serde_json::from_str(text).unwrap_or_default()
    }
}

/// A merge-patch of the labels: `None` leaves a label as it is, `Some(None)` clears it.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct MetaPatch {
    pub name: Option<Option<String>>,
    pub tags: Option<Vec<String>>,
    pub notes: Option<Option<String>>,
}

impl MetaPatch {
    /// The labels after the patch.
    pub fn apply(&self, mut m: StudyMeta) -> StudyMeta {
        if let Some(n) = &self.name {
            m.name = n.clone();
        }
        if let Some(t) = &self.tags {
            m.tags = t.clone();
        }
        if let Some(n) = &self.notes {
            m.notes = n.clone();
        }
        m
    }
}

/// The fields a label value may have.
const FIELDS: [&str; 3] = ["name", "tags", "notes"];

fn text(
    field: &str,
    v: &Value,
    max: usize,
    errors: &mut Vec<FieldError>,
) -> Option<Option<String>> {
    match v {
        Value::Null => Some(None),
        Value::String(s) => {
            let n = s.chars().count();
            if n > max {
                errors.push(FieldError::new(
                    field,
                    format!("must be a string of at most {max} characters, got {n}"),
                ));
                None
            } else if s.trim().is_empty() {
                Some(None)
            } else {
                Some(Some(s.clone()))
            }
        }
        other => {
            errors.push(FieldError::new(
                field,
                format!(
                    "must be a string of at most {max} characters (or null), got {}",
                    type_name(other)
                ),
            ));
            None
        }
    }
}

fn tags(v: &Value, errors: &mut Vec<FieldError>) -> Option<Vec<String>> {
    let items = match v {
        Value::Null => return Some(Vec::new()),
        Value::Array(items) => items,
        other => {
            errors.push(FieldError::new(
                "tags",
                format!(
                    "must be an array of at most {MAX_TAGS} strings of 1 to {MAX_TAG} characters, got {}",
                    type_name(other)
                ),
            ));
            return None;
        }
    };
    let before = errors.len();
    if items.len() > MAX_TAGS {
        errors.push(FieldError::new(
            "tags",
            format!("at most {MAX_TAGS} tags, got {}", items.len()),
        ));
    }
    let mut out: Vec<String> = Vec::new();
    for (i, t) in items.iter().enumerate() {
        let field = format!("tags[{i}]");
        match t {
            Value::String(s) => {
                let s = s.trim();
                let n = s.chars().count();
                if n == 0 || n > MAX_TAG {
                    errors.push(FieldError::new(
                        field,
                        format!("must be a string of 1 to {MAX_TAG} characters, got {n}"),
                    ));
                } else if !out.iter().any(|o| o == s) {
                    out.push(s.to_string());
                }
            }
            other => errors.push(FieldError::new(
                field,
                format!(
                    "must be a string of 1 to {MAX_TAG} characters, got {}",
                    type_name(other)
                ),
            )),
        }
    }
    (errors.len() == before).then_some(out)
}

fn type_name(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

/// The labels in `obj` (a missing label is `None`), with every error found.
fn read(obj: &Map<String, Value>) -> (MetaPatch, Vec<FieldError>) {
    let mut errors = Vec::new();
    let mut p = MetaPatch::default();
    if let Some(v) = obj.get("name") {
        p.name = text("name", v, MAX_NAME, &mut errors);
    }
    if let Some(v) = obj.get("tags") {
        p.tags = tags(v, &mut errors);
    }
    if let Some(v) = obj.get("notes") {
        p.notes = text("notes", v, MAX_NOTES, &mut errors);
    }
    (p, errors)
}

/// Take `name`, `tags` and `notes` out of a submitted study object and check them; the
/// rest of the object is the spec. A body that is not an object is left as it is (the
/// spec parser reports it). Every error found is returned, each naming its field and
/// the allowed range.
pub fn split_metadata(body: &mut Value) -> Result<StudyMeta, Vec<FieldError>> {
    let Value::Object(obj) = body else {
        return Ok(StudyMeta::default());
    };
    let (patch, errors) = read(obj);
    for f in FIELDS {
        obj.remove(f);
    }
    if errors.is_empty() {
        Ok(patch.apply(StudyMeta::default()))
    } else {
        Err(errors)
    }
}

/// A `PATCH /v1/studies/{id}` body (JSON merge-patch, RFC 7396) of the labels: an object
/// of `name`, `tags` and `notes` only (`null` clears one); any other member is an error
/// naming it.
pub fn parse_patch(body: &Value) -> Result<MetaPatch, Vec<FieldError>> {
    let Value::Object(obj) = body else {
        return Err(vec![FieldError::new(
            "",
            format!(
                "must be a JSON object of name, tags and notes, got {}",
                type_name(body)
            ),
        )]);
    };
    let (patch, mut errors) = read(obj);
    for k in obj.keys() {
        if !FIELDS.contains(&k.as_str()) {
            errors.push(FieldError::new(
                k.clone(),
                "cannot be changed; a study's spec is fixed once submitted (only name, tags and notes can be edited)",
            ));
        }
    }
    if errors.is_empty() {
        Ok(patch)
    } else {
        Err(errors)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn labels_are_taken_out_of_the_spec_and_checked() {
        let mut b = json!({"kind":"simulate","speed_mph":15,"name":"Baseline","tags":["a"," b ","a"],"notes":"n"});
        let m = split_metadata(&mut b).unwrap();
        assert_eq!(b, json!({"kind":"simulate","speed_mph":15}));
        assert_eq!(m.name.as_deref(), Some("Baseline"));
        assert_eq!(m.tags, vec!["a", "b"]);
        assert_eq!(m.notes.as_deref(), Some("n"));
        let mut b =
            json!({"kind":"simulate","name":"x".repeat(201),"tags":vec!["t"; 21],"notes":5});
        let e = split_metadata(&mut b).unwrap_err();
        let fields: Vec<&str> = e.iter().map(|e| e.field.as_str()).collect();
        assert_eq!(fields, vec!["name", "tags", "notes"]);
        assert!(e[0].message.contains("200"), "{}", e[0].message);
        let mut b = json!({"tags":["ok", "", "y".repeat(41), 3]});
        let e = split_metadata(&mut b).unwrap_err();
        let fields: Vec<&str> = e.iter().map(|e| e.field.as_str()).collect();
        assert_eq!(fields, vec!["tags[1]", "tags[2]", "tags[3]"]);
    }

    #[test]
    fn a_patch_changes_only_labels() {
        let p = parse_patch(&json!({"name":"B","notes":null})).unwrap();
        let m = p.apply(StudyMeta {
            name: Some("A".into()),
            tags: vec!["t".into()],
            notes: Some("old".into()),
        });
        assert_eq!(m.name.as_deref(), Some("B"));
        assert_eq!(m.tags, vec!["t"]);
        assert_eq!(m.notes, None);
        let e = parse_patch(&json!({"name":"x","speed_mph":3})).unwrap_err();
        assert_eq!(e[0].field, "speed_mph");
        assert!(parse_patch(&json!([1])).is_err());
    }
}
