//! ρ(A_aug) of the `paper` formulation against an independent numpy computation.
//!
//! `fixtures/stability_paper.json` was made by `python3 reference/stability.py` from the
//! A, B, S_z, S_u that `reference/identify.py` identified on the committed fixture
//! (`fixtures/reference_unit1_150s.json`): 13 gain sets, diagonal ones at the paper's
//! magnitudes (K_P ~ 2, K_I ~ 10; 5, 5; 10, 1) and full 3 × 3 ones. softctl assembles A_aug
//! from the same A, B, S_z, S_u and must agree to 1e-9.

use nalgebra::{DMatrix, DVector, Matrix3, Vector3};
use serde_json::Value;
use softctl_core::analysis::stability::{
    augmented_matrix_jacobian, augmented_matrix_paper, spectral_radius_jacobian,
    spectral_radius_paper,
};
use softctl_core::control::feedback::Gains;
use softctl_core::identify::residual::ResidualModel;

fn matrix(v: &Value) -> DMatrix<f64> {
    let rows: Vec<Vec<f64>> = serde_json::from_value(v.clone()).unwrap();
    DMatrix::from_fn(rows.len(), rows[0].len(), |i, j| rows[i][j])
}

#[test]
fn rho_of_the_augmented_matrix_matches_numpy() {
    let r: Value =
        serde_json::from_str(include_str!("fixtures/reference_unit1_150s.json")).unwrap();
    let cases: Value = serde_json::from_str(include_str!("fixtures/stability_paper.json")).unwrap();
    let a = matrix(&r["A"]);
    let nz = a.nrows();
    let vec = |k: &str| -> Vec<f64> { serde_json::from_value(r[k].clone()).unwrap() };
    let su = vec("s_u");
    let model = ResidualModel {
        history: nz / 3 - 1,
        a,
        b: matrix(&r["B"]),
        mu_z: DVector::from_vec(vec("mu_z")),
        mu_z_next: DVector::from_vec(vec("mu_z")),
        s_z: DVector::from_vec(vec("s_z")),
        mu_u: nalgebra::DVector::from_vec(vec("mu_u")),
        s_u: nalgebra::DVector::from_vec(vec![su[0], su[1], su[2]]),
        lambda: 1e-4,
        n_snapshots: 0,
    };
    let cases = cases["cases"].as_array().unwrap();
    assert_eq!(cases.len(), 13);
    for (i, c) in cases.iter().enumerate() {
        let g = |k: &str| Matrix3::from_fn(|r, col| c[k][r][col].as_f64().unwrap());
        let gains = Gains {
            k_p: g("kp"),
            k_i: g("ki"),
        };
        let aug = augmented_matrix_paper(&model, &gains, 0.02, 1e-4);
        for (what, got, want) in [
            ("A_aug[0,0]", aug[(0, 0)], c["a_aug_00"].as_f64().unwrap()),
            (
                "A_aug[0,n_z]",
                aug[(0, nz)],
                c["a_aug_0_nz"].as_f64().unwrap(),
            ),
        ] {
            assert!(
                (got - want).abs() <= 1e-9 * want.abs().max(1.0),
                "case {i} {what}: {got} vs {want}"
            );
        }
        let rho = spectral_radius_paper(&model, &gains, 0.02, 1e-4).unwrap();
        let want = c["rho"].as_f64().unwrap();
        assert!(
            (rho - want).abs() <= 1e-9 * want.max(1e-3),
            "case {i}: rho {rho} vs numpy {want}"
        );
    }
}

/// The fixture's residual model and d = 2 static map.
fn fixture_model() -> (ResidualModel, softctl_core::identify::static_map::StaticMap) {
    let r: Value =
        serde_json::from_str(include_str!("fixtures/reference_unit1_150s.json")).unwrap();
    let a = matrix(&r["A"]);
    let nz = a.nrows();
    let vec = |k: &str| -> Vec<f64> { serde_json::from_value(r[k].clone()).unwrap() };
    let su = vec("s_u");
    let model = ResidualModel {
        history: nz / 3 - 1,
        a,
        b: matrix(&r["B"]),
        mu_z: DVector::from_vec(vec("mu_z")),
        mu_z_next: DVector::from_vec(vec("mu_z")),
        s_z: DVector::from_vec(vec("s_z")),
        mu_u: nalgebra::DVector::from_vec(vec("mu_u")),
        s_u: nalgebra::DVector::from_vec(vec![su[0], su[1], su[2]]),
        lambda: 1e-4,
        n_snapshots: 0,
    };
    let map = softctl_core::identify::static_map::StaticMap {
        basis: softctl_core::identify::static_map::Basis::new(
            softctl_core::chambers::Channels::THREE,
            2,
        ),
        w: matrix(&r["W"]),
        p_max: 241.0,
    };
    (model, map)
}

/// `fixtures/stability_jacobian.json`: `python3 reference/stability.py jacobian`, the
/// default formulation's A_aug assembled in numpy from the same fixture, with J the numpy
/// analytic derivative of W at three operating pressures, in FF+FB mode (M = J) and FB-only
/// mode (M = J at the cube centre), for 9 gain sets each.
#[test]
fn jacobian_formulation_matches_numpy() {
    let (model, map) = fixture_model();
    let cases: Value =
        serde_json::from_str(include_str!("fixtures/stability_jacobian.json")).unwrap();
    let cases = cases["cases"].as_array().unwrap();
    assert_eq!(cases.len(), 54);
    let centre = map.jacobian(&Vector3::repeat(120.5));
    for (i, c) in cases.iter().enumerate() {
        let p: Vec<f64> = serde_json::from_value(c["pressure"].clone()).unwrap();
        let j = map.jacobian(&Vector3::from_vec(p));
        let j_np = matrix(&c["J"]);
        for r in 0..3 {
            for col in 0..3 {
                let (got, want) = (j[(r, col)], j_np[(r, col)]);
                assert!(
                    (got - want).abs() <= 1e-12 * want.abs().max(1e-3),
                    "case {i} J[{r},{col}]: {got} vs {want}"
                );
            }
        }
        let m = if c["mode"] == "fb" { centre } else { j };
        let g = |k: &str| Matrix3::from_fn(|r, col| c[k][r][col].as_f64().unwrap());
        let gains = Gains {
            k_p: g("kp"),
            k_i: g("ki"),
        };
        let dyn3 = |a: &Matrix3<f64>| nalgebra::DMatrix::from_fn(3, 3, |r, col| a[(r, col)]);
        let (j, m) = (dyn3(&j), dyn3(&m));
        let aug = augmented_matrix_jacobian(&model, &j, &m, &gains, 0.02, 1e-4);
        let want = matrix(&c["a_aug"]);
        assert_eq!(aug.shape(), want.shape());
        let scale = want.amax();
        let diff = (&aug - &want).amax();
        assert!(
            diff <= 1e-10 * scale,
            "case {i}: A_aug differs by {diff} (scale {scale})"
        );
        let rho = spectral_radius_jacobian(&model, &j, &m, &gains, 0.02, 1e-4).unwrap();
        let want = c["rho"].as_f64().unwrap();
        assert!(
            (rho - want).abs() <= 1e-9,
            "case {i}: rho {rho} vs numpy {want}"
        );
    }
}
