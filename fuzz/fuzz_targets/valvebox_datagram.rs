//! Valve-box datagrams: both decoders on the whole input (no panic; an accepted datagram
//! re-encodes to the same bytes), then the input cut into 32-byte commands fed to the
//! reference box (real-time clocking, so no physics runs): no panic, and the box's state
//! machine keeps its invariants (applied set-points within its limit and zero unless ARMED,
//! a fault code exactly in FAULT).
#![no_main]

use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;

softctl_fuzz::limit_allocations!();
use softctl_emu::valvebox::{BoxConfig, ValveBoxSim};
use softctl_hw::valvebox::{BoxState, COMMAND_LEN, Command, Fault, Status};
use softctl_sim::{SimParams, Simulator};

fn fresh_box() -> ValveBoxSim {
    static SIM: OnceLock<Simulator> = OnceLock::new();
    let sim = SIM
        .get_or_init(|| Simulator::new(SimParams::default().noiseless(), 0).unwrap())
        .clone();
    ValveBoxSim::new(sim, BoxConfig::default()).unwrap()
}

fuzz_target!(|data: &[u8]| {
    if let Ok(c) = Command::decode(data) {
        assert_eq!(&c.encode().unwrap()[..], data);
    }
    if let Ok(s) = Status::decode(data) {
        assert_eq!(&s.encode().unwrap()[..], data);
    }
    let mut vb = fresh_box();
    let p_max = vb.config().p_max;
    for chunk in data.chunks(COMMAND_LEN) {
        match vb.handle(chunk) {
            Ok(s) => {
                assert_eq!(s.state == BoxState::Fault, s.fault != Fault::None, "{s:?}");
                for a in s.applied {
                    assert!(f64::from(a) <= p_max && a >= 0.0, "{s:?}");
                    assert!(s.state == BoxState::Armed || a == 0.0, "{s:?}");
                }
                let bytes = s.encode().unwrap();
                assert_eq!(Status::decode(&bytes).unwrap(), s);
            }
            Err(e) => assert!(!e.to_string().contains('\n'), "{e}"),
        }
    }
});
