//! Which downloads a study offers, decided from its spec alone (no result read), and the
//! file names they are saved under.

use serde::Serialize;
use serde_json::Value;

/// Which downloads the study offers, decided from its spec (single study only): `csv`
/// only when the kind has a table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, schemars::JsonSchema)]
pub struct Downloads {
    /// The result as JSON (every succeeded study).
    pub json: bool,
    /// The result's table as CSV (`GET …/result?format=csv`).
    pub csv: bool,
    /// The self-contained HTML report (`GET …/report`).
    pub report: bool,
}

/// Whether a study of this (stored, valid) spec has a table: its kind's
/// [`Study::has_table`](crate::study::Study::has_table), decided from the spec alone.
pub fn has_table(spec: &Value) -> bool {
    crate::StudySpec::parse(spec.clone()).is_ok_and(|s| s.has_table())
}

/// The downloads of a study of this spec.
pub fn for_spec(spec: &Value) -> Downloads {
    Downloads {
        json: true,
        csv: has_table(spec),
        report: true,
    }
}

/// `{name or kind}-{short id}.{ext}`: the name made safe for a file name (letters,
/// digits, `-`, `_`, `.`; other characters become `_`, at most 60 of them).
pub fn filename(name: Option<&str>, kind: &str, id: &str, ext: &str) -> String {
    let base: String = name
        .map(str::trim)
        .filter(|n| !n.is_empty())
        .unwrap_or(kind)
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.') {
                c
            } else {
                '_'
            }
        })
        .take(60)
        .collect();
    let short: String = id.chars().take(8).collect();
    format!("{base}-{short}.{ext}")
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn csv_follows_the_kind() {
        assert!(has_table(&json!({"kind":"simulate","speed_mph":15})));
        assert!(!has_table(
            &json!({"kind":"simulate","speed_mph":15,"time_series":false})
        ));
        assert!(!has_table(&json!({"kind":"monte_carlo"})));
        // One speed: the response PSD is its table.
        assert!(has_table(&json!({"kind":"stochastic","speed_mph":17})));
        // A spec that does not parse offers nothing.
        assert!(!has_table(&json!({"kind":"simulate"})));
        assert!(has_table(
            &json!({"kind":"stochastic","speeds_mph":{"from":5,"to":6,"step":1}})
        ));
    }

    #[test]
    fn file_names_are_safe() {
        assert_eq!(
            filename(
                Some("Group 1 / optimum"),
                "optimize",
                "a0a54a12-1234",
                "csv"
            ),
            "Group_1___optimum-a0a54a12.csv"
        );
        assert_eq!(
            filename(None, "sweep", "0123456789", "json"),
            "sweep-01234567.json"
        );
    }
}
