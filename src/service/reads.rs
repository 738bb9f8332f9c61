//! Heavy reads with bounded memory: results, their CSV tables and their plots.
//!
//! A stored result can be tens of megabytes (a 600-s run at a 3-ms output step is
//! ~44 MB of JSON), and decoding it into a `serde_json::Value` costs about five times
//! that. So:
//!
//! - at most `--heavy-reads` results are read and decoded at once (a semaphore); a read
//!   of a large uncached artifact holds its permit until its response is sent;
//! - one read of a given artifact runs at a time (concurrent requests for the same plot
//!   wait for the first and share its output);
//! - rendered plots and decoded CSV tables are kept in a cache bounded in bytes
//!   (`--read-cache-bytes`, least recently used first out), so repeated reads cost no
//!   decode at all; results never change once stored;
//! - a plot decodes only the members it draws (a `rock_angle` plot reads 6 of the 14
//!   time-series columns), and a CSV table keeps its cells compactly (a number is 24
//!   bytes, not a 80-byte `Value`) and is written out row by row as it is sent.

use std::collections::{HashMap, VecDeque};
use std::convert::Infallible;
use std::fmt;
use std::future::Future;
use std::sync::{Arc, Mutex};

use axum::body::{Body, Bytes};
use futures::stream;
use serde::de::{self, DeserializeSeed, IgnoredAny, MapAccess, SeqAccess, Visitor};
use serde::Deserialize;
use serde_json::{Map, Number, Value};
use tokio::sync::{OwnedSemaphorePermit, Semaphore};

use crate::service::problem::ApiError;
use crate::StudySpec;

/// Bytes of one piece of a streamed body.
const PIECE: usize = 256 * 1024;

/// What a heavy read produces.
#[derive(Clone)]
pub enum Artifact {
    /// A rendered plot.
    Svg(Bytes),
    /// A result's CSV table, ready to stream.
    Table(Arc<Table>),
}

impl Artifact {
    /// Memory the artifact holds (about).
    fn bytes(&self) -> usize {
        match self {
            Artifact::Svg(b) => b.len(),
            Artifact::Table(t) => t.bytes(),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Eq, Hash)]
struct Key {
    study: String,
    what: String,
}

/// Least recently used first out, bounded in bytes.
#[derive(Default)]
struct Lru {
    map: HashMap<Key, Artifact>,
    order: VecDeque<Key>,
    bytes: usize,
}

impl Lru {
    fn get(&mut self, k: &Key) -> Option<Artifact> {
        let a = self.map.get(k)?.clone();
        if let Some(i) = self.order.iter().position(|x| x == k) {
            if let Some(k) = self.order.remove(i) {
                self.order.push_back(k);
            }
        }
        Some(a)
    }

    /// Keep `a` unless it would take more than half of `cap`; evict to fit.
    fn put(&mut self, k: Key, a: Artifact, cap: usize) -> bool {
        let n = a.bytes();
        if n > cap / 2 {
            return false;
        }
        while self.bytes + n > cap {
            let Some(old) = self.order.pop_front() else {
                break;
            };
            if let Some(o) = self.map.remove(&old) {
                self.bytes -= o.bytes();
            }
        }
        if let Some(o) = self.map.insert(k.clone(), a) {
            self.bytes -= o.bytes();
            self.order.retain(|x| x != &k);
        }
        self.order.push_back(k);
        self.bytes += n;
        true
    }

    fn forget(&mut self, study: &str) {
        let gone: Vec<Key> = self
            .map
            .keys()
            .filter(|k| k.study == study)
            .cloned()
            .collect();
        for k in gone {
            if let Some(o) = self.map.remove(&k) {
                self.bytes -= o.bytes();
            }
            self.order.retain(|x| x != &k);
        }
    }
}

/// The heavy-read gate and cache of a server.
pub struct Reads {
    permits: Arc<Semaphore>,
    cache: Mutex<Lru>,
    cap: usize,
    inflight: Mutex<HashMap<Key, Arc<tokio::sync::Mutex<()>>>>,
}

impl Reads {
    pub fn new(heavy_reads: usize, cache_bytes: usize) -> Self {
        Self {
            permits: Arc::new(Semaphore::new(heavy_reads.max(1))),
            cache: Mutex::new(Lru::default()),
            cap: cache_bytes,
            inflight: Mutex::new(HashMap::new()),
        }
    }

