//! Training curves (paper Figs. 2 and 4): success rate and path ratio (%) at every
//! evaluation vs exploration steps, one line per run, a colour per configuration.

use std::path::Path;

use plotters::prelude::*;

use crate::plot::{PlotError, Rgb};

/// One run's curve.
pub struct Series {
    pub label: String,
    pub colour: Rgb,
    /// (exploration steps, success rate %, path ratio %).
    pub points: Vec<(f64, f64, f64)>,
}

/// Colours per configuration, in table order.
pub const PALETTE: [Rgb; 4] = [
    (31, 119, 180),
    (214, 39, 40),
    (44, 160, 44),
    (148, 103, 189),
];

/// Writes a two-panel figure (a: success rate, b: path ratio) to `path` (.png or .svg).
pub fn save(path: &Path, title: &str, series: &[Series]) -> Result<(), PlotError> {
    crate::plot::save_figure(path, (1300, 520), &Curves { title, series })
}

struct Curves<'a> {
    title: &'a str,
    series: &'a [Series],
}

impl crate::plot::Figure for Curves<'_> {
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, plotters::coord::Shift>,
    ) -> Result<(), String> {
        draw(root, self.title, self.series)
    }
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    series: &[Series],
) -> Result<(), String> {
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    root.fill(&WHITE).map_err(e)?;
    let root = root.titled(title, ("sans-serif", 22)).map_err(e)?;
    let panels = root.split_evenly((1, 2));
    let x_max = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.0))
        .fold(1.0f64, f64::max)
        * 1.02;
    for (k, (area, what)) in panels
        .iter()
        .zip(["a  Success rate (%)", "b  Path ratio (%)"])
        .enumerate()
    {
        let mut chart = ChartBuilder::on(area)
            .caption(what, ("sans-serif", 18))
            .margin(14)
            .x_label_area_size(42)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..x_max, y_min(series, k)..102.0)
            .map_err(e)?;
        chart
            .configure_mesh()
            .light_line_style(RGBColor(235, 235, 235))
            .x_desc("exploration steps")
            .y_desc(if k == 0 {
                "success rate (%)"
            } else {
                "path ratio (%)"
            })
            .x_label_formatter(&|v| fmt_steps_axis(*v))
            .y_label_formatter(&|v| format!("{v:.0}"))
            .label_style(("sans-serif", 13))
            .draw()
            .map_err(e)?;
        let mut labelled = Vec::new();
        for s in series {
            let c = RGBColor(s.colour.0, s.colour.1, s.colour.2);
            let pts: Vec<(f64, f64)> = s
                .points
                .iter()
                .map(|p| (p.0, if k == 0 { p.1 } else { p.2 }))
                .collect();
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 3, c.filled())))
                .map_err(e)?;
            let line = chart
                .draw_series(LineSeries::new(pts, c.stroke_width(2)))
                .map_err(e)?;
            if !labelled.contains(&s.label) {
                labelled.push(s.label.clone());
                line.label(s.label.clone()).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(3))
                });
            }
        }
        if !series.is_empty() {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK.mix(0.3))
                .label_font(("sans-serif", 13))
                .position(SeriesLabelPosition::LowerRight)
                .draw()
                .map_err(e)?;
        }
    }
    Ok(())
}

/// Axis labels for exploration steps: 800, 2.5k, 250k, 1.5M.
fn fmt_steps_axis(v: f64) -> String {
    let a = v.abs();
    if a >= 1e6 {
        format!("{:.2}M", v / 1e6).replace(".00M", "M")
    } else if a >= 1e3 {
        format!("{:.1}k", v / 1e3).replace(".0k", "k")
    } else {
        format!("{v:.0}")
    }
}

/// The lower end of panel `k`'s y axis: 0, or below the lowest value (a path ratio is
/// negative when the tip ends farther from the target than it started).
fn y_min(series: &[Series], k: usize) -> f64 {
    let lo = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| if k == 0 { p.1 } else { p.2 }))
        .fold(0.0f64, f64::min);
    if lo < 0.0 { lo - 2.0 } else { 0.0 }
}
