//! Server-side SVG plots of study results (`GET /v1/studies/{id}/plots/{name}.svg`).
//!
//! Plots are drawn from the stored result document (JSON) with `plotters`' SVG backend;
//! text is written as SVG `<text>` (no font files are read). Which plots a study has is
//! decided from its spec ([`names_for_spec`]) so listing them costs no result read.

use std::error::Error;

use axum::extract::{Path, State};
use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use plotters::coord::Shift;
use plotters::prelude::*;
use serde::Serialize;
use serde_json::Value;

use crate::error::FieldError;
use crate::service::problem::{ApiError, Problem, PROBLEM_JSON};
use crate::service::reads::{decode_for_plot, pieces, Artifact};
use crate::service::routes::results::succeeded_result;
use crate::service::routes::studies::find;
use crate::service::AppState;

const W: u32 = 900;
const H: u32 = 520;
const FONT: &str = "sans-serif";

type Res = Result<(), Box<dyn Error>>;

/// One entry of a study's `plots` list.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct PlotLink {
    pub name: String,
    pub title: String,
    pub url: String,
}

/// Every plot name with its title.
pub const PLOTS: &[(&str, &str)] = &[
    ("rock_angle", "Rock angle θc and cross-level input vs time"),
    ("sweep", "Peak rock angle vs speed"),
    ("branches", "Steady-state branches (up / down) with jumps"),
    ("families", "Sensitivity families: peak rock angle vs speed"),
    (
        "peak_change",
        "Change of peak rock angle per parameter value",
    ),
    ("morris", "Morris screening: μ* vs σ"),
    ("history", "Optimization history"),
    ("before_after", "Sweep before / after optimization"),
    ("psd", "Response PSD of the rock angle"),
    ("rms_vs_speed", "RMS rock angle vs speed"),
    (
        "psd_before_after",
        "Rock-angle PSD before / after optimization",
    ),
    (
        "psd_comparison",
        "Monte Carlo PSD vs statistical linearization",
    ),
];

fn title_of(name: &str) -> &'static str {
    PLOTS
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, t)| *t)
        .unwrap_or("")
}

/// The plot names a study of this spec offers.
pub fn names_for_spec(spec: &Value) -> Vec<&'static str> {
    let kind = spec.get("kind").and_then(Value::as_str).unwrap_or("");
    match kind {
        "simulate" => vec!["rock_angle"],
        "sweep" => {
            if spec.get("mode").and_then(Value::as_str) == Some("steady_state") {
                vec!["sweep", "branches"]
            } else {
                vec!["sweep"]
            }
        }
        "sensitivity" => {
            let mut v = Vec::new();
            let has_params = spec
                .get("parameters")
                .and_then(Value::as_object)
                .is_some_and(|o| !o.is_empty());
            if has_params {
                v.extend(["families", "peak_change"]);
            }
            if spec.get("morris").is_some_and(|m| !m.is_null()) {
                v.push("morris");
            }
            v
        }
        "optimize" => vec!["history", "before_after"],
        "stochastic" => {
            if spec.get("speeds_mph").is_some_and(|s| !s.is_null()) {
                vec!["rms_vs_speed"]
            } else {
                vec!["psd"]
            }
        }
        "stochastic_optimize" => vec!["psd_before_after", "history"],
        "monte_carlo" => vec!["psd_comparison"],
        _ => vec![],
    }
}

/// The `plots` list of a study.
pub fn links_for(id: &str, spec: &Value) -> Vec<PlotLink> {
    names_for_spec(spec)
        .into_iter()
        .map(|n| PlotLink {
            name: n.to_string(),
            title: title_of(n).to_string(),
            url: format!("/v1/studies/{id}/plots/{n}.svg"),
        })
        .collect()
}

/// Why a plot cannot be drawn.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("this study has no plot `{0}`")]
    Unknown(String),
    #[error("cannot draw `{0}`: {1}")]
    Draw(String, String),
}

