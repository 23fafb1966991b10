//! The zoo's modal mechanics, measured from outside: the natural frequency and damping
//! ratio read off a step response of the tip by the logarithmic decrement and the period of
//! the ringing match the knobs f_n, ζ; the rest pose of `modal` measures (0, 0, 0).
//!
//! The plants are run noise-free with dt = 1 ms and no latency, so the response is sampled
//! at 1 kHz; peaks are located by parabolic interpolation.

// knobs and exact zeros (a vented chamber before its dead time) are compared exactly
#![allow(clippy::float_cmp)]

use nalgebra::Vector3;
use softctl_core::{Plant, PressureCommand};
use softctl_sim::zoo::{ZooParams, ZooPlant};

/// The member `name`, noise-free, sampled at 1 kHz without latency.
fn fast(name: &str) -> ZooPlant {
    let mut p = ZooParams::named(name).unwrap().noiseless();
    p.dt = 0.001;
    p.sensing.latency = 0;
    ZooPlant::new(p, 0).unwrap()
}

fn run(plant: &mut ZooPlant, p: [f64; 3], seconds: f64) -> Vec<Vector3<f64>> {
    let cmd = PressureCommand::saturate(p, 241.0).unwrap();
    let n = (seconds / plant.dt()).round() as usize;
    (0..n)
        .map(|_| plant.step(cmd).unwrap().tip.unwrap())
        .collect()
}

/// Extrema of `s` (sampled every `h` s) after sample `from`, as (time, |value|), with the
/// peak located by a parabola through the three samples around it; stops when the
/// amplitude falls below `floor`.
fn extrema(s: &[f64], h: f64, from: usize, floor: f64) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    for i in from.max(1)..s.len() - 1 {
        let (a, b, c) = (s[i - 1], s[i], s[i + 1]);
        let is_peak = (b > a && b >= c) || (b < a && b <= c);
        if !is_peak {
            continue;
        }
        if b.abs() < floor {
            break;
        }
        let denom = a - 2.0 * b + c;
        let shift = if denom.abs() > 0.0 {
            0.5 * (a - c) / denom
        } else {
            0.0
        };
        let value = b - 0.25 * (a - c) * shift;
        out.push(((i as f64 + shift) * h, value.abs()));
    }
    out
}

/// (f_n in Hz, ζ) from successive half-period extrema: the mean half period gives ω_d,
/// the mean logarithmic decrement per half period gives ζ = δ/√(π² + δ²).
fn frequency_and_damping(ext: &[(f64, f64)]) -> (f64, f64) {
    assert!(ext.len() >= 4, "too few extrema: {ext:?}");
    let n = ext.len() - 1;
    let half_period = (ext[n].0 - ext[0].0) / n as f64;
    let delta = (ext[0].1 / ext[n].1).ln() / n as f64;
    let zeta = delta / (std::f64::consts::PI.powi(2) + delta * delta).sqrt();
    let w_d = std::f64::consts::PI / half_period;
    let f_n = w_d / (1.0 - zeta * zeta).sqrt() / (2.0 * std::f64::consts::PI);
    (f_n, zeta)
}

/// A bending step at constant mean pressure: from 100 kPa everywhere to
/// 100 + 20 cos(φ_i − φ_1) kPa, projected on the direction of the final displacement.
fn bending_response(name: &str) -> (f64, f64) {
    let mut plant = fast(name);
    run(&mut plant, [100.0; 3], 10.0);
    let start = plant.tip_now();
    let step = [100.0 + 20.0, 100.0 - 10.0, 100.0 - 10.0];
    let tips = run(&mut plant, step, 25.0);
    let end = *tips.last().unwrap();
    let d = Vector3::new(end.x - start.x, end.y - start.y, 0.0);
    let u = d / d.norm();
    let s: Vec<f64> = tips.iter().map(|p| (p - end).dot(&u)).collect();
    // from 0.5 s on the pressure lag (τ ≤ 80 ms) has settled: free ringing
    let ext = extrema(&s, 1e-3, 500, 1e-4 * d.norm());
    frequency_and_damping(&ext)
}

/// An axial step: every chamber from 60 to 120 kPa, on the distance of the tip from the
/// joint (L + e: the gain mismatch also bends the link a little, which moves z at the
/// bending frequency but not this distance). Both members have an unrotated frame.
fn axial_response(name: &str) -> (f64, f64) {
    let mut plant = fast(name);
    assert_eq!(plant.params().frame.rotation_deg, 0.0);
    let joint = Vector3::new(0.0, 0.0, plant.params().statics.pivot_height) - plant.frame_origin();
    run(&mut plant, [60.0; 3], 10.0);
    let start = (plant.tip_now() - joint).norm();
    let tips = run(&mut plant, [120.0; 3], 25.0);
    let r: Vec<f64> = tips.iter().map(|p| (p - joint).norm()).collect();
    let end = *r.last().unwrap();
    let s: Vec<f64> = r.iter().map(|x| x - end).collect();
    let ext = extrema(&s, 1e-3, 500, 1e-4 * (end - start).abs());
    frequency_and_damping(&ext)
}

fn assert_close(what: &str, measured: f64, knob: f64, rel: f64) {
    let err = (measured - knob).abs() / knob;
    assert!(
        err < rel,
        "{what}: measured {measured:.4}, knob {knob:.4} ({:.2} % off)",
        100.0 * err
    );
    eprintln!(
        "{what}: measured {measured:.4}, knob {knob:.4} ({:+.2} %)",
        100.0 * (measured - knob) / knob
    );
}

#[test]
fn bending_step_rings_at_the_knobs() {
    for name in ["modal", "stiff4hz"] {
        let m = ZooParams::named(name).unwrap().modes;
        let (f_n, zeta) = bending_response(name);
        assert_close(&format!("{name} bending f_n (Hz)"), f_n, m.bend_freq, 0.02);
        assert_close(&format!("{name} bending zeta"), zeta, m.bend_zeta, 0.04);
    }
}

#[test]
fn axial_step_rings_at_the_knobs() {
    for name in ["modal", "stiff4hz"] {
        let m = ZooParams::named(name).unwrap().modes;
        let (f_n, zeta) = axial_response(name);
        assert_close(&format!("{name} axial f_n (Hz)"), f_n, m.axial_freq, 0.02);
        assert_close(&format!("{name} axial zeta"), zeta, m.axial_zeta, 0.04);
    }
}

#[test]
fn modal_rest_pose_measures_the_origin() {
    let plant_params = ZooParams::named("modal").unwrap();
    let sigma = plant_params.sensing.noise;
    let mut plant = ZooPlant::new(plant_params, 7).unwrap();
    let first = plant.info().initial.tip.unwrap();
    assert!(first.norm() < 5.0 * sigma * 3f64.sqrt(), "{first}");
    let mut sum = Vector3::zeros();
    let mut n = 0;
    for _ in 0..500 {
        let m = plant
            .step(PressureCommand::zero(
                softctl_core::chambers::Channels::THREE,
            ))
            .unwrap();
        assert_eq!(plant.ground_truth(), Some(Vector3::zeros()));
        if let Some(tip) = m.tip {
            // every sample within 5 σ per axis
            assert!(tip.amax() < 5.0 * sigma, "{tip}");
            sum += tip;
            n += 1;
        }
    }
    let mean = sum / n as f64;
    // the mean of n samples within 4 σ/√n per axis
    assert!(mean.amax() < 4.0 * sigma / (n as f64).sqrt(), "{mean}");
    eprintln!("modal rest pose: mean of {n} samples {mean:?} mm");
}
