//! The plots of a `sensitivity` study: sweep families, peak change per parameter value,
//! Morris μ*–σ.

use plotters::coord::Shift;
use plotters::prelude::*;
use serde_json::Value;

use super::axes::{
    caption, color, distinct, legend, legend_box, legend_line, range, speed_chart, Res, FONT,
};
use super::data::{arr, missing, num, sweep_xy};

pub(super) fn families(root: &DrawingArea<SVGBackend, Shift>, r: &Value) -> Res {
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

pub(super) fn peak_change(root: &DrawingArea<SVGBackend, Shift>, r: &Value) -> Res {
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

pub(super) fn morris(root: &DrawingArea<SVGBackend, Shift>, r: &Value) -> Res {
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
