//! The plots of a `sweep` study: peak rock angle vs speed, and the up/down branches of a
//! steady-state sweep with their jumps.

use plotters::coord::Shift;
use plotters::prelude::*;
use serde_json::Value;

use super::axes::{color, legend, legend_line, range, speed_chart, Res, FONT};
use super::data::{arr, missing, num, omega_per_mph, sweep_xy};

pub(super) fn sweep(root: &DrawingArea<SVGBackend, Shift>, r: &Value) -> Res {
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

pub(super) fn branches(root: &DrawingArea<SVGBackend, Shift>, r: &Value) -> Res {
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
