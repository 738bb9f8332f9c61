//! The tabular part of a result as CSV: the `time_series` columns of a run, or the
//! rows of `points` (sweeps), `history` (optimizations) or `rows` (sensitivity).
//!
//! Written with the `csv` crate (RFC 4180): a field is quoted, its `"` doubled, when it holds
//! `,`, `"`, `\r` or `\n`, and a record that would be an empty line is written as `""` so
//! that a reader keeps it. Ordinary cells (numbers, plain strings) come out as they are.

use std::borrow::Cow;

use serde::Serialize;
use serde_json::Value;

/// The text of a cell before quoting: a string as it is, `null` empty, anything else as its
/// JSON text.
pub fn cell_text(v: &Value) -> Cow<'_, str> {
    match v {
        Value::Null => Cow::Borrowed(""),
        Value::String(s) => Cow::Borrowed(s),
        other => Cow::Owned(other.to_string()),
    }
}

/// A CSV writer into memory with the crate's defaults (`,` between fields, `\n` after each
/// record). Flexible, so a ragged table is written as it is rather than refused.
pub fn writer() -> ::csv::Writer<Vec<u8>> {
    ::csv::WriterBuilder::new()
        .flexible(true)
        .from_writer(Vec::new())
}

/// The text a [`writer`] has written.
pub fn finish(w: ::csv::Writer<Vec<u8>>) -> String {
    // Writing into a Vec cannot fail, and every field written was a `str`.
    let bytes = w.into_inner().expect("flushing into memory");
    String::from_utf8(bytes).expect("UTF-8 fields")
}

/// One record into an in-memory writer (which cannot fail: no I/O, flexible lengths).
pub fn record<I, S>(w: &mut ::csv::Writer<Vec<u8>>, fields: I)
where
    I: IntoIterator<Item = S>,
    S: AsRef<str>,
{
    for f in fields {
        w.write_field(f.as_ref()).expect("writing into memory");
    }
    w.write_record(None::<&[u8]>).expect("writing into memory");
}

/// CSV of the result's main table, or `None` if it has none.
pub fn to_csv(result: &Value) -> Option<String> {
    if let Some(ts) = result.get("time_series").and_then(Value::as_object) {
        return Some(columns_to_csv(ts));
    }
    for key in ["points", "rows", "history"] {
        if let Some(rows) = result.get(key).and_then(Value::as_array) {
            return Some(rows_to_csv(rows));
        }
    }
    None
}

/// CSV of an object of equally long arrays (a time series, a PSD): one column per
/// array, in order, as many rows as the first has; scalar members are left out.
pub fn columns_to_csv(obj: &serde_json::Map<String, Value>) -> String {
    let cols: Vec<(&String, &Vec<Value>)> = obj
        .iter()
        .filter_map(|(k, v)| v.as_array().map(|a| (k, a)))
        .collect();
    let n = cols.first().map(|c| c.1.len()).unwrap_or(0);
    let mut w = writer();
    record(&mut w, cols.iter().map(|c| c.0.as_str()));
    for i in 0..n {
        let row = cols
            .iter()
            .map(|c| c.1.get(i).map(cell_text).unwrap_or_default());
        record(&mut w, row);
    }
    finish(w)
}

/// CSV of an array of objects: one column per scalar field (in order of first
/// appearance), one row per object; nested objects and arrays are left out.
pub fn rows_to_csv(rows: &[Value]) -> String {
    let flat: Vec<Vec<(String, &Value)>> = rows
        .iter()
        .map(|r| {
            let mut cells = Vec::new();
            flatten("", r, &mut cells);
            cells
        })
        .collect();
    let mut header: Vec<&str> = Vec::new();
    for cells in &flat {
        for (k, _) in cells {
            if !header.contains(&k.as_str()) {
                header.push(k);
            }
        }
    }
    let mut w = writer();
    record(&mut w, &header);
    for cells in &flat {
        let row = header.iter().map(|h| {
            cells
                .iter()
                .find(|(k, _)| k == h)
                .map(|(_, v)| cell_text(v))
                .unwrap_or_default()
        });
        record(&mut w, row);
    }
    finish(w)
}

/// The scalar leaves of `v` under dotted names (`probability.wheel_lift`); arrays are
/// left out (a column cannot hold them).
fn flatten<'a>(prefix: &str, v: &'a Value, out: &mut Vec<(String, &'a Value)>) {
    match v {
        Value::Object(o) => {
            for (k, x) in o {
                let name = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                flatten(&name, x, out);
            }
        }
        Value::Array(_) => {}
        scalar => out.push((prefix.to_string(), scalar)),
    }
}

