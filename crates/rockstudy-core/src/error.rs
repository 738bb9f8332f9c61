//! Typed errors of the library: spec validation (with JSON field paths) and study failures.

use serde::Serialize;

/// One invalid input field: the JSON path of the field and what is wrong with it.
#[derive(Debug, Clone, PartialEq, Serialize, schemars::JsonSchema)]
pub struct FieldError {
    /// JSON path of the offending field, e.g. `vehicle.m_c` or `speeds_mph.step`.
    pub field: String,
    /// Human-readable reason, naming the allowed range where there is one.
    pub message: String,
}

impl FieldError {
    pub fn new(field: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            message: message.into(),
        }
    }
}

/// Why a study spec was rejected.
#[derive(Debug, Clone, thiserror::Error)]
pub enum SpecError {
    /// The body is not JSON, or does not have the shape of a spec (wrong type, unknown field...).
    #[error("{}", format_errors(.0))]
    Malformed(Vec<FieldError>),
    /// The spec parsed but some values are out of range or inconsistent.
    #[error("{}", format_errors(.0))]
    Invalid(Vec<FieldError>),
}

impl SpecError {
    /// The field errors carried by this error.
    pub fn fields(&self) -> &[FieldError] {
        match self {
            SpecError::Malformed(v) | SpecError::Invalid(v) => v,
        }
    }
}

fn format_errors(errors: &[FieldError]) -> String {
    errors
        .iter()
        .map(|e| format!("{}: {}", e.field, e.message))
        .collect::<Vec<_>>()
        .join("; ")
}

/// Why a (valid) study did not produce a result.
#[derive(Debug, Clone, thiserror::Error)]
pub enum StudyError {
    /// The caller raised the cancel flag.
    #[error("cancelled")]
    Cancelled,
    /// The numerical solution failed (e.g. the adaptive step size collapsed, a state blew up).
    #[error("numerical failure: {0}")]
    Numerical(String),
    /// A broken contract between the parts of a run, not a verdict on its inputs: an
    /// executor (the cluster behind it) answered a batch with outputs that do not match
    /// its tasks, or a result could not be encoded. It fails the study; an optimizer never
    /// scores it as an infeasible design (only [`StudyError::Numerical`] is).
    #[error("internal error: {0}")]
    Internal(String),
    /// The spec is valid JSON but the study cannot be run with it.
    #[error("invalid spec: {0}")]
    Spec(#[from] SpecError),
    /// Work done elsewhere failed (a task on another node, or the queue holding it); the
    /// message is that failure's own, so a fanned-out study fails with the same text as a
    /// local run.
    #[error("{0}")]
    Remote(String),
}

/// Numbers longer than 24 characters in `msg` in scientific notation: an f64 prints in
/// full, so `1e300` would otherwise be 301 digits in a range error.
pub fn compact_numbers(msg: &str) -> String {
    let mut out = String::with_capacity(msg.len());
    let mut token = String::new();
    let flush = |token: &mut String, out: &mut String| {
        match token.parse::<f64>() {
            Ok(x) if token.len() > 24 && x.is_finite() => out.push_str(&format!("{x:e}")),
            _ => out.push_str(token),
        }
        token.clear();
    };
    for c in msg.chars() {
        if c.is_ascii_digit() || (c == '.' && !token.is_empty()) {
            token.push(c);
        } else {
            flush(&mut token, &mut out);
            out.push(c);
        }
    }
    flush(&mut token, &mut out);
    out
}

/// Collects field errors while validating.
#[derive(Debug, Default)]
pub struct Validator {
    errors: Vec<FieldError>,
    prefix: Vec<String>,
}

impl Validator {
    pub fn new() -> Self {
        Self::default()
    }

    /// Run `f` with `name` appended to the field path.
    pub fn nested(&mut self, name: &str, f: impl FnOnce(&mut Validator)) {
        self.prefix.push(name.to_string());
        f(self);
        self.prefix.pop();
    }

    fn path(&self, field: &str) -> String {
        let mut p = self.prefix.join(".");
        if !field.is_empty() {
            if !p.is_empty() {
                p.push('.');
            }
            p.push_str(field);
        }
        p
    }

    pub fn error(&mut self, field: &str, message: impl Into<String>) {
        let path = self.path(field);
        self.errors
            .push(FieldError::new(path, compact_numbers(&message.into())));
    }

    /// `value` must be finite and > 0.
    pub fn positive(&mut self, field: &str, value: f64) {
        if !(value.is_finite() && value > 0.0) {
            self.error(field, format!("must be a finite number > 0, got {value}"));
        }
    }

    /// `value` must be finite and >= 0.
    pub fn non_negative(&mut self, field: &str, value: f64) {
        if !(value.is_finite() && value >= 0.0) {
            self.error(field, format!("must be a finite number >= 0, got {value}"));
        }
    }

    /// `value` must lie in `[lo, hi]`.
    pub fn range(&mut self, field: &str, value: f64, lo: f64, hi: f64) {
        if !(value.is_finite() && value >= lo && value <= hi) {
            self.error(field, format!("must be between {lo} and {hi}, got {value}"));
        }
    }

    /// True while no error has been recorded.
    pub fn is_empty_so_far(&self) -> bool {
        self.errors.is_empty()
    }

    pub fn finish(self) -> Result<(), SpecError> {
        if self.errors.is_empty() {
            Ok(())
        } else {
            Err(SpecError::Invalid(self.errors))
        }
    }

    pub fn into_errors(self) -> Vec<FieldError> {
        self.errors
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn huge_and_tiny_numbers_print_compactly_and_ordinary_ones_unchanged() {
        let mut v = Validator::new();
        v.range("speed_mph", 1e300, 0.5, 150.0);
        v.range("duration_s", -1e-300, 0.01, 600.0);
        v.range("x", 12345678901234567890.0, 0.5, 150.5);
        let e = v.into_errors();
        assert_eq!(e[0].message, "must be between 0.5 and 150, got 1e300");
        assert_eq!(e[1].message, "must be between 0.01 and 600, got -1e-300");
        assert_eq!(
            e[2].message,
            "must be between 0.5 and 150.5, got 12345678901234567000"
        );
        assert_eq!(compact_numbers("a 1.5. b"), "a 1.5. b");
    }
}