    /// A permit for one heavy read (waits while `--heavy-reads` are in progress).
    pub async fn permit(&self) -> Result<OwnedSemaphorePermit, ApiError> {
        self.permits
            .clone()
            .acquire_owned()
            .await
            .map_err(|e| ApiError::Internal(format!("read gate closed: {e}")))
    }

    fn cached(&self, k: &Key) -> Option<Artifact> {
        self.cache.lock().ok()?.get(k)
    }

    /// Artifact `what` of `study`, from the cache or made by `make` (under a heavy-read
    /// permit, one maker per artifact at a time). When the artifact is too large to
    /// cache, the permit comes back with it: hold it until the response is sent.
    pub async fn get_or_make<F, Fut>(
        &self,
        study: &str,
        what: &str,
        make: F,
    ) -> Result<(Artifact, Option<OwnedSemaphorePermit>), ApiError>
    where
        F: FnOnce() -> Fut,
        Fut: Future<Output = Result<Artifact, ApiError>>,
    {
        let key = Key {
            study: study.to_string(),
            what: what.to_string(),
        };
        if let Some(a) = self.cached(&key) {
            return Ok((a, None));
        }
        let lock = {
            let mut m = self
                .inflight
                .lock()
                .map_err(|_| ApiError::Internal("read gate poisoned".into()))?;
            m.entry(key.clone()).or_default().clone()
        };
        // Forgets the artifact's lock when the last waiter is done, also when this
        // request is dropped half-way (its client went away).
        let _forget = Inflight {
            reads: self,
            key: &key,
            lock: &lock,
        };
        async {
            let _one_at_a_time = lock.lock().await;
            if let Some(a) = self.cached(&key) {
                return Ok((a, None));
            }
            let permit = self.permit().await?;
            let a = make().await?;
            let kept = self
                .cache
                .lock()
                .map(|mut c| c.put(key.clone(), a.clone(), self.cap))
                .unwrap_or(false);
            Ok((a, (!kept).then_some(permit)))
        }
        .await
    }

    /// Drop what is cached of `study` (deleted).
    pub fn forget(&self, study: &str) {
        if let Ok(mut c) = self.cache.lock() {
            c.forget(study);
        }
    }
}

/// See [`Reads::get_or_make`].
struct Inflight<'a> {
    reads: &'a Reads,
    key: &'a Key,
    lock: &'a Arc<tokio::sync::Mutex<()>>,
}

impl Drop for Inflight<'_> {
    fn drop(&mut self) {
        if let Ok(mut m) = self.reads.inflight.lock() {
            // Ours and the map's: nobody else waits for this artifact.
            if Arc::strong_count(self.lock) <= 2 {
                m.remove(self.key);
            }
        }
    }
}

/// A body sending `bytes` in pieces, holding `permit` until the last piece is taken (the
/// server takes the next piece only when the previous ones are on their way).
pub fn pieces(bytes: Bytes, permit: Option<OwnedSemaphorePermit>) -> Body {
    let s = stream::unfold((bytes, permit), |(rest, permit)| async move {
        if rest.is_empty() {
            return None;
        }
        let mut rest = rest;
        let piece = rest.split_to(rest.len().min(PIECE));
        Some((Ok::<_, Infallible>(piece), (rest, permit)))
    });
    Body::from_stream(s)
}

// ------------------------------------------------------------------ CSV tables

/// One cell of a time-series column: a number as parsed, or the text of any other value
/// (before CSV quoting).
#[derive(Debug, Clone, PartialEq)]
pub enum Cell {
    Num(Number),
    Text(Box<str>),
}

impl Cell {
    /// The cell as a field of `w` (quoted by the writer where needed); `num` is scratch
    /// space for a number's text.
    fn write(&self, w: &mut csv::Writer<Vec<u8>>, num: &mut String) {
        use std::fmt::Write;
        let field = match self {
            Cell::Num(n) => {
                num.clear();
                let _ = write!(num, "{n}");
                num.as_str()
            }
            Cell::Text(t) => t,
        };
        w.write_field(field).expect("writing into memory");
    }
}

