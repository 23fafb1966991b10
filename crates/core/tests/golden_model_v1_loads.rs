//! A version-1 model file written by softctl before version 2 (committed, made by
//! `softctl identify --data crates/core/tests/fixtures/staircase_unit1_150s.csv` at commit
//! 0963ecb) must keep loading, with the version-2 fields defaulted: the rest pose is the
//! static map's prediction at zero pressure and there are no stored gains or MPC settings.

use nalgebra::Vector3;
use softctl_core::model::{MODEL_VERSION, ModelFile};

#[test]
fn the_golden_version_1_file_loads_with_defaults() {
    let text = include_str!("fixtures/model_v1.json");
    let file: ModelFile = serde_json::from_str(text).unwrap();
    assert_eq!(file.version, 1);
    let m = file.to_runtime().unwrap();
    assert!(m.gains.is_none() && m.mpc.is_none() && m.equilibria.is_empty());
    let rest = m.map.predict(&Vector3::zeros());
    assert_eq!(m.rest, rest);
    assert_eq!(m.residual.history, 2);
    // its numbers are the file's: ρ(A) recomputed from A is the one it reports
    let rho = m.residual.spectral_radius().unwrap();
    assert!(
        (rho - file.report.rho_a).abs() < 1e-12,
        "{rho} vs {}",
        file.report.rho_a
    );
}

#[test]
fn a_version_2_file_without_its_rest_pose_is_refused() {
    let text = include_str!("fixtures/model_v1.json");
    let mut file: ModelFile = serde_json::from_str(text).unwrap();
    file.version = MODEL_VERSION;
    let e = file.to_runtime().unwrap_err();
    assert_eq!(e.to_string(), "model field `rest` is missing");
    file.rest = Some([0.5, -0.2, 202.0]);
    let m = file.to_runtime().unwrap();
    assert_eq!(m.rest, Vector3::new(0.5, -0.2, 202.0));
    // and it round-trips through JSON unchanged
    let again: ModelFile = serde_json::from_str(&serde_json::to_string(&file).unwrap()).unwrap();
    assert_eq!(again, file);
}
