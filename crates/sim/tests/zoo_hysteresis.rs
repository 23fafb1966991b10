//! The `hysteretic` member on a slow ramp of chamber 1 (0 → p_max → 0 over 240 s): the
//! loading and unloading branches are at least 15 mm apart laterally at p_max/2, and as far
//! apart as the static equilibrium says for effective pressures p_max/2 ∓ W/2, computed
//! here from the equations of docs/zoo.md; the loop closes at zero pressure.

// knobs and exact zeros (a vented chamber before its dead time) are compared exactly
#![allow(clippy::float_cmp)]

use softctl_core::{Plant, PressureCommand};
use softctl_sim::zoo::{ZooParams, ZooPlant};

/// Lateral tip position (along −Y, away from chamber 1 at 90°) for effective pressure `p`
/// (kPa) in chamber 1 alone, from the statics of docs/zoo.md: θ = θ_max tanh(g m₁ p/θ_max),
/// e = k_e m₁ p/3 − k_c θ², lateral = (L + e) sin θ.
fn lateral_from_the_equations(k: &ZooParams, p: f64) -> f64 {
    let s = &k.statics;
    let theta = s.bend_max * (s.bend_gain * s.chamber_gain[0] * p / s.bend_max).tanh();
    let e = s.ext_gain * s.chamber_gain[0] * p / 3.0 - s.ext_coupling * theta * theta;
    (s.link_length + e) * theta.sin()
}

#[test]
fn slow_ramp_opens_a_loop_as_wide_as_the_knob_says() {
    let mut k = ZooParams::named("hysteretic").unwrap().noiseless();
    k.sensing.latency = 0;
    assert_eq!(k.statics.phi0_deg, 90.0);
    let (p_max, w) = (k.p_max, k.hysteresis.width);
    let mut plant = ZooPlant::new(k.clone(), 0).unwrap();
    let rest = plant.info().initial.tip.unwrap();
    let n = 6000; // 120 s each way at 50 Hz: 2 kPa/s
    let mut up = Vec::new();
    let mut down = Vec::new();
    for i in 0..=2 * n {
        let s = if i <= n { i } else { 2 * n - i } as f64 / n as f64;
        let c = PressureCommand::saturate([s * p_max, 0.0, 0.0], p_max).unwrap();
        let m = plant.step(c).unwrap();
        let lateral = -(m.tip.unwrap().y - rest.y);
        if i <= n { &mut up } else { &mut down }.push((m.pressure[0], lateral));
    }
    // the lateral position at the measured chamber pressure p_max/2 on each branch
    let at = |branch: &[(f64, f64)], rising: bool| {
        let i = branch
            .iter()
            .position(|&(p, _)| {
                if rising {
                    p >= p_max / 2.0
                } else {
                    p <= p_max / 2.0
                }
            })
            .unwrap();
        let ((p0, y0), (p1, y1)) = (branch[i - 1], branch[i]);
        y0 + (p_max / 2.0 - p0) / (p1 - p0) * (y1 - y0)
    };
    let (y_up, y_down) = (at(&up, true), at(&down, false));
    let width = y_down - y_up;
    let expected = lateral_from_the_equations(&k, p_max / 2.0 + w / 2.0)
        - lateral_from_the_equations(&k, p_max / 2.0 - w / 2.0);
    eprintln!(
        "hysteretic: loop width at p_max/2 {width:.3} mm (equations: {expected:.3} mm; \
         loading {y_up:.2} mm, unloading {y_down:.2} mm)"
    );
    assert!(width >= 15.0, "{width}");
    // the modes lag a 2 kPa/s ramp by ≈ 2ζ/ω ≈ 0.05 s: ≈ 0.05 mm on each branch
    assert!((width - expected).abs() < 0.3, "{width} vs {expected}");
    // back at zero pressure the loop has closed: the tip returns to the rest pose
    let settle = PressureCommand::zero(softctl_core::chambers::Channels::THREE);
    for _ in 0..250 {
        plant.step(settle).unwrap();
    }
    let back = plant.step(settle).unwrap().tip.unwrap();
    assert!((back - rest).norm() < 1e-3, "{back} vs {rest}");
}
