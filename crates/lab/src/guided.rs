//! The obstacle layer's numbers and Fig. 10 (distance L(t) with r_in, r_out and the active
//! intervals shaded) of a `softctl track --obstacle FILE.csv` run.

use std::path::Path;

use anyhow::{Result, anyhow};
use plotters::prelude::*;
use serde::Serialize;
use softctl_core::reference::obstacle::ObstacleConfig;
use softctl_core::reference::trajectory::Trajectory;
use softctl_core::runtime::closed_loop::LoopRow;

/// What the obstacle layer did in a run (`summary.json` → `obstacle`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ObstacleStats {
    /// Where L was measured from: `measured-tip` (the paper) or `reference`.
    pub distance_from: softctl_core::reference::obstacle::DistanceFrom,
    /// Inner safety distance r_in, mm.
    pub r_in_mm: f64,
    /// Outer safety distance r_out, mm.
    pub r_out_mm: f64,
    /// Smallest measured tip-obstacle distance L over the run, mm.
    pub min_distance_mm: f64,
    /// Smallest distance of the noise-free tip to the obstacle (simulated plants), mm.
    pub min_distance_true_mm: Option<f64>,
    /// Time with the modification active (L < r_out, w > 0), s.
    pub active_s: f64,
    /// Number of separate active intervals.
    pub active_intervals: usize,
    /// Largest |p_mod − p_ref| in the samples with L ≥ r_out, mm: 0 when the nominal
    /// reference is restored exactly beyond r_out.
    pub max_deviation_beyond_r_out_mm: f64,
}

/// The largest step of the controller's reference between consecutive rows, mm.
pub fn max_reference_step(rows: &[LoopRow]) -> f64 {
    rows.windows(2)
        .map(|w| (w[1].row.reference - w[0].row.reference).norm())
        .fold(0.0, f64::max)
}

/// The obstacle statistics of `rows` (`None` if no row had an obstacle).
pub fn obstacle_stats(rows: &[LoopRow], config: &ObstacleConfig, dt: f64) -> Option<ObstacleStats> {
    let with: Vec<&LoopRow> = rows
        .iter()
        .filter(|r| r.reference.blend.is_some())
        .collect();
    if with.is_empty() {
        return None;
    }
    let mut min_l = f64::INFINITY;
    let mut min_true: Option<f64> = None;
    let (mut active_s, mut intervals, mut was_active, mut dev) = (0.0, 0, false, 0.0f64);
    for r in rows {
        let (Some(b), Some(o)) = (r.reference.blend, r.reference.obstacle) else {
            was_active = false;
            continue;
        };
        if let Some(p) = r.row.tip {
            min_l = min_l.min((p - o).norm());
        }
        if let Some(p) = r.row.truth {
            let d = (p - o).norm();
            min_true = Some(min_true.map_or(d, |m: f64| m.min(d)));
        }
        let active = b.active();
        if active {
            active_s += dt;
            if !was_active {
                intervals += 1;
            }
        }
        was_active = active;
        if b.distance >= config.r_out {
            dev = dev.max((r.reference.modified - r.reference.nominal).norm());
        }
    }
    Some(ObstacleStats {
        distance_from: config.distance_from,
        r_in_mm: config.r_in,
        r_out_mm: config.r_out,
        min_distance_mm: min_l,
        min_distance_true_mm: min_true,
        active_s,
        active_intervals: intervals,
        max_deviation_beyond_r_out_mm: dev,
    })
}

/// Reads an obstacle path file (`t,x,y,z`, the strict reader of path files).
pub fn read_obstacle(path: &Path) -> Result<Trajectory> {
    let text = crate::limits::read_text(path, crate::limits::MAX_TEXT_BYTES)?;
    let t = Trajectory::from_path_csv(&path.display().to_string(), &text)?;
    // the run lasts as long as the obstacle's path (its periods are checked at the plant's)
    crate::limits::run_seconds(
        &format!("the obstacle path {}", path.display()),
        t.duration(),
    )?;
    Ok(t)
}

/// Intervals `[t0, t1)` where the obstacle modification is active (w > 0).
fn active_intervals(rows: &[LoopRow]) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    let mut start: Option<f64> = None;
    for r in rows {
        let active = r.reference.blend.is_some_and(|b| b.active());
        match (active, start) {
            (true, None) => start = Some(r.row.t),
            (false, Some(s)) => {
                out.push((s, r.row.t));
                start = None;
            }
            _ => {}
        }
    }
    if let (Some(s), Some(last)) = (start, rows.last()) {
        out.push((s, last.row.t));
    }
    out
}

const ORANGE: RGBColor = RGBColor(255, 127, 14);
const GREEN: RGBColor = RGBColor(44, 160, 44);
const RED: RGBColor = RGBColor(214, 39, 40);
const BLUE: RGBColor = RGBColor(31, 119, 180);

