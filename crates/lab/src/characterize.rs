//! `softctl characterize`: the step responses and the hysteresis loop of a simulated unit
//! (docs/simulator.md §8), measured the way one would on the bench, with figures.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use serde::Serialize;
use softctl_core::{Plant, PressureCommand};
use softctl_sim::{SimParams, Simulator};

use crate::plot::{Chart, Series, chart};

/// Arguments of `softctl characterize`.
#[derive(Debug, Clone)]
#[cfg_attr(feature = "clap", derive(clap::Args))]
pub struct CharacterizeSpec {
    /// Simulated unit (0 = nominal).
    #[cfg_attr(feature = "clap", arg(long, default_value_t = 0))]
    pub unit: u64,
    /// Folder for the figures and `characterization.json`.
    #[cfg_attr(feature = "clap", arg(long, default_value = "docs/figures"))]
    pub out: PathBuf,
    /// Also write the unit's parameters to `<out>/sim_params.json` (a template for
    /// `--sim-params`).
    #[cfg_attr(feature = "clap", arg(long))]
    pub dump_params: bool,
}

/// The command's defaults; a required option (a path, a trajectory) is empty and must be
/// set (`CharacterizeSpec { field: …, ..Default::default() }`).
impl Default for CharacterizeSpec {
    fn default() -> Self {
        Self {
            unit: 0,
            out: PathBuf::from("docs/figures"),
            dump_params: false,
        }
    }
}

/// A pressure step measured at 1 kHz.
#[derive(Debug, Clone, Serialize)]
pub struct PressureStep {
    /// What was stepped.
    pub name: String,
    /// Time to 63.2 % of the step, chamber pressure, s.
    pub tau63_chamber: f64,
    /// Time to 63.2 % of the step, sensor reading, s.
    pub tau63_sensor: f64,
    /// 10-90 % rise (or fall) time of the chamber pressure, s.
    pub rise_10_90: f64,
    /// Overshoot beyond the final value, % of the step.
    pub overshoot_pct: f64,
}

/// A tip step measured at 1 kHz on the noise-free motion capture.
#[derive(Debug, Clone, Serialize)]
pub struct TipStep {
    /// What was stepped.
    pub name: String,
    /// Size of the step at the end of the 3 s hold, mm.
    pub size_mm: f64,
    /// Time to 63.2 % of it, s.
    pub t63: f64,
    /// Time to 90 %, s.
    pub t90: f64,
    /// Time after which the tip stays within ±5 % of the step of its 3 s value, s.
    pub settle_5pct: f64,
    /// Fraction reached at 0.1 s, 0.5 s, 1 s.
    pub fraction_at: [f64; 3],
}

/// The hysteresis loop under a slow triangular ramp.
#[derive(Debug, Clone, Serialize)]
pub struct Hysteresis {
    /// Ramp rate, kPa/s.
    pub rate_kpa_per_s: f64,
    /// Largest gap between the loading and unloading branches at equal pressure, mm.
    pub max_gap_mm: f64,
    /// Pressure at which the gap is largest, kPa.
    pub at_kpa: f64,
}

/// Everything `characterize` measures.
#[derive(Debug, Clone, Serialize)]
pub struct Characterization {
    /// The unit.
    pub unit: u64,
    /// Inner-loop pressure steps.
    pub pressure_steps: Vec<PressureStep>,
    /// Tip steps.
    pub tip_steps: Vec<TipStep>,
    /// Hysteresis of chamber 1 (lateral) and of all chambers (axial).
    pub hysteresis: Vec<(String, Hysteresis)>,
}

/// First time at which `y` has covered `frac` of the step from `y0` to `y1`.
fn crossing(t: &[f64], y: &[f64], y0: f64, y1: f64, frac: f64) -> f64 {
    t.iter()
        .zip(y)
        .find(|&(_, &v)| (v - y0) / (y1 - y0) >= frac)
        .map_or(f64::NAN, |(&t, _)| t)
}

fn settled_sim(params: &SimParams, hold: [f64; 3]) -> Result<Simulator> {
    let mut sim = Simulator::with_preroll(params.clone().noiseless(), 0, 0.0)?;
    for _ in 0..3000 {
        sim.step_inner_kpa(hold);
    }
    Ok(sim)
}

