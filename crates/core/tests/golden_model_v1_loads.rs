//! A version-1 model file written by softctl before version 2 (committed, made by
//! `softctl identify --data crates/core/tests/fixtures/staircase_unit1_150s.csv` at commit
//! 0963ecb) must keep loading, with the version-2 fields defaulted: the rest pose is the
//! static map's prediction at zero pressure and there are no stored gains or MPC settings.

use nalgebra::Vector3;
use softctl_core::model::{LearnedModel, MODEL_VERSION, ModelError, ModelFile};

const GOLDEN: &str = include_str!("fixtures/model_v1.json");

#[test]
fn the_golden_version_1_file_loads_with_defaults() {
    let file = ModelFile::from_json(GOLDEN).unwrap();
    assert_eq!(file.version, 1);
    let m = LearnedModel::from_json(GOLDEN).unwrap();
    assert!(m.controller.is_none() && m.mpc.is_none() && m.equilibria.is_empty());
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
    let mut file = ModelFile::from_json(GOLDEN).unwrap();
    file.version = MODEL_VERSION;
    let e = file.to_model().unwrap_err();
    assert_eq!(e.to_string(), "model field `rest` is missing");
    file.rest = Some([0.5, -0.2, 202.0]);
    let m = file.to_model().unwrap();
    assert_eq!(m.rest, Vector3::new(0.5, -0.2, 202.0));
    // and it round-trips through JSON unchanged
    let again = ModelFile::from_json(&file.to_json().unwrap()).unwrap();
    assert_eq!(again, file);
}

/// The runtime model written back is the golden file at this version with its rest pose: every
/// number of the version-1 file is kept, and the JSON loads again to the same model.
#[test]
fn the_runtime_model_round_trips_through_json() {
    let m = LearnedModel::from_json(GOLDEN).unwrap();
    let text = m.to_json().unwrap();
    let written = ModelFile::from_json(&text).unwrap();
    let mut golden = ModelFile::from_json(GOLDEN).unwrap();
    golden.version = MODEL_VERSION;
    golden.rest = Some([m.rest.x, m.rest.y, m.rest.z]);
    assert_eq!(written, golden);
    let back = LearnedModel::from_json(&text).unwrap();
    assert_eq!(back.map.w, m.map.w);
    assert_eq!(back.residual.a, m.residual.a);
}

#[test]
fn another_format_or_version_is_named_before_any_field() {
    let v9 = GOLDEN.replacen("\"version\": 1", "\"version\": 9", 1);
    assert!(matches!(
        LearnedModel::from_json(&v9),
        Err(ModelError::Version { found: 9, .. })
    ));
    let half = GOLDEN.replacen("\"version\": 1", "\"version\": 1.5", 1);
    let e = LearnedModel::from_json(&half).unwrap_err();
    assert!(e.to_string().contains("`version` is 1.5"), "{e}");
    assert!(matches!(
        LearnedModel::from_json("[1, 2"),
        Err(ModelError::NotJson(_))
    ));
}
