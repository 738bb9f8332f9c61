//! The plots of a `sweep` study: roll vs speed with the roll criterion (both branches of a
//! steady-state sweep, its hysteresis band shaded), the up/down branches with their jumps,
//! and the minimum wheel load vs speed with the wheel-load criterion.

use crate::study::sweep::{SweepPoint, SweepResult};
use plotters::coord::Shift;
use plotters::prelude::*;

use super::axes::{
    color, criterion_line, legend, legend_box, legend_line, range, speed_chart, Res, FONT,
};
use super::data::{finite, missing, omega_per_mph, sweep_xy, xy_of, Inputs};

/// A branch's label with its max |θc| and peak-to-peak curves.
type Curves<'a> = (&'a str, Vec<(f64, f64)>, Vec<(f64, f64)>);

/// The branches of a sweep result: (label, points); one unlabelled for a transient one.
fn branches_of(r: &SweepResult) -> Vec<(&'static str, &[SweepPoint])> {
    match &r.branches {
        Some(b) => vec![("up", &b.up), ("down", &b.down)],
        None => vec![("", &r.points)],
    }
}

/// Shade the hysteresis band of a steady-state sweep.
fn hysteresis<DB: DrawingBackend>(
    chart: &mut ChartContext<'_, DB, super::axes::Xy>,
    r: &SweepResult,
    y: (f64, f64),
) -> Res
where
    DB::ErrorType: 'static,
{
    if let Some([a, b]) = r.hysteresis_mph.filter(|[a, b]| finite(&(*a, *b))) {
        let c = RGBColor(255, 200, 0).mix(0.18);
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(a, y.0), (b, y.1)],
                c.filled(),
            )))?
            .label(format!("hysteresis {a:.1}–{b:.1} mph (two responses)"))
            .legend(legend_box(c));
    }
    Ok(())
}

pub(super) fn sweep(root: &DrawingArea<SVGBackend, Shift>, r: &SweepResult, i: &Inputs) -> Res {
    let limits = i.limits;
    let branches = branches_of(r);
    let series: Vec<Curves> = branches
        .iter()
        .map(|(label, pts)| {
            (
                *label,
                sweep_xy(pts),
                xy_of(pts, |p| p.peak_to_peak_rock_angle_deg),
            )
        })
        .collect();
    if series.iter().all(|s| s.1.is_empty()) {
        return Err(missing("sweep points"));
    }
    let all = series
        .iter()
        .flat_map(|s| s.1.iter().chain(s.2.iter()))
        .copied();
    let x = range(all.clone().map(|p| p.0), false);
    let y = range(
        all.map(|p| p.1).chain(std::iter::once(limits.roll_p2p_deg)),
        true,
    );
    let mut chart = speed_chart(
        root,
        "sweep",
        x,
        y,
        "roll θc [deg]",
        omega_per_mph(branches[0].1),
    )?;
    hysteresis(&mut chart, r, y)?;
    criterion_line(
        &mut chart,
        x,
        limits.roll_p2p_deg,
        format!("criterion: {} ° peak to peak", limits.roll_p2p_deg),
    )?;
    for (i, (label, amp, p2p)) in series.iter().enumerate() {
        let c = color(i);
        let name = if label.is_empty() {
            String::new()
        } else {
            format!(" ({label})")
        };
        chart
            .draw_series(LineSeries::new(amp.clone(), c.stroke_width(2)))?
            .label(format!("max |θc|{name}"))
            .legend(legend_line(c));
        chart.draw_series(amp.iter().map(|&p| Circle::new(p, 3, c.filled())))?;
        chart
            .draw_series(DashedLineSeries::new(p2p.clone(), 6, 4, c.stroke_width(2)))?
            .label(format!("θc peak to peak{name}"))
            .legend(move |(x0, y0)| {
                PathElement::new(vec![(x0, y0), (x0 + 8, y0)], c.stroke_width(2))
            });
        // Points that fail the roll criterion, where they fail.
        chart.draw_series(
            p2p.iter()
                .filter(|p| p.1 > limits.roll_p2p_deg)
                .map(|&p| Cross::new(p, 6, RED.stroke_width(2))),
        )?;
    }
    let (s, d) = (r.peak.speed_mph, r.peak.max_abs_rock_angle_deg);
    if finite(&(s, d)) {
        chart
            .draw_series(std::iter::once(Circle::new((s, d), 7, RED.stroke_width(2))))?
            .label(format!("peak {d:.2}° at {s:.1} mph"))
            .legend(|(x, y)| Circle::new((x + 10, y), 5, RED.stroke_width(2)));
    }
    legend!(chart, SeriesLabelPosition::UpperLeft)
}

