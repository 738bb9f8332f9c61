//! Overlay plots of several studies (`GET /v1/compare/plots/{name}.svg?ids=…`): one
//! series per study, in the study's colour, labelled with its name or short id.
//!
//! - `sweep`, `roll_p2p`, `wheel_load`: max |θc|, θc peak to peak (with the roll
//!   criterion) and the minimum wheel load (with the wheel-load criterion) vs speed of
//!   sweeps (both branches of a steady-state sweep: up solid, down dashed);
//! - `response_curve`: periodic responses vs speed (stable solid, unstable dashed) with
//!   half the roll criterion;
//! - `rock_angle`: rock angle vs time of runs.

use std::error::Error;

use plotters::coord::Shift;
use plotters::prelude::*;
use serde::de::DeserializeOwned;
use serde::Deserialize;
use serde_json::Value;

use super::axes::{color, criterion_line, fmt_deg, legend, legend_line, range, Res, FONT, H, W};
use super::data::{finite_xy, missing, xy_of, Inputs, Limits};
use super::render::{PlotError, Source, PERIODIC, SWEEP};
use crate::study::periodic::PeriodicResult;
use crate::study::sweep::{SweepPoint, SweepResult};

/// Every overlay plot name with its title.
pub const COMPARE_PLOTS: &[(&str, &str)] = &[
    ("sweep", "Peak rock angle vs speed, all studies"),
    (
        "roll_p2p",
        "Roll peak to peak vs speed, all studies, with the roll criterion",
    ),
    (
        "wheel_load",
        "Minimum wheel load vs speed, all studies, with the wheel-load criterion",
    ),
    (
        "response_curve",
        "Periodic response vs speed, all studies (stable solid, unstable dashed)",
    ),
    ("rock_angle", "Rock angle θc vs time, all studies"),
];

/// One study of an overlay: its label, its typed output and the echoed inputs.
struct Shown<T> {
    label: String,
    r: T,
    i: Inputs,
}

/// The studies of an overlay decoded as outputs of kind `kind` (the overlays are offered
/// only for studies of one kind: [`names_for`]).
fn decoded<T: DeserializeOwned>(
    kind: &str,
    series: &[(String, Value)],
) -> Result<Vec<Shown<T>>, Box<dyn Error>> {
    series
        .iter()
        .map(|(label, v)| {
            let (r, i) = Source::Value(v).decode::<T>(kind)?;
            Ok(Shown {
                label: label.clone(),
                r,
                i,
            })
        })
        .collect()
}

/// The overlay plots studies of these kinds (and specs) share: `sweep` when every one
/// is a sweep, `rock_angle` when every one is a run with a time series.
pub fn names_for(specs: &[&Value]) -> Vec<&'static str> {
    let all = |k: &str| {
        !specs.is_empty()
            && specs
                .iter()
                .all(|s| s.get("kind").and_then(Value::as_str) == Some(k))
    };
    if all("sweep") {
        vec!["sweep", "roll_p2p", "wheel_load"]
    } else if all("periodic_response") {
        vec!["response_curve"]
    } else if all("simulate")
        && specs
            .iter()
            .all(|s| s.get("time_series").and_then(Value::as_bool) != Some(false))
    {
        vec!["rock_angle"]
    } else {
        vec![]
    }
}

pub fn title_of(name: &str) -> &'static str {
    COMPARE_PLOTS
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, t)| *t)
        .unwrap_or("")
}

/// A drawer of an overlay on a canvas.
type Overlay = fn(&DrawingArea<SVGBackend, Shift>, &[(String, Value)]) -> Res;

/// Points of a curve: (speed or time, degrees).
type Curve = Vec<(f64, f64)>;

