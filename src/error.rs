//! Typed errors of the library: spec validation (with JSON field paths) and study failures.

use serde::Serialize;

/// One invalid input field: the JSON path of the field and what is wrong with it.
#[derive(Debug, Clone, PartialEq, Serialize)]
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
    /// The spec is valid JSON but the study cannot be run with it.
    #[error("invalid spec: {0}")]
    Spec(#[from] SpecError),
    /// Work done elsewhere failed (a task on another node, or the queue holding it); the
    /// message is that failure's own, so a fanned-out study fails with the same text as a
    /// local run.
    #[error("{0}")]
    Remote(String),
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
        self.errors.push(FieldError::new(path, message));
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
