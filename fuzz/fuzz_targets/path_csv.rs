//! The path CSV (`Trajectory::from_path_csv`, `t,x,y,z`): no panic, errors one line, and an
//! accepted path gives finite positions and velocities at any time.
#![no_main]

use libfuzzer_sys::fuzz_target;

softctl_fuzz::limit_allocations!();
use softctl_core::reference::trajectory::Trajectory;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match Trajectory::from_path_csv("fuzz.csv", text) {
        Ok(path) => {
            let end = path.duration();
            assert!(end.is_finite());
            for t in [
                -1.0,
                0.0,
                path.tracking_start(),
                0.5 * end,
                end,
                end + 1.0,
                f64::NAN,
                f64::INFINITY,
            ] {
                let p = path.position(t);
                let v = path.velocity(t);
                assert!(p.iter().all(|x| x.is_finite()), "position {p} at {t}");
                assert!(v.iter().all(|x| x.is_finite()), "velocity {v} at {t}");
            }
        }
        Err(e) => assert!(!e.to_string().contains('\n'), "{e}"),
    }
});
