//! Every zoo member: the same seed gives identical output and another seed another noise;
//! `validate()` refuses NaN, infinite and negative knobs with a message naming the field;
//! unknown names and unknown JSON fields are refused.

use softctl_core::{Measurement, Plant, PressureCommand};
use softctl_sim::zoo::{NAMES, Origin, ZooError, ZooParams, ZooPlant};

fn record(name: &str, seed: u64) -> Vec<Measurement> {
    let params = ZooParams::named(name).unwrap();
    let p_max = params.p_max;
    let mut plant = ZooPlant::new(params, seed).unwrap();
    let mut out = vec![plant.info().initial];
    for k in 0..400 {
        let level = |i: usize| ((k / 25 + 7 * i) % 5) as f64 / 4.0 * 241.0;
        let c = PressureCommand::saturate([level(0), level(1), level(2)], p_max).unwrap();
        out.push(plant.step(c).unwrap());
    }
    out
}

#[test]
fn same_seed_same_output_other_seed_other_noise() {
    for name in NAMES {
        let a = record(name, 11);
        let b = record(name, 11);
        assert_eq!(a, b, "{name}: same seed, different output");
        let c = record(name, 12);
        assert_ne!(a, c, "{name}: another seed gave the same output");
        // the times are whole periods
        let dt = ZooParams::named(name).unwrap().dt;
        for (k, m) in a.iter().enumerate() {
            assert!((m.t - k as f64 * dt).abs() < 1e-9, "{name}: t = {}", m.t);
        }
    }
}

#[test]
fn bad_knobs_are_refused_naming_the_field() {
    type Edit = fn(&mut ZooParams, f64);
    let edits: &[(&str, Edit)] = &[
        ("dt", |p, v| p.dt = v),
        ("p_max", |p, v| p.p_max = v),
        ("valve.dead_time", |p, v| p.valve.dead_time = v),
        ("valve.tau_fill", |p, v| p.valve.tau_fill = v),
        ("valve.tau_exhaust", |p, v| p.valve.tau_exhaust = v),
        ("hysteresis.width", |p, v| p.hysteresis.width = v),
        ("statics.phi0_deg", |p, v| p.statics.phi0_deg = v),
        ("statics.chamber_gain[2]", |p, v| {
            p.statics.chamber_gain[2] = v
        }),
        ("statics.bend_gain", |p, v| p.statics.bend_gain = v),
        ("statics.bend_max", |p, v| p.statics.bend_max = v),
        ("statics.ext_gain", |p, v| p.statics.ext_gain = v),
        ("statics.ext_coupling", |p, v| p.statics.ext_coupling = v),
        ("statics.link_length", |p, v| p.statics.link_length = v),
        ("statics.pivot_height", |p, v| p.statics.pivot_height = v),
        ("modes.bend_freq", |p, v| p.modes.bend_freq = v),
        ("modes.bend_zeta", |p, v| p.modes.bend_zeta = v),
        ("modes.axial_freq", |p, v| p.modes.axial_freq = v),
        ("modes.axial_zeta", |p, v| p.modes.axial_zeta = v),
        ("sensing.noise", |p, v| p.sensing.noise = v),
        ("sensing.pressure_noise", |p, v| {
            p.sensing.pressure_noise = v
        }),
        ("sensing.dropout", |p, v| p.sensing.dropout = v),
        ("frame.rotation_deg", |p, v| p.frame.rotation_deg = v),
        ("frame.origin.point[1]", |p, v| {
            p.frame.origin = Origin::Point([0.0, v, 0.0])
        }),
    ];
    for &(field, edit) in edits {
        // a negative number is out of range for every knob but the angles and the point
        let negative = !matches!(
            field,
            "statics.phi0_deg" | "frame.rotation_deg" | "frame.origin.point[1]"
        );
        let bad = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY]
            .into_iter()
            .chain(negative.then_some(-0.5));
        for value in bad {
            let mut p = ZooParams::named("modal").unwrap();
            edit(&mut p, value);
            let e = p.validate().unwrap_err();
            let text = e.to_string();
            assert!(
                matches!(&e, ZooError::InvalidParam { field: f, .. } if f == field),
                "{field} = {value}: {text}"
            );
            assert!(text.contains(&format!("`{field}`")), "{text}");
            assert!(
                ZooPlant::new(p, 0).is_err(),
                "{field} = {value} built a plant"
            );
        }
    }
    // integer knobs out of range
    let mut p = ZooParams::named("modal").unwrap();
    p.hysteresis.plays = 0;
    assert!(
        p.validate()
            .unwrap_err()
            .to_string()
            .contains("hysteresis.plays")
    );
    let mut p = ZooParams::named("modal").unwrap();
    p.sensing.latency = 11;
    assert!(
        p.validate()
            .unwrap_err()
            .to_string()
            .contains("sensing.latency")
    );
}

#[test]
fn unknown_names_and_fields_are_refused() {
    let e = ZooParams::named("bellows").unwrap_err();
    let text = e.to_string();
    assert!(matches!(e, ZooError::UnknownName { .. }));
    for name in NAMES {
        assert!(text.contains(name), "{text}");
    }
    let mut v = serde_json::to_value(ZooParams::named("modal").unwrap()).unwrap();
    v["modes"]["bend_hz"] = serde_json::json!(2.0);
    let e = serde_json::from_value::<ZooParams>(v)
        .unwrap_err()
        .to_string();
    assert!(e.contains("bend_hz"), "{e}");
}