/// Draw plot `name` of a result document as an SVG string.
pub fn render(name: &str, result: &Value) -> Result<String, PlotError> {
    let f: fn(&DrawingArea<SVGBackend, Shift>, &Value) -> Res = match name {
        "rock_angle" => rock_angle,
        "sweep" => sweep,
        "branches" => branches,
        "families" => families,
        "peak_change" => peak_change,
        "morris" => morris,
        "history" => history,
        "before_after" => before_after,
        "psd" => psd,
        "rms_vs_speed" => rms_vs_speed,
        "psd_before_after" => psd_before_after,
        "psd_comparison" => psd_comparison,
        _ => return Err(PlotError::Unknown(name.to_string())),
    };
    let mut buf = String::new();
    {
        let root = SVGBackend::with_string(&mut buf, (W, H)).into_drawing_area();
        root.fill(&WHITE)
            .map_err(|e| PlotError::Draw(name.into(), e.to_string()))?;
        f(&root, result).map_err(|e| PlotError::Draw(name.into(), e.to_string()))?;
        root.present()
            .map_err(|e| PlotError::Draw(name.into(), e.to_string()))?;
    }
    Ok(buf)
}

/// GET /v1/studies/{id}/plots/{name}.svg
pub async fn plot(
    State(state): State<AppState>,
    Path((id, file)): Path<(String, String)>,
) -> Result<Response, ApiError> {
    let row = find(&state, &id).await?;
    let name = file.strip_suffix(".svg").unwrap_or("");
    let spec: Value = serde_json::from_str(&row.spec)
        .map_err(|e| ApiError::Internal(format!("stored spec: {e}")))?;
    if !names_for_spec(&spec).contains(&name) {
        return Ok(plot_not_found(&row.kind, &file, &spec));
    }
    let status = row.status()?;
    if status != crate::service::store::Status::Succeeded {
        return Err(ApiError::NoResult { status });
    }
    // Drawn once from the stored result (only the members the plot reads are decoded)
    // and kept in the read cache: a result never changes.
    let (svg, permit) = state
        .reads
        .get_or_make(&row.id, &format!("plot:{name}"), || async {
            let body = succeeded_result(&state, &row).await?;
            let name = name.to_string();
            let svg = tokio::task::spawn_blocking(move || {
                let value = decode_for_plot(&name, &body)
                    .map_err(|e| ApiError::Internal(format!("stored result: {e}")))?;
                drop(body);
                render(&name, &value).map_err(|e| ApiError::Internal(e.to_string()))
            })
            .await
            .map_err(|e| ApiError::Internal(format!("plot task: {e}")))??;
            Ok(Artifact::Svg(svg.into()))
        })
        .await?;
    let Artifact::Svg(svg) = svg else {
        return Err(ApiError::Internal("plot cache holds a table".into()));
    };
    let len = svg.len();
    let mut resp = pieces(svg, permit).into_response();
    let h = resp.headers_mut();
    h.insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("image/svg+xml"),
    );
    h.insert(
        header::CACHE_CONTROL,
        HeaderValue::from_static("private, max-age=3600"),
    );
    h.insert(header::CONTENT_LENGTH, HeaderValue::from(len));
    Ok(resp)
}

/// 404 problem+json naming the plots the study does have.
fn plot_not_found(kind: &str, file: &str, spec: &Value) -> Response {
    let names = names_for_spec(spec);
    let problem = Problem {
        type_uri: "https://rockstudy.dev/problems/plot-not-found".into(),
        title: "Plot not found".into(),
        status: 404,
        detail: format!(
            "a {kind} study has no plot `{file}`; it has: {}",
            names
                .iter()
                .map(|n| format!("{n}.svg"))
                .collect::<Vec<_>>()
                .join(", ")
        ),
        errors: vec![FieldError::new("name", "unknown plot name")],
        study_status: None,
    };
    (
        StatusCode::NOT_FOUND,
        [(header::CONTENT_TYPE, PROBLEM_JSON)],
        serde_json::to_string(&problem).unwrap_or_default(),
    )
        .into_response()
}

