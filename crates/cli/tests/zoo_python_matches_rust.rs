//! The independent cross-check of the zoo's equations: `crates/sim/zoo/zoo_plant.py`, a
//! pure-Python implementation written from docs/zoo.md, driven over the exec protocol
//! (`softctl_hw::ExecPlant`), gives the same measurements as the Rust `ZooPlant` for the
//! same commands, to 1e-6 mm and 1e-6 kPa, with the noise off.
//!
//! `modal` runs on the script's own built-in knobs (transcribed from docs/zoo.md, not
//! from the Rust table); every other member on the knobs the Rust side serialises.

mod common;

use std::path::PathBuf;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use softctl_core::{Measurement, Plant, PressureCommand};
use softctl_hw::{ExecConfig, ExecPlant};
use softctl_sim::zoo::{NAMES, ZooParams, ZooPlant};

const TOL: f64 = 1e-6;

fn script() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../sim/zoo/zoo_plant.py")
}

/// Staircase levels (held 5 to 40 periods, one chamber at a time vented or at full scale
/// now and then) interleaved with ramps: steps, reversals and slow sweeps, so the dead
/// time, both lag directions and the hysteresis are all exercised.
fn commands(p_max: f64, n: usize) -> Vec<[f64; 3]> {
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let mut out = Vec::with_capacity(n);
    while out.len() < n {
        let hold = rng.random_range(5..40);
        let level: [f64; 3] = std::array::from_fn(|_| match rng.random_range(0..6) {
            0 => 0.0,
            1 => p_max,
            _ => rng.random::<f64>() * p_max,
        });
        if rng.random_range(0..4) == 0 {
            let from = *out.last().unwrap_or(&[0.0; 3]);
            for k in 1..=hold {
                let s = k as f64 / hold as f64;
                out.push(std::array::from_fn(|i| from[i] + s * (level[i] - from[i])));
            }
        } else {
            out.extend(std::iter::repeat_n(level, hold));
        }
    }
    out.truncate(n);
    out
}

fn max_diff(a: &Measurement, b: &Measurement) -> (f64, f64) {
    let tip = match (a.tip, b.tip) {
        (Some(x), Some(y)) => (x - y).amax(),
        _ => f64::INFINITY,
    };
    (tip, (a.pressure - b.pressure).amax())
}

fn compare(name: &str, python_args: &str) {
    let params = ZooParams::named(name).unwrap().noiseless();
    let mut rust = ZooPlant::new(params.clone(), 0).unwrap();
    let command = format!(
        "python3 {} --noiseless {python_args}",
        common::sh_quote(&script().display().to_string())
    );
    let config = ExecConfig {
        // the zoo has a 100 Hz member; the protocol's 50 Hz rule is not what is tested here
        expected_dt: None,
        ..ExecConfig::default()
    };
    let mut python = ExecPlant::spawn(&command, config)
        .unwrap_or_else(|e| panic!("{name}: cannot start {command}: {e}"));
    assert!((python.dt() - rust.dt()).abs() < 1e-12, "{name}: dt");
    assert!(
        (python.p_max() - rust.p_max()).abs() < 1e-12,
        "{name}: p_max"
    );
    let (mut worst_tip, mut worst_p) = max_diff(&rust.info().initial, &python.info().initial);
    for (k, c) in commands(params.p_max, 1500).into_iter().enumerate() {
        let c = PressureCommand::saturate(c, params.p_max).unwrap();
        let a = rust.step(c).unwrap();
        let b = python.step(c).unwrap();
        assert!(
            (a.t - b.t).abs() < 1e-9,
            "{name} step {k}: t {} vs {}",
            a.t,
            b.t
        );
        let (tip, p) = max_diff(&a, &b);
        assert!(
            tip <= TOL && p <= TOL,
            "{name} step {k}: Rust {a:?} vs Python {b:?} (tip {tip:e} mm, pressure {p:e} kPa)"
        );
        worst_tip = worst_tip.max(tip);
        worst_p = worst_p.max(p);
    }
    python.stop().unwrap();
    eprintln!(
        "{name}: Python and Rust agree to {worst_tip:.1e} mm and {worst_p:.1e} kPa over 1500 periods"
    );
}

#[test]
fn modal_in_python_matches_the_rust_plant() {
    compare("modal", "");
}

#[test]
fn every_other_member_in_python_matches_the_rust_plant() {
    let dir = common::Scratch::new("zoo_python");
    for name in NAMES.iter().filter(|&&n| n != "modal") {
        let file = dir.join(&format!("{name}.json"));
        let params = ZooParams::named(name).unwrap();
        std::fs::write(&file, serde_json::to_string_pretty(&params).unwrap()).unwrap();
        let args = format!("--params {}", common::sh_quote(&file.display().to_string()));
        compare(name, &args);
    }
}
