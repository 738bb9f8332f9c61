//! The plots of a `fleet` study: probability of exceeding each criterion vs speed with its
//! 95 % band, and the fleet's roll quantile band vs speed with the roll criterion.

use plotters::coord::Shift;
use plotters::prelude::*;
use serde_json::Value;

use super::axes::{
    color, criterion_line, legend, legend_box, legend_line, range, speed_chart, Res, FONT,
};
use super::data::{arr, criteria, missing, num};

type Xys = Vec<(f64, f64)>;

/// (speed, %) of `points[*].key` and of the two ends of `points[*].key_ci`.
fn series(points: &[Value], key: &str) -> (Xys, Xys, Xys) {
    let (mut mid, mut lo, mut hi) = (Vec::new(), Vec::new(), Vec::new());
    for p in points {
        let Some(s) = num(p, "speed_mph") else {
            continue;
        };
        if let Some(v) = num(p, key) {
            mid.push((s, 100.0 * v));
        }
        if let Some(ci) = p.get(format!("{key}_ci")).and_then(Value::as_array) {
            if let (Some(a), Some(b)) = (
                ci.first().and_then(Value::as_f64),
                ci.get(1).and_then(Value::as_f64),
            ) {
                lo.push((s, 100.0 * a));
                hi.push((s, 100.0 * b));
            }
        }
    }
    (mid, lo, hi)
}

fn band(lo: &[(f64, f64)], hi: &[(f64, f64)]) -> Vec<(f64, f64)> {
    hi.iter().copied().chain(lo.iter().rev().copied()).collect()
}

pub(super) fn exceedance(root: &DrawingArea<SVGBackend, Shift>, r: &Value) -> Res {
    let points = arr(r, "points");
    if points.is_empty() {
        return Err(missing("fleet points"));
    }
    let limits = criteria(r);
    let x = range(points.iter().filter_map(|p| num(p, "speed_mph")), false);
    let mut chart = speed_chart(
        root,
        "exceedance",
        x,
        (0.0, 105.0),
        "cars exceeding the criterion [%]",
        None,
    )?;
    for (i, (key, label)) in [
        (
            "p_roll_exceed",
            format!("roll > {} ° peak to peak", limits.roll_p2p_deg),
        ),
        (
            "p_wheel_load_exceed",
            format!(
                "wheel load < {} % of static",
                100.0 * limits.wheel_load_fraction
            ),
        ),
    ]
    .into_iter()
    .enumerate()
    {
        let c = color(i);
        let (mid, lo, hi) = series(points, key);
        chart
            .draw_series(std::iter::once(Polygon::new(
                band(&lo, &hi),
                c.mix(0.18).filled(),
            )))?
            .label(format!(
                "95 % interval ({})",
                if i == 0 { "roll" } else { "wheel load" }
            ))
            .legend(legend_box(c.mix(0.18)));
        chart
            .draw_series(LineSeries::new(mid.clone(), c.stroke_width(2)))?
            .label(label)
            .legend(legend_line(c));
        chart.draw_series(mid.iter().map(|&p| Circle::new(p, 3, c.filled())))?;
    }
    if let Some(h) = r.get("highest_risk") {
        if let (Some(s), Some(p)) = (num(h, "speed_mph"), num(h, "p")) {
            chart
                .draw_series(std::iter::once(Circle::new(
                    (s, 100.0 * p),
                    7,
                    RED.stroke_width(2),
                )))?
                .label(format!("highest risk {:.1} % at {s:.1} mph", 100.0 * p))
                .legend(|(x0, y0)| Circle::new((x0 + 10, y0), 5, RED.stroke_width(2)));
        }
    }
    // The subset-simulation estimate is of the whole range (a car exceeding at some
    // speed), often far below what the fleet's own cars resolve: a level with its value.
    if let Some(re) = r.get("rare_event") {
        if let (Some(p), Some(cv)) = (num(re, "p"), num(re, "cv")) {
            let what = match re.get("criterion").and_then(Value::as_str) {
                Some("wheel_load") => "wheel load",
                _ => "roll",
            };
            let c = RGBColor(90, 90, 90);
            chart
                .draw_series(DashedLineSeries::new(
                    vec![(x.0, 100.0 * p), (x.1, 100.0 * p)],
                    4,
                    4,
                    c.stroke_width(2),
                ))?
                .label(format!(
                    "subset simulation: P({what} exceeded at some speed) = {p:.2e} (cv {cv:.2})"
                ))
                .legend(move |(x0, y0)| {
                    PathElement::new(vec![(x0, y0), (x0 + 20, y0)], c.stroke_width(2))
                });
        }
    }
    legend!(chart, SeriesLabelPosition::UpperLeft)
}

pub(super) fn fleet_quantiles(root: &DrawingArea<SVGBackend, Shift>, r: &Value) -> Res {
    let points = arr(r, "points");
    let q = |p: &Value, k: &str| p.get("roll_p2p_quantiles_deg").and_then(|q| num(q, k));
    let pick = |k: &str| -> Vec<(f64, f64)> {
        points
            .iter()
            .filter_map(|p| Some((num(p, "speed_mph")?, q(p, k)?)))
            .collect()
    };
    let (p05, p50, p95) = (pick("p05"), pick("p50"), pick("p95"));
    if p50.is_empty() {
        return Err(missing("fleet quantiles"));
    }
    let limits = criteria(r);
    let x = range(p50.iter().map(|p| p.0), false);
    let y = range(
        p95.iter()
            .chain(p05.iter())
            .map(|p| p.1)
            .chain([limits.roll_p2p_deg]),
        true,
    );
    let mut chart = speed_chart(
        root,
        "fleet_quantiles",
        x,
        y,
        "roll θc peak to peak [deg]",
        None,
    )?;
    let c = color(0);
    chart
        .draw_series(std::iter::once(Polygon::new(
            band(&p05, &p95),
            c.mix(0.2).filled(),
        )))?
        .label("5–95 % of the fleet")
        .legend(legend_box(c.mix(0.2)));
    chart
        .draw_series(LineSeries::new(p50, c.stroke_width(2)))?
        .label("median car")
        .legend(legend_line(c));
    criterion_line(
        &mut chart,
        x,
        limits.roll_p2p_deg,
        format!("criterion: {} ° peak to peak", limits.roll_p2p_deg),
    )?;
    legend!(chart, SeriesLabelPosition::UpperLeft)
}
