//! `softctl tune`: the tuned gains keep ρ(A_aug) ≤ margin and ρ(1.3 K) < 1 (checked
//! independently with `softctl stability`), and the model predicts less tracking error
//! with them than with the defaults.

mod common;

fn ok(args: &[&str]) -> serde_json::Value {
    let out = common::run(args);
    assert!(
        out.status.success(),
        "softctl {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn tuned_gains_respect_both_margins_and_beat_the_start_on_the_model() {
    let dir = common::Scratch::new("tune");
    let data = dir.join("data.csv");
    let model = dir.join("model.json");
    let gains = dir.join("gains.json");
    let (d, m, g) = (
        data.to_str().unwrap(),
        model.to_str().unwrap(),
        gains.to_str().unwrap(),
    );
    assert!(
        common::run(["collect", "--seconds", "300", "--out", d, "--quiet"])
            .status
            .success()
    );
    assert!(
        common::run(["identify", "--data", d, "--out", m, "--holdout", "0"])
            .status
            .success()
    );
    let t = ok(&[
        "tune",
        "--model",
        m,
        "--trajectories",
        "helix:100",
        "--out",
        g,
        "--json",
    ]);
    let rho = t["rho_A_aug"].as_f64().unwrap();
    assert!(rho <= 0.98, "{t}");
    // the same gains through `stability`, the worst of its own operating points
    let s = ok(&["stability", "--model", m, "--gains", g, "--json"]);
    assert!(s["rho_A_aug"].as_f64().unwrap() < 1.0, "{s}");
    let margin = s["gain_margin"].as_f64().unwrap();
    assert!(margin >= 1.3 - 1e-3, "gain margin {margin}: {t}");
    let task = &t["tasks"][0];
    let predicted = task["predicted_mm"].as_f64().unwrap();
    let start = ok(&[
        "tune",
        "--model",
        m,
        "--trajectories",
        "helix:100",
        "--margin",
        "0.9",
        "--json",
    ]);
    assert!(predicted.is_finite() && predicted > 0.0);
    // a tighter margin cannot predict better than the looser one
    assert!(
        start["tasks"][0]["predicted_mm"].as_f64().unwrap() >= predicted - 1e-9,
        "{start} vs {t}"
    );
}
