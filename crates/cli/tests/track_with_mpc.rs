//! `softctl track --controller mpc`: the MPC runs end to end on the simulator, beats the
//! paper's PI on a fast helix, logs `P_ff` and `P_cmd − P_ff`, reports its step time and
//! QP counters; `--mode` is refused with it.

mod common;

fn summary(run: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap()
}

#[test]
fn mpc_tracks_a_fast_helix_better_than_the_paper_pi() {
    let dir = common::Scratch::new("track-mpc");
    let (data, model) = (dir.join("data.csv"), dir.join("model.json"));
    let (d, m) = (data.to_str().unwrap(), model.to_str().unwrap());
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
    let mut rmse = Vec::new();
    for controller in ["pi", "mpc"] {
        let run = dir.join(controller);
        let out = common::run([
            "track",
            "--model",
            m,
            "--trajectory",
            "helix",
            "--speed",
            "100",
            "--kp",
            "2",
            "--ki",
            "5",
            "--seed",
            "1",
            "--controller",
            controller,
            "--out",
            run.to_str().unwrap(),
        ]);
        assert!(
            out.status.success(),
            "{controller}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let s = summary(&run);
        assert_eq!(s["controller"], controller);
        assert!(s["step_ns_median"].as_f64().unwrap() > 0.0);
        rmse.push(s["rmse_mm"].as_f64().unwrap());
        if controller == "mpc" {
            assert_eq!(s["horizon"], 15);
            assert_eq!(s["qp_fallbacks"], 0, "{s}");
            assert!(s["qp_iterations_max"].as_u64().unwrap() > 0);
            // the log's feedback columns are P_cmd − P_ff (to the log's 3 decimals)
            let text = std::fs::read_to_string(run.join("log.csv")).unwrap();
            for line in text.lines().skip(1) {
                let v: Vec<f64> = line
                    .split(',')
                    .take(16)
                    .map(|x| x.parse().unwrap_or(f64::NAN))
                    .collect();
                for ch in 0..3 {
                    let (ff, fb, cmd) = (v[7 + ch], v[10 + ch], v[13 + ch]);
                    assert!((cmd - ff - fb).abs() < 2e-3, "{line}");
                    assert!((0.0..=241.0).contains(&cmd), "{line}");
                }
            }
        } else {
            assert!(s["horizon"].is_null() && s["qp_fallbacks"].is_null());
        }
    }
    assert!(
        rmse[1] < 0.8 * rmse[0],
        "MPC {} mm vs PI {} mm",
        rmse[1],
        rmse[0]
    );

    let out = common::run([
        "track",
        "--model",
        m,
        "--trajectory",
        "helix",
        "--controller",
        "mpc",
        "--mode",
        "fb",
        "--out",
        dir.join("bad").to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    common::assert_one_error_line(&String::from_utf8_lossy(&out.stderr), &["--mode"]);
}
