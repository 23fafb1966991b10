//! The three-chamber simulator is bit for bit what it was before the chamber count became
//! a parameter: the repository's reproduction of the paper's tables depends on every
//! number of units 0..=n staying the same.
//!
//! The hashes below were taken from the three-chamber-only code (commit f54658c) and
//! checked again after the generalisation to n chambers; a change of any bit of a unit's
//! parameters or of a measurement (time, tip, pressure, noise-free tip) changes them. If a
//! deliberate physics change moves them, say so in the commit and docs/simulator.md.

use softctl_core::{Plant, PressureCommand};
use softctl_sim::{SimParams, Simulator};

/// FNV-1a over 64-bit words.
#[derive(Debug)]
struct Fnv(u64);

impl Fnv {
    fn new() -> Self {
        Self(0xcbf2_9ce4_8422_2325)
    }
    fn word(&mut self, w: u64) {
        for b in w.to_le_bytes() {
            self.0 ^= u64::from(b);
            self.0 = self.0.wrapping_mul(0x0100_0000_01b3);
        }
    }
    fn floats(&mut self, v: &[f64]) {
        for x in v {
            self.word(x.to_bits());
        }
    }
}

/// 2000 samples (40 s) of a staircase on `unit` with noise stream `seed`.
fn run_hash(unit: u64, seed: u64) -> u64 {
    let levels = [
        [0.0, 0.0, 0.0],
        [200.0, 30.0, 120.0],
        [50.0, 241.0, 10.0],
        [141.0, 141.0, 141.0],
        [241.0, 0.0, 0.0],
        [0.0, 180.0, 60.0],
        [10.0, 20.0, 241.0],
    ];
    let mut sim = Simulator::new(SimParams::unit(unit), seed).unwrap();
    let mut h = Fnv::new();
    let i = sim.info().initial;
    h.floats(&[i.t]);
    h.floats(i.pressure.as_slice());
    h.floats(i.tip.unwrap().as_slice());
    for k in 0..2000 {
        let cmd = PressureCommand::saturate(levels[(k / 37) % levels.len()], 241.0).unwrap();
        let m = sim.step(cmd).unwrap();
        h.floats(&[m.t]);
        match m.tip {
            Some(tip) => h.floats(tip.as_slice()),
            None => h.word(u64::MAX),
        }
        h.floats(m.pressure.as_slice());
        h.floats(sim.ground_truth().unwrap().as_slice());
    }
    h.0
}

#[test]
fn unit_parameters_are_unchanged() {
    let mut h = Fnv::new();
    for unit in 0..40 {
        for b in format!("{:?}", SimParams::unit(unit)).bytes() {
            h.word(u64::from(b));
        }
    }
    assert_eq!(
        h.0, 0xcc65b67fee0557c1,
        "hash of the Debug text of units 0..40"
    );
}

#[test]
fn three_chamber_runs_are_unchanged() {
    assert_eq!(run_hash(0, 1), 0x89d2135854267cad, "unit 0, seed 1");
    assert_eq!(run_hash(3, 4), 0x65f8ccec58da9606, "unit 3, seed 4");
}