// ---------------------------------------------------------------- data helpers

fn nums(v: &Value, key: &str) -> Vec<f64> {
    v.get(key)
        .and_then(Value::as_array)
        .map(|a| a.iter().map(|x| x.as_f64().unwrap_or(f64::NAN)).collect())
        .unwrap_or_default()
}

fn num(v: &Value, key: &str) -> Option<f64> {
    v.get(key).and_then(Value::as_f64)
}

fn arr<'a>(v: &'a Value, key: &str) -> &'a [Value] {
    v.get(key)
        .and_then(Value::as_array)
        .map(|a| a.as_slice())
        .unwrap_or(&[])
}

/// (speed_mph, max |θc| deg) of a list of sweep points.
fn sweep_xy(points: &[Value]) -> Vec<(f64, f64)> {
    points
        .iter()
        .filter_map(|p| Some((num(p, "speed_mph")?, num(p, "max_abs_rock_angle_deg")?)))
        .collect()
}

fn missing(what: &str) -> Box<dyn Error> {
    format!("the result has no {what}").into()
}

/// A range around the values with a little headroom; never empty.
fn range(vals: impl IntoIterator<Item = f64>, include_zero: bool) -> (f64, f64) {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for v in vals.into_iter().filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if include_zero {
        lo = lo.min(0.0);
        hi = hi.max(0.0);
    }
    let span = hi - lo;
    let pad = if span > 0.0 {
        span * 0.05
    } else {
        hi.abs().max(1.0) * 0.1
    };
    (
        if include_zero && lo >= 0.0 {
            lo
        } else {
            lo - pad
        },
        hi + pad,
    )
}

/// A positive range for a log axis.
fn log_range(vals: impl IntoIterator<Item = f64>) -> (f64, f64) {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for v in vals.into_iter().filter(|v| v.is_finite() && *v > 0.0) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (1e-6, 1.0);
    }
    if hi <= lo {
        return (lo / 10.0, hi * 10.0);
    }
    (lo / 1.5, hi * 1.5)
}

fn color(i: usize) -> RGBColor {
    const C: [RGBColor; 10] = [
        RGBColor(31, 119, 180),
        RGBColor(214, 39, 40),
        RGBColor(44, 160, 44),
        RGBColor(255, 127, 14),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(127, 127, 127),
        RGBColor(188, 189, 34),
        RGBColor(23, 190, 207),
    ];
    C[i % C.len()]
}

fn legend_line(c: RGBColor) -> impl Fn((i32, i32)) -> PathElement<(i32, i32)> {
    move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
}

fn legend_box(c: RGBAColor) -> impl Fn((i32, i32)) -> Rectangle<(i32, i32)> {
    move |(x, y)| Rectangle::new([(x, y - 5), (x + 16, y + 5)], c.filled())
}

fn caption(name: &str) -> (&'static str, (&'static str, u32)) {
    (title_of(name), (FONT, 22))
}

fn fmt_deg(v: &f64) -> String {
    format!("{v:.2}")
}

// ---------------------------------------------------------------- the plots