pub(super) fn wheel_load(
    root: &DrawingArea<SVGBackend, Shift>,
    r: &SweepResult,
    i: &Inputs,
) -> Res {
    let limits = i.limits;
    let branches = branches_of(r);
    let series: Vec<(&str, Vec<(f64, f64)>)> = branches
        .iter()
        .map(|(label, pts)| (*label, xy_of(pts, |p| 100.0 * p.min_wheel_load_fraction)))
        .collect();
    if series.iter().all(|s| s.1.is_empty()) {
        return Err(missing("sweep points"));
    }
    let all = series.iter().flat_map(|s| s.1.iter()).copied();
    let x = range(all.clone().map(|p| p.0), false);
    let limit_pct = 100.0 * limits.wheel_load_fraction;
    let y = range(all.map(|p| p.1).chain([limit_pct, 100.0, 0.0]), true);
    let mut chart = speed_chart(
        root,
        "wheel_load",
        x,
        y,
        "minimum wheel load [% of static]",
        omega_per_mph(branches[0].1),
    )?;
    hysteresis(&mut chart, r, y)?;
    criterion_line(
        &mut chart,
        x,
        limit_pct,
        format!("criterion: {limit_pct} % of static"),
    )?;
    for (i, (label, xy)) in series.iter().enumerate() {
        let c = color(i);
        let name = if label.is_empty() {
            "min wheel load".to_string()
        } else {
            format!("min wheel load ({label})")
        };
        chart
            .draw_series(LineSeries::new(xy.clone(), c.stroke_width(2)))?
            .label(name)
            .legend(legend_line(c));
        chart.draw_series(xy.iter().map(|&p| Circle::new(p, 3, c.filled())))?;
        chart.draw_series(
            xy.iter()
                .filter(|p| p.1 < limit_pct)
                .map(|&p| Cross::new(p, 6, RED.stroke_width(2))),
        )?;
    }
    legend!(chart, SeriesLabelPosition::LowerLeft)
}

pub(super) fn branches(root: &DrawingArea<SVGBackend, Shift>, r: &SweepResult, i: &Inputs) -> Res {
    let b = r.branches.as_ref().ok_or_else(|| missing("branches"))?;
    let up = sweep_xy(&b.up);
    let down = sweep_xy(&b.down);
    let all = up.iter().chain(down.iter());
    let x = range(all.clone().map(|p| p.0), false);
    let y = range(all.map(|p| p.1), true);
    let mut chart = speed_chart(
        root,
        "branches",
        x,
        y,
        "steady-state max |θc| [deg]",
        omega_per_mph(&b.up),
    )?;
    hysteresis(&mut chart, r, y)?;
    chart
        .draw_series(LineSeries::new(up.clone(), color(0).stroke_width(2)))?
        .label("up (increasing speed)")
        .legend(legend_line(color(0)));
    chart.draw_series(up.iter().map(|&p| Circle::new(p, 3, color(0).filled())))?;
    chart
        .draw_series(LineSeries::new(down.clone(), color(1).stroke_width(2)))?
        .label("down (decreasing speed)")
        .legend(legend_line(color(1)));
    chart.draw_series(
        down.iter()
            .map(|&p| TriangleMarker::new(p, 4, color(1).filled())),
    )?;
    // Points that fail the roll criterion (their peak to peak over the limit).
    let limit = i.limits.roll_p2p_deg;
    let failing: Vec<(f64, f64)> =
        b.up.iter()
            .chain(&b.down)
            .filter(|p| p.peak_to_peak_rock_angle_deg > limit)
            .map(|p| (p.speed_mph, p.max_abs_rock_angle_deg))
            .filter(finite)
            .collect();
    if !failing.is_empty() {
        chart
            .draw_series(
                failing
                    .into_iter()
                    .map(|p| Cross::new(p, 6, RED.stroke_width(2))),
            )?
            .label(format!("fails the roll criterion ({limit} ° p-p)"))
            .legend(|(x, y)| Cross::new((x + 10, y), 5, RED.stroke_width(2)));
    }
    let mut first = true;
    for j in &r.jumps {
        let (a, b2, da, db) = (j.from_speed_mph, j.to_speed_mph, j.from_deg, j.to_deg);
        if !finite(&(a, da)) || !finite(&(b2, db)) {
            continue;
        }
        let c = if j.branch == "down" {
            color(1)
        } else {
            color(0)
        };
        let s = chart.draw_series(std::iter::once(PathElement::new(
            vec![(a, da), (b2, db)],
            BLACK.stroke_width(2),
        )))?;
        if first {
            s.label("jump").legend(legend_line(RGBColor(0, 0, 0)));
            first = false;
        }
        chart.draw_series(std::iter::once(Cross::new((b2, db), 6, c.stroke_width(2))))?;
    }
    legend!(chart, SeriesLabelPosition::UpperLeft)
}