/// The text `study::csv` writes for a value that is not a number (before quoting).
fn text_cell(v: &Value) -> Box<str> {
    crate::study::csv::cell_text(v).into()
}

/// A result's CSV table: the columns of a time series (streamed row by row), or the text
/// of a small table made by `study::csv::to_csv`.
#[derive(Debug)]
pub enum Table {
    Columns {
        names: Vec<String>,
        columns: Vec<Vec<Cell>>,
    },
    Text(Bytes),
}

impl Table {
    fn bytes(&self) -> usize {
        match self {
            Table::Columns { columns, .. } => columns
                .iter()
                .map(|c| c.len() * std::mem::size_of::<Cell>())
                .sum(),
            Table::Text(b) => b.len(),
        }
    }

    /// Decode the table of a stored result of `spec` (`None`: the result has none).
    /// Output is byte for byte that of the kind's [`StudySpec::table`] on the decoded
    /// result.
    pub fn decode(text: &str, spec: &StudySpec) -> Result<Option<Self>, serde_json::Error> {
        let mut de = serde_json::Deserializer::from_str(text);
        let top = TopLevel { columns_of: true }.deserialize(&mut de)?;
        de.end()?;
        if let Some((names, columns)) = top.columns {
            return Ok(Some(Table::Columns { names, columns }));
        }
        // The rest decodes into the kind's typed result; a document that does not is
        // reported, not taken for a result without a table.
        let table = spec
            .table(&Value::Object(top.rest))
            .map_err(de::Error::custom)?;
        Ok(table.map(|t| Table::Text(t.into())))
    }

    /// The CSV as a body, written in pieces as it is sent; `permit` is held until done.
    pub fn body(self: Arc<Self>, permit: Option<OwnedSemaphorePermit>) -> Body {
        if let Table::Text(b) = &*self {
            return pieces(b.clone(), permit);
        }
        let s = stream::unfold((self, 0usize, permit), |(t, row, permit)| async move {
            let Table::Columns { names, columns } = &*t else {
                return None;
            };
            let n = columns.first().map_or(0, Vec::len);
            // The same writer as `study::csv::to_csv`, so the bytes are the same.
            let mut w = crate::study::csv::writer();
            let mut i = row;
            if i == 0 {
                crate::study::csv::record(&mut w, names);
            } else if i > n {
                return None;
            }
            let mut num = String::new();
            // The writer's own buffer lags behind its Vec by at most a few KiB.
            while i < n && w.get_ref().len() < PIECE {
                for c in columns {
                    match c.get(i) {
                        Some(cell) => cell.write(&mut w, &mut num),
                        None => w.write_field("").expect("writing into memory"),
                    }
                }
                w.write_record(None::<&[u8]>).expect("writing into memory");
                i += 1;
            }
            let out = crate::study::csv::finish(w);
            // One step past the end marks the stream done after this piece.
            let next = if i >= n { n + 1 } else { i };
            Some((Ok::<_, Infallible>(Bytes::from(out)), (t, next, permit)))
        });
        Body::from_stream(s)
    }
}

/// One cell, decoded without building a `Value` for numbers.
struct CellValue(Cell);

impl<'de> Deserialize<'de> for CellValue {
    fn deserialize<D: de::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = CellValue;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a JSON value")
            }
            fn visit_u64<E>(self, v: u64) -> Result<CellValue, E> {
                Ok(CellValue(Cell::Num(v.into())))
            }
            fn visit_i64<E>(self, v: i64) -> Result<CellValue, E> {
                Ok(CellValue(Cell::Num(v.into())))
            }
            fn visit_f64<E>(self, v: f64) -> Result<CellValue, E> {
                Ok(CellValue(match Number::from_f64(v) {
                    Some(n) => Cell::Num(n),
                    None => Cell::Text("".into()),
                }))
            }
            fn visit_bool<E>(self, v: bool) -> Result<CellValue, E> {
                Ok(CellValue(Cell::Text(text_cell(&Value::Bool(v)))))
            }
            fn visit_str<E>(self, v: &str) -> Result<CellValue, E> {
                Ok(CellValue(Cell::Text(text_cell(&Value::String(v.into())))))
            }
            fn visit_unit<E>(self) -> Result<CellValue, E> {
                Ok(CellValue(Cell::Text("".into())))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, seq: A) -> Result<CellValue, A::Error> {
                let v = Value::deserialize(de::value::SeqAccessDeserializer::new(seq))?;
                Ok(CellValue(Cell::Text(text_cell(&v))))
            }
            fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<CellValue, A::Error> {
                let v = Value::deserialize(de::value::MapAccessDeserializer::new(map))?;
                Ok(CellValue(Cell::Text(text_cell(&v))))
            }
        }
        d.deserialize_any(V)
    }
}

