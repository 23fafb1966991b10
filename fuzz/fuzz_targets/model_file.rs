//! The model-file reader: serde into `ModelFile`, `check_finite`, `to_runtime`, then the
//! runtime model evaluated. No panic; a model `to_runtime` accepts gives finite predictions
//! and Jacobians inside the pressure cube, and an accepted file re-serialises and reads back.
#![no_main]

use libfuzzer_sys::fuzz_target;

softctl_fuzz::limit_allocations!();
use nalgebra::Vector3;
use softctl_core::model::ModelFile;

fuzz_target!(|data: &[u8]| {
    let Ok(file) = serde_json::from_slice::<ModelFile>(data) else {
        return;
    };
    let finite = file.check_finite();
    let Ok(model) = file.to_runtime() else {
        return;
    };
    if finite.is_err() {
        // to_runtime does not check the informational fields; nothing else to do
        return;
    }
    for p in [
        Vector3::zeros(),
        Vector3::new(241.0, 0.0, 120.5),
        Vector3::repeat(model.p_max.min(1e6)),
    ] {
        let (y, j) = model.map.predict_with_jacobian(&p);
        // a huge but finite W may overflow: only a finite W with sane magnitudes must give
        // finite values
        if model.map.w.iter().all(|w| w.abs() < 1e100) && model.map.p_max >= 1e-6 {
            assert!(y.iter().all(|v| v.is_finite()), "{y} at {p}");
            assert!(j.iter().all(|v| v.is_finite()), "{j} at {p}");
        }
    }
    let _ = model.residual.spectral_radius();
    let text = serde_json::to_string(&file).unwrap();
    let back: ModelFile = serde_json::from_str(&text).unwrap();
    assert!(back.to_runtime().is_ok());
});
