//! Valve-box datagrams: every decoder on the whole input (the three-channel one, the one
//! for each count, the one for any count: no panic; an accepted datagram re-encodes to the
//! same bytes), then the input cut into 32-byte commands fed to a three-channel reference
//! box, and (after its first byte, which picks n = 1..=8) into commands of an n-channel
//! box's length fed to that box (real-time clocking, so no physics runs): no panic, and the
//! box's state machine keeps its invariants (a status of the box's own count, applied
//! set-points within its limit and zero unless ARMED, a fault code exactly in FAULT).
#![no_main]

use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;

softctl_fuzz::limit_allocations!();
use softctl_core::Channels;
use softctl_core::chambers::MAX_CHANNELS;
use softctl_emu::valvebox::{BoxConfig, ValveBoxSim};
use softctl_hw::valvebox::{BoxState, COMMAND_LEN, Command, Fault, Status, command_len};
use softctl_sim::{SimParams, Simulator};

fn fresh_box(n: usize) -> ValveBoxSim {
    static SIMS: OnceLock<Vec<Simulator>> = OnceLock::new();
    let sims = SIMS.get_or_init(|| {
        (1..=MAX_CHANNELS)
            .map(|k| {
                let params = SimParams::unit_with_channels(0, Channels::new(k).unwrap());
                Simulator::new(params.noiseless(), 0).unwrap()
            })
            .collect()
    });
    ValveBoxSim::new(sims[n - 1].clone(), BoxConfig::default()).unwrap()
}

fn feed(vb: &mut ValveBoxSim, data: &[u8], chunk: usize) {
    let p_max = vb.config().p_max;
    let n = vb.channels();
    for chunk in data.chunks(chunk) {
        match vb.handle(chunk) {
            Ok(s) => {
                assert_eq!(s.channels(), n, "{s:?}");
                assert_eq!(s.state == BoxState::Fault, s.fault != Fault::None, "{s:?}");
                for &a in s.applied.iter() {
                    assert!(f64::from(a) <= p_max && a >= 0.0, "{s:?}");
                    assert!(s.state == BoxState::Armed || a == 0.0, "{s:?}");
                }
                let bytes = s.encode().unwrap();
                assert_eq!(Status::decode_for(&bytes, n).unwrap(), s);
            }
            Err(e) => assert!(!e.to_string().contains('\n'), "{e}"),
        }
    }
}

fuzz_target!(|data: &[u8]| {
    if let Ok(c) = Command::decode(data) {
        assert_eq!(&c.encode().unwrap()[..], data);
    }
    if let Ok(s) = Status::decode(data) {
        assert_eq!(&s.encode().unwrap()[..], data);
    }
    if let Ok(c) = Command::decode_any(data) {
        assert_eq!(&c.encode().unwrap()[..], data);
        assert_eq!(Command::decode_for(data, c.channels()).unwrap(), c);
    }
    if let Ok(s) = Status::decode_any(data) {
        assert_eq!(&s.encode().unwrap()[..], data);
        assert_eq!(Status::decode_for(data, s.channels()).unwrap(), s);
    }
    for k in 1..=MAX_CHANNELS {
        let n = Channels::new(k).unwrap();
        if let Err(e) = Command::decode_for(data, n) {
            assert!(!e.to_string().contains('\n'), "{e}");
        }
        let _ = Status::decode_for(data, n);
    }
    feed(&mut fresh_box(3), data, COMMAND_LEN);
    if let Some((&first, rest)) = data.split_first() {
        let k = 1 + usize::from(first) % MAX_CHANNELS;
        let mut vb = fresh_box(k);
        let len = command_len(vb.channels());
        feed(&mut vb, rest, len);
    }
});
