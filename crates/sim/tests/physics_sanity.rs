//! Physics sanity of the simulated actuator: rest pose, pure extension, bending direction,
//! the long-term force balance, and determinism.

use nalgebra::Vector3;
use softctl_core::{Plant, PressureCommand};
use softctl_sim::bellows::Backbone;
use softctl_sim::{SimParams, Simulator};

fn hold(sim: &mut Simulator, p: [f64; 3], seconds: f64) {
    for _ in 0..(seconds * 1000.0).round() as usize {
        sim.step_inner_kpa(p);
    }
}

#[test]
fn zero_pressure_leaves_the_actuator_at_its_rest_pose() {
    // Fabricated sensors carry offsets of ~2 kPa that the inner loop faithfully regulates to,
    // so "zero pressure" is tested on the physics: ideal sensors and valves, any unit's body.
    for unit in [0, 1, 2, 3] {
        let mut params = SimParams::unit(unit).noiseless();
        params.pressure_loop.sens_off.as_mut_slice().fill(0.0);
        params.pneumatics.null_off.as_mut_slice().fill(0.0);
        let mut sim = Simulator::with_preroll(params, 0, 0.0).unwrap();
        hold(&mut sim, [0.0; 3], 3.0);
        let q = sim.configuration();
        let (tip, _) = sim.tip_plate_pose();
        let m = &sim.params().mechanics;
        // straight, length within the gravity sag m_g g / (3 k0) < 0.2 mm; a fabricated unit's
        // unequal bellows share the weight unequally, which tilts it by well under 0.1°
        let (tilt, lateral) = if unit == 0 { (1e-9, 1e-6) } else { (2e-3, 0.3) };
        assert!(q[1].hypot(q[2]) < tilt, "unit {unit}: bent at rest {q:?}");
        assert!(tip.x.hypot(tip.y) < lateral, "unit {unit}: tip {tip}");
        let free = (m.l0 + m.h_base + m.h_tip) * 1e3;
        assert!(
            (tip.z - free).abs() < 0.5,
            "unit {unit}: tip z {} vs free length {free}",
            tip.z
        );
        // the chambers sit at atmosphere (within the leak balance of the closed valve)
        assert!(
            sim.chamber_pressure_kpa().abs().max() < 1.0,
            "{}",
            sim.chamber_pressure_kpa()
        );
    }
}

#[test]
fn sensor_offsets_of_a_fabricated_unit_bias_its_zero_pressure_pose_a_little() {
    // unit 1 as fabricated: a negative sensor offset makes the loop hold a few kPa in that
    // chamber when 0 is commanded, as on a real rig before the sensors are zeroed
    let params = SimParams::unit(1).noiseless();
    let offsets = params.pressure_loop.sens_off;
    let mut sim = Simulator::with_preroll(params, 0, 0.0).unwrap();
    hold(&mut sim, [0.0; 3], 3.0);
    let p = sim.chamber_pressure_kpa();
    for i in 0..3 {
        if offsets[i] < -500.0 {
            assert!(
                (p[i] + offsets[i] / 1e3).abs() < 1.0,
                "chamber {i}: {} kPa for offset {} Pa",
                p[i],
                offsets[i]
            );
        }
        assert!(p[i] < 6.0 && p[i] > -0.5);
    }
    let (tip, _) = sim.tip_plate_pose();
    assert!(
        tip.x.hypot(tip.y) < 6.0,
        "lateral bias {} mm",
        tip.x.hypot(tip.y)
    );
}

#[test]
fn equal_pressures_extend_along_z_only() {
    let mut sim = Simulator::with_preroll(SimParams::default().noiseless(), 0, 0.0).unwrap();
    let rest = sim.ideal_tip_mm();
    hold(&mut sim, [150.0; 3], 3.0);
    let tip = sim.ideal_tip_mm();
    let d = tip - rest;
    assert!(d.x.abs() < 1e-6 && d.y.abs() < 1e-6, "lateral drift {d}");
    // docs/simulator.md §8.1: common 0 → 150 kPa gives about 33 mm axially after the step
    assert!(d.z > 25.0 && d.z < 40.0, "extension {} mm", d.z);
}

#[test]
fn one_chamber_bends_away_from_itself() {
    let sim0 = Simulator::with_preroll(SimParams::default().noiseless(), 0, 0.0).unwrap();
    let rest = sim0.ideal_tip_mm();
    for (i, phi) in [90f64, 210.0, 330.0].into_iter().enumerate() {
        let mut sim = sim0.clone();
        let mut p = [0.0; 3];
        p[i] = 120.0;
        hold(&mut sim, p, 2.0);
        let d = sim.ideal_tip_mm() - rest;
        let away = -Vector3::new(phi.to_radians().cos(), phi.to_radians().sin(), 0.0);
        let lateral = Vector3::new(d.x, d.y, 0.0);
        let angle = lateral.angle(&away).to_degrees();
        assert!(
            angle < 0.01,
            "chamber {}: bends {angle}° off the direction away from it",
            i + 1
        );
        // docs/simulator.md §8.1: about 81 mm lateral for 0 → 120 kPa on one chamber
        assert!(
            lateral.norm() > 65.0 && lateral.norm() < 95.0,
            "chamber {}: {} mm",
            i + 1,
            lateral.norm()
        );
    }
}

