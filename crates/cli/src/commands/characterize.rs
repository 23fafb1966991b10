//! `softctl characterize`: [`softctl_lab::characterize::run`], rendered as three markdown
//! tables.

use anyhow::Result;
use softctl_lab::characterize::{self, Characterization, CharacterizeSpec};

/// Runs `softctl characterize`.
pub fn run(args: CharacterizeSpec) -> Result<()> {
    let c = characterize::run(&args)?;
    tables(&c)?;
    note!(
        "figures and characterization.json in {}",
        args.out.display()
    );
    Ok(())
}

/// The pressure steps, the tip steps and the hysteresis loops.
fn tables(c: &Characterization) -> Result<()> {
    outln!("| pressure step | τ63 chamber | τ63 sensor | 10-90 % | overshoot |")?;
    outln!("|---|---|---|---|---|")?;
    for s in &c.pressure_steps {
        outln!(
            "| {} | {:.0} ms | {:.0} ms | {:.0} ms | {:.1} % |",
            s.name,
            s.tau63_chamber * 1e3,
            s.tau63_sensor * 1e3,
            s.rise_10_90 * 1e3,
            s.overshoot_pct
        )?;
    }
    outln!("\n| tip step | size | t63 | t90 | settling (±5 %) | at 0.1 / 0.5 / 1 s |")?;
    outln!("|---|---|---|---|---|---|")?;
    for s in &c.tip_steps {
        outln!(
            "| {} | {:.1} mm | {:.0} ms | {:.0} ms | {:.2} s | {:.0} / {:.0} / {:.0} % |",
            s.name,
            s.size_mm,
            s.t63 * 1e3,
            s.t90 * 1e3,
            s.settle_5pct,
            100.0 * s.fraction_at[0],
            100.0 * s.fraction_at[1],
            100.0 * s.fraction_at[2]
        )?;
    }
    outln!("\n| hysteresis | ramp | largest branch gap |")?;
    outln!("|---|---|---|")?;
    for (name, h) in &c.hysteresis {
        outln!(
            "| {name} | {:.1} kPa/s | {:.1} mm at {:.0} kPa |",
            h.rate_kpa_per_s,
            h.max_gap_mm,
            h.at_kpa
        )?;
    }
    Ok(())
}
