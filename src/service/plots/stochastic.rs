//! The plots of a `stochastic` study: the rock-angle PSD at one speed, or RMS vs speed.

use plotters::coord::Shift;
use plotters::prelude::*;
use serde_json::Value;

use super::axes::{
    color, convention, legend, legend_line, psd_chart, range, speed_chart, Res, FONT,
};
use super::data::{arr, missing, num, nums};

pub(super) fn psd(root: &DrawingArea<SVGBackend, Shift>, r: &Value) -> Res {
    let p = r.get("psd").ok_or_else(|| missing("psd"))?;
    let omega = nums(p, "omega_rad_s");
    let label = match num(r, "speed_mph") {
        Some(s) => format!("rock angle θc at {s} mph (linearization)"),
        None => "rock angle θc".to_string(),
    };
    psd_chart(
        root,
        "psd",
        &omega,
        vec![(label, color(0), nums(p, "rock_angle"))],
        None,
        &convention(p),
    )
}

pub(super) fn rms_vs_speed(root: &DrawingArea<SVGBackend, Shift>, r: &Value) -> Res {
    let pts = arr(r, "points");
    let xy: Vec<(f64, f64)> = pts
        .iter()
        .filter_map(|p| Some((num(p, "speed_mph")?, num(p, "rms_rock_angle_deg")?)))
        .collect();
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
