//! softctl's identification against an independent numpy implementation.
//!
//! `fixtures/staircase_unit1_150s.csv` is a 150 s staircase on simulated unit 1 (seed 1,
//! with its dropouts), made by `softctl collect --plant sim --unit 1 --seed 1 --seconds 150`.
//! `fixtures/reference_unit1_150s.json` is what `reference/identify.py` (numpy, written from
//! the paper and docs/conventions.md, see its docstring) computed on it:
//! `python3 reference/identify.py crates/core/tests/fixtures/staircase_unit1_150s.csv 2`.
//! Every quantity must agree to 1e-6 relative.

use nalgebra::DMatrix;
use serde_json::Value;
use softctl_core::identify::dataset::Dataset;
use softctl_core::identify::residual::{fit_residual_model, residuals};
use softctl_core::identify::static_map::{
    cross_validated_rmse, equilibria, fit_static_map, static_rmse,
};

const TOL: f64 = 1e-6;

fn close(what: &str, got: f64, want: f64) {
    let scale = want.abs().max(1e-3);
    assert!(
        (got - want).abs() <= TOL * scale,
        "{what}: softctl {got:e}, reference {want:e}"
    );
}

fn matrix(v: &Value) -> DMatrix<f64> {
    let rows: Vec<Vec<f64>> = serde_json::from_value(v.clone()).unwrap();
    DMatrix::from_fn(rows.len(), rows[0].len(), |i, j| rows[i][j])
}

fn vector(v: &Value) -> Vec<f64> {
    serde_json::from_value(v.clone()).unwrap()
}

#[test]
fn static_map_residual_model_and_table_one_match_numpy() {
    let text = include_str!("fixtures/staircase_unit1_150s.csv");
    let reference: Value =
        serde_json::from_str(include_str!("fixtures/reference_unit1_150s.json")).unwrap();
    let data = Dataset::parse_csv("staircase_unit1_150s.csv", text, 0.02).unwrap();
    let eq = equilibria(&data.samples, data.dt);
    assert_eq!(eq.len() as u64, reference["n_equilibria"].as_u64().unwrap());

    // Table I, in sample and 5-fold cross-validated
    for d in 1..=4 {
        let map = fit_static_map(
            &eq,
            d,
            1e-4,
            241.0,
            softctl_core::chambers::Outputs::SPATIAL,
        )
        .unwrap();
        let r = static_rmse(&map, &eq);
        let want = &reference["static"][d.to_string()];
        for (axis, got) in [
            ("x", r.axis.x),
            ("y", r.axis.y),
            ("z", r.axis.z),
            ("total", r.total),
        ] {
            close(
                &format!("Table I d={d} {axis}"),
                got,
                want[axis].as_f64().unwrap(),
            );
        }
        let cv = cross_validated_rmse(
            &eq,
            d,
            1e-4,
            241.0,
            softctl_core::chambers::Outputs::SPATIAL,
            5,
        )
        .unwrap();
        close(
            &format!("CV d={d}"),
            cv.total,
            reference["static_cv"][d.to_string()]["total"]
                .as_f64()
                .unwrap(),
        );
    }

    // W of the d = 2 map
    let map = fit_static_map(
        &eq,
        2,
        1e-4,
        241.0,
        softctl_core::chambers::Outputs::SPATIAL,
    )
    .unwrap();
    let w = matrix(&reference["W"]);
    assert_eq!(map.w.shape(), w.shape());
    for i in 0..w.nrows() {
        for j in 0..3 {
            close(&format!("W[{i},{j}]"), map.w[(i, j)], w[(i, j)]);
        }
    }

    // EDMDc with t_r = 2 over the whole record
    let r = residuals(&data.samples, &map);
    let m = fit_residual_model(
        &data.samples,
        &r,
        0..data.samples.len(),
        2,
        1e-4,
        softctl_core::chambers::Outputs::SPATIAL,
    )
    .unwrap();
    assert_eq!(
        m.n_snapshots as u64,
        reference["n_snapshots"].as_u64().unwrap()
    );
    for (name, got, want) in [
        (
            "mu_z",
            m.mu_z.iter().copied().collect::<Vec<_>>(),
            vector(&reference["mu_z"]),
        ),
        (
            "s_z",
            m.s_z.iter().copied().collect(),
            vector(&reference["s_z"]),
        ),
        (
            "mu_u",
            m.mu_u.iter().copied().collect(),
            vector(&reference["mu_u"]),
        ),
        (
            "s_u",
            m.s_u.iter().copied().collect(),
            vector(&reference["s_u"]),
        ),
    ] {
        for (i, (g, w)) in got.iter().zip(&want).enumerate() {
            close(&format!("{name}[{i}]"), *g, *w);
        }
    }
    // A and B entries are O(1) in normalised coordinates: compare to 1e-6 of the largest
    for (name, got, want) in [
        ("A", &m.a, matrix(&reference["A"])),
        ("B", &m.b, matrix(&reference["B"])),
    ] {
        assert_eq!(got.shape(), want.shape());
        let scale = want.amax();
        let err = (got - &want).amax();
        assert!(
            err <= TOL * scale,
            "{name}: largest difference {err:e} against entries up to {scale:e}"
        );
    }
    let mm = m.feedback_map_paper();
    let want = matrix(&reference["M"]);
    let err = (DMatrix::from_fn(3, 3, |i, j| mm[(i, j)]) - &want).amax();
    assert!(
        err <= TOL * want.amax(),
        "M: largest difference {err:e} against entries up to {:e}",
        want.amax()
    );
    close(
        "rho(A)",
        m.spectral_radius().unwrap(),
        reference["rho_A"].as_f64().unwrap(),
    );
}