/// Fig. 10 of Kumar & Barth: (a) x, y, z histories and (b) the distance L(t), with the
/// active intervals shaded orange and nominal tracking green, and r_in, r_out dashed.
pub fn figure_obstacle(dir: &Path, rows: &[LoopRow], config: &ObstacleConfig) -> Result<()> {
    let active = active_intervals(rows);
    let (t0, t1) = (
        rows.first().map_or(0.0, |r| r.row.t),
        rows.last().map_or(1.0, |r| r.row.t).max(1e-6),
    );
    let path = dir.join("fig10_distance.svg");
    let err = |e: &dyn std::fmt::Display| anyhow!("cannot draw {}: {e}", path.display());
    {
        let root = SVGBackend::new(&path, (900, 420)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(&e))?;
        let l: Vec<(f64, f64)> = rows
            .iter()
            .filter_map(|r| r.tip_obstacle_distance().map(|d| (r.row.t, d)))
            .collect();
        let y1 = l
            .iter()
            .map(|p| p.1)
            .fold(config.r_out, f64::max)
            .min(400.0)
            * 1.1;
        let mut c = ChartBuilder::on(&root)
            .caption(
                "Fig. 10(b): obstacle-tip distance L (orange: modification active, green: nominal)",
                ("sans-serif", 18),
            )
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(t0..t1, 0.0..y1)
            .map_err(|e| err(&e))?;
        c.configure_mesh()
            .x_desc("t [s]")
            .y_desc("L [mm]")
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(|e| err(&e))?;
        shade(&mut c, &active, t0, t1, 0.0, y1).map_err(|e| err(&e))?;
        c.draw_series(LineSeries::new(l, BLUE.stroke_width(2)))
            .map_err(|e| err(&e))?
            .label("L = ‖p − p_o‖")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE.stroke_width(2)));
        for (r, color, label) in [
            (config.r_out, ORANGE, format!("r_out = {} mm", config.r_out)),
            (config.r_in, RED, format!("r_in = {} mm", config.r_in)),
        ] {
            c.draw_series(DashedLineSeries::new(
                vec![(t0, r), (t1, r)],
                8,
                5,
                color.stroke_width(2),
            ))
            .map_err(|e| err(&e))?
            .label(label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
            });
        }
        c.configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(|e| err(&e))?;
        root.present().map_err(|e| err(&e))?;
    }
    let path = dir.join("fig10_positions.svg");
    let err = |e: &dyn std::fmt::Display| anyhow!("cannot draw {}: {e}", path.display());
    let root = SVGBackend::new(&path, (900, 900)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let panels = root.split_evenly((3, 1));
    for (i, (area, axis)) in panels.iter().zip(["x", "y", "z"]).enumerate() {
        let nominal: Vec<(f64, f64)> = rows
            .iter()
            .map(|r| (r.row.t, r.reference.nominal[i]))
            .collect();
        let reference: Vec<(f64, f64)> =
            rows.iter().map(|r| (r.row.t, r.row.reference[i])).collect();
        let tip: Vec<(f64, f64)> = rows
            .iter()
            .filter_map(|r| r.row.tip.map(|p| (r.row.t, p[i])))
            .collect();
        let obstacle: Vec<(f64, f64)> = rows
            .iter()
            .filter_map(|r| r.reference.obstacle.map(|p| (r.row.t, p[i])))
            .collect();
        let (lo, hi) = reference
            .iter()
            .chain(&tip)
            .chain(&nominal)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
                (a.min(p.1), b.max(p.1))
            });
        let pad = ((hi - lo) * 0.08).max(1.0);
        let (lo, hi) = if lo.is_finite() {
            (lo - pad, hi + pad)
        } else {
            (0.0, 1.0)
        };
        let mut c = ChartBuilder::on(area)
            .caption(
                if i == 0 {
                    "Fig. 10(a): positions (orange: modification active)"
                } else {
                    ""
                },
                ("sans-serif", 18),
            )
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(60)
            .build_cartesian_2d(t0..t1, lo..hi)
            .map_err(|e| err(&e))?;
        c.configure_mesh()
            .x_desc("t [s]")
            .y_desc(format!("{axis} [mm]"))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(|e| err(&e))?;
        shade(&mut c, &active, t0, t1, lo, hi).map_err(|e| err(&e))?;
        let clipped: Vec<(f64, f64)> = obstacle
            .into_iter()
            .filter(|p| p.1 >= lo && p.1 <= hi)
            .collect();
        for (points, color, label, dashed) in [
            (nominal, RGBColor(120, 120, 120), "nominal p_ref", true),
            (reference, BLACK, "reference to the controller", false),
            (tip, RED, "measured tip", false),
        ] {
            if dashed {
                c.draw_series(DashedLineSeries::new(points, 6, 4, color.stroke_width(1)))
                    .map_err(|e| err(&e))?
                    .label(label)
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(1))
                    });
            } else {
                c.draw_series(LineSeries::new(points, color.stroke_width(2)))
                    .map_err(|e| err(&e))?
                    .label(label)
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                    });
            }
        }
        c.draw_series(clipped.iter().map(|&p| Circle::new(p, 1, BLUE.filled())))
            .map_err(|e| err(&e))?
            .label("obstacle")
            .legend(|(x, y)| Circle::new((x + 10, y), 3, BLUE.filled()));
        if i == 0 {
            c.configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .position(SeriesLabelPosition::UpperRight)
                .draw()
                .map_err(|e| err(&e))?;
        }
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

type Cartesian<'a, 'b> = ChartContext<
    'a,
    SVGBackend<'b>,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

/// Shades the whole time axis: green for nominal tracking, orange over `active`.
fn shade(
    c: &mut Cartesian<'_, '_>,
    active: &[(f64, f64)],
    t0: f64,
    t1: f64,
    lo: f64,
    hi: f64,
) -> Result<(), String> {
    c.draw_series(std::iter::once(Rectangle::new(
        [(t0, lo), (t1, hi)],
        GREEN.mix(0.10).filled(),
    )))
    .map_err(|e| e.to_string())?;
    c.draw_series(
        active
            .iter()
            .map(|&(a, b)| Rectangle::new([(a, lo), (b, hi)], ORANGE.mix(0.25).filled())),
    )
    .map_err(|e| e.to_string())?;
    Ok(())
}