fn rock_angle(root: &DrawingArea<SVGBackend, Shift>, r: &Value) -> Res {
    let ts = r.get("time_series").ok_or_else(|| missing("time_series"))?;
    let t = nums(ts, "t_s");
    let theta: Vec<f64> = nums(ts, "theta_c_rad")
        .into_iter()
        .map(f64::to_degrees)
        .collect();
    let xl = nums(ts, "cross_level_in");
    if t.len() < 2 {
        return Err(missing("time samples"));
    }
    let (t0, t1) = (t[0], t[t.len() - 1]);
    let (y0, y1) = range(theta.iter().copied(), true);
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
    let configs: Vec<String> = arr(ts, "configuration")
        .iter()
        .map(|v| v.as_str().unwrap_or("").to_string())
        .collect();
    let mut labels: Vec<String> = Vec::new();
    for c in &configs {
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
            let bands = runs(&|i| configs.get(i) == Some(label));
            chart
                .draw_series(
                    bands
                        .into_iter()
                        .map(|(a, b)| Rectangle::new([(a, y0), (b, y1)], c.filled())),
                )?
                .label(format!("configuration {label}"))
                .legend(legend_box(c));
        }
    }
    let rr = nums(ts, "r_r_lbf");
    let rl = nums(ts, "r_l_lbf");
    if rr.len() == t.len() && rl.len() == t.len() {
        let lifted = runs(&|i| rr[i] <= 0.0 || rl[i] <= 0.0);
        if !lifted.is_empty() {
            let c = RED.mix(0.3);
            chart
                .draw_series(
                    lifted
                        .into_iter()
                        .map(|(a, b)| Rectangle::new([(a, y0), (b, y1)], c.filled())),
                )?
                .label("wheel lift")
                .legend(legend_box(c));
        }
    }

    chart
        .draw_series(LineSeries::new(
            t.iter().copied().zip(theta.iter().copied()),
            color(0).stroke_width(2),
        ))?
        .label("θc [deg]")
        .legend(legend_line(color(0)));
    if xl.len() == t.len() {
        chart
            .draw_secondary_series(LineSeries::new(
                t.iter().copied().zip(xl.iter().copied()),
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

/// omega [rad/s] per mph of a list of points (a linear map), if the points carry it.
fn omega_per_mph(points: &[Value]) -> Option<f64> {
    points.iter().find_map(|p| {
        let s = num(p, "speed_mph")?;
        let w = num(p, "omega_rad_s")?;
        (s > 0.0).then_some(w / s)
    })
}

type Xy = plotters::coord::cartesian::Cartesian2d<
    plotters::coord::types::RangedCoordf64,
    plotters::coord::types::RangedCoordf64,
>;

/// A speed chart, with a top axis in rad/s when `k` (rad/s per mph) is known.
fn speed_chart<'a, 'b>(
    root: &'a DrawingArea<SVGBackend<'b>, Shift>,
    name: &str,
    x: (f64, f64),
    y: (f64, f64),
    y_desc: &str,
    k: Option<f64>,
) -> Result<plotters::chart::DualCoordChartContext<'a, SVGBackend<'b>, Xy, Xy>, Box<dyn Error>> {
    let (title, font) = caption(name);
    let mut b = ChartBuilder::on(root);
    b.caption(title, font)
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(65);
    if k.is_some() {
        b.top_x_label_area_size(45);
    }
    let kk = k.unwrap_or(1.0);
    let mut chart = b
        .build_cartesian_2d(x.0..x.1, y.0..y.1)?
        .set_secondary_coord(x.0 * kk..x.1 * kk, y.0..y.1);
    chart
        .configure_mesh()
        .x_desc("speed [mph]")
        .y_desc(y_desc)
        .y_label_formatter(&fmt_deg)
        .label_style((FONT, 16))
        .draw()?;
    if k.is_some() {
        chart
            .configure_secondary_axes()
            .x_desc("forcing frequency ω [rad/s]")
            .label_style((FONT, 16))
            .draw()?;
    }
    Ok(chart)
}

/// Draw the legend of a chart (plain or dual-axis) at `pos`.
macro_rules! legend {
    ($chart:expr, $pos:expr) => {{
        $chart
            .configure_series_labels()
            .position($pos)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font((FONT, 15))
            .draw()?;
        Ok(())
    }};
}

fn sweep(root: &DrawingArea<SVGBackend, Shift>, r: &Value) -> Res {
    let points = arr(r, "points");
    let xy = sweep_xy(points);
    if xy.is_empty() {
        return Err(missing("sweep points"));
    }
    let x = range(xy.iter().map(|p| p.0), false);
    let y = range(xy.iter().map(|p| p.1), true);
    let mut chart = speed_chart(root, "sweep", x, y, "max |θc| [deg]", omega_per_mph(points))?;
    chart
        .draw_series(LineSeries::new(xy.clone(), color(0).stroke_width(2)))?
        .label("max |θc|")
        .legend(legend_line(color(0)));
    chart.draw_series(xy.iter().map(|&p| Circle::new(p, 3, color(0).filled())))?;
    if let Some(peak) = r.get("peak") {
        if let (Some(s), Some(d)) = (num(peak, "speed_mph"), num(peak, "max_abs_rock_angle_deg")) {
            chart
                .draw_series(std::iter::once(Circle::new((s, d), 7, RED.stroke_width(2))))?
                .label(format!("peak {d:.2}° at {s:.1} mph"))
                .legend(|(x, y)| Circle::new((x + 10, y), 5, RED.stroke_width(2)));
        }
    }
    legend!(chart, SeriesLabelPosition::UpperLeft)
}

fn branches(root: &DrawingArea<SVGBackend, Shift>, r: &Value) -> Res {
    let b = r.get("branches").ok_or_else(|| missing("branches"))?;
    let up = sweep_xy(arr(b, "up"));
    let down = sweep_xy(arr(b, "down"));
    let jumps = arr(r, "jumps");
    let all = up.iter().chain(down.iter());
    let x = range(all.clone().map(|p| p.0), false);
    let y = range(all.map(|p| p.1), true);
    let mut chart = speed_chart(
        root,
        "branches",
        x,
        y,
        "steady-state max |θc| [deg]",
        omega_per_mph(arr(b, "up")),
    )?;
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
    let mut first = true;
    for j in jumps {
        let (Some(a), Some(b2), Some(da), Some(db)) = (
            num(j, "from_speed_mph"),
            num(j, "to_speed_mph"),
            num(j, "from_deg"),
            num(j, "to_deg"),
        ) else {
            continue;
        };
        let c = if j.get("branch").and_then(Value::as_str) == Some("down") {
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

fn families(root: &DrawingArea<SVGBackend, Shift>, r: &Value) -> Res {
    let base = r.get("baseline").map(|b| sweep_xy(arr(b, "points")));
    let params = arr(r, "parameters");
    let mut curves: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
    for p in params {
        let name = p.get("name").and_then(Value::as_str).unwrap_or("?");
        for v in arr(p, "values") {
            let val = num(v, "value").unwrap_or(f64::NAN);
            curves.push((format!("{name} = {val}"), sweep_xy(arr(v, "points"))));
        }
    }
    if curves.is_empty() {
        return Err(missing("sensitivity parameters"));
    }
    let all: Vec<(f64, f64)> = curves
        .iter()
        .flat_map(|c| c.1.iter().copied())
        .chain(base.iter().flatten().copied())
        .collect();
    let x = range(all.iter().map(|p| p.0), false);
    let y = range(all.iter().map(|p| p.1), true);
    let mut chart = speed_chart(root, "families", x, y, "max |θc| [deg]", None)?;
    if let Some(base) = base.filter(|b| !b.is_empty()) {
        chart
            .draw_series(LineSeries::new(base, BLACK.stroke_width(3)))?
            .label("baseline")
            .legend(legend_line(RGBColor(0, 0, 0)));
    }
    for (i, (label, xy)) in curves.into_iter().enumerate() {
        let c = color(i);
        chart
            .draw_series(LineSeries::new(xy, c.stroke_width(2)))?
            .label(label)
            .legend(legend_line(c));
    }
    legend!(chart, SeriesLabelPosition::UpperLeft)
}

fn peak_change(root: &DrawingArea<SVGBackend, Shift>, r: &Value) -> Res {
    let rows: Vec<(String, f64)> = arr(r, "rows")
        .iter()
        .filter_map(|row| {
            let p = row.get("parameter")?.as_str()?;
            let v = num(row, "value")?;
            Some((format!("{p} = {v}"), num(row, "change_pct")?))
        })
        .collect();
    if rows.is_empty() {
        return Err(missing("sensitivity rows"));
    }
    let n = rows.len();
    let (y0, y1) = range(rows.iter().map(|r| r.1), true);
    let labels: Vec<String> = rows.iter().map(|r| r.0.clone()).collect();
    let (title, font) = caption("peak_change");
    let mut chart = ChartBuilder::on(root)
        .caption(title, font)
        .margin(12)
        .x_label_area_size(70)
        .y_label_area_size(65)
        .build_cartesian_2d(-0.5f64..(n as f64 - 0.5), y0..y1)?;
    let fmt = move |x: &f64| {
        let i = x.round();
        if (x - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < labels.len() {
            labels[i as usize].clone()
        } else {
            String::new()
        }
    };
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(n.max(1) * 2 + 1)
        .x_label_formatter(&fmt)
        .x_desc("parameter value")
        .y_desc("change of peak max |θc| vs baseline [%]")
        .label_style((FONT, 15))
        .draw()?;
    chart
        .draw_series(rows.iter().enumerate().map(|(i, (_, v))| {
            let c = if *v <= 0.0 { color(2) } else { color(1) };
            Rectangle::new([(i as f64 - 0.35, 0.0), (i as f64 + 0.35, *v)], c.filled())
        }))?
        .label("reduction (≤ 0 %)")
        .legend(legend_box(color(2).to_rgba()));
    chart
        .draw_series(std::iter::empty::<Rectangle<(f64, f64)>>())?
        .label("increase (> 0 %)")
        .legend(legend_box(color(1).to_rgba()));
    chart.draw_series(std::iter::once(PathElement::new(
        vec![(-0.5, 0.0), (n as f64 - 0.5, 0.0)],
        BLACK.stroke_width(1),
    )))?;
    legend!(chart, SeriesLabelPosition::UpperRight)
}

fn morris(root: &DrawingArea<SVGBackend, Shift>, r: &Value) -> Res {
    let m = r.get("morris").ok_or_else(|| missing("morris"))?;
    let effects: Vec<(String, f64, f64)> = arr(m, "effects")
        .iter()
        .filter_map(|e| {
            Some((
                e.get("name")?.as_str()?.to_string(),
                num(e, "mu_star")?,
                num(e, "sigma")?,
            ))
        })
        .collect();
    if effects.is_empty() {
        return Err(missing("Morris effects"));
    }
    let x = range(effects.iter().map(|e| e.1), true);
    let y = range(effects.iter().map(|e| e.2), true);
    let (title, font) = caption("morris");
    let mut chart = ChartBuilder::on(root)
        .caption(title, font)
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(65)
        .build_cartesian_2d(x.0..x.1 * 1.15, y.0..y.1 * 1.1)?;
    chart
        .configure_mesh()
        .x_desc("μ* (mean |elementary effect|) [deg]")
        .y_desc("σ (std. dev. of effects) [deg]")
        .label_style((FONT, 16))
        .draw()?;
    for (i, (name, mu, sigma)) in effects.iter().enumerate() {
        let c = color(i);
        chart
            .draw_series(std::iter::once(Circle::new((*mu, *sigma), 6, c.filled())))?
            .label(name.clone())
            .legend(move |(x, y)| Circle::new((x + 10, y), 5, c.filled()));
        chart.draw_series(std::iter::once(Text::new(
            name.clone(),
            (*mu, *sigma),
            (FONT, 16).into_font(),
        )))?;
    }
    legend!(chart, SeriesLabelPosition::UpperLeft)
}

fn history(root: &DrawingArea<SVGBackend, Shift>, r: &Value) -> Res {
    let h = arr(r, "history");
    let obj: Vec<(f64, f64)> = h
        .iter()
        .filter_map(|e| Some((num(e, "evaluation")?, num(e, "objective")?)))
        .collect();
    let best: Vec<(f64, f64)> = h
        .iter()
        .filter_map(|e| Some((num(e, "evaluation")?, num(e, "best_so_far")?)))
        .collect();
    if obj.is_empty() {
        return Err(missing("history"));
    }
    let x = range(obj.iter().map(|p| p.0), false);
    let y = range(obj.iter().chain(best.iter()).map(|p| p.1), false);
    let y_desc = match r.get("objective_measure").and_then(Value::as_str) {
        Some(m) if m.ends_with("angle") => format!("{m} [rad]"),
        Some(m) => m.to_string(),
        // stochastic_optimize minimizes the peak of the rock-angle PSD.
        None => "objective: peak PSD of θc [rad²/(rad/s)]".to_string(),
    };
    let (title, font) = caption("history");
    let mut chart = ChartBuilder::on(root)
        .caption(title, font)
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(75)
        .build_cartesian_2d(x.0..x.1, y.0..y.1)?;
    chart
        .configure_mesh()
        .x_desc("evaluation")
        .y_desc(y_desc)
        .y_label_formatter(&|v| format!("{v:.4}"))
        .label_style((FONT, 16))
        .draw()?;
    let feasible = |e: &Value| e.get("feasible").and_then(Value::as_bool).unwrap_or(true);
    chart
        .draw_series(
            h.iter()
                .filter(|e| feasible(e))
                .filter_map(|e| Some((num(e, "evaluation")?, num(e, "objective")?)))
                .map(|p| Circle::new(p, 3, color(7).filled())),
        )?
        .label("objective of each evaluation")
        .legend(|(x, y)| Circle::new((x + 10, y), 3, color(7).filled()));
    let infeasible: Vec<(f64, f64)> = h
        .iter()
        .filter(|e| !feasible(e))
        .filter_map(|e| Some((num(e, "evaluation")?, num(e, "objective")?)))
        .collect();
    if !infeasible.is_empty() {
        chart
            .draw_series(
                infeasible
                    .into_iter()
                    .map(|p| Cross::new(p, 4, color(1).stroke_width(2))),
            )?
            .label("infeasible")
            .legend(|(x, y)| Cross::new((x + 10, y), 4, color(1).stroke_width(2)));
    }
    chart
        .draw_series(LineSeries::new(best, color(0).stroke_width(2)))?
        .label("best so far")
        .legend(legend_line(color(0)));
    legend!(chart, SeriesLabelPosition::UpperRight)
}

fn before_after(root: &DrawingArea<SVGBackend, Shift>, r: &Value) -> Res {
    let before = sweep_xy(arr(r, "before"));
    let after = sweep_xy(arr(r, "after"));
    if before.is_empty() && after.is_empty() {
        return Err(missing("before / after sweeps"));
    }
    let all = before.iter().chain(after.iter());
    let x = range(all.clone().map(|p| p.0), false);
    let y = range(all.map(|p| p.1), true);
    let mut chart = speed_chart(
        root,
        "before_after",
        x,
        y,
        "max |θc| [deg]",
        omega_per_mph(arr(r, "before")),
    )?;
    chart
        .draw_series(LineSeries::new(before, color(7).stroke_width(2)))?
        .label("before (baseline)")
        .legend(legend_line(color(7)));
    let label = match num(r, "reduction_pct") {
        Some(p) => format!("after (optimized, −{p:.1} % objective)"),
        None => "after (optimized)".to_string(),
    };
    chart
        .draw_series(LineSeries::new(after, color(0).stroke_width(2)))?
        .label(label)
        .legend(legend_line(color(0)));
    legend!(chart, SeriesLabelPosition::UpperLeft)
}

/// A log-y PSD chart over ω; series are (label, color, points).
fn psd_chart(
    root: &DrawingArea<SVGBackend, Shift>,
    name: &str,
    omega: &[f64],
    series: Vec<(String, RGBColor, Vec<f64>)>,
    band: Option<(&[f64], &[f64])>,
    convention: &str,
) -> Res {
    let positive = |v: f64| v.is_finite() && v > 0.0;
    let all = series.iter().flat_map(|s| s.2.iter().copied()).chain(
        band.iter()
            .flat_map(|b| b.0.iter().chain(b.1.iter()).copied()),
    );
    let (y0, y1) = log_range(all);
    let (x0, x1) = range(omega.iter().copied(), false);
    let (title, font) = caption(name);
    let mut chart = ChartBuilder::on(root)
        .caption(title, font)
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(80)
        .build_cartesian_2d(x0.max(0.0)..x1, (y0..y1).log_scale())?;
    chart
        .configure_mesh()
        .x_desc("frequency ω [rad/s]")
        .y_desc(format!("PSD of θc [rad²/(rad/s)], {convention}"))
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .label_style((FONT, 16))
        .draw()?;
    if let Some((lo, hi)) = band {
        let c = color(0).mix(0.2);
        let mut poly: Vec<(f64, f64)> = omega
            .iter()
            .zip(hi.iter())
            .filter(|(_, v)| positive(**v))
            .map(|(w, v)| (*w, *v))
            .collect();
        let back: Vec<(f64, f64)> = omega
            .iter()
            .zip(lo.iter())
            .filter(|(_, v)| positive(**v))
            .map(|(w, v)| (*w, *v))
            .rev()
            .collect();
        poly.extend(back);
        chart
            .draw_series(std::iter::once(Polygon::new(poly, c.filled())))?
            .label("Monte Carlo 95 % interval")
            .legend(legend_box(c));
    }
    for (label, c, ys) in series {
        let pts: Vec<(f64, f64)> = omega
            .iter()
            .zip(ys.iter())
            .filter(|(_, v)| positive(**v))
            .map(|(w, v)| (*w, *v))
            .collect();
        chart
            .draw_series(LineSeries::new(pts, c.stroke_width(2)))?
            .label(label)
            .legend(legend_line(c));
    }
    legend!(chart, SeriesLabelPosition::UpperRight)
}

fn convention(p: &Value) -> String {
    p.get("convention")
        .and_then(Value::as_str)
        .unwrap_or("one_sided_per_rad_s")
        .replace('_', " ")
}

fn psd(root: &DrawingArea<SVGBackend, Shift>, r: &Value) -> Res {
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

fn rms_vs_speed(root: &DrawingArea<SVGBackend, Shift>, r: &Value) -> Res {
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

fn psd_before_after(root: &DrawingArea<SVGBackend, Shift>, r: &Value) -> Res {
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

fn psd_comparison(root: &DrawingArea<SVGBackend, Shift>, r: &Value) -> Res {
    let p = r.get("psd").ok_or_else(|| missing("psd"))?;
    let omega = nums(p, "omega_rad_s");
    let lo = nums(p, "ci95_lo");
    let hi = nums(p, "ci95_hi");
    let n = num(r, "realizations").unwrap_or(0.0);
    psd_chart(
        root,
        "psd_comparison",
        &omega,
        vec![
            (
                format!("Monte Carlo ({n} realizations, Welch)"),
                color(0),
                nums(p, "monte_carlo"),
            ),
            (
                "statistical linearization".into(),
                color(1),
                nums(p, "linearization"),
            ),
        ],
        Some((&lo, &hi)),
        &convention(p),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_follow_the_spec() {
        let s = serde_json::json!({"kind":"sweep","mode":"steady_state"});
        assert_eq!(names_for_spec(&s), vec!["sweep", "branches"]);
        let s = serde_json::json!({"kind":"stochastic","speeds_mph":{"from":5,"to":6,"step":1}});
        assert_eq!(names_for_spec(&s), vec!["rms_vs_speed"]);
        assert!(matches!(
            render("nope", &Value::Null),
            Err(PlotError::Unknown(_))
        ));
    }

    #[test]
    fn a_sweep_plot_is_an_svg() {
        let r = serde_json::json!({"points":[
            {"speed_mph":10.0,"omega_rad_s":2.36,"max_abs_rock_angle_deg":1.0},
            {"speed_mph":12.0,"omega_rad_s":2.83,"max_abs_rock_angle_deg":2.0}],
            "peak":{"speed_mph":12.0,"max_abs_rock_angle_deg":2.0}});
        let svg = render("sweep", &r).unwrap();
        assert!(svg.starts_with("<svg"), "{svg}");
        assert!(svg.contains("<polyline"));
        assert!(svg.contains("rad/s"));
    }
}
