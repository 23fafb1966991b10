//! Every zoo member reaches a dome like the paper's (Fig. 2): lateral reach ±60–110 mm,
//! axial extent 30–70 mm, the most extended poses near the axis above the rest pose and
//! the most bent ones lowest. Checked on the plant's own measurements of long holds at
//! random pressures (noise off), in each member's output frame made axis-aligned again.

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use softctl_core::{Plant, PressureCommand};
use softctl_sim::zoo::{NAMES, ZooParams, ZooPlant};

#[test]
fn every_member_reaches_a_dome() {
    for name in NAMES {
        let params = ZooParams::named(name).unwrap().noiseless();
        let p_max = params.p_max;
        let mut plant = ZooPlant::new(params, 0).unwrap();
        let rest = plant.info().initial.tip.unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut points: Vec<Vector3<f64>> = Vec::new();
        let holds = (3.0 / plant.dt()).round() as usize;
        for _ in 0..150 {
            let p = [0; 3].map(|_| rng.random::<f64>() * p_max);
            let c = PressureCommand::saturate(p, p_max).unwrap();
            for _ in 0..holds {
                plant.step(c).unwrap();
            }
            points.push(plant.step(c).unwrap().tip.unwrap() - rest);
        }
        // the rest pose is the centre of the dome's base: offsets from it, lateral radius
        let lateral = |p: &Vector3<f64>| p.x.hypot(p.y);
        let reach = points.iter().map(lateral).fold(0.0, f64::max);
        let (z_lo, z_hi) = points.iter().fold((f64::MAX, f64::MIN), |(lo, hi), p| {
            (lo.min(p.z), hi.max(p.z))
        });
        let extent = z_hi - z_lo;
        eprintln!(
            "{name}: lateral reach {reach:.1} mm, axial extent {extent:.1} mm \
             (z from rest {z_lo:+.1} to {z_hi:+.1} mm)"
        );
        assert!((60.0..=110.0).contains(&reach), "{name}: reach {reach}");
        assert!((30.0..=70.0).contains(&extent), "{name}: extent {extent}");
        // dome: every chamber at p_max is the top, near the axis, and the outer poses lie
        // lower than the inner ones
        let c = PressureCommand::saturate([p_max; 3], p_max).unwrap();
        for _ in 0..holds {
            plant.step(c).unwrap();
        }
        let top = plant.step(c).unwrap().tip.unwrap() - rest;
        let highest_in = |lo: f64, hi: f64| {
            points
                .iter()
                .filter(|p| (lo * reach..hi * reach).contains(&lateral(p)))
                .map(|p| p.z)
                .fold(f64::MIN, f64::max)
        };
        let (inner, outer) = (highest_in(0.0, 0.4), highest_in(0.7, 1.01));
        eprintln!(
            "  top {top:?}; highest within 0.4 reach {inner:+.1} mm, beyond 0.7 reach {outer:+.1} mm"
        );
        assert!(
            top.z >= z_hi - 1e-9,
            "{name}: top {top} below a random pose {z_hi}"
        );
        assert!(lateral(&top) < 0.3 * reach, "{name}: top at {top}");
        assert!(
            outer < inner - 10.0,
            "{name}: outer {outer} vs inner {inner}"
        );
        assert!(
            z_hi > 25.0,
            "{name}: the dome must rise above the rest pose"
        );
    }
}
