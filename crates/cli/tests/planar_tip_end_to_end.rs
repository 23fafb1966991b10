//! A planar tip (m = 2) end to end on the simulator: `collect --outputs 2` records x and y
//! only, `identify` makes a planar model, `track` runs it on the plant's planar view with
//! its shapes in the plane (z = 0 in the reference and the measurement), and a view that
//! disagrees with the model is refused in one line.

mod common;

use common::{Scratch, assert_no_panic, assert_one_error_line, run, show};

use common::run_ok as ok;

#[test]
fn a_planar_tip_is_collected_identified_and_tracked() {
    let dir = Scratch::new("planar-tip");
    let (data, model, runs) = (dir.join("d.csv"), dir.join("m.json"), dir.join("run"));
    let (d, m, r) = (
        data.to_str().unwrap(),
        model.to_str().unwrap(),
        runs.to_str().unwrap(),
    );
    ok(&[
        "collect",
        "--outputs",
        "2",
        "--seconds",
        "150",
        "--out",
        d,
        "--quiet",
    ]);
    let text = std::fs::read_to_string(&data).unwrap();
    assert!(
        text.starts_with("t,P1_cmd,P2_cmd,P3_cmd,P1,P2,P3,x,y\n"),
        "{}",
        text.lines().next().unwrap()
    );
    ok(&["identify", "--data", d, "--out", m, "--holdout", "0"]);
    let file: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&model).unwrap()).unwrap();
    assert_eq!(file["outputs"], 2);
    assert!(
        file["controller"].is_object(),
        "no default gains for the planar model"
    );
    let out = ok(&[
        "track",
        "--model",
        m,
        "--trajectory",
        "helix",
        "--speed",
        "10",
        "--out",
        r,
        "--json",
    ]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let rmse = v["rmse_mm"].as_f64().unwrap();
    eprintln!("planar tip, three chambers: helix 10 mm/s RMSE {rmse:.2} mm");
    assert!(rmse < 5.0, "RMSE {rmse} mm");
    // the reference and the measured tip stay in the plane, and the circle is traversed
    let log = std::fs::read_to_string(runs.join("log.csv")).unwrap();
    let mut lines = log.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (xr, zr, z) = (col("x_ref"), col("z_ref"), col("z"));
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for line in lines {
        let cells: Vec<&str> = line.split(',').collect();
        let zref: f64 = cells[zr].parse().unwrap();
        assert!(zref.abs() < 1e-12, "z_ref {zref} in {line}");
        if let Ok(zm) = cells[z].parse::<f64>() {
            assert!(zm.abs() < 1e-12, "z {zm} in {line}");
        }
        let x: f64 = cells[xr].parse().unwrap();
        lo = lo.min(x);
        hi = hi.max(x);
    }
    assert!(hi - lo > 20.0, "the planar helix spans {lo}..{hi} mm in x");
    // a spatial view of the plant under a planar model is refused before anything runs
    let o = run([
        "track",
        "--model",
        m,
        "--outputs",
        "3",
        "--trajectory",
        "helix",
        "--out",
        dir.join("run3").to_str().unwrap(),
    ]);
    let (so, se) = (
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr),
    );
    assert_no_panic(&so, &se);
    assert_eq!(o.status.code(), Some(1), "{}", show(&o));
    assert_one_error_line(&se, &[m, "2 tip coordinates", "--outputs 3"]);
    // and a tip of four coordinates is no tip
    let o = run([
        "collect",
        "--outputs",
        "4",
        "--seconds",
        "10",
        "--out",
        dir.join("bad.csv").to_str().unwrap(),
    ]);
    let se = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{}", show(&o));
    assert_one_error_line(&se, &["--outputs 4"]);
}
