//! The model-file reader: `ModelFile::from_json` (header first), `check_finite`,
//! `to_model`, then the runtime model evaluated. No panic; a model `to_model` accepts gives
//! finite predictions and Jacobians inside the pressure cube, and an accepted model is
//! written by `LearnedModel::to_json` and reads back.
#![no_main]

use libfuzzer_sys::fuzz_target;

softctl_fuzz::limit_allocations!();
use softctl_core::Pressures;
use softctl_core::model::{LearnedModel, ModelError, ModelFile};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(file) = ModelFile::from_json(text) else {
        return;
    };
    let finite = file.check_finite();
    let Ok(model) = file.to_model() else {
        return;
    };
    if finite.is_err() {
        // to_model does not check the informational fields; nothing else to do
        return;
    }
    let n = model.map.channels();
    for p in [
        Pressures::zeros(n),
        Pressures::from_fn(n, |i| [241.0, 0.0, 120.5][i % 3]),
        Pressures::repeat(n, model.p_max.min(1e6)),
    ] {
        let (y, j) = (model.map.predict(&p), model.map.jacobian_dyn(&p));
        // a huge but finite W may overflow: only a finite W with sane magnitudes must give
        // finite values
        if model.map.w.iter().all(|w| w.abs() < 1e100) && model.map.p_max >= 1e-6 {
            assert!(y.iter().all(|v| v.is_finite()), "{y} at {p:?}");
            assert!(j.iter().all(|v| v.is_finite()), "{j} at {p:?}");
        }
    }
    let _ = model.residual.spectral_radius();
    // M is recomputed from A and B on writing: huge finite entries may overflow it, which
    // the writer refuses (a non-finite number is never written)
    match model.to_json() {
        Ok(text) => assert!(LearnedModel::from_json(&text).is_ok()),
        Err(e) => assert!(matches!(e, ModelError::BadValue { .. }), "{e}"),
    }
});
