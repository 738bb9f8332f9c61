//! The plot of a `simulate` study: rock angle and cross level vs time.

use plotters::coord::Shift;
use plotters::prelude::*;
use serde_json::Value;

use super::axes::{caption, color, fmt_deg, legend_box, legend_line, range, Res, FONT};
use super::data::{arr, missing, nums};

pub(super) fn rock_angle(root: &DrawingArea<SVGBackend, Shift>, r: &Value) -> Res {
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