/// Draw overlay `name` of `(label, result)` pairs as an SVG string, with a `<title>`
/// naming the studies it shows. The results come as the compare route reads them (parsed
/// documents); each overlay decodes them into its kind's typed output, and a result that
/// does not decode is a [`PlotError::Draw`] naming the member.
pub fn render_overlay(name: &str, series: &[(String, Value)]) -> Result<String, PlotError> {
    let f: Overlay = match name {
        "sweep" => sweep,
        "roll_p2p" => roll_p2p,
        "wheel_load" => wheel_load,
        "response_curve" => response_curve,
        "rock_angle" => rock_angle,
        _ => return Err(PlotError::Unknown(name.to_string())),
    };
    let mut buf = String::new();
    {
        let root = SVGBackend::with_string(&mut buf, (W, H)).into_drawing_area();
        root.fill(&WHITE)
            .map_err(|e| PlotError::Draw(name.into(), e.to_string()))?;
        f(&root, series).map_err(|e| PlotError::Draw(name.into(), e.to_string()))?;
        root.present()
            .map_err(|e| PlotError::Draw(name.into(), e.to_string()))?;
    }
    // A title naming the studies (shown as a tooltip, kept when the file is saved).
    let labels: Vec<&str> = series.iter().map(|(l, _)| l.as_str()).collect();
    let title = format!(
        "<title>{}: {}</title>",
        xml_escape(title_of(name)),
        xml_escape(&labels.join(", "))
    );
    if let Some(i) = buf.find('>') {
        buf.insert_str(i + 1, &title);
    }
    Ok(buf)
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn chart_frame<'a, 'b>(
    root: &'a DrawingArea<SVGBackend<'b>, Shift>,
    name: &str,
    x: (f64, f64),
    y: (f64, f64),
    x_desc: &str,
    y_desc: &str,
) -> Result<
    ChartContext<
        'a,
        SVGBackend<'b>,
        plotters::coord::cartesian::Cartesian2d<
            plotters::coord::types::RangedCoordf64,
            plotters::coord::types::RangedCoordf64,
        >,
    >,
    Box<dyn std::error::Error>,
> {
    let mut chart = ChartBuilder::on(root)
        .caption(title_of(name), (FONT, 22))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(65)
        .build_cartesian_2d(x.0..x.1, y.0..y.1)?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .y_label_formatter(&fmt_deg)
        .label_style((FONT, 16))
        .draw()?;
    Ok(chart)
}

/// A measure of a sweep point (in the unit the overlay draws).
type Measure = fn(&SweepPoint) -> f64;

/// (up or only curve, down curve) of `y` of a sweep result.
fn sweep_curves(r: &SweepResult, y: Measure) -> (Curve, Curve) {
    match &r.branches {
        Some(b) if !b.up.is_empty() => (xy_of(&b.up, y), xy_of(&b.down, y)),
        _ => (xy_of(&r.points, y), Vec::new()),
    }
}

/// A criterion of a result: (limit, its legend).
type Limit<'a> = &'a dyn Fn(&Limits) -> (f64, String);

/// Every distinct limit of the studies (their criteria may differ), first seen first.
fn limits<T>(series: &[Shown<T>], of: impl Fn(&Limits) -> f64) -> Vec<f64> {
    let mut out: Vec<f64> = Vec::new();
    for s in series {
        let l = of(&s.i.limits);
        if l.is_finite() && !out.contains(&l) {
            out.push(l);
        }
    }
    out
}

/// One measure of several sweeps vs speed: a colour per study, its up branch solid and
/// its down branch dashed, with the criterion lines `limit` gives (value, label).
#[allow(clippy::too_many_arguments)]
fn by_speed(
    root: &DrawingArea<SVGBackend, Shift>,
    series: &[(String, Value)],
    name: &str,
    y: Measure,
    y_desc: &str,
    limit: Option<Limit>,
    pos: SeriesLabelPosition,
) -> Res {
    let series = decoded::<SweepResult>(SWEEP, series)?;
    let curves: Vec<_> = series.iter().map(|s| sweep_curves(&s.r, y)).collect();
    let all = || curves.iter().flat_map(|(u, d)| u.iter().chain(d.iter()));
    if all().next().is_none() {
        return Err(missing("sweep points"));
    }
    // Every distinct limit of the studies (their criteria may differ), first seen first.
    let mut lines: Vec<(f64, String)> = Vec::new();
    for (v, label) in series.iter().filter_map(|s| limit.map(|f| f(&s.i.limits))) {
        if v.is_finite() && !lines.iter().any(|(w, _)| *w == v) {
            lines.push((v, label));
        }
    }
    let x = range(all().map(|p| p.0), false);
    let y = range(all().map(|p| p.1).chain(lines.iter().map(|l| l.0)), true);
    let mut chart = chart_frame(root, name, x, y, "speed [mph]", y_desc)?;
    for (v, label) in lines {
        criterion_line(&mut chart, x, v, label)?;
    }
    for (i, (Shown { label, .. }, (up, down))) in series.iter().zip(curves).enumerate() {
        let c = color(i);
        let up_label = if down.is_empty() {
            label.clone()
        } else {
            format!("{label} (up)")
        };
        chart
            .draw_series(LineSeries::new(up.clone(), c.stroke_width(2)))?
            .label(up_label)
            .legend(legend_line(c));
        chart.draw_series(up.iter().map(|&p| Circle::new(p, 3, c.filled())))?;
        if !down.is_empty() {
            chart
                .draw_series(DashedLineSeries::new(down.clone(), 8, 5, c.stroke_width(2)))?
                .label(format!("{label} (down)"))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 8, y)], c.stroke_width(2))
                });
            chart.draw_series(down.iter().map(|&p| TriangleMarker::new(p, 4, c.filled())))?;
        }
    }
    legend!(chart, pos)
}

