//! The zoo's valves, measured from the pressure the plant reports: the dead time of
//! `deadtime` to one inner step, the fill and exhaust τ63 of `slowvalve`, and the pressure
//! limit of `lowpressure` (commands beyond p_max never give a chamber pressure above it).

// knobs and exact zeros (a vented chamber before its dead time) are compared exactly
#![allow(clippy::float_cmp)]

use softctl_core::{Plant, PressureCommand};
use softctl_sim::zoo::{ZooParams, ZooPlant};

/// The member noise-free (its pressure reading is then the chamber pressure), with
/// period `dt` s.
fn plant(name: &str, dt: f64) -> ZooPlant {
    let mut p = ZooParams::named(name).unwrap().noiseless();
    p.dt = dt;
    ZooPlant::new(p, 0).unwrap()
}

fn cmd(p: [f64; 3]) -> PressureCommand {
    PressureCommand::saturate(p, 241.0).unwrap()
}

/// Pressure of chamber 1 after each of `n` periods of command `p`, with the sample time.
fn record(plant: &mut ZooPlant, p: [f64; 3], n: usize) -> Vec<(f64, f64)> {
    (0..n)
        .map(|_| {
            let m = plant.step(cmd(p)).unwrap();
            (m.t, m.pressure[0])
        })
        .collect()
}

/// First time (linear interpolation between samples) the record crosses `level` going
/// in the direction of `rising`.
fn crossing(rec: &[(f64, f64)], level: f64, rising: bool) -> f64 {
    let above = |v: f64| if rising { v >= level } else { v <= level };
    let i = rec.iter().position(|&(_, v)| above(v)).unwrap();
    assert!(i > 0, "crossed at the first sample");
    let ((t0, v0), (t1, v1)) = (rec[i - 1], rec[i]);
    t0 + (level - v0) / (v1 - v0) * (t1 - t0)
}

#[test]
fn deadtime_member_waits_its_dead_time() {
    let tau_d = ZooParams::named("deadtime").unwrap().valve.dead_time;
    // at 1 kHz: the first sample with pressure is the end of the first inner step the
    // valve acts in, t = τ_d + 1 ms
    let mut fast = plant("deadtime", 0.001);
    let rec = record(&mut fast, [100.0, 0.0, 0.0], 200);
    let first = rec.iter().find(|&&(_, p)| p > 0.0).unwrap().0;
    let measured = first - 0.001;
    eprintln!("deadtime: measured dead time {measured:.4} s, knob {tau_d} s");
    assert!(
        (measured - tau_d).abs() <= 0.001 + 1e-12,
        "{measured} vs {tau_d}"
    );
    // at its own 50 Hz: nothing at t = 0.06 s (3 periods), pressure at 0.08 s
    let mut slow = plant("deadtime", 0.02);
    let rec = record(&mut slow, [100.0, 0.0, 0.0], 5);
    assert_eq!(rec[2], (0.06, 0.0), "{rec:?}");
    assert!(rec[3].1 > 0.0, "{rec:?}");
}

#[test]
fn slowvalve_fills_and_exhausts_with_its_time_constants() {
    let v = ZooParams::named("slowvalve").unwrap().valve;
    let mut p = plant("slowvalve", 0.001);
    let rec = record(&mut p, [200.0, 0.0, 0.0], 3000);
    let fill = crossing(&rec, 200.0 * (1.0 - (-1.0f64).exp()), true) - v.dead_time;
    // settle, then exhaust from 200 kPa to 0
    let settled = record(&mut p, [200.0, 0.0, 0.0], 5000).last().unwrap().1;
    assert!((settled - 200.0).abs() < 1e-6, "{settled}");
    let rec = record(&mut p, [0.0; 3], 3000);
    let t0 = p.time() - 3.0;
    let exhaust = crossing(&rec, 200.0 * (-1.0f64).exp(), false) - t0 - v.dead_time;
    eprintln!(
        "slowvalve: tau63 fill {fill:.4} s (knob {}), exhaust {exhaust:.4} s (knob {})",
        v.tau_fill, v.tau_exhaust
    );
    // linear interpolation on a 1 ms grid: well within 0.5 ms
    assert!((fill - v.tau_fill).abs() < 5e-4, "{fill}");
    assert!((exhaust - v.tau_exhaust).abs() < 5e-4, "{exhaust}");
}

#[test]
fn lowpressure_never_exceeds_its_limit() {
    let mut p = plant("lowpressure", 0.02);
    let p_max = p.params().p_max;
    assert_eq!(p_max, 120.0);
    assert_eq!(p.info().p_max, 120.0);
    let mut highest: f64 = 0.0;
    // full-scale commands (241 kPa, twice the limit), steps and reversals
    let seq = [
        [241.0, 241.0, 241.0],
        [0.0, 241.0, 130.0],
        [241.0, 0.0, 0.0],
        [121.0, 119.0, 241.0],
    ];
    for c in seq.iter().cycle().take(40) {
        for _ in 0..50 {
            let m = p.step(cmd(*c)).unwrap();
            highest = highest.max(m.pressure.amax());
            let chamber = p.chamber_pressure();
            assert!(chamber.iter().all(|&x| x <= p_max), "{chamber:?}");
        }
    }
    eprintln!("lowpressure: highest measured pressure {highest:.6} kPa (p_max {p_max})");
    assert!(highest <= p_max && highest > p_max - 1e-3, "{highest}");
}
