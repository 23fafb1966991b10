//! The valve-box wire format: it refuses every corruption and never panics, it matches an
//! independent implementation byte for byte, and sequence numbers wrap. The link end to end
//! against the reference box is in `crates/emu/tests/valvebox.rs`.

use proptest::prelude::*;
use proptest::test_runner::FileFailurePersistence;
use softctl_hw::valvebox::{
    BoxState, COMMAND_LEN, Command, CommandMode, Fault, Kind, STATUS_LEN, SeqVerdict,
    SequenceFilter, Status, WireError, crc32, seq_newer,
};

/// Rewrites the CRC of a datagram after a test changed its body.
fn reseal(b: &mut [u8]) {
    let n = b.len() - 4;
    let crc = crc32(&b[..n]);
    b[n..].copy_from_slice(&crc.to_le_bytes());
}

fn sample_status() -> Status {
    Status {
        echo: u32::MAX,
        box_seq: 17,
        box_time_us: 123_456_789,
        state: BoxState::Armed,
        watchdog: false,
        stale: true,
        clamped: true,
        fault: Fault::None,
        measured: [118.25, -3.5, 240.0].into(),
        applied: [120.0, 0.0, 241.0].into(),
    }
}

// ---------------------------------------------------------------- wire format

#[test]
fn commands_and_statuses_round_trip() {
    for mode in [
        CommandMode::Disarm,
        CommandMode::Arm,
        CommandMode::Vent,
        CommandMode::Reset,
        CommandMode::Query,
    ] {
        for (seq, t) in [(0, 0), (u32::MAX, u64::MAX), (0x8000_0000, 1)] {
            let c = Command {
                seq,
                timestamp_us: t,
                mode,
                setpoints: [0.0, 120.5, 241.0].into(),
            };
            let b = c.encode().unwrap();
            assert_eq!(b.len(), COMMAND_LEN);
            assert_eq!(Command::decode(&b).unwrap(), c);
        }
    }
    let s = sample_status();
    assert_eq!(Status::decode(&s.encode().unwrap()).unwrap(), s);
    for (state, fault, watchdog) in [
        (BoxState::Idle, Fault::None, false),
        (BoxState::Vented, Fault::None, true),
        (BoxState::Fault, Fault::Overpressure, false),
        (BoxState::Fault, Fault::Sensor, true),
        (BoxState::Fault, Fault::Internal, false),
    ] {
        let s = Status {
            state,
            fault,
            watchdog,
            applied: [0.0; 3].into(),
            ..sample_status()
        };
        let b = s.encode().unwrap();
        assert_eq!(b.len(), STATUS_LEN);
        assert_eq!(Status::decode(&b).unwrap(), s);
    }
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

/// The same datagrams made independently with Python's struct and zlib
/// (tests/valvebox_golden.py): the layout and the CRC are the documented ones.
#[test]
fn encoding_matches_an_independent_implementation() {
    let c = Command {
        seq: 7,
        timestamp_us: 123_456,
        mode: CommandMode::Arm,
        setpoints: [120.0, 0.5, 241.0].into(),
    };
    assert_eq!(
        hex(&c.encode().unwrap()),
        "564301010700000040e20100000000000000f0420000003f00007143b7ea7ed4"
    );
    let s = Status {
        echo: 7,
        box_seq: 99,
        box_time_us: 2_000_000,
        state: BoxState::Armed,
        watchdog: false,
        stale: false,
        clamped: true,
        fault: Fault::None,
        measured: [118.25, -1.5, 0.0].into(),
        applied: [120.0, 0.5, 200.0].into(),
    };
    assert_eq!(
        hex(&s.encode().unwrap()),
        "5653010107000000630000000400000080841e00000000000080ec420000c0bf00000000\
         0000f0420000003f000048433e952597"
    );
}

#[test]
fn every_single_byte_corruption_is_detected() {
    let command = Command {
        seq: 42,
        timestamp_us: 1_000_000,
        mode: CommandMode::Arm,
        setpoints: [120.0, 60.0, 0.0].into(),
    }
    .encode()
    .unwrap();
    let status = sample_status().encode().unwrap();
    let mut checked = 0;
    for (bytes, kind) in [
        (command.to_vec(), Kind::Command),
        (status.to_vec(), Kind::Status),
    ] {
        for at in 0..bytes.len() {
            for xor in 1..=255u8 {
                let mut b = bytes.clone();
                b[at] ^= xor;
                let err = match kind {
                    Kind::Command => Command::decode(&b).err(),
                    Kind::Status => Status::decode(&b).err(),
                };
                let err = err.unwrap_or_else(|| panic!("{kind}: byte {at} ^ {xor:#x} accepted"));
                // past magic and version, it is the CRC that catches it
                match at {
                    0 | 1 => assert!(matches!(err, WireError::Magic { .. }), "{err}"),
                    2 => assert!(matches!(err, WireError::Version { .. }), "{err}"),
                    _ => assert!(matches!(err, WireError::Crc { .. }), "{err}"),
                }
                checked += 1;
            }
        }
    }
    assert_eq!(checked, (COMMAND_LEN + STATUS_LEN) * 255);
}

#[test]
fn strict_decoding_names_the_field() {
    let good = Command {
        seq: 1,
        timestamp_us: 2,
        mode: CommandMode::Arm,
        setpoints: [10.0, 20.0, 30.0].into(),
    }
    .encode()
    .unwrap();
    let decode = |b: &[u8]| Command::decode(b).unwrap_err();
    let with = |f: &dyn Fn(&mut Vec<u8>)| {
        let mut b = good.to_vec();
        f(&mut b);
        reseal(&mut b);
        decode(&b)
    };
    // length, magic, version
    assert!(matches!(
        decode(&good[..31]),
        WireError::Length {
            got: 31,
            expected: 32,
            ..
        }
    ));
    assert!(matches!(decode(&[]), WireError::Length { got: 0, .. }));
    let mut long = good.to_vec();
    long.push(0);
    assert!(matches!(decode(&long), WireError::Length { got: 33, .. }));
    assert!(matches!(
        Status::decode(&good).unwrap_err(),
        WireError::Magic { .. }
    ));
    let e = with(&|b| b[2] = 2);
    assert!(matches!(e, WireError::Version { got: 2, .. }), "{e}");
    // flags
    let e = with(&|b| b[3] = 0x03);
    assert!(matches!(e, WireError::ConflictingFlags { bits: 3 }), "{e}");
    let e = with(&|b| b[3] = 0x81);
    assert!(matches!(e, WireError::UnknownFlags { bits: 0x81 }), "{e}");
    // set-points: NaN, infinite, negative, above the limit
    for (v, index) in [
        (f32::NAN, 0),
        (f32::INFINITY, 1),
        (-0.5, 2),
        (241.01, 0),
        (1e30, 1),
    ] {
        let e = with(&|b| b[16 + 4 * index..20 + 4 * index].copy_from_slice(&v.to_le_bytes()));
        assert!(
            matches!(e, WireError::Setpoint { index: i, .. } if i == index),
            "{e}"
        );
        assert!(
            e.to_string().contains(&format!("`setpoint[{index}]`")),
            "{e}"
        );
    }
    // and nothing invalid can be encoded
    let bad = Command {
        setpoints: [f32::NAN, 0.0, 0.0].into(),
        ..Command::decode(&good).unwrap()
    };
    assert!(bad.encode().is_err());

    // status fields
    let good = sample_status().encode().unwrap();
    let with = |f: &dyn Fn(&mut Vec<u8>)| {
        let mut b = good.to_vec();
        f(&mut b);
        reseal(&mut b);
        Status::decode(&b).unwrap_err()
    };
    let cases: Vec<(WireError, &str)> = vec![
        (with(&|b| b[3] = 9), "`state`"),
        (with(&|b| b[12] = 0x40), "`status_flags`"),
        (with(&|b| b[13] = 7), "`fault`"),
        (with(&|b| b[13] = 1), "`state`"), // ARMED with a fault code
        (with(&|b| b[14] = 1), "`reserved`"),
        (
            with(&|b| b[24..28].copy_from_slice(&f32::NAN.to_le_bytes())),
            "`measured[0]`",
        ),
        (
            with(&|b| b[32..36].copy_from_slice(&(-200.0f32).to_le_bytes())),
            "`measured[2]`",
        ),
        (
            with(&|b| b[40..44].copy_from_slice(&(300.0f32).to_le_bytes())),
            "`applied[1]`",
        ),
        (with(&|b| b[3] = 0), "`applied[0]`"), // IDLE applying 120 kPa
    ];
    for (e, field) in cases {
        let s = e.to_string();
        assert!(s.contains(field), "{s} (want {field})");
        assert!(!s.contains('\n'));
    }
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 2000,
        failure_persistence: Some(Box::new(FileFailurePersistence::Direct(
            "proptest-regressions/tests/valvebox_wire.txt",
        ))),
        ..ProptestConfig::default()
    })]

    #[test]
    fn random_bytes_never_panic_the_decoders(bytes in proptest::collection::vec(any::<u8>(), 0..80)) {
        let _ = Command::decode(&bytes);
        let _ = Status::decode(&bytes);
    }

    /// Random bodies behind a valid header and CRC: refused with an error, or accepted and
    /// then re-encoded to exactly the same bytes (the encoding is canonical).
    #[test]
    fn sealed_random_bodies_decode_canonically(
        body in proptest::collection::vec(any::<u8>(), 52),
        flags in 0u8..16,
        state in 0u8..5,
        fault in 0u8..5,
    ) {
        let mut c = body[..COMMAND_LEN].to_vec();
        c[..3].copy_from_slice(b"VC\x01");
        c[3] = flags;
        reseal(&mut c);
        if let Ok(cmd) = Command::decode(&c) {
            prop_assert_eq!(cmd.encode().unwrap().to_vec(), c);
        }
        let mut s = body.clone();
        s[..3].copy_from_slice(b"VS\x01");
        s[3] = state;
        s[12] &= 0x07;
        s[13] = fault;
        s[14] = 0;
        s[15] = 0;
        reseal(&mut s);
        if let Ok(st) = Status::decode(&s) {
            prop_assert_eq!(st.encode().unwrap().to_vec(), s);
        }
    }

    #[test]
    fn valid_commands_round_trip(
        seq in any::<u32>(), t in any::<u64>(), mode in 0usize..5,
        p in proptest::array::uniform3(0.0f32..=241.0),
    ) {
        let mode = [CommandMode::Disarm, CommandMode::Arm, CommandMode::Vent, CommandMode::Reset, CommandMode::Query][mode];
        let c = Command { seq, timestamp_us: t, mode, setpoints: p.into() };
        prop_assert_eq!(Command::decode(&c.encode().unwrap()).unwrap(), c);
    }

    #[test]
    fn newer_is_antisymmetric_across_the_wrap(a in any::<u32>(), d in 1u32..(1 << 31)) {
        let b = a.wrapping_add(d);
        prop_assert!(seq_newer(b, a));
        prop_assert!(!seq_newer(a, b));
        let mut f = SequenceFilter::new();
        prop_assert_eq!(f.accept(a), SeqVerdict::New);
        prop_assert_eq!(f.accept(b), SeqVerdict::New);
        prop_assert_eq!(f.accept(a), SeqVerdict::Older);
        prop_assert_eq!(f.accept(b), SeqVerdict::Duplicate);
    }
}

#[test]
fn sequence_numbers_wrap_without_a_hiccup() {
    let mut f = SequenceFilter::new();
    let start = u32::MAX - 3;
    for i in 0..8u32 {
        assert_eq!(f.accept(start.wrapping_add(i)), SeqVerdict::New, "{i}");
    }
    assert_eq!(f.last(), Some(3));
    assert_eq!(f.accept(u32::MAX), SeqVerdict::Older);
    assert_eq!(f.accept(3), SeqVerdict::Duplicate);
}
