//! The plots of a `simulate` study: rock angle and cross level vs time, and the wheel
//! loads vs time, each with its criterion: the settling time the criteria ignore is
//! shaded and the first violation after it is marked.

use crate::simulate::SimulateResult;
use plotters::coord::Shift;
use plotters::prelude::*;

use super::axes::{
    caption, color, criterion_line, fmt_deg, legend, legend_box, legend_line, range, Res, FONT,
};
use super::data::{finite, finite_xy, missing, Inputs};

/// The criteria block of a run's result: (settle_s, first roll violation, first wheel-load
/// violation), the non-finite ones left out.
fn judged(r: &SimulateResult) -> (f64, Option<f64>, Option<f64>) {
    let c = &r.criteria;
    let at = |t: Option<f64>| t.filter(|t| t.is_finite());
    (
        at(Some(c.settle_s)).unwrap_or(0.0),
        at(c.roll_violation_s),
        at(c.wheel_load_violation_s),
    )
}

/// Shade the settling time `[t0, settle)` the criteria do not judge.
fn settling<DB: DrawingBackend>(
    chart: &mut ChartContext<'_, DB, super::axes::Xy>,
    t0: f64,
    settle: f64,
    y: (f64, f64),
) -> Res
where
    DB::ErrorType: 'static,
{
    if settle > t0 {
        let c = BLACK.mix(0.07);
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(t0, y.0), (settle, y.1)],
                c.filled(),
            )))?
            .label(format!("settling 0–{settle:.1} s (not judged)"))
            .legend(legend_box(c));
    }
    Ok(())
}

/// Shade the time spans `[a, b)` over the height `y`, as one legend entry.
fn bands<DB: DrawingBackend>(
    chart: &mut ChartContext<'_, DB, super::axes::Xy>,
    spans: Vec<(f64, f64)>,
    y: (f64, f64),
    c: RGBAColor,
    label: impl Into<String>,
) -> Res
where
    DB::ErrorType: 'static,
{
    chart
        .draw_series(
            spans
                .into_iter()
                .map(|(a, b)| Rectangle::new([(a, y.0), (b, y.1)], c.filled())),
        )?
        .label(label)
        .legend(legend_box(c));
    Ok(())
}

/// A vertical red line at the first violation of a criterion.
fn violation<DB: DrawingBackend>(
    chart: &mut ChartContext<'_, DB, super::axes::Xy>,
    at: Option<f64>,
    y: (f64, f64),
    what: &str,
) -> Res
where
    DB::ErrorType: 'static,
{
    if let Some(t) = at {
        let c = RGBColor(200, 0, 0);
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(t, y.0), (t, y.1)],
                c.stroke_width(3),
            )))?
            .label(format!("{what} criterion first exceeded at {t:.2} s"))
            .legend(move |(x0, y0)| {
                PathElement::new(vec![(x0 + 8, y0 - 6), (x0 + 8, y0 + 6)], c.stroke_width(3))
            });
    }
    Ok(())
}

