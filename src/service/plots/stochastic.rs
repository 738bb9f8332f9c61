//! The plots of a `stochastic` study: the rock-angle PSD at one speed, or RMS vs speed.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::axes::{
    color, convention, legend, legend_line, psd_chart, range, speed_chart, Res, FONT,
};
use super::data::{finite_xy, missing, Inputs};
use crate::study::stochastic::StochasticResult;

pub(super) fn psd(root: &DrawingArea<SVGBackend, Shift>, r: &StochasticResult, _: &Inputs) -> Res {
    let p = r.psd.as_ref().ok_or_else(|| missing("psd"))?;
    let label = match r.speed().filter(|s| s.is_finite()) {
        Some(s) => format!("rock angle θc at {s} mph (linearization)"),
        None => "rock angle θc".to_string(),
    };
    psd_chart(
        root,
        "psd",
        &p.omega_rad_s,
        vec![(label, color(0), &p.rock_angle)],
        None,
        &convention(&p.convention),
    )
}

pub(super) fn rms_vs_speed(
    root: &DrawingArea<SVGBackend, Shift>,
    r: &StochasticResult,
    _: &Inputs,
) -> Res {
    let pts = r.points.as_deref().unwrap_or_default();
    let xy = finite_xy(pts.iter().map(|p| (p.speed_mph, p.rms_rock_angle_deg)));
    if xy.is_empty() {
        return Err(missing("points"));
    }
    let x = range(xy.iter().map(|p| p.0), false);
    let y = range(xy.iter().map(|p| p.1), true);
    let mut chart = speed_chart(root, "rms_vs_speed", x, y, "RMS θc [deg]", None)?;
    chart
        .draw_series(LineSeries::new(xy.clone(), color(0).stroke_width(2)))?
        .label("RMS rock angle (statistical linearization)")
        .legend(legend_line(color(0)));
    chart.draw_series(xy.iter().map(|&p| Circle::new(p, 3, color(0).filled())))?;
    legend!(chart, SeriesLabelPosition::UpperLeft)
}
