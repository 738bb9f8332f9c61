//! The plots of an `optimize` study: the evaluation history (also drawn for
//! `stochastic_optimize`) and the sweep before / after.

use crate::study::optimize::OptimizeResult;
use plotters::coord::Shift;
use plotters::prelude::*;

use super::axes::{caption, color, legend, legend_line, range, speed_chart, Res, FONT};
use super::data::{finite, missing, omega_per_mph, sweep_xy, tag, Inputs};

/// One evaluation of a search's history: (evaluation, objective, best so far, feasible).
pub(super) type Evaluation = (f64, f64, f64, bool);

pub(super) fn history(
    root: &DrawingArea<SVGBackend, Shift>,
    r: &OptimizeResult,
    _: &Inputs,
) -> Res {
    let rows: Vec<Evaluation> = r
        .history
        .iter()
        .map(|e| (e.evaluation as f64, e.objective, e.best_so_far, e.feasible))
        .collect();
    draw_history(root, Some(&tag(&r.objective_measure)), &rows)
}

/// The history of a search minimizing `measure` (`None`: stochastic_optimize's peak PSD);
/// an infinite objective (an infeasible design's barrier) is left out.
pub(super) fn draw_history(
    root: &DrawingArea<SVGBackend, Shift>,
    measure: Option<&str>,
    h: &[Evaluation],
) -> Res {
    // Angles in degrees, as every other plot (the result keeps the seed's radians).
    // Each measure in the unit of its objective: only max |θc| is kept in radians (peak to
    // peak and the worst stable response are degrees already).
    let (scale, y_desc) = match measure {
        Some(m @ "max_abs_rock_angle") => (180.0 / std::f64::consts::PI, format!("{m} [deg]")),
        Some(m @ ("peak_to_peak_rock_angle" | "worst_stable_amplitude")) => {
            (1.0, format!("{m} [deg]"))
        }
        Some(m @ "max_side_bearing_force") => (1.0, format!("{m} [lbf]")),
        Some(m) => (1.0, m.to_string()),
        // stochastic_optimize minimizes the peak of the rock-angle PSD.
        None => (1.0, "objective: peak PSD of θc [rad²/(rad/s)]".to_string()),
    };
    let objective = |e: &Evaluation| (e.0, scale * e.1);
    let obj: Vec<(f64, f64)> = h.iter().map(objective).filter(finite).collect();
    let best: Vec<(f64, f64)> = h
        .iter()
        .map(|e| (e.0, scale * e.2))
        .filter(finite)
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
    chart
        .draw_series(
            h.iter()
                .filter(|e| e.3)
                .map(objective)
                .filter(finite)
                .map(|p| Circle::new(p, 3, color(7).filled())),
        )?
        .label("objective of each evaluation")
        .legend(|(x, y)| Circle::new((x + 10, y), 3, color(7).filled()));
    let infeasible: Vec<(f64, f64)> = h
        .iter()
        .filter(|e| !e.3)
        .map(objective)
        .filter(finite)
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

pub(super) fn before_after(
    root: &DrawingArea<SVGBackend, Shift>,
    r: &OptimizeResult,
    _: &Inputs,
) -> Res {
    let before = sweep_xy(&r.before);
    let after = sweep_xy(&r.after);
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
        omega_per_mph(&r.before),
    )?;
    chart
        .draw_series(LineSeries::new(before, color(7).stroke_width(2)))?
        .label("before (baseline)")
        .legend(legend_line(color(7)));
    let p = r.reduction_pct;
    let label = if p.is_finite() {
        format!("after (optimized, −{p:.1} % objective)")
    } else {
        "after (optimized)".to_string()
    };
    chart
        .draw_series(LineSeries::new(after, color(0).stroke_width(2)))?
        .label(label)
        .legend(legend_line(color(0)));
    legend!(chart, SeriesLabelPosition::UpperLeft)
}
