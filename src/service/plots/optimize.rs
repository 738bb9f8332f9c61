//! The plots of an `optimize` study: the evaluation history (also drawn for
//! `stochastic_optimize`) and the sweep before / after.

use plotters::coord::Shift;
use plotters::prelude::*;
use serde_json::Value;

use super::axes::{caption, color, legend, legend_line, range, speed_chart, Res, FONT};
use super::data::{arr, missing, num, omega_per_mph, sweep_xy};

pub(super) fn history(root: &DrawingArea<SVGBackend, Shift>, r: &Value) -> Res {
    let h = arr(r, "history");
    // Angles in degrees, as every other plot (the result keeps the seed's radians).
    let (scale, y_desc) = match r.get("objective_measure").and_then(Value::as_str) {
        Some(m) if m.ends_with("angle") => (180.0 / std::f64::consts::PI, format!("{m} [deg]")),
        Some(m) => (1.0, m.to_string()),
        // stochastic_optimize minimizes the peak of the rock-angle PSD.
        None => (1.0, "objective: peak PSD of θc [rad²/(rad/s)]".to_string()),
    };
    let obj: Vec<(f64, f64)> = h
        .iter()
        .filter_map(|e| Some((num(e, "evaluation")?, scale * num(e, "objective")?)))
        .collect();
    let best: Vec<(f64, f64)> = h
        .iter()
        .filter_map(|e| Some((num(e, "evaluation")?, scale * num(e, "best_so_far")?)))
        .collect();
    if obj.is_empty() {
        return Err(missing("history"));
    }
    let x = range(obj.iter().map(|p| p.0), false);
    let y = range(obj.iter().chain(best.iter()).map(|p| p.1), false);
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
                .filter_map(|e| Some((num(e, "evaluation")?, scale * num(e, "objective")?)))
                .map(|p| Circle::new(p, 3, color(7).filled())),
        )?
        .label("objective of each evaluation")
        .legend(|(x, y)| Circle::new((x + 10, y), 3, color(7).filled()));
    let infeasible: Vec<(f64, f64)> = h
        .iter()
        .filter(|e| !feasible(e))
        .filter_map(|e| Some((num(e, "evaluation")?, scale * num(e, "objective")?)))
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

pub(super) fn before_after(root: &DrawingArea<SVGBackend, Shift>, r: &Value) -> Res {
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
