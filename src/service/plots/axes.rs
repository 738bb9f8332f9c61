//! Shared SVG helpers: canvas size, font, axis ranges, colours, legends, and the two chart
//! layouts used by several study kinds (speed axis with ω on top, log-y PSD).

use std::error::Error;

use crate::lyapunov::PsdConvention;
use plotters::coord::Shift;
use plotters::prelude::*;

use super::catalog::title_of;

pub(super) const W: u32 = 900;
pub(super) const H: u32 = 520;
pub(super) const FONT: &str = "sans-serif";

pub(super) type Res = Result<(), Box<dyn Error>>;

/// A range around the values with a little headroom; never empty.
pub(super) fn range(vals: impl IntoIterator<Item = f64>, include_zero: bool) -> (f64, f64) {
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
pub(super) fn log_range(vals: impl IntoIterator<Item = f64>) -> (f64, f64) {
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

pub(super) fn color(i: usize) -> RGBColor {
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

pub(super) fn legend_line(c: RGBColor) -> impl Fn((i32, i32)) -> PathElement<(i32, i32)> {
    move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
}

pub(super) fn legend_box(c: RGBAColor) -> impl Fn((i32, i32)) -> Rectangle<(i32, i32)> {
    move |(x, y)| Rectangle::new([(x, y - 5), (x + 16, y + 5)], c.filled())
}

pub(super) fn caption(name: &str) -> (&'static str, (&'static str, u32)) {
    (title_of(name), (FONT, 22))
}

pub(super) fn fmt_deg(v: &f64) -> String {
    format!("{v:.2}")
}

pub(super) type Xy = plotters::coord::cartesian::Cartesian2d<
    plotters::coord::types::RangedCoordf64,
    plotters::coord::types::RangedCoordf64,
>;

/// A speed chart, with a top axis in rad/s when `k` (rad/s per mph) is known.
pub(super) fn speed_chart<'a, 'b>(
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

/// A criterion's limit as a dashed red horizontal line across `x`, labelled.
pub(super) fn criterion_line<DB: DrawingBackend>(
    chart: &mut ChartContext<'_, DB, Xy>,
    x: (f64, f64),
    y: f64,
    label: String,
) -> Res
where
    DB::ErrorType: 'static,
{
    let c = RGBColor(200, 0, 0);
    chart
        .draw_series(DashedLineSeries::new(
            vec![(x.0, y), (x.1, y)],
            10,
            5,
            c.stroke_width(2),
        ))?
        .label(label)
        .legend(move |(x0, y0)| PathElement::new(vec![(x0, y0), (x0 + 20, y0)], c.stroke_width(1)));
    Ok(())
}

/// `n` colours as far apart as hues allow (for families larger than the palette).
pub(super) fn distinct(i: usize, n: usize) -> RGBColor {
    if n <= 10 {
        return color(i);
    }
    let (r, g, b) = HSLColor(i as f64 / n as f64, 0.7, 0.42).rgb();
    RGBColor(r, g, b)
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

pub(super) use legend;

/// A log-y PSD chart over ω; series are (label, color, points).
pub(super) fn psd_chart(
    root: &DrawingArea<SVGBackend, Shift>,
    name: &str,
    omega: &[f64],
    series: Vec<(String, RGBColor, &[f64])>,
    band: Option<(&[f64], &[f64])>,
    convention: &str,
) -> Res {
    let positive = |v: f64| v.is_finite() && v > 0.0;
    // A point is drawn where ω is finite and the value positive (a log axis).
    let at = |w: &f64, v: &f64| w.is_finite() && positive(*v);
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
            .filter(|(w, v)| at(w, v))
            .map(|(w, v)| (*w, *v))
            .collect();
        let back: Vec<(f64, f64)> = omega
            .iter()
            .zip(lo.iter())
            .filter(|(w, v)| at(w, v))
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
            .filter(|(w, v)| at(w, v))
            .map(|(w, v)| (*w, *v))
            .collect();
        chart
            .draw_series(LineSeries::new(pts, c.stroke_width(2)))?
            .label(label)
            .legend(legend_line(c));
    }
    legend!(chart, SeriesLabelPosition::UpperRight)
}

/// A PSD convention as the axis names it (`one sided per rad s`).
pub(super) fn convention(c: &PsdConvention) -> String {
    super::data::tag(c).replace('_', " ")
}