/// The `time_series` member: its array members as columns (in order), or, when it is
/// not an object, its value.
enum Series {
    Columns(Vec<String>, Vec<Vec<Cell>>),
    Other(Value),
}

impl<'de> Deserialize<'de> for Series {
    fn deserialize<D: de::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Series;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a time series")
            }
            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Series, A::Error> {
                let (mut names, mut cols) = (Vec::new(), Vec::new());
                while let Some(k) = map.next_key::<String>()? {
                    match map.next_value::<MaybeColumn>()? {
                        MaybeColumn::Column(c) => {
                            names.push(k);
                            cols.push(c);
                        }
                        // `to_csv` skips members that are not arrays.
                        MaybeColumn::Skip => {}
                    }
                }
                Ok(Series::Columns(names, cols))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, seq: A) -> Result<Series, A::Error> {
                Value::deserialize(de::value::SeqAccessDeserializer::new(seq)).map(Series::Other)
            }
            fn visit_str<E>(self, v: &str) -> Result<Series, E> {
                Ok(Series::Other(Value::String(v.into())))
            }
            fn visit_f64<E>(self, v: f64) -> Result<Series, E> {
                Ok(Series::Other(
                    Number::from_f64(v).map_or(Value::Null, Value::Number),
                ))
            }
            fn visit_u64<E>(self, v: u64) -> Result<Series, E> {
                Ok(Series::Other(v.into()))
            }
            fn visit_i64<E>(self, v: i64) -> Result<Series, E> {
                Ok(Series::Other(v.into()))
            }
            fn visit_bool<E>(self, v: bool) -> Result<Series, E> {
                Ok(Series::Other(v.into()))
            }
            fn visit_unit<E>(self) -> Result<Series, E> {
                Ok(Series::Other(Value::Null))
            }
        }
        d.deserialize_any(V)
    }
}

enum MaybeColumn {
    Column(Vec<Cell>),
    Skip,
}

impl<'de> Deserialize<'de> for MaybeColumn {
    fn deserialize<D: de::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = MaybeColumn;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a column")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<MaybeColumn, A::Error> {
                let mut out = Vec::with_capacity(seq.size_hint().unwrap_or(0));
                while let Some(v) = seq.next_element::<CellValue>()? {
                    out.push(v.0);
                }
                out.shrink_to_fit();
                Ok(MaybeColumn::Column(out))
            }
            fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<MaybeColumn, A::Error> {
                IgnoredAny::deserialize(de::value::MapAccessDeserializer::new(map))?;
                Ok(MaybeColumn::Skip)
            }
            fn visit_str<E>(self, _: &str) -> Result<MaybeColumn, E> {
                Ok(MaybeColumn::Skip)
            }
            fn visit_f64<E>(self, _: f64) -> Result<MaybeColumn, E> {
                Ok(MaybeColumn::Skip)
            }
            fn visit_u64<E>(self, _: u64) -> Result<MaybeColumn, E> {
                Ok(MaybeColumn::Skip)
            }
            fn visit_i64<E>(self, _: i64) -> Result<MaybeColumn, E> {
                Ok(MaybeColumn::Skip)
            }
            fn visit_bool<E>(self, _: bool) -> Result<MaybeColumn, E> {
                Ok(MaybeColumn::Skip)
            }
            fn visit_unit<E>(self) -> Result<MaybeColumn, E> {
                Ok(MaybeColumn::Skip)
            }
        }
        d.deserialize_any(V)
    }
}

/// A result document split at its `time_series`.
struct Split {
    /// The time series as columns, when it is an object (CSV decoding).
    columns: Option<(Vec<String>, Vec<Vec<Cell>>)>,
    /// Every other member (and a time series that is not an object).
    rest: Map<String, Value>,
}

struct TopLevel {
    columns_of: bool,
}

