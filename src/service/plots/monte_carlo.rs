//! The plot of a `monte_carlo` study: the Welch PSD with its 95 % band beside the
//! linearization's.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::axes::{color, convention, psd_chart, Res};
use super::data::Inputs;
use crate::study::monte_carlo::MonteCarloResult;

pub(super) fn psd_comparison(
    root: &DrawingArea<SVGBackend, Shift>,
    r: &MonteCarloResult,
    _: &Inputs,
) -> Res {
    let p = &r.psd;
    let n = r.realizations;
    psd_chart(
        root,
        "psd_comparison",
        &p.omega_rad_s,
        vec![
            (
                format!("Monte Carlo ({n} realizations, Welch)"),
                color(0),
                &p.monte_carlo,
            ),
            (
                "statistical linearization".into(),
                color(1),
                &p.linearization,
            ),
        ],
        Some((&p.ci95_lo, &p.ci95_hi)),
        &convention(&p.convention),
    )
}
