//! `softctl stability`: ρ(A_aug), eigenvalues and gain margin for given gains, full gains
//! from a file, bad input, and a small screening validated on the simulator.

mod common;

use serde_json::Value;

fn ok(args: &[&str]) -> Value {
    let out = common::run(args);
    assert!(
        out.status.success(),
        "softctl {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn model(dir: &common::Scratch) -> String {
    let data = dir.join("data.csv");
    let model = dir.join("model.json");
    let (d, m) = (data.to_str().unwrap(), model.to_str().unwrap());
    let out = common::run(["collect", "--seconds", "300", "--out", d, "--quiet"]);
    assert!(out.status.success());
    let out = common::run([
        "identify",
        "--data",
        d,
        "--out",
        m,
        "--holdout",
        "0",
        "--history",
        "2",
    ]);
    assert!(out.status.success());
    m.to_string()
}

#[test]
fn stability_of_given_gains_files_and_bad_input() {
    let dir = common::Scratch::new("stability");
    let m = model(&dir);
    let stable = ok(&[
        "stability",
        "--model",
        &m,
        "--kp",
        "2",
        "--ki",
        "10",
        "--json",
    ]);
    let rho = stable["rho_A_aug"].as_f64().unwrap();
    assert!(rho < 0.98, "{stable}");
    assert_eq!(stable["regime"], "stable");
    // the spectral radius is the largest eigenvalue's modulus; n_z + 6 = 15 of them
    let eig = stable["eigenvalues"].as_array().unwrap();
    assert_eq!(eig.len(), 15);
    let largest = eig
        .iter()
        .map(|e| e[0].as_f64().unwrap().hypot(e[1].as_f64().unwrap()))
        .fold(0.0, f64::max);
    assert!((largest - rho).abs() < 1e-12, "{largest} vs {rho}");
    let margin = stable["gain_margin"].as_f64().unwrap();
    assert!(margin > 1.0, "{stable}");
    // scaling both gains by the margin reaches ρ = 1
    let (kp, ki) = (format!("{}", 2.0 * margin), format!("{}", 10.0 * margin));
    let edge = ok(&[
        "stability",
        "--model",
        &m,
        "--kp",
        &kp,
        "--ki",
        &ki,
        "--json",
    ]);
    assert!(
        (edge["rho_A_aug"].as_f64().unwrap() - 1.0).abs() < 1e-4,
        "{edge}"
    );

    let unstable = ok(&[
        "stability",
        "--model",
        &m,
        "--kp",
        "10",
        "--ki",
        "1",
        "--json",
    ]);
    assert_eq!(unstable["regime"], "unstable", "{unstable}");
    assert!(unstable["gain_margin"].as_f64().unwrap() < 1.0);

    // full matrices from a file: the diagonal ones give the same ρ
    let gains = dir.join("gains.json");
    std::fs::write(
        &gains,
        r#"{"kp": [[2,0,0],[0,2,0],[0,0,2]], "ki": [[10,0,0],[0,10,0],[0,0,10]]}"#,
    )
    .unwrap();
    let g = gains.to_str().unwrap();
    let from_file = ok(&["stability", "--model", &m, "--gains", g, "--json"]);
    assert_eq!(from_file["rho_A_aug"], stable["rho_A_aug"]);
    let paper = ok(&[
        "stability",
        "--model",
        &m,
        "--feedback-map",
        "paper",
        "--json",
    ]);
    assert!(paper["rho_A_aug"].as_f64().unwrap().is_finite());

    // bad input: one line naming the file or the field, non-zero exit
    std::fs::write(
        &gains,
        r#"{"kp": [[2,0,0],[0,2,0]], "ki": [[10,0,0],[0,10,0],[0,0,10]]}"#,
    )
    .unwrap();
    for (args, needle) in [
        (vec!["--gains", g], "gains.json"),
        (vec!["--at", "1,2"], "--at"),
        (vec!["--screen", "5", "--kp-range", "3:1"], "--kp-range"),
        (vec!["--kp", "nan"], "--kp"),
    ] {
        let mut all = vec!["stability", "--model", &m];
        all.extend(args.iter().copied());
        let out = common::run(&all);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{all:?} succeeded");
        assert!(err.contains(needle), "{all:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{all:?}: {err}");
    }
}

#[test]
fn a_small_screening_is_validated_on_the_simulator() {
    let dir = common::Scratch::new("screening");
    let m = model(&dir);
    let out = dir.join("screen");
    let o = out.to_str().unwrap();
    let v = ok(&[
        "stability",
        "--model",
        &m,
        "--screen",
        "12",
        "--kp-range",
        "1:12",
        "--ki-range",
        "2:15",
        "--validate",
        "--duration",
        "20",
        "--out",
        o,
        "--json",
    ]);
    let sets = v["sets"].as_array().unwrap();
    assert_eq!(sets.len(), 12);
    for s in sets {
        let rho = s["rho_A_aug"].as_f64().unwrap();
        let observed = s["observed"]["observed"].as_str().unwrap();
        // far from the boundary the prediction must hold
        if rho > 1.15 {
            assert_ne!(observed, "converging", "{s}");
        }
        if rho < 0.93 {
            assert_eq!(observed, "converging", "{s}");
        }
    }
    let c = &v["confusion"];
    let scored: u64 = [
        "stable_converging",
        "stable_not",
        "unstable_converging",
        "unstable_not",
    ]
    .iter()
    .map(|k| c[k].as_u64().unwrap())
    .sum();
    let marginal: u64 = c["marginal"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_u64().unwrap())
        .sum();
    assert_eq!(scored + marginal, 12);
    for f in [
        "screening.json",
        "screening.csv",
        "rho_map.svg",
        "fig11_error.svg",
    ] {
        assert!(out.join(f).exists(), "{f} missing");
    }
}
