//! NatNet datagrams through every supported decoder (3.0-4.1, strict and lenient): no
//! panic, no oversized allocation, every error one line.
#![no_main]

use libfuzzer_sys::fuzz_target;

softctl_fuzz::limit_allocations!();
use softctl_hw::natnet::{Decoder, Version};

const VERSIONS: [Version; 4] = [Version::V3_0, Version::V3_1, Version::V4_0, Version::V4_1];

fuzz_target!(|data: &[u8]| {
    for v in VERSIONS {
        let strict = Decoder::new(v).unwrap();
        for d in [strict, strict.lenient()] {
            if let Err(e) = d.decode(data) {
                let s = e.to_string();
                assert!(!s.contains('\n'), "{s}");
            }
        }
    }
});
