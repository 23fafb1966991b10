//! Fewer chambers than tip coordinates end to end on the simulator: two chambers bend the
//! actuator in one plane only, so its workspace is flat. `identify` still finds default
//! gains (the PI integrates only the reachable error, and the stability analysis carries
//! only the reachable integral), and `track` follows the reachable part of a helix (its
//! part along the flat workspace's thin axis projected away) without a trip.

mod common;

use common::Scratch;

use common::run_ok as ok;

#[test]
fn two_chambers_are_identified_with_default_gains_and_track_the_reachable_helix() {
    let dir = Scratch::new("two-chambers");
    let (data, model, runs) = (dir.join("d.csv"), dir.join("m.json"), dir.join("run"));
    let (d, m, r) = (
        data.to_str().unwrap(),
        model.to_str().unwrap(),
        runs.to_str().unwrap(),
    );
    ok(&[
        "collect",
        "--chambers",
        "2",
        "--seconds",
        "200",
        "--out",
        d,
        "--quiet",
    ]);
    ok(&["identify", "--data", d, "--out", m, "--holdout", "0"]);
    let file: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&model).unwrap()).unwrap();
    assert_eq!(file["channels"], 2);
    let c = &file["controller"];
    assert!(c.is_object(), "no default gains for two chambers");
    let rho = c["rho"].as_f64().unwrap();
    assert!(rho < 1.0, "ρ {rho}");
    // the workspace is flat: one horizontal semi-axis under a tenth of the other
    let s = &file["workspace"]["semi_axes"];
    let (a, b) = (s[0].as_f64().unwrap(), s[1].as_f64().unwrap());
    assert!(a.min(b) < 0.1 * a.max(b), "semi-axes {a}, {b}");
    let out = ok(&[
        "track",
        "--model",
        m,
        "--chambers",
        "2",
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
    eprintln!("two chambers: helix 10 mm/s RMSE {rmse:.2} mm (the reachable part)");
    assert!(rmse < 3.0, "RMSE {rmse} mm");
    // the reference moves along the wide axis by the helix's diameter, not the thin one's
    let log = std::fs::read_to_string(runs.join("log.csv")).unwrap();
    let mut lines = log.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let wide = if a > b { "x_ref" } else { "y_ref" };
    let col = header.iter().position(|h| *h == wide).unwrap();
    let values: Vec<f64> = lines
        .map(|l| l.split(',').nth(col).unwrap().parse().unwrap())
        .collect();
    let span = values.iter().copied().fold(f64::NEG_INFINITY, f64::max)
        - values.iter().copied().fold(f64::INFINITY, f64::min);
    assert!(span > 0.6 * a.max(b), "{wide} spans {span} mm");
}
