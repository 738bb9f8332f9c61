//! The plots of a `sensitivity` study: sweep families, peak change per parameter value,
//! Morris μ*–σ.

use crate::study::sensitivity::SensitivityResult;
use plotters::coord::Shift;
use plotters::prelude::*;

use super::axes::{
    caption, color, distinct, legend, legend_box, legend_line, range, speed_chart, Res, FONT,
};
use super::data::{finite, missing, sweep_xy, Inputs};

pub(super) fn families(
    root: &DrawingArea<SVGBackend, Shift>,
    r: &SensitivityResult,
    _: &Inputs,
) -> Res {
    let base = sweep_xy(&r.baseline.points);
    let mut curves: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
    for p in &r.parameters {
        for v in &p.values {
            curves.push((format!("{} = {}", p.name, v.value), sweep_xy(&v.points)));
        }
    }
    if curves.is_empty() {
        return Err(missing("sensitivity parameters"));
    }
    let all: Vec<(f64, f64)> = curves
        .iter()
        .flat_map(|c| c.1.iter().copied())
        .chain(base.iter().copied())
        .collect();
    let x = range(all.iter().map(|p| p.0), false);
    let y = range(all.iter().map(|p| p.1), true);
    let mut chart = speed_chart(root, "families", x, y, "max |θc| [deg]", None)?;
    if !base.is_empty() {
        chart
            .draw_series(LineSeries::new(base, BLACK.stroke_width(3)))?
            .label("baseline")
            .legend(legend_line(RGBColor(0, 0, 0)));
    }
    let n = curves.len();
    for (i, (label, xy)) in curves.into_iter().enumerate() {
        // One colour per curve, never repeated (the palette's 10 cycle).
        let c = distinct(i, n);
        chart
            .draw_series(LineSeries::new(xy, c.stroke_width(2)))?
            .label(label)
            .legend(legend_line(c));
    }
    legend!(chart, SeriesLabelPosition::UpperLeft)
}

pub(super) fn peak_change(
    root: &DrawingArea<SVGBackend, Shift>,
    r: &SensitivityResult,
    _: &Inputs,
) -> Res {
    let rows: Vec<(String, f64)> = r
        .rows
        .iter()
        .filter(|row| finite(&(row.value, row.change_pct)))
        .map(|row| (format!("{} = {}", row.parameter, row.value), row.change_pct))
        .collect();
    if rows.is_empty() {
        return Err(missing("sensitivity rows"));
    }
    let n = rows.len();
    let (y0, y1) = range(rows.iter().map(|r| r.1), true);
    // Headroom above the bars for the legend, so it covers none of them.
    let y1 = y1 + 0.3 * (y1 - y0);
    let labels: Vec<String> = rows.iter().map(|r| r.0.clone()).collect();
    let (title, font) = caption("peak_change");
    let mut chart = ChartBuilder::on(root)
        .caption(title, font)
        .margin(12)
        .x_label_area_size(120)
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
        // Upright labels overlap once there are more than a few values.
        .x_label_style((FONT, 14).into_font().transform(FontTransform::Rotate90))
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

pub(super) fn morris(
    root: &DrawingArea<SVGBackend, Shift>,
    r: &SensitivityResult,
    _: &Inputs,
) -> Res {
    let m = r.morris.as_ref().ok_or_else(|| missing("morris"))?;
    let effects: Vec<(String, f64, f64)> = m
        .effects
        .iter()
        .filter(|e| finite(&(e.mu_star, e.sigma)))
        .map(|e| (e.name.clone(), e.mu_star, e.sigma))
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
    let n = effects.len();
    for (i, (name, mu, sigma)) in effects.iter().enumerate() {
        let c = distinct(i, n);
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
