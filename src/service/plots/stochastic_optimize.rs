//! The plots of a `stochastic_optimize` study: its history (drawn as `optimize`'s) and
//! the PSD before / after.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::axes::{color, convention, psd_chart, Res};
use super::data::Inputs;
use super::optimize::{draw_history, Evaluation};
use crate::study::stochastic::StochasticOptimizeResult;

pub(super) fn history(
    root: &DrawingArea<SVGBackend, Shift>,
    r: &StochasticOptimizeResult,
    _: &Inputs,
) -> Res {
    // Every design is feasible: an infeasible one scores +∞ and is left out.
    let rows: Vec<Evaluation> = r
        .history
        .iter()
        .map(|e| (e.evaluation as f64, e.objective, e.best_so_far, true))
        .collect();
    draw_history(root, None, &rows)
}

pub(super) fn psd_before_after(
    root: &DrawingArea<SVGBackend, Shift>,
    r: &StochasticOptimizeResult,
    _: &Inputs,
) -> Res {
    let (b, a) = (&r.before, &r.after);
    psd_chart(
        root,
        "psd_before_after",
        &b.omega_rad_s,
        vec![
            ("before (baseline)".into(), color(7), &b.rock_angle),
            ("after (optimized)".into(), color(0), &a.rock_angle),
        ],
        None,
        &convention(&b.convention),
    )
}