impl<'de> DeserializeSeed<'de> for TopLevel {
    type Value = Split;

    fn deserialize<D: de::Deserializer<'de>>(self, d: D) -> Result<Split, D::Error> {
        d.deserialize_map(self)
    }
}

impl<'de> Visitor<'de> for TopLevel {
    type Value = Split;
    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a result object")
    }
    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Split, A::Error> {
        let mut out = Split {
            columns: None,
            rest: Map::new(),
        };
        while let Some(k) = map.next_key::<String>()? {
            if self.columns_of && k == "time_series" {
                match map.next_value::<Series>()? {
                    Series::Columns(n, c) => out.columns = Some((n, c)),
                    Series::Other(v) => {
                        out.rest.insert(k, v);
                    }
                }
            } else {
                let v: Value = map.next_value()?;
                out.rest.insert(k, v);
            }
        }
        Ok(out)
    }
}

// ------------------------------------------------------------------ plots

/// A member and the members of it a plot reads (the others are skipped while parsing).
struct Keep<'a> {
    member: &'a str,
    keep: &'a [&'a str],
}

struct Pruned<'a>(&'a [&'a str]);

impl<'de> DeserializeSeed<'de> for Pruned<'_> {
    type Value = Value;

    fn deserialize<D: de::Deserializer<'de>>(self, d: D) -> Result<Value, D::Error> {
        d.deserialize_map(self)
    }
}

impl<'de> Visitor<'de> for Pruned<'_> {
    type Value = Value;
    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("an object")
    }
    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Value, A::Error> {
        let mut out = Map::new();
        while let Some(k) = map.next_key::<String>()? {
            if self.0.contains(&k.as_str()) {
                out.insert(k, map.next_value()?);
            } else {
                map.next_value::<IgnoredAny>()?;
            }
        }
        Ok(Value::Object(out))
    }
}

impl<'de> DeserializeSeed<'de> for Keep<'_> {
    type Value = Value;

    fn deserialize<D: de::Deserializer<'de>>(self, d: D) -> Result<Value, D::Error> {
        d.deserialize_map(self)
    }
}

impl<'de> Visitor<'de> for Keep<'_> {
    type Value = Value;
    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a result object")
    }
    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Value, A::Error> {
        let mut out = Map::new();
        while let Some(k) = map.next_key::<String>()? {
            let v = if k == self.member {
                map.next_value_seed(Pruned(self.keep))?
            } else {
                map.next_value()?
            };
            out.insert(k, v);
        }
        Ok(Value::Object(out))
    }
}

/// The time-series columns the `rock_angle` plot draws.
const ROCK_ANGLE_COLUMNS: &[&str] = &[
    "t_s",
    "theta_c_rad",
    "cross_level_in",
    "configuration",
    "r_r_lbf",
    "r_l_lbf",
];

/// Decode what plot `name` of a stored result needs.
pub fn decode_for_plot(name: &str, text: &str) -> Result<Value, serde_json::Error> {
    if name == "rock_angle" {
        let mut de = serde_json::Deserializer::from_str(text);
        let v = Keep {
            member: "time_series",
            keep: ROCK_ANGLE_COLUMNS,
        }
        .deserialize(&mut de)?;
        de.end()?;
        return Ok(v);
    }
    serde_json::from_str(text)
}

#[cfg(test)]
mod tests {
    use super::*;
    use futures::StreamExt;

    async fn body_text(b: Body) -> String {
        let mut s = b.into_data_stream();
        let mut out = Vec::new();
        while let Some(c) = s.next().await {
            out.extend_from_slice(&c.unwrap());
        }
        String::from_utf8(out).unwrap()
    }

    fn csv_of(v: &Value) -> Option<String> {
        let text = v.to_string();
        let spec =
            crate::StudySpec::parse(serde_json::json!({"kind": "simulate", "speed_mph": 15}))
                .unwrap();
        let t = Table::decode(&text, &spec).unwrap()?;
        let rt = tokio::runtime::Builder::new_current_thread()
            .build()
            .unwrap();
        Some(rt.block_on(body_text(Arc::new(t).body(None))))
    }

