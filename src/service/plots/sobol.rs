//! The plot of a `sobol` study: first-order and total indices per input with their 95 %
//! bootstrap intervals, and the Morris μ* of the same inputs when the study ran one
//! (scaled so the largest μ* sits at the largest total index).

use crate::study::sobol::{SobolIndex, SobolResult};
use plotters::coord::Shift;
use plotters::prelude::*;

use super::axes::{caption, color, legend, legend_box, Res, FONT};
use super::data::{missing, tag, Inputs};

/// A number, if it can be drawn.
fn num(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

/// An interval, if both its ends can be drawn.
fn ci([a, b]: [f64; 2]) -> Option<(f64, f64)> {
    Some((num(a)?, num(b)?))
}

/// The first-order or total index of an input, with its interval.
type Index = fn(&SobolIndex) -> (f64, [f64; 2]);

pub(super) fn sobol(root: &DrawingArea<SVGBackend, Shift>, r: &SobolResult, _: &Inputs) -> Res {
    let rows = &r.indices;
    if rows.is_empty() {
        return Err(missing("Sobol indices"));
    }
    let n = rows.len();
    let hi = rows
        .iter()
        .filter_map(|x| ci(x.total_ci).map(|c| c.1).or(num(x.total)))
        .fold(1.0_f64, f64::max);
    let lo = rows
        .iter()
        .filter_map(|x| ci(x.first_order_ci).map(|c| c.0))
        .fold(0.0_f64, f64::min);
    let labels: Vec<String> = rows.iter().map(|x| x.parameter.clone()).collect();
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
            tag(&r.measure).replace('_', " ")
        ))
        .label_style((FONT, 16))
        .draw()?;
    let first: Index = |x| (x.first_order, x.first_order_ci);
    let total: Index = |x| (x.total, x.total_ci);
    for (k, (key, label)) in [(first, "first order S"), (total, "total S_T")]
        .into_iter()
        .enumerate()
    {
        let c = color(k);
        let off = if k == 0 { -0.2 } else { 0.2 };
        chart
            .draw_series(rows.iter().enumerate().filter_map(|(i, x)| {
                let v = num(key(x).0)?;
                let xc = i as f64 + off;
                Some(Rectangle::new(
                    [(xc - 0.17, 0.0), (xc + 0.17, v)],
                    c.filled(),
                ))
            }))?
            .label(label)
            .legend(legend_box(c.to_rgba()));
        chart.draw_series(rows.iter().enumerate().filter_map(|(i, x)| {
            let (a, b) = ci(key(x).1)?;
            let xc = i as f64 + off;
            Some(PathElement::new(
                vec![(xc, a), (xc, b)],
                BLACK.stroke_width(2),
            ))
        }))?;
    }
    if let Some(m) = &r.morris {
        let effects = &m.effects;
        let mu = |name: &str| {
            effects
                .iter()
                .find(|e| e.name == name)
                .and_then(|e| num(e.mu_star))
        };
        let max_mu = effects
            .iter()
            .filter_map(|e| num(e.mu_star))
            .fold(0.0_f64, f64::max);
        let max_total = rows
            .iter()
            .filter_map(|x| num(x.total))
            .fold(0.0_f64, f64::max);
        if max_mu > 0.0 {
            let c = color(2);
            chart
                .draw_series(rows.iter().enumerate().filter_map(|(i, x)| {
                    let m = mu(&x.parameter)?;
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
