//! The plot of a `periodic_response` study: the response curve over speed — stable orbits
//! solid, unstable dashed, bifurcations marked, the worst stable response ringed; the
//! severe branch and the middle branch's saddles (crosses: found speed by speed, the
//! speeds edge tracking missed left out) in their own colours.

use crate::periodic::Direction;
use crate::study::periodic::{PeriodicResult, ResponsePoint};
use plotters::coord::Shift;
use plotters::prelude::*;

use super::axes::{color, criterion_line, legend, legend_line, range, speed_chart, Res, FONT};
use super::data::{finite, missing, tag, Inputs};

/// (speed, max |θc|) of the drawable points of a branch.
fn xy(points: &[ResponsePoint]) -> Vec<(f64, f64)> {
    points
        .iter()
        .map(|p| (p.speed_mph, p.max_abs_rock_angle_deg))
        .filter(finite)
        .collect()
}

/// Runs of consecutive points of equal stability: (stable, points); a point that cannot
/// be drawn is left out.
pub(super) fn runs(points: &[ResponsePoint]) -> Vec<(bool, Vec<(f64, f64)>)> {
    let mut out: Vec<(bool, Vec<(f64, f64)>)> = Vec::new();
    for p in points {
        let (s, a) = (p.speed_mph, p.max_abs_rock_angle_deg);
        if !finite(&(s, a)) {
            continue;
        }
        let stable = p.stable;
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

pub(super) fn response_curve(
    root: &DrawingArea<SVGBackend, Shift>,
    r: &PeriodicResult,
    i: &Inputs,
) -> Res {
    let branches = &r.branches;
    let all: Vec<(f64, f64)> = branches.iter().flat_map(|b| xy(&b.points)).collect();
    if all.is_empty() {
        return Err(missing("response curve points"));
    }
    let limits = i.limits;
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
        let locked = b.friction_locked;
        let dir = b.direction;
        // The severe branch and the unstable middle branch (edge tracking) in their own
        // colours: the curve is drawn branch by branch, not as one line.
        let c = match dir {
            _ if locked => color(7),
            Direction::Severe => color(4),
            Direction::Middle => color(3),
            _ => color(0),
        };
        if dir == Direction::Middle && !middle_labelled {
            middle_labelled = true;
            chart
                .draw_series(
                    xy(&b.points)
                        .into_iter()
                        .map(move |p| Cross::new(p, 4, c.stroke_width(2))),
                )?
                .label("unstable middle branch (edge tracking)")
                .legend(move |(x0, y0)| Cross::new((x0 + 10, y0), 4, c.stroke_width(2)));
        } else if dir == Direction::Middle {
            chart.draw_series(
                xy(&b.points)
                    .into_iter()
                    .map(move |p| Cross::new(p, 4, c.stroke_width(2))),
            )?;
        }
        if dir == Direction::Severe && !severe_labelled {
            severe_labelled = true;
            chart
                .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())?
                .label("severe branch")
                .legend(legend_line(c));
        }
        for (stable, xy) in runs(&b.points) {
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
    for (k, bif) in r.bifurcations.iter().enumerate() {
        let (s, a) = (bif.speed_mph, bif.max_abs_rock_angle_deg);
        if !finite(&(s, a)) {
            continue;
        }
        let kind = tag(&bif.kind);
        let c = color(1 + (k % 3));
        chart
            .draw_series(std::iter::once(TriangleMarker::new((s, a), 7, c.filled())))?
            .label(format!("{} at {s:.2} mph", kind.replace('_', " ")))
            .legend(move |(x0, y0)| TriangleMarker::new((x0 + 10, y0), 5, c.filled()));
    }
    if let Some(w) = &r.worst_stable {
        let (s, a) = (w.speed_mph, w.max_abs_rock_angle_deg);
        if finite(&(s, a)) {
            chart
                .draw_series(std::iter::once(Circle::new((s, a), 8, RED.stroke_width(2))))?
                .label(format!("worst stable {a:.2}° at {s:.1} mph"))
                .legend(|(x0, y0)| Circle::new((x0 + 10, y0), 5, RED.stroke_width(2)));
        }
    }
    legend!(chart, SeriesLabelPosition::UpperLeft)
}
