//! The plot of a `sobol` study: first-order and total indices per input with their 95 %
//! bootstrap intervals, and the Morris μ* of the same inputs when the study ran one
//! (scaled so the largest μ* sits at the largest total index).

use plotters::coord::Shift;
use plotters::prelude::*;
use serde_json::Value;

use super::axes::{caption, color, legend, legend_box, Res, FONT};
use super::data::{arr, missing, num};

fn ci(v: &Value, key: &str) -> Option<(f64, f64)> {
    let a = v.get(key)?.as_array()?;
    Some((a.first()?.as_f64()?, a.get(1)?.as_f64()?))
}

pub(super) fn sobol(root: &DrawingArea<SVGBackend, Shift>, r: &Value) -> Res {
    let rows = arr(r, "indices");
    if rows.is_empty() {
        return Err(missing("Sobol indices"));
    }
    let n = rows.len();
    let hi = rows
        .iter()
        .filter_map(|x| ci(x, "total_ci").map(|c| c.1).or(num(x, "total")))
        .fold(1.0_f64, f64::max);
    let lo = rows
        .iter()
        .filter_map(|x| ci(x, "first_order_ci").map(|c| c.0))
        .fold(0.0_f64, f64::min);
    let labels: Vec<String> = rows
        .iter()
        .map(|x| {
            x.get("parameter")
                .and_then(Value::as_str)
                .unwrap_or("?")
                .to_string()
        })
        .collect();
    let (title, font) = caption("sobol");
    let mut chart = ChartBuilder::on(root)
        .caption(title, font)
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(65)
        .build_cartesian_2d(-0.5f64..(n as f64 - 0.5), lo..hi * 1.25)?;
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
        .x_labels(n * 2 + 1)
        .x_label_formatter(&fmt)
        .x_desc("input")
        .y_desc(format!(
            "Sobol index of {}",
            r.get("measure")
                .and_then(Value::as_str)
                .unwrap_or("the measure")
                .replace('_', " ")
        ))
        .label_style((FONT, 16))
        .draw()?;
    for (k, (key, label)) in [("first_order", "first order S"), ("total", "total S_T")]
        .into_iter()
        .enumerate()
    {
        let c = color(k);
        let off = if k == 0 { -0.2 } else { 0.2 };
        chart
            .draw_series(rows.iter().enumerate().filter_map(|(i, x)| {
                let v = num(x, key)?;
                let xc = i as f64 + off;
                Some(Rectangle::new(
                    [(xc - 0.17, 0.0), (xc + 0.17, v)],
                    c.filled(),
                ))
            }))?
            .label(label)
            .legend(legend_box(c.to_rgba()));
        chart.draw_series(rows.iter().enumerate().filter_map(|(i, x)| {
            let (a, b) = ci(x, &format!("{key}_ci"))?;
            let xc = i as f64 + off;
            Some(PathElement::new(
                vec![(xc, a), (xc, b)],
                BLACK.stroke_width(2),
            ))
        }))?;
    }
    let effects = r.pointer("/morris/effects").and_then(Value::as_array);
    if let Some(effects) = effects {
        let mu = |name: &str| {
            effects
                .iter()
                .find(|e| e.get("name").and_then(Value::as_str) == Some(name))
                .and_then(|e| num(e, "mu_star"))
        };
        let max_mu = effects
            .iter()
            .filter_map(|e| num(e, "mu_star"))
            .fold(0.0_f64, f64::max);
        let max_total = rows
            .iter()
            .filter_map(|x| num(x, "total"))
            .fold(0.0_f64, f64::max);
        if max_mu > 0.0 {
            let c = color(2);
            chart
                .draw_series(rows.iter().enumerate().filter_map(|(i, x)| {
                    let m = mu(x.get("parameter")?.as_str()?)?;
                    Some(Circle::new(
                        (i as f64, m / max_mu * max_total),
                        6,
                        c.filled(),
                    ))
                }))?
                .label("Morris μ* (scaled)")
                .legend(legend_box(c.to_rgba()));
        }
    }
    legend!(chart, SeriesLabelPosition::UpperRight)
}