fn pressure_step(
    params: &SimParams,
    name: &str,
    slug: &str,
    from: [f64; 3],
    to: [f64; 3],
    ch: usize,
    out: &Path,
) -> Result<PressureStep> {
    let mut sim = settled_sim(params, from)?;
    let (y0, y1) = (sim.chamber_pressure_kpa()[ch], to[ch]);
    let (mut t, mut chamber, mut sensor) = (vec![], vec![], vec![]);
    for k in 0..1000 {
        let used = sim.step_inner_kpa(to);
        t.push((k + 1) as f64 * 1e-3);
        chamber.push(sim.chamber_pressure_kpa()[ch]);
        sensor.push(used[ch]);
    }
    let peak = if y1 > y0 {
        chamber.iter().cloned().fold(f64::MIN, f64::max)
    } else {
        chamber.iter().cloned().fold(f64::MAX, f64::min)
    };
    let file = out.join(format!("pressure_step_{slug}.svg"));
    chart(
        &file,
        &Chart {
            title: &format!("Pressure step {name} (inner PI loop, 1 kHz)"),
            x_label: "t [s]",
            y_label: "pressure [kPa gauge]",
        },
        &[
            Series::line(
                "chamber",
                t.iter().copied().zip(chamber.iter().copied()).collect(),
            ),
            Series::line(
                "sensor (valve end)",
                t.iter().copied().zip(sensor.iter().copied()).collect(),
            ),
            Series::line("set-point", vec![(0.0, y1), (1.0, y1)]),
        ],
    )?;
    Ok(PressureStep {
        name: name.into(),
        tau63_chamber: crossing(&t, &chamber, y0, y1, 0.632),
        tau63_sensor: crossing(&t, &sensor, y0, y1, 0.632),
        rise_10_90: crossing(&t, &chamber, y0, y1, 0.9) - crossing(&t, &chamber, y0, y1, 0.1),
        overshoot_pct: 100.0 * ((peak - y1) / (y1 - y0)).max(0.0),
    })
}

fn tip_step(
    params: &SimParams,
    name: &str,
    slug: &str,
    from: [f64; 3],
    to: [f64; 3],
    out: &Path,
) -> Result<TipStep> {
    let mut sim = settled_sim(params, from)?;
    let start = sim.ideal_tip_mm();
    let (mut t, mut d) = (vec![], vec![]);
    let mut trace = vec![];
    for k in 0..3000 {
        sim.step_inner_kpa(to);
        let tip = sim.ideal_tip_mm();
        t.push((k + 1) as f64 * 1e-3);
        d.push(tip - start);
        trace.push(tip);
    }
    let fin = *d.last().unwrap();
    let size = fin.norm();
    let frac: Vec<f64> = d.iter().map(|v| v.dot(&fin) / (size * size)).collect();
    let last_out = t
        .iter()
        .zip(&frac)
        .rev()
        .find(|&(_, &f)| (f - 1.0).abs() > 0.05)
        .map_or(0.0, |(&t, _)| t);
    let at = |s: f64| frac[((s / 1e-3).round() as usize).min(frac.len()) - 1];
    let file = out.join(format!("tip_step_{slug}.svg"));
    chart(
        &file,
        &Chart {
            title: &format!("Tip step: {name}"),
            x_label: "t [s]",
            y_label: "tip position [mm]",
        },
        &[
            Series::line("x", t.iter().zip(&trace).map(|(&t, p)| (t, p.x)).collect()),
            Series::line("y", t.iter().zip(&trace).map(|(&t, p)| (t, p.y)).collect()),
            Series::line("z", t.iter().zip(&trace).map(|(&t, p)| (t, p.z)).collect()),
        ],
    )?;
    Ok(TipStep {
        name: name.into(),
        size_mm: size,
        t63: crossing(&t, &frac, 0.0, 1.0, 0.632),
        t90: crossing(&t, &frac, 0.0, 1.0, 0.9),
        settle_5pct: last_out,
        fraction_at: [at(0.1), at(0.5), at(1.0)],
    })
}

/// Slow triangular ramps 0 → 241 → 0 kPa, two cycles, through the 50 Hz plant interface
/// with the unit's normal measurement noise: returns (pressure, coordinate) on the second
/// cycle's loading and unloading branches.
#[allow(clippy::type_complexity)] // two branches of (kPa, mm) points
fn ramp(
    params: &SimParams,
    chambers: [bool; 3],
    axis: usize,
    rate: f64,
) -> Result<(Vec<(f64, f64)>, Vec<(f64, f64)>)> {
    let mut sim = Simulator::new(params.clone(), 7)?;
    let half = 241.0 / rate;
    let steps = (4.0 * half / sim.dt()).round() as usize;
    let (mut up, mut down) = (vec![], vec![]);
    for k in 0..steps {
        let t = k as f64 * sim.dt();
        let phase = (t % (2.0 * half)) / half;
        let level = 241.0 * if phase < 1.0 { phase } else { 2.0 - phase };
        let cmd = chambers.map(|on| if on { level } else { 0.0 });
        let m = sim.step(PressureCommand::saturate(cmd, 241.0)?)?;
        if let (Some(tip), true) = (m.tip, t >= 2.0 * half) {
            let ch = chambers.iter().position(|&c| c).unwrap_or(0);
            let p = m.pressure[ch];
            if phase < 1.0 {
                up.push((p, tip[axis]))
            } else {
                down.push((p, tip[axis]))
            }
        }
    }
    Ok((up, down))
}

