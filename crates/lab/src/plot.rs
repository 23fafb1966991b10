//! Figures as SVG with plotters: simple line and scatter charts in one style.

use std::path::Path;

use anyhow::{Result, anyhow};
use plotters::prelude::*;

/// One curve of a chart.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend label.
    pub label: String,
    /// Points (x, y).
    pub points: Vec<(f64, f64)>,
    /// Draw as markers instead of a line.
    pub markers: bool,
}

impl Series {
    /// A line.
    pub fn line(label: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self {
            label: label.into(),
            points,
            markers: false,
        }
    }
    /// Markers.
    pub fn markers(label: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self {
            label: label.into(),
            points,
            markers: true,
        }
    }
}

/// A chart's labels.
#[derive(Debug, Clone)]
pub struct Chart<'a> {
    /// Title above the plot.
    pub title: &'a str,
    /// X axis label with unit.
    pub x_label: &'a str,
    /// Y axis label with unit.
    pub y_label: &'a str,
}

const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(0, 0, 0),
];

/// Largest magnitude drawn on either axis: the figures show mm, kPa and s, and a value
/// beyond this is an overflow or a unit error. Plotters' tick computation does not return on
/// a range like ±1e308, so such points are left out (and counted in the caption).
pub const MAX_PLOTTED: f64 = 1e6;

/// Whether a point is drawn: both coordinates finite and within ±[`MAX_PLOTTED`].
fn drawable(p: &(f64, f64)) -> bool {
    p.0.abs() <= MAX_PLOTTED && p.1.abs() <= MAX_PLOTTED
}

/// An axis range covering `values` (all drawable), padded by 5 %, never empty: the span is
/// at least a millionth of the magnitude (and 1e-9), so that the bounds differ in f64 and
/// plotters finds a handful of ticks.
fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    if !(lo.is_finite() && hi.is_finite()) {
        return (0.0, 1.0);
    }
    let scale = lo.abs().max(hi.abs());
    let pad = ((hi - lo) * 0.05).max(scale * 1e-6).max(1e-9);
    (lo - pad, hi + pad)
}

/// The runs of consecutive drawable points of `points`: a line is broken where a point is
/// left out rather than drawn across it.
fn runs(points: &[(f64, f64)]) -> Vec<Vec<(f64, f64)>> {
    points
        .split(|p| !drawable(p))
        .filter(|r| !r.is_empty())
        .map(<[_]>::to_vec)
        .collect()
}

/// Draws `series` into an SVG file at `path` (800 × 500 px).
///
/// Points with a coordinate that is not finite or beyond ±[`MAX_PLOTTED`] are not drawn
/// (lines break there), and the title says how many were left out; the axes cover the
/// remaining points. Always returns: no input makes the drawing hang.
pub fn chart(path: &Path, chart: &Chart<'_>, series: &[Series]) -> Result<()> {
    let err = |e: &dyn std::fmt::Display| anyhow!("cannot draw {}: {e}", path.display());
    let skipped: usize = series
        .iter()
        .map(|s| s.points.iter().filter(|p| !drawable(p)).count())
        .sum();
    let title = match skipped {
        0 => chart.title.to_owned(),
        1 => format!(
            "{} (1 point not drawn: not finite or beyond ±{MAX_PLOTTED:e})",
            chart.title
        ),
        n => format!(
            "{} ({n} points not drawn: not finite or beyond ±{MAX_PLOTTED:e})",
            chart.title
        ),
    };
    let drawn = || {
        series
            .iter()
            .flat_map(|s| s.points.iter().filter(|p| drawable(p)))
    };
    let root = SVGBackend::new(path, (800, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let (x0, x1) = range(drawn().map(|p| p.0));
    let (y0, y1) = range(drawn().map(|p| p.1));
    let mut c = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| err(&e))?;
    c.configure_mesh()
        .x_desc(chart.x_label)
        .y_desc(chart.y_label)
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(|e| err(&e))?;
    for (i, s) in series.iter().enumerate() {
        let color = PALETTE[i % PALETTE.len()];
        if s.markers {
            let points = s.points.iter().filter(|p| drawable(p));
            c.draw_series(points.map(|&p| Circle::new(p, 3, color.filled())))
                .map_err(|e| err(&e))?
                .label(s.label.clone())
                .legend(move |(x, y)| Circle::new((x + 10, y), 3, color.filled()));
        } else {
            let mut runs = runs(&s.points);
            if runs.is_empty() {
                runs.push(Vec::new()); // keep the legend entry
            }
            for (k, run) in runs.into_iter().enumerate() {
                let drawn = c
                    .draw_series(LineSeries::new(run, color.stroke_width(2)))
                    .map_err(|e| err(&e))?;
                if k == 0 {
                    drawn.label(s.label.clone()).legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                    });
                }
            }
        }
    }
    c.configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::mpsc;
    use std::time::Duration;

    /// Draws on another thread and fails if it does not return within 60 s (a hang).
    fn draw_within_a_minute(name: &str, series: Vec<Series>) -> String {
        let dir = std::env::temp_dir().join(format!("softctl-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(name);
        let (tx, rx) = mpsc::channel();
        let p = path.clone();
        std::thread::spawn(move || {
            let chart_labels = Chart {
                title: "history",
                x_label: "t [s]",
                y_label: "tip [mm]",
            };
            let _ = tx.send(chart(&p, &chart_labels, &series).map_err(|e| e.to_string()));
        });
        match rx.recv_timeout(Duration::from_secs(60)) {
            Ok(r) => r.unwrap(),
            Err(_) => panic!("drawing {name} did not return within 60 s"),
        }
        std::fs::read_to_string(&path).unwrap()
    }

    #[test]
    fn absurd_and_non_finite_values_are_skipped_with_a_note_and_never_hang() {
        let t: Vec<f64> = (0..50).map(|k| 0.02 * f64::from(k)).collect();
        let mut x: Vec<(f64, f64)> = t.iter().map(|&t| (t, 10.0 * t)).collect();
        x[20].1 = 1e308;
        x[21].1 = -1e308;
        x[22].1 = f64::NAN;
        x[23].1 = f64::INFINITY;
        let y: Vec<(f64, f64)> = t.iter().map(|&t| (t, 1e308)).collect();
        let svg = draw_within_a_minute(
            "absurd.svg",
            vec![Series::line("x", x), Series::markers("y", y)],
        );
        assert!(svg.contains("54 points not drawn"), "{svg}");
        // only the sane values set the axes: x·10 stays below 10 mm
        assert!(!svg.contains("e30"), "{svg}");
    }

    #[test]
    fn a_single_point_and_an_all_absurd_chart_are_drawn() {
        draw_within_a_minute("one.svg", vec![Series::line("x", vec![(0.0, 1e5)])]);
        let svg = draw_within_a_minute(
            "none.svg",
            vec![Series::line("x", vec![(0.0, 1e308), (1e308, -1e308)])],
        );
        assert!(svg.contains("2 points not drawn"), "{svg}");
    }

    #[test]
    fn huge_but_plausible_ranges_and_tiny_spans_are_drawn() {
        // 1e6 mm on a span of 1e-9: plotters must still find its ticks
        let pts = vec![(0.0, 1e6), (1.0, 1e6 - 1e-9), (2.0, -1e6)];
        draw_within_a_minute("wide.svg", vec![Series::line("x", pts)]);
        let flat = vec![(5e5, 123456.789), (5e5, 123456.789)];
        draw_within_a_minute("flat.svg", vec![Series::markers("x", flat)]);
    }
}