pub(super) fn rock_angle(
    root: &DrawingArea<SVGBackend, Shift>,
    r: &SimulateResult,
    i: &Inputs,
) -> Res {
    let ts = r
        .time_series
        .as_ref()
        .ok_or_else(|| missing("time_series"))?;
    let t = &ts.t_s;
    let theta: Vec<f64> = ts.theta_c_rad.iter().map(|v| v.to_degrees()).collect();
    let xl = &ts.cross_level_in;
    if t.len() < 2 {
        return Err(missing("time samples"));
    }
    let (t0, t1) = (t[0], t[t.len() - 1]);
    let (settle, roll_violation, _) = judged(r);
    let limit = i.limits.roll_p2p_deg;
    // The roll criterion as a band `limit` wide centred on the judged window's mid roll:
    // the trace leaves it on both sides exactly when its peak to peak exceeds the limit.
    let e = &r.measures.extremes;
    // The judged window's extremes as the run measured them (every step), else from the
    // samples after the settling time.
    let (lo, hi) = match (e.min_rock_angle.value, e.max_rock_angle.value) {
        (lo, hi) if finite(&(lo, hi)) => (lo, hi),
        _ => t
            .iter()
            .zip(&theta)
            .filter(|(t, v)| **t >= settle && v.is_finite())
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), (_, v)| {
                (a.min(*v), b.max(*v))
            }),
    };
    let band = (lo.is_finite() && hi.is_finite()).then(|| {
        let mid = 0.5 * (lo + hi);
        (mid - 0.5 * limit, mid + 0.5 * limit)
    });
    let (y0, y1) = range(
        theta
            .iter()
            .copied()
            .chain(band.into_iter().flat_map(|(a, b)| [a, b])),
        true,
    );
    let (c0, c1) = range(xl.iter().copied(), true);
    let (title, font) = caption("rock_angle");
    let mut chart = ChartBuilder::on(root)
        .caption(title, font)
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(65)
        .right_y_label_area_size(65)
        .build_cartesian_2d(t0..t1, y0..y1)?
        .set_secondary_coord(t0..t1, c0..c1);
    chart
        .configure_mesh()
        .x_desc("time t [s]")
        .y_desc("rock angle θc [deg]")
        .y_label_formatter(&fmt_deg)
        .label_style((FONT, 16))
        .draw()?;
    chart
        .configure_secondary_axes()
        .y_desc("cross-level input [in]")
        .label_style((FONT, 16))
        .draw()?;

    // Configuration bands (runs of equal labels) and wheel-lift bands.
    let configs = &ts.configuration;
    let mut labels: Vec<String> = Vec::new();
    for c in configs {
        if !c.is_empty() && !labels.contains(c) {
            labels.push(c.clone());
        }
    }
    labels.sort();
    let runs = |pred: &dyn Fn(usize) -> bool| -> Vec<(f64, f64)> {
        let mut out = Vec::new();
        let mut start: Option<usize> = None;
        for i in 0..t.len() {
            let on = pred(i);
            match (on, start) {
                (true, None) => start = Some(i),
                (false, Some(s)) => {
                    out.push((t[s], t[i]));
                    start = None;
                }
                _ => {}
            }
        }
        if let Some(s) = start {
            out.push((t[s], t1));
        }
        out
    };
    if labels.len() > 1 {
        for (k, label) in labels.iter().enumerate() {
            let c = color(k + 2).mix(0.12);
            let spans = runs(&|i| configs.get(i) == Some(label));
            bands(
                &mut chart,
                spans,
                (y0, y1),
                c,
                format!("configuration {label}"),
            )?;
        }
    }
    let (rr, rl) = (&ts.r_r_lbf, &ts.r_l_lbf);
    if rr.len() == t.len() && rl.len() == t.len() {
        let lifted = runs(&|i| rr[i] <= 0.0 || rl[i] <= 0.0);
        if !lifted.is_empty() {
            bands(&mut chart, lifted, (y0, y1), RED.mix(0.3), "wheel lift")?;
        }
    }

    settling(&mut chart, t0, settle, (y0, y1))?;
    if let Some((a, b)) = band {
        let c = RGBColor(200, 0, 0);
        let from = settle.max(t0);
        chart
            .draw_series(DashedLineSeries::new(
                vec![(from, b), (t1, b)],
                10,
                5,
                c.stroke_width(2),
            ))?
            .label(format!(
                "roll criterion: {limit} ° peak to peak (band about the mid roll)"
            ))
            .legend(move |(x0, y0)| {
                PathElement::new(vec![(x0, y0), (x0 + 20, y0)], c.stroke_width(2))
            });
        chart.draw_series(DashedLineSeries::new(
            vec![(from, a), (t1, a)],
            10,
            5,
            c.stroke_width(2),
        ))?;
    }
    violation(&mut chart, roll_violation, (y0, y1), "roll")?;
    chart
        .draw_series(LineSeries::new(
            finite_xy(t.iter().copied().zip(theta.iter().copied())),
            color(0).stroke_width(2),
        ))?
        .label("θc [deg]")
        .legend(legend_line(color(0)));
    if xl.len() == t.len() {
        chart
            .draw_secondary_series(LineSeries::new(
                finite_xy(t.iter().copied().zip(xl.iter().copied())),
                color(7).stroke_width(1),
            ))?
            .label("cross level [in] (right axis)")
            .legend(legend_line(color(7)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FONT, 15))
        .draw()?;
    Ok(())
}

/// Both wheel loads vs time as % of static, with the wheel-load criterion.
pub(super) fn wheel_loads(
    root: &DrawingArea<SVGBackend, Shift>,
    r: &SimulateResult,
    i: &Inputs,
) -> Res {
    let ts = r
        .time_series
        .as_ref()
        .ok_or_else(|| missing("time_series"))?;
    let t = &ts.t_s;
    // The static wheel load of the run's effective vehicle (its echoed inputs; the default
    // car for a result stored before results echoed them).
    let w = i.static_wheel_load();
    let pct = |xs: &[f64]| -> Vec<f64> { xs.iter().map(|f| 100.0 * f / w).collect() };
    let (rr, rl) = (pct(&ts.r_r_lbf), pct(&ts.r_l_lbf));
    if t.len() < 2 || rr.len() != t.len() || rl.len() != t.len() || w.is_nan() || w <= 0.0 {
        return Err(missing("wheel-load samples"));
    }
    let (t0, t1) = (t[0], t[t.len() - 1]);
    let (settle, _, violation_at) = judged(r);
    let limit_pct = 100.0 * i.limits.wheel_load_fraction;
    let y = range(rr.iter().chain(&rl).copied().chain([limit_pct, 0.0]), true);
    let (title, font) = caption("wheel_loads");
    let mut chart = ChartBuilder::on(root)
        .caption(title, font)
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(65)
        .build_cartesian_2d(t0..t1, y.0..y.1)?;
    chart
        .configure_mesh()
        .x_desc("time t [s]")
        .y_desc("wheel load [% of static]")
        .y_label_formatter(&fmt_deg)
        .label_style((FONT, 16))
        .draw()?;
    settling(&mut chart, t0, settle, y)?;
    criterion_line(
        &mut chart,
        (t0, t1),
        limit_pct,
        format!("criterion: {limit_pct} % of static"),
    )?;
    violation(&mut chart, violation_at, y, "wheel-load")?;
    for (i, (name, xs)) in [("right wheel R_r", &rr), ("left wheel R_l", &rl)]
        .into_iter()
        .enumerate()
    {
        let c = color(i);
        chart
            .draw_series(LineSeries::new(
                finite_xy(t.iter().copied().zip(xs.iter().copied())),
                c.stroke_width(2),
            ))?
            .label(format!("{name} [% of static]"))
            .legend(legend_line(c));
    }
    legend!(chart, SeriesLabelPosition::LowerLeft)
}
