//! The dataset CSV parser (`Dataset::parse_csv`), then identification on what it accepts:
//! no panic, no hang, every accepted value finite and plausible, every error one line, and
//! an identification that succeeds yields a model whose every number is finite.
#![no_main]

use libfuzzer_sys::fuzz_target;

softctl_fuzz::limit_allocations!();
use softctl_core::identify::dataset::{Dataset, MAX_ABS_POSITION_MM, MAX_ABS_PRESSURE_KPA};
use softctl_core::identify::{IdentifySettings, identify};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match Dataset::parse_csv("fuzz.csv", text, softctl_core::DT) {
        Ok(d) => {
            assert!(!d.samples.is_empty());
            for s in &d.samples {
                assert!(s.t.is_finite());
                for p in s.command.iter().chain(s.pressure.iter().flat_map(|p| p.iter())) {
                    assert!(p.abs() <= MAX_ABS_PRESSURE_KPA, "{p}");
                }
                if let Some(tip) = s.tip {
                    assert!(tip.iter().all(|x| x.abs() <= MAX_ABS_POSITION_MM), "{tip}");
                }
            }
            let settings = IdentifySettings {
                holdout: 0.0,
                ..IdentifySettings::default()
            };
            if let Ok(id) = identify(&d, &settings) {
                assert!(id.map.w.iter().all(|w| w.is_finite()));
                assert!(id.residual.a.iter().all(|a| a.is_finite()));
                assert!(id.rho_a.is_finite());
            }
        }
        Err(e) => assert!(!e.to_string().contains('\n'), "{e}"),
    }
});
