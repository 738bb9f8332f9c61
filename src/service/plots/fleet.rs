//! The plots of a `fleet` study: probability of exceeding each criterion vs speed with its
//! 95 % band, and the fleet's roll quantile band vs speed with the roll criterion.

use crate::study::fleet::{Criterion, FleetPoint, FleetResult, Quantiles, RareEventResult};
use plotters::coord::Shift;
use plotters::prelude::*;

use super::axes::{
    color, criterion_line, legend, legend_box, legend_line, range, speed_chart, Res, FONT,
};
use super::data::{finite, finite_xy, missing, Inputs};

type Xys = Vec<(f64, f64)>;

/// (speed, %) of a probability of the points and of the two ends of its interval.
fn series(points: &[FleetPoint], of: impl Fn(&FleetPoint) -> (f64, [f64; 2])) -> (Xys, Xys, Xys) {
    let (mut mid, mut lo, mut hi) = (Vec::new(), Vec::new(), Vec::new());
    for p in points {
        let s = p.speed_mph;
        let (v, [a, b]) = of(p);
        if finite(&(s, v)) {
            mid.push((s, 100.0 * v));
        }
        if finite(&(s, a)) && b.is_finite() {
            lo.push((s, 100.0 * a));
            hi.push((s, 100.0 * b));
        }
    }
    (mid, lo, hi)
}

/// The subset simulation's (p, cv), when both are numbers (cv is null when p = 0).
fn rare_estimate(re: &RareEventResult) -> Option<(f64, f64)> {
    let (p, cv) = (re.estimate.p, re.estimate.cv?);
    finite(&(p, cv)).then_some((p, cv))
}

fn band(lo: &[(f64, f64)], hi: &[(f64, f64)]) -> Vec<(f64, f64)> {
    hi.iter().copied().chain(lo.iter().rev().copied()).collect()
}

/// The probability of exceeding a criterion at a point, with its interval.
type Of = fn(&FleetPoint) -> (f64, [f64; 2]);

pub(super) fn exceedance(
    root: &DrawingArea<SVGBackend, Shift>,
    r: &FleetResult,
    i: &Inputs,
) -> Res {
    let points = &r.points;
    if points.is_empty() {
        return Err(missing("fleet points"));
    }
    let limits = i.limits;
    let x = range(points.iter().map(|p| p.speed_mph), false);
    let mut chart = speed_chart(
        root,
        "exceedance",
        x,
        (0.0, 105.0),
        "cars exceeding the criterion [%]",
        None,
    )?;
    let roll: Of = |p| (p.p_roll_exceed, p.p_roll_exceed_ci);
    let wheel: Of = |p| (p.p_wheel_load_exceed, p.p_wheel_load_exceed_ci);
    for (i, (key, label)) in [
        (
            roll,
            format!("roll > {} ° peak to peak", limits.roll_p2p_deg),
        ),
        (
            wheel,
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
    let (s, p) = (r.highest_risk.speed_mph, r.highest_risk.p);
    if finite(&(s, p)) {
        chart
            .draw_series(std::iter::once(Circle::new(
                (s, 100.0 * p),
                7,
                RED.stroke_width(2),
            )))?
            .label(format!("highest risk {:.1} % at {s:.1} mph", 100.0 * p))
            .legend(|(x0, y0)| Circle::new((x0 + 10, y0), 5, RED.stroke_width(2)));
    }
    // The subset-simulation estimate is of the whole range (a car exceeding at some
    // speed), often far below what the fleet's own cars resolve: a level with its value.
    if let Some(re) = &r.rare_event {
        if let Some((p, cv)) = rare_estimate(re) {
            let what = match re.criterion {
                Criterion::WheelLoad => "wheel load",
                Criterion::RollPeakToPeak => "roll",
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

pub(super) fn fleet_quantiles(
    root: &DrawingArea<SVGBackend, Shift>,
    r: &FleetResult,
    i: &Inputs,
) -> Res {
    let pick = |k: fn(&Quantiles) -> f64| -> Vec<(f64, f64)> {
        finite_xy(
            r.points
                .iter()
                .map(|p| (p.speed_mph, k(&p.roll_p2p_quantiles_deg))),
        )
    };
    let (p05, p50, p95) = (pick(|q| q.p05), pick(|q| q.p50), pick(|q| q.p95));
    if p50.is_empty() {
        return Err(missing("fleet quantiles"));
    }
    let limits = i.limits;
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