fn sweep(root: &DrawingArea<SVGBackend, Shift>, series: &[(String, Value)]) -> Res {
    by_speed(
        root,
        series,
        "sweep",
        |p| p.max_abs_rock_angle_deg,
        "max |θc| [deg]",
        None,
        SeriesLabelPosition::UpperLeft,
    )
}

fn roll_p2p(root: &DrawingArea<SVGBackend, Shift>, series: &[(String, Value)]) -> Res {
    let limit = |c: &Limits| {
        let l = c.roll_p2p_deg;
        (l, format!("criterion: {l} ° peak to peak"))
    };
    by_speed(
        root,
        series,
        "roll_p2p",
        |p| p.peak_to_peak_rock_angle_deg,
        "θc peak to peak [deg]",
        Some(&limit),
        SeriesLabelPosition::UpperLeft,
    )
}

fn wheel_load(root: &DrawingArea<SVGBackend, Shift>, series: &[(String, Value)]) -> Res {
    let limit = |c: &Limits| {
        let l = 100.0 * c.wheel_load_fraction;
        (l, format!("criterion: {l} % of static"))
    };
    by_speed(
        root,
        series,
        "wheel_load",
        |p| 100.0 * p.min_wheel_load_fraction,
        "minimum wheel load [% of static]",
        Some(&limit),
        SeriesLabelPosition::LowerLeft,
    )
}

fn response_curve(root: &DrawingArea<SVGBackend, Shift>, series: &[(String, Value)]) -> Res {
    let series = decoded::<PeriodicResult>(PERIODIC, series)?;
    let runs: Vec<Vec<(bool, Curve)>> = series
        .iter()
        .map(|s| {
            s.r.branches
                .iter()
                .flat_map(|b| super::periodic::runs(&b.points))
                .collect()
        })
        .collect();
    let all = || runs.iter().flatten().flat_map(|(_, xy)| xy.iter());
    if all().next().is_none() {
        return Err(missing("response curve points"));
    }
    let halves = limits(&series, |c| c.roll_p2p_deg / 2.0);
    let x = range(all().map(|p| p.0), false);
    let y = range(all().map(|p| p.1).chain(halves.iter().copied()), true);
    let mut chart = chart_frame(
        root,
        "response_curve",
        x,
        y,
        "speed [mph]",
        "max |θc| of the orbit [deg]",
    )?;
    for h in halves {
        criterion_line(&mut chart, x, h, format!("½ × {} ° p-p criterion", 2.0 * h))?;
    }
    for (i, (Shown { label, .. }, study)) in series.iter().zip(runs).enumerate() {
        let c = color(i);
        let mut labelled = false;
        for (stable, xy) in study {
            if stable {
                let s = chart.draw_series(LineSeries::new(xy, c.stroke_width(2)))?;
                if !labelled {
                    s.label(label.clone()).legend(legend_line(c));
                    labelled = true;
                }
            } else {
                chart.draw_series(DashedLineSeries::new(xy, 6, 4, c.stroke_width(2)))?;
            }
        }
    }
    legend!(chart, SeriesLabelPosition::UpperLeft)
}