#[test]
fn long_term_extension_matches_the_static_force_balance() {
    // With the creep branches and hysteresis off the equilibrium is the backbone's:
    // 3 A_eff p = 3 f(s) + m_g g (straight, hanging: gravity pulls along +z).
    // Solve that scalar equation by bisection and compare with the simulated settled length.
    let mut params = SimParams::default().noiseless();
    params.mechanics.g = [0.0; 3];
    params.mechanics.alpha_h = 0.0;
    let m = params.mechanics.clone();
    let mut sim = Simulator::with_preroll(params, 0, 0.0).unwrap();
    hold(&mut sim, [200.0; 3], 4.0);
    let bb = Backbone {
        k0: m.k0[0],
        e_ke: m.e_knee_ext[0],
        l_e: m.es_ext[0],
        e_kc: m.e_knee_cmp[0],
        l_c: m.es_cmp[0],
    };
    let target = m.a_eff[0] * 200e3 + m.m_g * 9.81 / 3.0;
    let (mut lo, mut hi) = (0.0, 0.1);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if bb.force(mid) < target {
            lo = mid
        } else {
            hi = mid
        }
    }
    let s = sim.configuration()[0];
    // the inner PI regulates the sensor reading, which equals the chamber pressure at steady state
    assert!(
        (sim.chamber_pressure_kpa().x - 200.0).abs() < 0.05,
        "{}",
        sim.chamber_pressure_kpa()
    );
    assert!(
        (s - lo).abs() < 2e-5,
        "simulated {s} m vs force balance {lo} m"
    );
}

#[test]
fn same_seed_same_measurements_other_seed_other_noise() {
    let run = |seed: u64| {
        let mut sim = Simulator::new(SimParams::unit(4), seed).unwrap();
        let cmd = PressureCommand::saturate([80.0, 160.0, 20.0], 241.0).unwrap();
        (0..200).map(|_| sim.step(cmd).unwrap()).collect::<Vec<_>>()
    };
    assert_eq!(run(1), run(1));
    assert_ne!(run(1), run(2));
}

#[test]
fn measurements_follow_the_sampling_convention() {
    let mut sim = Simulator::new(SimParams::default(), 0).unwrap();
    assert!(sim.info().initial.t.abs() < 1e-12);
    let mut missing = 0;
    for k in 1..=5000 {
        let m = sim
            .step(PressureCommand::zero(
                softctl_core::chambers::Channels::THREE,
            ))
            .unwrap();
        assert!((m.t - 0.02 * k as f64).abs() < 1e-9);
        missing += usize::from(m.tip.is_none());
    }
    // dropouts: (1 − 0.002)^6 valid from i.i.d. loss, plus occlusion bursts (duty ~ 3/1200)
    let rate = missing as f64 / 5000.0;
    assert!(rate > 0.002 && rate < 0.04, "missing rate {rate}");
}

#[test]
fn latency_delays_the_tip_by_one_sample() {
    // a frame exposed at t_k arrives 8 ms later: the measurement at t_{k+1} shows the pose at t_k
    let mut params = SimParams::default().noiseless();
    params.mocap.drop = 0.0;
    let mut sim = Simulator::new(params, 0).unwrap();
    let cmd = PressureCommand::saturate([241.0, 0.0, 0.0], 241.0).unwrap();
    let mut truth = vec![sim.ideal_tip_mm()];
    let mut seen = vec![];
    for _ in 0..30 {
        seen.push(sim.step(cmd).unwrap().tip.unwrap());
        truth.push(sim.ideal_tip_mm());
    }
    for k in 0..30 {
        assert!(
            (seen[k] - truth[k]).norm() < 1e-9,
            "sample {k}: {} vs {}",
            seen[k],
            truth[k]
        );
    }
}

#[test]
fn ground_truth_is_the_noise_free_measurement_of_the_same_frame() {
    let cmd = PressureCommand::saturate([200.0, 20.0, 90.0], 241.0).unwrap();
    let mut quiet = Simulator::new(SimParams::default().noiseless(), 4).unwrap();
    let mut noisy = Simulator::new(SimParams::default(), 4).unwrap();
    let mut worst = 0.0f64;
    for _ in 0..100 {
        let m = quiet.step(cmd).unwrap();
        assert!((m.tip.unwrap() - quiet.ground_truth().unwrap()).norm() < 1e-9);
        let n = noisy.step(cmd).unwrap();
        if let Some(tip) = n.tip {
            worst = worst.max((tip - noisy.ground_truth().unwrap()).norm());
        }
    }
    // the noisy plant's measurement differs from its truth by the marker noise (~1 mm), not
    // by the tip's motion over a sample (~20 mm here)
    assert!(worst > 0.1 && worst < 6.0, "{worst}");
}