fn branch_gap(up: &[(f64, f64)], down: &[(f64, f64)]) -> (f64, f64) {
    // mean of each branch in 10 kPa bins, largest difference between the branches
    let bin = |v: &[(f64, f64)], lo: f64| {
        let sel: Vec<f64> = v
            .iter()
            .filter(|p| p.0 >= lo && p.0 < lo + 10.0)
            .map(|p| p.1)
            .collect();
        (!sel.is_empty()).then(|| sel.iter().sum::<f64>() / sel.len() as f64)
    };
    let mut best = (0.0, 0.0);
    for b in 1..23 {
        let lo = b as f64 * 10.0;
        if let (Some(a), Some(c)) = (bin(up, lo), bin(down, lo))
            && (a - c).abs() > best.0
        {
            best = ((a - c).abs(), lo + 5.0);
        }
    }
    best
}

/// Runs every measurement and writes the figures into `out`.
pub fn characterize(unit: u64, out: &Path) -> Result<Characterization> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let params = SimParams::unit(unit);
    let pressure_steps = vec![
        pressure_step(
            &params,
            "0 -> 120 kPa, one chamber",
            "one_chamber",
            [0.0; 3],
            [120.0, 0.0, 0.0],
            0,
            out,
        )?,
        pressure_step(
            &params,
            "0 -> 150 kPa, all chambers",
            "all_chambers",
            [0.0; 3],
            [150.0; 3],
            0,
            out,
        )?,
        pressure_step(
            &params,
            "120 -> 0 kPa, exhaust",
            "exhaust",
            [120.0, 0.0, 0.0],
            [0.0; 3],
            0,
            out,
        )?,
    ];
    let tip_steps = vec![
        tip_step(
            &params,
            "lateral: chamber 1, 0 -> 120 kPa",
            "lateral",
            [0.0; 3],
            [120.0, 0.0, 0.0],
            out,
        )?,
        tip_step(
            &params,
            "release: chamber 1, 120 -> 0 kPa",
            "release",
            [120.0, 0.0, 0.0],
            [0.0; 3],
            out,
        )?,
        tip_step(
            &params,
            "axial: all chambers, 0 -> 150 kPa",
            "axial",
            [0.0; 3],
            [150.0; 3],
            out,
        )?,
    ];
    let rate = 241.0 / 30.0;
    let (up1, down1) = ramp(&params, [true, false, false], 1, rate)?;
    let (up3, down3) = ramp(&params, [true; 3], 2, rate)?;
    for (file, what, up, down) in [
        (
            "hysteresis_lateral.svg",
            "chamber 1 alone, tip y",
            &up1,
            &down1,
        ),
        (
            "hysteresis_axial.svg",
            "all chambers together, tip z",
            &up3,
            &down3,
        ),
    ] {
        chart(
            &out.join(file),
            &Chart {
                title: &format!(
                    "Hysteresis, {what}: ramp 0 -> 241 -> 0 kPa at 8 kPa/s (2nd cycle, 50 Hz mocap)"
                ),
                x_label: "measured pressure [kPa gauge]",
                y_label: "tip coordinate [mm]",
            },
            &[
                Series::line("loading", up.clone()),
                Series::line("unloading", down.clone()),
            ],
        )?;
    }
    let g1 = branch_gap(&up1, &down1);
    let g3 = branch_gap(&up3, &down3);
    Ok(Characterization {
        unit,
        pressure_steps,
        tip_steps,
        hysteresis: vec![
            (
                "chamber 1, tip y".into(),
                Hysteresis {
                    rate_kpa_per_s: rate,
                    max_gap_mm: g1.0,
                    at_kpa: g1.1,
                },
            ),
            (
                "all chambers, tip z".into(),
                Hysteresis {
                    rate_kpa_per_s: rate,
                    max_gap_mm: g3.0,
                    at_kpa: g3.1,
                },
            ),
        ],
    })
}

/// `softctl characterize`: [`characterize`] of the unit, then `characterization.json`
/// (and `sim_params.json` with `--dump-params`) beside the figures.
pub fn run(args: &CharacterizeSpec) -> Result<Characterization> {
    let c = characterize(args.unit, &args.out)?;
    let json = args.out.join("characterization.json");
    std::fs::write(&json, serde_json::to_string_pretty(&c)? + "\n")
        .with_context(|| format!("cannot write {}", json.display()))?;
    if args.dump_params {
        let p = args.out.join("sim_params.json");
        std::fs::write(
            &p,
            serde_json::to_string_pretty(&SimParams::unit(args.unit))? + "\n",
        )
        .with_context(|| format!("cannot write {}", p.display()))?;
    }
    Ok(c)
}
