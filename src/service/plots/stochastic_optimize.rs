//! The plot of a `stochastic_optimize` study besides its history: the PSD before / after.

use plotters::coord::Shift;
use plotters::prelude::*;
use serde_json::Value;

use super::axes::{color, convention, psd_chart, Res};
use super::data::{missing, nums};

pub(super) fn psd_before_after(root: &DrawingArea<SVGBackend, Shift>, r: &Value) -> Res {
    let b = r.get("before").ok_or_else(|| missing("before"))?;
    let a = r.get("after").ok_or_else(|| missing("after"))?;
    let omega = nums(b, "omega_rad_s");
    psd_chart(
        root,
        "psd_before_after",
        &omega,
        vec![
            ("before (baseline)".into(), color(7), nums(b, "rock_angle")),
            ("after (optimized)".into(), color(0), nums(a, "rock_angle")),
        ],
        None,
        &convention(b),
    )
}
