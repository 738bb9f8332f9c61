//! The result of `kind: "optimize"` and its parts.

use std::collections::BTreeMap;

use serde::Serialize;

use crate::minimax::{Evaluation, OptMethod};
use crate::study::fleet::Criterion;
use crate::study::sweep::{NumericsSummary, SweepPoint};
use crate::uq::design::Sampling;

use super::Measure;

/// One objective evaluation of the history.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct HistoryRow {
    /// Evaluation number over the whole study (every start), from 1.
    pub evaluation: usize,
    pub start: usize,
    /// Evaluation number within its start, from 1 (`max_evaluations` caps it per start).
    pub evaluation_in_start: usize,
    #[serde(deserialize_with = "crate::study::nonfinite::inf")]
    pub objective: f64,
    #[serde(deserialize_with = "crate::study::nonfinite::inf")]
    pub best_so_far: f64,
    pub feasible: bool,
    #[serde(flatten)]
    pub params: BTreeMap<String, f64>,
}

/// Best design found.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct Best {
    pub params: BTreeMap<String, f64>,
    #[serde(deserialize_with = "crate::study::nonfinite::inf")]
    pub objective: f64,
}

/// Result of `kind: "optimize"`.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct OptimizeResult {
    pub method: OptMethod,
    pub objective_measure: Measure,
    pub best: Best,
    pub baseline: Best,
    #[serde(deserialize_with = "crate::study::nonfinite::inf")]
    pub baseline_objective: f64,
    #[serde(deserialize_with = "crate::study::nonfinite::nan")]
    pub reduction_pct: f64,
    pub evaluations: usize,
    pub stopped: String,
    pub history: Vec<HistoryRow>,
    pub before: Vec<SweepPoint>,
    pub after: Vec<SweepPoint>,
    /// Convergence verdicts of the reported sweeps (`before`, `after`).
    pub numerics: NumericsSummary,
    /// Convergence verdicts of every sweep the search evaluated (designs it passed through
    /// included).
    pub search_numerics: NumericsSummary,
    /// `objective: "fleet_exceedance"`: the fleet's exceedance per speed at the baseline
    /// and at the best design.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fleet: Option<FleetOutcome>,
    /// `objective: "worst_stable_amplitude"`: the response curves of the baseline and of
    /// the best design.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub curves: Option<super::CurveOutcomes>,
}

/// The fleets of the baseline and the best design.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct FleetOutcome {
    pub criterion: Criterion,
    pub samples: usize,
    pub sampling: Sampling,
    pub seed: u64,
    pub baseline: Vec<SpeedExceedance>,
    pub best: Vec<SpeedExceedance>,
}

/// A fleet's exceedance at one speed.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct SpeedExceedance {
    pub speed_mph: f64,
    pub p: f64,
    /// 95 % Wilson interval.
    pub ci: [f64; 2],
}

/// An evaluation of a search as its history reports it (the row of
/// `stochastic_optimize`; `optimize` adds whether the design was feasible).
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct EvaluationRow {
    /// Evaluation number over the whole study (every start), from 1.
    pub evaluation: usize,
    pub start: usize,
    /// Evaluation number within its start, from 1 (`max_evaluations` caps it per start).
    pub evaluation_in_start: usize,
    #[serde(deserialize_with = "crate::study::nonfinite::inf")]
    pub objective: f64,
    #[serde(deserialize_with = "crate::study::nonfinite::inf")]
    pub best_so_far: f64,
    #[serde(flatten)]
    pub params: BTreeMap<String, f64>,
}

impl EvaluationRow {
    pub(crate) fn with_feasible(self, feasible: bool) -> HistoryRow {
        HistoryRow {
            evaluation: self.evaluation,
            start: self.start,
            evaluation_in_start: self.evaluation_in_start,
            objective: self.objective,
            best_so_far: self.best_so_far,
            feasible,
            params: self.params,
        }
    }
}

/// The design `x` by variable name.
pub(crate) fn design_map(vars: &[(String, [f64; 2])], x: &[f64]) -> BTreeMap<String, f64> {
    vars.iter()
        .map(|(n, _)| n.clone())
        .zip(x.iter().copied())
        .collect()
}

/// The rows of a search's history, numbered over the whole study.
pub(crate) fn history_rows(
    history: &[Evaluation],
    vars: &[(String, [f64; 2])],
) -> Vec<EvaluationRow> {
    let mut best = f64::INFINITY;
    history
        .iter()
        .enumerate()
        .map(|(i, e)| EvaluationRow {
            evaluation: i + 1,
            start: e.start,
            evaluation_in_start: e.evaluation + 1,
            objective: e.objective,
            // The best over every start so far: each start's own restarts at its first
            // evaluation, which made the line wrap back across the plot.
            best_so_far: {
                best = best.min(e.best_so_far);
                best
            },
            params: design_map(vars, &e.x),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn summary() -> NumericsSummary {
        NumericsSummary {
            converged: true,
            points: 0,
            not_converged: 0,
            not_converged_speeds_mph: vec![],
            max_error_estimate: None,
        }
    }

    /// Every design of this search was infeasible: the objectives, the best so far and the
    /// best itself are +∞, written as `null`; decoding reads them back as +∞ and the
    /// document re-encodes to itself.
    #[test]
    fn a_result_with_a_null_objective_decodes() {
        let params = BTreeMap::from([("k_s".to_string(), 1.0e4)]);
        let row = HistoryRow {
            evaluation: 1,
            start: 0,
            evaluation_in_start: 1,
            objective: f64::INFINITY,
            best_so_far: f64::INFINITY,
            feasible: false,
            params: params.clone(),
        };
        let best = Best {
            params,
            objective: f64::INFINITY,
        };
        let r = OptimizeResult {
            method: OptMethod::default(),
            objective_measure: Measure::default(),
            best: best.clone(),
            baseline: best,
            baseline_objective: f64::INFINITY,
            reduction_pct: f64::NAN,
            evaluations: 1,
            stopped: "max_evaluations".into(),
            history: vec![row],
            before: vec![],
            after: vec![],
            numerics: summary(),
            search_numerics: summary(),
            fleet: None,
            curves: None,
        };
        let mut doc = serde_json::to_value(&r).unwrap();
        assert!(doc["best"]["objective"].is_null());
        assert!(doc["history"][0]["best_so_far"].is_null());
        // The stored document also carries what the run adds; decoding ignores it.
        doc["kind"] = "optimize".into();
        doc["warnings"] = serde_json::json!(["w"]);
        let back: OptimizeResult = crate::study::kind::decode("optimize", &doc).unwrap();
        assert_eq!(back.best.objective, f64::INFINITY);
        assert_eq!(back.history[0].objective, f64::INFINITY);
        assert_eq!(back.history[0].best_so_far, f64::INFINITY);
        assert_eq!(back.baseline_objective, f64::INFINITY);
        assert!(back.reduction_pct.is_nan());
        assert_eq!(back.history[0].params["k_s"], 1.0e4);
        assert_eq!(
            serde_json::to_string(&back).unwrap(),
            serde_json::to_string(&r).unwrap()
        );
    }

    #[test]
    fn a_document_of_another_shape_is_an_error_naming_the_member() {
        let doc = serde_json::json!({"history": [{"objective": "low"}]});
        let e = crate::study::kind::decode::<OptimizeResult>("optimize", &doc).unwrap_err();
        assert!(
            e.to_string()
                .contains("a `optimize` result does not decode"),
            "{e}"
        );
    }
}
