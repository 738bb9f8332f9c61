//! The plot of a `periodic_response` study: the response curve over speed — stable orbits
//! solid, unstable dashed, bifurcations marked, the worst stable response ringed; the
//! severe branch and the middle branch's saddles (crosses: found speed by speed, the
//! speeds edge tracking missed left out) in their own colours.

use plotters::coord::Shift;
use plotters::prelude::*;
use serde_json::Value;

use super::axes::{color, criterion_line, legend, legend_line, range, speed_chart, Res, FONT};
use super::data::{arr, criteria, missing, num};

/// Runs of consecutive points of equal stability: (stable, points).
pub(super) fn runs(points: &[Value]) -> Vec<(bool, Vec<(f64, f64)>)> {
    let mut out: Vec<(bool, Vec<(f64, f64)>)> = Vec::new();
    for p in points {
        let (Some(s), Some(a)) = (num(p, "speed_mph"), num(p, "max_abs_rock_angle_deg")) else {
            continue;
        };
        let stable = p.get("stable").and_then(Value::as_bool).unwrap_or(false);
        match out.last_mut() {
            Some((st, xy)) if *st == stable => xy.push((s, a)),
            Some((_, xy)) => {
                // Start the new run at the last point, so the curve stays connected.
                let last = xy.last().copied();
                out.push((stable, last.into_iter().chain([(s, a)]).collect()));
            }
            None => out.push((stable, vec![(s, a)])),
        }
    }
    out
}

pub(super) fn response_curve(root: &DrawingArea<SVGBackend, Shift>, r: &Value) -> Res {
    let branches = arr(r, "branches");
    let all: Vec<(f64, f64)> = branches
        .iter()
        .flat_map(|b| arr(b, "points"))
        .filter_map(|p| Some((num(p, "speed_mph")?, num(p, "max_abs_rock_angle_deg")?)))
        .collect();
    if all.is_empty() {
        return Err(missing("response curve points"));
    }
    let limits = criteria(r);
    let x = range(all.iter().map(|p| p.0), false);
    let y = range(all.iter().map(|p| p.1), true);
    let mut chart = speed_chart(
        root,
        "response_curve",
        x,
        y,
        "max |θc| of the orbit [deg]",
        None,
    )?;
    // Half the peak-to-peak limit: the amplitude of a symmetric orbit at the limit.
    if limits.roll_p2p_deg / 2.0 <= y.1 {
        criterion_line(
            &mut chart,
            x,
            limits.roll_p2p_deg / 2.0,
            format!("½ × {} ° p-p criterion", limits.roll_p2p_deg),
        )?;
    }
    let (mut stable_labelled, mut unstable_labelled) = (false, false);
    let (mut severe_labelled, mut middle_labelled) = (false, false);
    for b in branches {
        let locked = b.get("friction_locked").and_then(Value::as_bool) == Some(true);
        let dir = b.get("direction").and_then(Value::as_str).unwrap_or("");
        // The severe branch and the unstable middle branch (edge tracking) in their own
        // colours: the curve is drawn branch by branch, not as one line.
        let c = match dir {
            _ if locked => color(7),
            "severe" => color(4),
            "middle" => color(3),
            _ => color(0),
        };
        if dir == "middle" && !middle_labelled {
            middle_labelled = true;
            let xy: Vec<(f64, f64)> = arr(b, "points")
                .iter()
                .filter_map(|p| Some((num(p, "speed_mph")?, num(p, "max_abs_rock_angle_deg")?)))
                .collect();
            chart
                .draw_series(
                    xy.into_iter()
                        .map(move |p| Cross::new(p, 4, c.stroke_width(2))),
                )?
                .label("unstable middle branch (edge tracking)")
                .legend(move |(x0, y0)| Cross::new((x0 + 10, y0), 4, c.stroke_width(2)));
        } else if dir == "middle" {
            let xy: Vec<(f64, f64)> = arr(b, "points")
                .iter()
                .filter_map(|p| Some((num(p, "speed_mph")?, num(p, "max_abs_rock_angle_deg")?)))
                .collect();
            chart.draw_series(
                xy.into_iter()
                    .map(move |p| Cross::new(p, 4, c.stroke_width(2))),
            )?;
        }
        if dir == "severe" && !severe_labelled {
            severe_labelled = true;
            chart
                .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())?
                .label("severe branch")
                .legend(legend_line(c));
        }
        for (stable, xy) in runs(arr(b, "points")) {
            let style = c.stroke_width(if stable { 3 } else { 2 });
            let s = if stable {
                chart.draw_series(LineSeries::new(xy, style))?
            } else {
                chart.draw_series(DashedLineSeries::new(xy, 7, 5, style))?
            };
            if stable && !stable_labelled {
                s.label("stable orbits").legend(legend_line(c));
                stable_labelled = true;
            } else if !stable && !unstable_labelled {
                s.label("unstable orbits (dashed)").legend(move |(x0, y0)| {
                    PathElement::new(vec![(x0, y0), (x0 + 8, y0)], c.stroke_width(2))
                });
                unstable_labelled = true;
            }
        }
    }
    for (k, bif) in arr(r, "bifurcations").iter().enumerate() {
        let (Some(s), Some(a)) = (num(bif, "speed_mph"), num(bif, "max_abs_rock_angle_deg")) else {
            continue;
        };
        let kind = bif.get("type").and_then(Value::as_str).unwrap_or("?");
        let c = color(1 + (k % 3));
        chart
            .draw_series(std::iter::once(TriangleMarker::new((s, a), 7, c.filled())))?
            .label(format!("{} at {s:.2} mph", kind.replace('_', " ")))
            .legend(move |(x0, y0)| TriangleMarker::new((x0 + 10, y0), 5, c.filled()));
    }
    if let Some(w) = r.get("worst_stable").filter(|w| w.is_object()) {
        if let (Some(s), Some(a)) = (num(w, "speed_mph"), num(w, "max_abs_rock_angle_deg")) {
            chart
                .draw_series(std::iter::once(Circle::new((s, a), 8, RED.stroke_width(2))))?
                .label(format!("worst stable {a:.2}° at {s:.1} mph"))
                .legend(|(x0, y0)| Circle::new((x0 + 10, y0), 5, RED.stroke_width(2)));
        }
    }
    legend!(chart, SeriesLabelPosition::UpperLeft)
}
