//! Reading back the non-finite numbers of a result document.
//!
//! serde_json writes a non-finite `f64` as `null`: the objective of an infeasible design
//! (+∞, the extreme barrier of `optimize` and `stochastic_optimize`), the best so far of a
//! history that has met only such designs, the peak speed of a sweep with no point (NaN).
//! A plain `f64` field refuses `null` when the document is decoded again, so each result
//! field that can hold a non-finite value reads `null` as the value it stood for:
//!
//! ```ignore
//! #[serde(deserialize_with = "crate::study::nonfinite::inf")]   // +∞
//! pub objective: f64,
//! #[serde(deserialize_with = "crate::study::nonfinite::nan")]   // NaN
//! pub speed_mph: f64,
//! ```
//!
//! Written again, the value is `null` once more, so a decoded result re-encodes to the
//! document it came from. A finite number reads as itself.

use serde::{Deserialize, Deserializer};

/// A number, or `null` read as +∞ (a field whose only non-finite value is an infinite
/// objective).
pub fn inf<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::INFINITY))
}

/// A number, or `null` read as NaN (a field left undefined: no point to take it from, a
/// ratio of infinities).
pub fn nan<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Deserialize)]
    struct Row {
        #[serde(deserialize_with = "inf")]
        objective: f64,
        #[serde(deserialize_with = "nan")]
        ratio: f64,
    }

    #[test]
    fn null_reads_as_the_value_it_stood_for_and_a_number_as_itself() {
        let r: Row = serde_json::from_str(r#"{"objective": null, "ratio": null}"#).unwrap();
        assert_eq!(r.objective, f64::INFINITY);
        assert!(r.ratio.is_nan());
        let r: Row = serde_json::from_str(r#"{"objective": 1.5, "ratio": -2}"#).unwrap();
        assert_eq!((r.objective, r.ratio), (1.5, -2.0));
        assert!(serde_json::from_str::<Row>(r#"{"objective": "x", "ratio": 1}"#).is_err());
    }
}
