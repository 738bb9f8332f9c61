//! The plot of a `monte_carlo` study: the Welch PSD with its 95 % band beside the
//! linearization's.

use plotters::coord::Shift;
use plotters::prelude::*;
use serde_json::Value;

use super::axes::{color, convention, psd_chart, Res};
use super::data::{missing, num, nums};

pub(super) fn psd_comparison(root: &DrawingArea<SVGBackend, Shift>, r: &Value) -> Res {
    let p = r.get("psd").ok_or_else(|| missing("psd"))?;
    let omega = nums(p, "omega_rad_s");
    let lo = nums(p, "ci95_lo");
    let hi = nums(p, "ci95_hi");
    let n = num(r, "realizations").unwrap_or(0.0);
    psd_chart(
        root,
        "psd_comparison",
        &omega,
        vec![
            (
                format!("Monte Carlo ({n} realizations, Welch)"),
                color(0),
                nums(p, "monte_carlo"),
            ),
            (
                "statistical linearization".into(),
                color(1),
                nums(p, "linearization"),
            ),
        ],
        Some((&lo, &hi)),
        &convention(p),
    )
}