    #[test]
    fn the_streamed_csv_is_byte_for_byte_the_cores() {
        let spec = crate::StudySpec::from_json_str(
            r#"{"kind":"simulate","speed_mph":15,"duration_s":3,"solver":{"output_step_s":0.001}}"#,
        )
        .unwrap();
        let cancel = std::sync::atomic::AtomicBool::new(false);
        let progress = |_: u64, _: u64| {};
        let rc = crate::study::RunContext {
            progress: &progress,
            cancel: &cancel,
        };
        let result = crate::study::run(&spec, &rc).unwrap();
        let ours = csv_of(&result).unwrap();
        assert_eq!(ours, crate::study::csv::to_csv(&result).unwrap());
        assert!(
            ours.lines().count() > 2 * (PIECE / 200),
            "more than one piece"
        );
        // Odd cells, ragged columns, members that are no columns.
        for v in [
            serde_json::json!({"time_series":{"a":[1,-2,3.5,null,true,"x,y","q\"","r\rs",[1,2],{"k":1}],
                "b":[1e300,-0.0],"note":"not a column","c":{"nested":[1]}}}),
            serde_json::json!({"time_series":{}}),
            serde_json::json!({"time_series":{"only":[1,null,"",2]}}),
        ] {
            assert_eq!(csv_of(&v), crate::study::csv::to_csv(&v), "{v}");
        }
        // Without a time series the table comes from the typed result: a document that is
        // no simulate result is an error, not a missing table.
        for v in [
            serde_json::json!({"time_series":null,"points":[{"speed_mph":10,"x":1},{"speed_mph":11,"y":"a"}]}),
            serde_json::json!({"kind":"stochastic","psd":[1,2]}),
        ] {
            let e = Table::decode(&v.to_string(), &spec)
                .unwrap_err()
                .to_string();
            assert!(e.contains("a `simulate` result does not decode"), "{e}");
        }
    }

    #[test]
    fn a_plot_decodes_only_the_columns_it_draws() {
        let v = serde_json::json!({"kind":"simulate","x":1,
            "time_series":{"t_s":[0,1],"theta_c_rad":[0,0.1],"y_c_in":[5,6]}});
        let d = decode_for_plot("rock_angle", &v.to_string()).unwrap();
        assert_eq!(d["x"], 1);
        assert_eq!(d["time_series"]["theta_c_rad"][1], 0.1);
        assert!(d["time_series"].get("y_c_in").is_none());
        assert_eq!(decode_for_plot("sweep", &v.to_string()).unwrap(), v);
    }

    #[test]
    fn the_cache_is_bounded_and_least_recently_used_goes_first() {
        let mut c = Lru::default();
        let k = |s: &str| Key {
            study: s.into(),
            what: "p".into(),
        };
        let a = |n: usize| Artifact::Svg(Bytes::from(vec![0u8; n]));
        assert!(c.put(k("a"), a(40), 100));
        assert!(c.put(k("b"), a(40), 100));
        assert!(c.get(&k("a")).is_some());
        assert!(c.put(k("c"), a(40), 100));
        assert!(c.get(&k("b")).is_none(), "b was the least recently used");
        assert!(c.get(&k("a")).is_some() && c.get(&k("c")).is_some());
        assert!(!c.put(k("d"), a(60), 100), "larger than half the cache");
        c.forget("a");
        assert_eq!(c.bytes, 40);
    }

    #[tokio::test]
    async fn one_maker_per_artifact_and_the_rest_share_its_output() {
        let r = Arc::new(Reads::new(4, 1 << 20));
        let made = Arc::new(std::sync::atomic::AtomicUsize::new(0));
        let mut tasks = Vec::new();
        for _ in 0..8 {
            let (r, made) = (r.clone(), made.clone());
            tasks.push(tokio::spawn(async move {
                r.get_or_make("s", "plot", || async {
                    made.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                    tokio::time::sleep(std::time::Duration::from_millis(20)).await;
                    Ok(Artifact::Svg(Bytes::from_static(b"<svg/>")))
                })
                .await
                .map(|(a, p)| (a.bytes(), p.is_some()))
                .unwrap()
            }));
        }
        for t in tasks {
            assert_eq!(t.await.unwrap(), (6, false));
        }
        assert_eq!(made.load(std::sync::atomic::Ordering::SeqCst), 1);
        assert!(r.inflight.lock().unwrap().is_empty());
    }
}