/// What the `rock_angle` overlay reads of a run: its rock angle vs time. Not the whole
/// `SimulateResult`: the compare route hands the overlay the stored document with its
/// time series cut to the columns the plots draw (`reads::decode_for_plot`, to keep a
/// long run's columns out of memory), from which the full output, whose `TimeSeries`
/// requires every column, does not decode.
#[derive(Deserialize)]
struct Trace {
    #[serde(default)]
    time_series: Option<TraceColumns>,
}

#[derive(Deserialize)]
struct TraceColumns {
    t_s: Vec<f64>,
    theta_c_rad: Vec<f64>,
}

fn rock_angle(root: &DrawingArea<SVGBackend, Shift>, series: &[(String, Value)]) -> Res {
    let mut curves: Vec<Vec<(f64, f64)>> = Vec::new();
    for (_, r) in series {
        let trace = Trace::deserialize(r)
            .map_err(|e| format!("a `simulate` result does not decode: {e}"))?;
        curves.push(match trace.time_series {
            Some(ts) => finite_xy(
                ts.t_s
                    .into_iter()
                    .zip(ts.theta_c_rad)
                    .map(|(t, v)| (t, v.to_degrees())),
            ),
            None => Vec::new(),
        });
    }
    let all = || curves.iter().flatten();
    if all().count() < 2 {
        return Err(missing("time samples"));
    }
    let x = range(all().map(|p| p.0), false);
    let y = range(all().map(|p| p.1), true);
    let mut chart = chart_frame(
        root,
        "rock_angle",
        (x.0.max(0.0), x.1),
        y,
        "time t [s]",
        "rock angle θc [deg]",
    )?;
    for (i, ((label, _), pts)) in series.iter().zip(curves).enumerate() {
        let c = color(i);
        chart
            .draw_series(LineSeries::new(pts, c.stroke_width(1)))?
            .label(label.clone())
            .legend(legend_line(c));
    }
    legend!(chart, SeriesLabelPosition::UpperRight)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn an_overlay_has_one_series_per_study_and_their_names() {
        let r = |d: f64| super::super::tests::sweep_doc(&[(10.0, d), (12.0, 2.0 * d)]);
        let svg = render_overlay(
            "sweep",
            &[("baseline".into(), r(1.0)), ("candidate".into(), r(0.5))],
        )
        .unwrap();
        // One series per study in its colour (the mesh is drawn with polylines too).
        for c in ["#1F77B4", "#D62728"] {
            assert!(
                svg.split("<polyline")
                    .skip(1)
                    .any(|p| p[..p.find('>').unwrap_or(0)].contains(c)),
                "no series in {c}"
            );
        }
        assert!(svg.contains("baseline") && svg.contains("candidate"));
        assert!(svg.contains("<title>"));
        assert!(render_overlay("nope", &[]).is_err());
        // A study whose result does not decode: an error naming it, not a panic.
        let mut bad = r(1.0);
        bad["points"] = json!([{"speed_mph": 10.0}]);
        let Err(PlotError::Draw(_, msg)) =
            render_overlay("sweep", &[("a".into(), r(1.0)), ("b".into(), bad)])
        else {
            panic!("drawn");
        };
        assert!(msg.contains("a `sweep` result does not decode"), "{msg}");
        let s = json!({"kind":"sweep"});
        assert_eq!(
            names_for(&[&s, &s]),
            vec!["sweep", "roll_p2p", "wheel_load"]
        );
        let m = json!({"kind":"monte_carlo"});
        assert!(names_for(&[&s, &m]).is_empty());
    }
}