/// CSV of typed rows (a sweep's points, a history, the indices of a Sobol study): each row
/// encoded as the result document holds it, then as [`rows_to_csv`], so the table is the
/// one the document's rows give. `None` only if a row cannot be encoded (a result type
/// whose rows are plain structs cannot fail).
pub fn typed_rows<T: Serialize>(rows: &[T]) -> Option<String> {
    let rows = rows
        .iter()
        .map(serde_json::to_value)
        .collect::<Result<Vec<_>, _>>()
        .ok()?;
    Some(rows_to_csv(&rows))
}

/// Typed rows each with a first column `label` set to `value` (the points of a sweep
/// branch tagged with the branch's name), for [`rows_to_csv`].
pub fn typed_labelled<T: Serialize>(rows: &[T], label: &str, value: &str) -> Option<Vec<Value>> {
    rows.iter()
        .map(|r| {
            let mut o = serde_json::Map::new();
            o.insert(label.to_string(), Value::String(value.to_string()));
            if let Value::Object(src) = serde_json::to_value(r).ok()? {
                o.extend(src);
            }
            Some(Value::Object(o))
        })
        .collect()
}

/// CSV of a typed object of equally long arrays (a time series, a PSD), as
/// [`columns_to_csv`] of its encoding.
pub fn typed_columns<T: Serialize>(obj: &T) -> Option<String> {
    match serde_json::to_value(obj).ok()? {
        Value::Object(o) => Some(columns_to_csv(&o)),
        _ => None,
    }
}

/// The rows of `result[key]` (an array of objects), each with a first column `label`
/// set to `value` — e.g. the points of a sweep branch tagged with the branch's name.
pub fn labelled_rows(result: &Value, pointer: &str, label: &str, value: &str) -> Vec<Value> {
    result
        .pointer(pointer)
        .and_then(Value::as_array)
        .map(|rows| {
            rows.iter()
                .map(|r| {
                    let mut o = serde_json::Map::new();
                    o.insert(label.to_string(), Value::String(value.to_string()));
                    if let Some(src) = r.as_object() {
                        o.extend(src.iter().map(|(k, v)| (k.clone(), v.clone())));
                    }
                    Value::Object(o)
                })
                .collect()
        })
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn a_time_series_becomes_columns() {
        let r = json!({"time_series": {"t_s": [0.0, 0.1], "theta_c_rad": [0.0, 0.5]}});
        assert_eq!(to_csv(&r).unwrap(), "t_s,theta_c_rad\n0.0,0.0\n0.1,0.5\n");
    }

    #[test]
    fn points_become_rows() {
        let r = json!({"points": [{"speed_mph": 8.0, "x": 1}, {"speed_mph": 9.0, "x": 2}]});
        assert_eq!(to_csv(&r).unwrap(), "speed_mph,x\n8.0,1\n9.0,2\n");
    }

    #[test]
    fn ordinary_cells_are_written_as_before() {
        // What the hand-written writer gave: no quotes unless `,`, `"` or `\n`.
        let r = json!({"rows": [
            {"parameter": "k_s", "value": -1.5e-7, "ok": true, "note": null, "u": "in/s"},
            {"parameter": "a,b", "value": 2, "ok": false, "note": "say \"hi\"", "u": "x\ny"}]});
        assert_eq!(
            to_csv(&r).unwrap(),
            "parameter,value,ok,note,u\nk_s,-1.5e-7,true,,in/s\n\"a,b\",2,false,\"say \"\"hi\"\"\",\"x\ny\"\n"
        );
    }

    #[test]
    fn awkward_fields_round_trip_through_a_csv_reader() {
        let awkward = "a\rb, \"c\"\nd\r\n";
        let r = json!({"points": [{"label": awkward, "x": 1}, {"label": "plain", "x": 2}]});
        let text = to_csv(&r).unwrap();
        let mut rd = ::csv::Reader::from_reader(text.as_bytes());
        assert_eq!(rd.headers().unwrap(), vec!["label", "x"]);
        let rows: Vec<::csv::StringRecord> = rd.records().map(Result::unwrap).collect();
        assert_eq!(rows.len(), 2, "{text:?}");
        assert_eq!(&rows[0][0], awkward);
        assert_eq!(&rows[0][1], "1");
        assert_eq!(&rows[1][0], "plain");
    }
}
