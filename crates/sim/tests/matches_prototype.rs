//! The Rust simulator against the numpy prototype `reference/sim_proto.py`.
//!
//! The fixture `fixtures/proto_steps.csv` was made by `reference/sim_steps.py` (nominal unit,
//! every random disturbance off, ideal marker placement, 4 s of pressure set-point steps;
//! see the script). Both implementations integrate the same equations with RK4 at 1 ms, so
//! they must agree to rounding: the tolerance below (1 mPa, 1 nm) is far tighter than any
//! physical effect and would catch a wrong sign, a missing term or an off-by-one delay.

use softctl_sim::{SimParams, Simulator};

struct Row {
    t: f64,
    p_ref: [f64; 3],
    sensor: [f64; 3],
    chamber: [f64; 3],
    tip: [f64; 3],
}

fn fixture() -> Vec<Row> {
    let text = include_str!("fixtures/proto_steps.csv");
    let mut lines = text.lines();
    assert_eq!(
        lines.next().unwrap(),
        "t,P1_ref,P2_ref,P3_ref,P1_sensor,P2_sensor,P3_sensor,P1,P2,P3,x,y,z"
    );
    lines
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            assert_eq!(v.len(), 13);
            Row {
                t: v[0],
                p_ref: [v[1], v[2], v[3]],
                sensor: [v[4], v[5], v[6]],
                chamber: [v[7], v[8], v[9]],
                tip: [v[10], v[11], v[12]],
            }
        })
        .collect()
}

#[test]
fn pressures_and_tip_match_the_prototype_over_four_seconds_of_steps() {
    let rows = fixture();
    assert_eq!(rows.len(), 400);
    let mut sim = Simulator::with_preroll(SimParams::default().noiseless(), 0, 0.0).unwrap();
    let (mut worst_p, mut worst_tip) = (0.0f64, 0.0f64);
    for row in &rows {
        // the ten 1 ms steps ending at row.t all had this row's set-point (the profile
        // switches on multiples of 10 ms); keep the reading the PI used in the last one
        let mut used = [f64::NAN; 3];
        while sim.time() < row.t - 1e-9 {
            used.copy_from_slice(sim.step_inner_kpa(row.p_ref).as_slice());
        }
        assert!(
            (sim.time() - row.t).abs() < 1e-9,
            "time {} vs {}",
            sim.time(),
            row.t
        );
        let chamber = sim.chamber_pressure_kpa();
        let tip = sim.ideal_tip_mm();
        for i in 0..3 {
            worst_p = worst_p
                .max((chamber[i] - row.chamber[i]).abs())
                .max((used[i] - row.sensor[i]).abs());
            worst_tip = worst_tip.max((tip[i] - row.tip[i]).abs());
        }
    }
    eprintln!("largest differences: pressure {worst_p:.3e} kPa, tip {worst_tip:.3e} mm");
    assert!(worst_p < 1e-6, "largest pressure difference {worst_p} kPa");
    assert!(worst_tip < 1e-6, "largest tip difference {worst_tip} mm");
    // and the trace is not trivial: the steps moved the tip by tens of mm
    let last = rows.last().unwrap();
    assert!(last.tip[0] > 50.0 && last.chamber[1] > 99.0);
}
