//! softctl out of the box on every member of the plant zoo (plants of other structure than
//! the built-in simulator, docs/zoo.md) and on the simulator: `softctl study` runs, per
//! plant, a 500 s staircase → identify → track with no gains given. On every plant:
//! - the default PI tracks the helix at 10 mm/s and the lemniscate at 100 mm/s with no trip;
//! - feedforward alone at 100 mm/s never trips (its error is the plant's lag, not an
//!   instability: the guard must tell them apart);
//! - the default MPC runs with no trip and is no worse than the PI at 100 mm/s.
//!
//! The brute-force grid these are compared with is not run here (`softctl study --grid`,
//! minutes per plant; its numbers are in docs/zoo.md).

mod common;

#[test]
fn every_zoo_plant_out_of_the_box() {
    let dir = common::Scratch::new("zoo-study");
    let out = dir.join("study");
    let o = common::run(["study", "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("study.json")).unwrap()).unwrap();
    let plants = v.as_array().unwrap();
    // the seven members and the simulator
    assert_eq!(plants.len(), 8, "{v}");
    let mut failures = Vec::new();
    for p in plants {
        let name = p["plant"].as_str().unwrap();
        let rmse = |k: &str| p[k]["rmse"].as_f64().unwrap();
        for k in [
            "helix_10",
            "lemniscate_100",
            "ff_lemniscate_100",
            "helix_100",
            "mpc_helix_100",
            "mpc_lemniscate_100",
        ] {
            if !p[k]["trip"].is_null() {
                failures.push(format!("{name} {k}: trip {}", p[k]["trip"]));
            }
            if !rmse(k).is_finite() {
                failures.push(format!("{name} {k}: RMSE {}", rmse(k)));
            }
        }
        for (mpc, pi) in [
            ("mpc_helix_100", "helix_100"),
            ("mpc_lemniscate_100", "lemniscate_100"),
        ] {
            if rmse(mpc) > rmse(pi) {
                failures.push(format!(
                    "{name}: MPC {:.2} mm worse than the PI's {:.2} mm ({pi})",
                    rmse(mpc),
                    rmse(pi)
                ));
            }
        }
        // the closed loop improves on feedforward alone
        if rmse("lemniscate_100") >= rmse("ff_lemniscate_100") {
            failures.push(format!("{name}: feedback does not help at 100 mm/s"));
        }
    }
    assert!(failures.is_empty(), "{failures:#?}\n{v}");
}
