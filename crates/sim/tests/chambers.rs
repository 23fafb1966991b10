//! The simulator with n = 1..=8 chambers, end to end through the `Plant` interface
//! (docs/simulator.md §1, "n chambers"): symmetric commands give symmetric poses, one
//! chamber bends the tip away from itself, rotating the command by one chamber rotates the
//! tip by 360°/n, long noisy runs stay finite, and a command of another count is refused.
//!
//! The physics checks run the nominal actuator without noise and read the noise-free
//! motion capture (`Plant::ground_truth`).

use nalgebra::{Rotation3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use softctl_core::chambers::{Channels, MAX_CHANNELS};
use softctl_core::{Plant, PlantError, PressureCommand};
use softctl_sim::zoo::{NAMES, ZooParams, ZooPlant};
use softctl_sim::{SimParams, Simulator};

const P_MAX: f64 = 241.0;

fn ch(n: usize) -> Channels {
    Channels::new(n).unwrap()
}

/// The nominal n-chamber actuator, noise off, at its rest pose.
fn quiet(n: usize) -> Simulator {
    Simulator::new(SimParams::nominal(ch(n)).noiseless(), 0).unwrap()
}

fn cmd(p: &[f64]) -> PressureCommand {
    PressureCommand::saturate(p, P_MAX).unwrap()
}

/// Holds `p` for `seconds`; returns the noise-free tip of every sample, mm.
fn hold(sim: &mut Simulator, p: &[f64], seconds: f64) -> Vec<Vector3<f64>> {
    let c = cmd(p);
    (0..(seconds / 0.02).round() as usize)
        .map(|_| {
            let m = sim.step(c).unwrap();
            assert_eq!(m.pressure.len(), p.len());
            sim.ground_truth().unwrap()
        })
        .collect()
}

#[test]
fn equal_pressures_extend_along_z_without_bending() {
    for n in 1..=MAX_CHANNELS {
        let mut sim = quiet(n);
        let rest = sim.ground_truth().unwrap();
        assert!(
            rest.x.abs() < 1e-9 && rest.y.abs() < 1e-9,
            "n = {n}: rest {rest}"
        );
        let tips = hold(&mut sim, &vec![150.0; n], 3.0);
        for tip in &tips {
            assert!(
                tip.x.abs() < 1e-6 && tip.y.abs() < 1e-6,
                "n = {n}: bent by equal pressures, tip {tip}"
            );
        }
        // every bellow carries its own pressure force: about the three-chamber 33 mm
        // (docs/simulator.md §8.1), whatever n
        let dz = tips.last().unwrap().z - rest.z;
        assert!(dz > 25.0 && dz < 40.0, "n = {n}: extension {dz} mm");
        let p = sim.step(cmd(&vec![150.0; n])).unwrap().pressure;
        assert!(p.iter().all(|&x| (x - 150.0).abs() < 1.0), "n = {n}: {p:?}");
    }
}

#[test]
fn one_chamber_bends_the_tip_away_from_itself() {
    for n in 2..=MAX_CHANNELS {
        let base = quiet(n);
        let rest = base.ground_truth().unwrap();
        let phi = base.params().mechanics.phi_deg;
        for i in 0..n {
            let mut sim = base.clone();
            let mut p = vec![0.0; n];
            p[i] = 120.0;
            let d = *hold(&mut sim, &p, 2.0).last().unwrap() - rest;
            let lateral = Vector3::new(d.x, d.y, 0.0);
            let a = phi[i].to_radians();
            let away = -Vector3::new(a.cos(), a.sin(), 0.0);
            let angle = lateral.angle(&away).to_degrees();
            // the tip direction in the x-y plane is φ_i + 180°
            assert!(
                angle < 0.01,
                "n = {n}, chamber {}: bends {angle}° off φ + 180°",
                i + 1
            );
            assert!(
                lateral.norm() > 15.0 && lateral.norm() < 150.0,
                "n = {n}, chamber {}: {} mm",
                i + 1,
                lateral.norm()
            );
            if n == 2 {
                // two bellows on ±Y bend in the y-z plane only
                assert!(d.x.abs() < 1e-6, "n = 2: out of plane by {} mm", d.x);
            }
        }
    }
}

#[test]
fn rotating_the_command_by_one_chamber_rotates_the_tip_by_360_over_n() {
    let pattern = [200.0, 90.0, 30.0, 0.0, 150.0, 60.0, 10.0, 120.0];
    for n in 3..=MAX_CHANNELS {
        let p = &pattern[..n];
        // chamber i + 1 gets what chamber i had: the pattern moves by +360°/n
        let turned: Vec<f64> = (0..n).map(|i| p[(i + n - 1) % n]).collect();
        let rz = Rotation3::from_axis_angle(&Vector3::z_axis(), (360.0 / n as f64).to_radians());
        let (mut a, mut b) = (quiet(n), quiet(n));
        let (ta, tb) = (hold(&mut a, p, 3.0), hold(&mut b, &turned, 3.0));
        let worst = ta
            .iter()
            .zip(&tb)
            .map(|(x, y)| (rz * x - y).norm())
            .fold(0.0, f64::max);
        assert!(worst < 1e-6, "n = {n}: rotated tip off by {worst} mm");
        // and the run is not trivial: the tip is well off the axis
        let last = ta.last().unwrap();
        assert!(last.x.hypot(last.y) > 10.0, "n = {n}: tip {last}");
        // the measured pressures turn with the command
        let (pa, pb) = (a.sensor_readings_kpa(), b.sensor_readings_kpa());
        for i in 0..n {
            assert!((pb[i] - pa[(i + n - 1) % n]).abs() < 1e-9, "n = {n}");
        }
    }
}

#[test]
fn long_noisy_runs_of_fabricated_units_stay_finite_and_bounded() {
    for n in 1..=MAX_CHANNELS {
        for unit in [0u64, 1, 5] {
            let params = SimParams::unit_with_channels(unit, ch(n));
            params.validate().unwrap();
            let mut sim = Simulator::new(params, unit + 10).unwrap();
            assert_eq!(sim.info().initial.pressure.len(), n);
            let mut rng = ChaCha8Rng::seed_from_u64(unit * 31 + n as u64);
            let (mut lo, mut hi) = (Vector3::repeat(f64::MAX), Vector3::repeat(f64::MIN));
            let mut level = vec![0.0; n];
            for k in 0..1500 {
                if k % 25 == 0 {
                    level
                        .iter_mut()
                        .for_each(|p| *p = rng.random_range(0.0..P_MAX));
                }
                let m = sim.step(cmd(&level)).unwrap();
                assert!(m.t.is_finite());
                assert_eq!(m.pressure.len(), n);
                assert!(m.pressure.is_finite(), "n = {n}, unit {unit}: {m:?}");
                if let Some(tip) = m.tip {
                    assert!(tip.iter().all(|v| v.is_finite()), "{m:?}");
                }
                let truth = sim.ground_truth().unwrap();
                assert!(truth.iter().all(|v| v.is_finite()), "{truth}");
                lo = lo.inf(&truth);
                hi = hi.sup(&truth);
            }
            let extent = hi - lo;
            assert!(
                extent.iter().all(|e| e.is_finite() && *e < 400.0),
                "n = {n}, unit {unit}: extent {extent}"
            );
            assert!(extent.z > 5.0, "n = {n}, unit {unit}: extent {extent}");
            if n >= 2 {
                assert!(
                    extent.x.max(extent.y) > 20.0,
                    "n = {n}, unit {unit}: extent {extent}"
                );
            }
            if n >= 3 {
                assert!(
                    extent.x.min(extent.y) > 20.0,
                    "n = {n}, unit {unit}: {extent}"
                );
            }
        }
    }
}

#[test]
fn a_command_of_another_chamber_count_is_refused() {
    for n in 1..=MAX_CHANNELS {
        let mut sim = quiet(n);
        assert_eq!(sim.info().channels(), ch(n));
        assert_eq!(sim.channels(), ch(n));
        let t = sim.time();
        for m in (1..=MAX_CHANNELS).filter(|&m| m != n) {
            match sim.step(PressureCommand::zero(ch(m))) {
                Err(PlantError::WrongChannels { expected, found }) => {
                    assert_eq!((expected, found), (n, m));
                }
                other => panic!("n = {n}, command of {m}: {other:?}"),
            }
        }
        // refused without a step: the plant is where it was and runs on
        assert_eq!(sim.time().to_bits(), t.to_bits());
        let m = sim.step(PressureCommand::zero(ch(n))).unwrap();
        assert_eq!(m.pressure.len(), n);
    }
}

#[test]
fn zoo_plants_stay_three_chamber_and_refuse_other_counts() {
    for name in NAMES {
        let mut plant = ZooPlant::new(ZooParams::named(name).unwrap(), 0).unwrap();
        assert_eq!(plant.info().channels(), Channels::THREE);
        for m in [1, 2, 4, 8] {
            assert!(
                matches!(
                    plant.step(PressureCommand::zero(ch(m))),
                    Err(PlantError::WrongChannels {
                        expected: 3,
                        found
                    }) if found == m
                ),
                "{name}: a {m}-chamber command"
            );
        }
        plant.step(PressureCommand::zero(Channels::THREE)).unwrap();
    }
}

#[test]
#[allow(clippy::float_cmp)] // the same draws give the same numbers, exactly
fn units_draw_the_same_scatter_for_every_chamber_count() {
    for unit in 1..20 {
        let three = SimParams::unit(unit);
        assert_eq!(SimParams::unit_with_channels(unit, Channels::THREE), three);
        for n in 1..=MAX_CHANNELS {
            let p = SimParams::unit_with_channels(unit, ch(n));
            p.validate()
                .unwrap_or_else(|e| panic!("unit {unit}, n = {n}: {e}"));
            assert_eq!(p.channels(), ch(n));
            let (m, m3) = (&p.mechanics, &three.mechanics);
            // shared draws: plates, masses, tube, markers, and the first bellows
            assert_eq!(m.l0.to_bits(), m3.l0.to_bits());
            assert_eq!(m.m_ax.to_bits(), m3.m_ax.to_bits());
            assert_eq!(m.g, m3.g);
            assert_eq!(
                p.pneumatics.l_tube.to_bits(),
                three.pneumatics.l_tube.to_bits()
            );
            assert_eq!(p.mocap, three.mocap);
            if n > 1 {
                assert_eq!(m.d.to_bits(), m3.d.to_bits());
            } else {
                assert_eq!(m.d, 0.0);
            }
            for i in 0..n.min(3) {
                assert_eq!(m.k0[i].to_bits(), m3.k0[i].to_bits());
                assert_eq!(
                    p.pressure_loop.sens_off[i].to_bits(),
                    three.pressure_loop.sens_off[i].to_bits()
                );
            }
            // the bellows beyond the third are fabricated too, each its own
            let nominal = SimParams::nominal(ch(n));
            for i in 3..n {
                assert_ne!(m.k0[i], nominal.mechanics.k0[i]);
                assert_ne!(m.k0[i], m.k0[i - 1]);
                assert!((m.phi_deg[i] - nominal.mechanics.phi_deg[i]).abs() < 10.0);
            }
        }
    }
}
