//! The valve-box protocol for n = 1..=8 channels (docs/valvebox.md, version 2): round trips
//! for n = 1, 3, 4, 8, the layout against an independent Python encoder, three channels
//! still version 1 byte for byte, and every malformed count or length refused with one line
//! naming the field, never a panic. The link's side (a hello tells the box's count, a
//! mismatch is refused before anything is commanded) is tested against a fake box here and
//! against the reference box in `crates/emu/tests/valvebox.rs`.

use std::net::UdpSocket;
use std::time::Duration;

use proptest::prelude::*;
use softctl_core::{Channels, PressureCommand};
use softctl_hw::valvebox::{
    BoxState, COMMAND_LEN, Command, CommandMode, Fault, Kind, LinkConfig, LinkError,
    MAX_DATAGRAM_LEN, STATUS_LEN, Status, VERSION, VERSION_N, ValveLink, WireError, WirePressures,
    command_len, crc32, status_len,
};

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

fn reseal(b: &mut [u8]) {
    let n = b.len() - 4;
    let crc = crc32(&b[..n]);
    b[n..].copy_from_slice(&crc.to_le_bytes());
}

fn ch(n: usize) -> Channels {
    Channels::new(n).unwrap()
}

/// n set-points in [0, 241] that differ per chamber.
fn setpoints(n: usize) -> WirePressures {
    WirePressures::from_fn(ch(n), |i| 241.0 - 29.5 * i as f32)
}

fn command(n: usize, mode: CommandMode) -> Command {
    Command {
        seq: 0xfeed_0000 + n as u32,
        timestamp_us: 1_000_000 * n as u64,
        mode,
        setpoints: setpoints(n),
    }
}

fn status(n: usize, state: BoxState) -> Status {
    let armed = state == BoxState::Armed;
    Status {
        echo: 41,
        box_seq: 7,
        box_time_us: 123_456_789,
        state,
        watchdog: state == BoxState::Vented,
        stale: false,
        clamped: armed,
        fault: if state == BoxState::Fault {
            Fault::Sensor
        } else {
            Fault::None
        },
        measured: WirePressures::from_fn(ch(n), |i| -101.325 + 137.0 * i as f32),
        applied: if armed {
            setpoints(n)
        } else {
            WirePressures::zeros(ch(n))
        },
    }
}

const MODES: [CommandMode; 5] = [
    CommandMode::Disarm,
    CommandMode::Arm,
    CommandMode::Vent,
    CommandMode::Reset,
    CommandMode::Query,
];

const STATES: [BoxState; 4] = [
    BoxState::Idle,
    BoxState::Armed,
    BoxState::Vented,
    BoxState::Fault,
];

// ---------------------------------------------------------------- round trips

#[test]
fn commands_and_statuses_round_trip_for_1_3_4_and_8_channels() {
    for n in [1, 3, 4, 8] {
        let (cl, sl) = (command_len(ch(n)), status_len(ch(n)));
        let version = if n == 3 { VERSION } else { VERSION_N };
        for mode in MODES {
            let c = command(n, mode);
            let b = c.encode().unwrap();
            assert_eq!((b.len(), b[2]), (cl, version), "n = {n}");
            assert_eq!(Command::decode_for(&b, ch(n)).unwrap(), c, "n = {n}");
            assert_eq!(Command::decode_any(&b).unwrap(), c, "n = {n}");
            assert_eq!(c.channels(), ch(n));
        }
        for state in STATES {
            let s = status(n, state);
            let b = s.encode().unwrap();
            assert_eq!((b.len(), b[2]), (sl, version), "n = {n}");
            assert_eq!(Status::decode_for(&b, ch(n)).unwrap(), s, "n = {n}");
            assert_eq!(Status::decode_any(&b).unwrap(), s, "n = {n}");
            assert_eq!(s.channels(), ch(n));
            assert_eq!(s.measured_kpa().len(), n);
        }
    }
    assert_eq!((command_len(ch(1)), status_len(ch(1))), (28, 36));
    assert_eq!((command_len(ch(4)), status_len(ch(4))), (40, 60));
    assert_eq!((command_len(ch(8)), status_len(ch(8))), (56, 92));
    assert_eq!(MAX_DATAGRAM_LEN, 92);
}

#[test]
fn three_channels_are_version_1_exactly_as_before() {
    // the same datagrams through every decoder, and the layout of the original protocol
    for mode in MODES {
        let c = command(3, mode);
        let b = c.encode().unwrap();
        assert_eq!((b.len(), &b[..3]), (COMMAND_LEN, &b"VC\x01"[..]));
        assert_eq!(&b[16..20], &241.0f32.to_le_bytes());
        assert_eq!(Command::decode(&b).unwrap(), c);
        assert_eq!(Command::decode_any(&b).unwrap(), c);
    }
    let s = status(3, BoxState::Armed);
    let b = s.encode().unwrap();
    assert_eq!(
        (b.len(), &b[..3], &b[14..16]),
        (STATUS_LEN, &b"VS\x01"[..], &[0u8, 0][..])
    );
    assert_eq!(Status::decode(&b).unwrap(), s);
    // the golden datagrams of valvebox_wire.rs, unchanged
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
}

/// The version-2 datagrams made independently with Python's struct and zlib
/// (tests/valvebox_golden.py).
#[test]
fn version_2_matches_an_independent_implementation() {
    let c = Command {
        seq: 7,
        timestamp_us: 123_456,
        mode: CommandMode::Arm,
        setpoints: [120.0, 0.5, 241.0, 12.25].into(),
    };
    let golden = "564302010700000040e2010000000000040000000000f0420000003f00007143000044419f4ab54f";
    assert_eq!(hex(&c.encode().unwrap()), golden);
    let s = Status {
        echo: 7,
        box_seq: 99,
        box_time_us: 2_000_000,
        state: BoxState::Armed,
        watchdog: false,
        stale: false,
        clamped: true,
        fault: Fault::None,
        measured: [118.25, -1.5, 0.0, 12.0].into(),
        applied: [120.0, 0.5, 200.0, 12.25].into(),
    };
    assert_eq!(
        hex(&s.encode().unwrap()),
        "5653020107000000630000000400040080841e00000000000080ec420000c0bf000000000000\
         40410000f0420000003f0000484300004441e374f57f"
    );
    let c1 = Command {
        seq: 1,
        timestamp_us: 2,
        mode: CommandMode::Vent,
        setpoints: [0.0].into(),
    };
    assert_eq!(
        hex(&c1.encode().unwrap()),
        "564302020100000002000000000000000100000000000000b3eb9ddd"
    );
    let s8 = Status {
        echo: 1,
        box_seq: 2,
        box_time_us: 3,
        state: BoxState::Idle,
        watchdog: false,
        stale: false,
        clamped: false,
        fault: Fault::None,
        measured: WirePressures::from_fn(ch(8), |i| i as f32),
        applied: WirePressures::zeros(ch(8)),
    };
    assert_eq!(
        hex(&s8.encode().unwrap()),
        "565302000100000002000000000008000300000000000000000000000000803f000000400000\
         4040000080400000a0400000c0400000e04000000000000000000000000000000000000000\
         0000000000000000000000000032253ee1"
    );
}

// ---------------------------------------------------------------- refusals

#[test]
fn bad_counts_are_refused_naming_channels() {
    let good = command(4, CommandMode::Arm).encode().unwrap();
    for (count, want) in [
        (0u8, "field `channels` is 0, not a count in 1..=8"),
        (9, "field `channels` is 9, not a count in 1..=8"),
        (255, "field `channels` is 255, not a count in 1..=8"),
        (
            3,
            "field `channels` is 3 in version 2; three channels travel as version 1",
        ),
    ] {
        let mut b = good.to_vec();
        b[16] = count;
        reseal(&mut b);
        for e in [
            Command::decode_any(&b).unwrap_err(),
            Command::decode_for(&b, ch(4)).unwrap_err(),
        ] {
            let s = e.to_string();
            assert_eq!(s, format!("command datagram: {want}"));
        }
    }
    let good = status(4, BoxState::Idle).encode().unwrap();
    for count in [0u8, 9, 3] {
        let mut b = good.to_vec();
        b[14] = count;
        reseal(&mut b);
        let e = Status::decode_any(&b).unwrap_err();
        assert!(
            matches!(
                e,
                WireError::ChannelCount {
                    kind: Kind::Status,
                    ..
                } | WireError::ThreeInVersion2 { kind: Kind::Status }
            ),
            "{e}"
        );
        assert!(e.to_string().contains("`channels`"), "{e}");
    }
}

#[test]
fn a_length_that_does_not_follow_the_count_is_refused() {
    for n in [1, 2, 4, 8] {
        let c = command(n, CommandMode::Arm).encode().unwrap();
        let s = status(n, BoxState::Armed).encode().unwrap();
        for (bytes, kind) in [(c.to_vec(), Kind::Command), (s.to_vec(), Kind::Status)] {
            let decode = |b: &[u8]| match kind {
                Kind::Command => Command::decode_any(b).map(|_| ()),
                Kind::Status => Status::decode_any(b).map(|_| ()),
            };
            // every truncation and one byte too many: an error naming the length (or, too
            // short to hold `channels`, the header), never a panic
            for len in 0..bytes.len() {
                let e = decode(&bytes[..len]).unwrap_err();
                let msg = e.to_string();
                assert!(!msg.contains('\n'));
                if len >= 17 {
                    assert_eq!(
                        e,
                        WireError::Length {
                            kind,
                            got: len,
                            expected: bytes.len()
                        },
                        "n = {n}"
                    );
                }
            }
            let mut long = bytes.clone();
            long.push(0);
            let e = decode(&long).unwrap_err();
            assert!(
                matches!(e, WireError::Length { got, expected, .. } if got == bytes.len() + 1 && expected == bytes.len()),
                "{e}"
            );
            // the count of a longer datagram: still the length, after the count is read
            let mut b = bytes.clone();
            let at = if kind == Kind::Command { 16 } else { 14 };
            b[at] = if n == 8 { 7 } else { n as u8 + 1 };
            if b[at] == 3 {
                b[at] = 5;
            }
            reseal(&mut b);
            assert!(matches!(decode(&b).unwrap_err(), WireError::Length { .. }));
        }
    }
    let short = [b'V', b'C', 2, 1, 0, 0, 0, 0, 0, 0];
    let e = Command::decode_any(&short).unwrap_err();
    assert_eq!(
        e.to_string(),
        "command datagram is 10 bytes, too short for a version-2 header with `channels` (at least 17)"
    );
}

#[test]
fn a_datagram_for_another_count_is_refused_by_a_side_that_expects_one() {
    let four = command(4, CommandMode::Arm).encode().unwrap();
    let three = command(3, CommandMode::Arm).encode().unwrap();
    let e = Command::decode_for(&four, ch(8)).unwrap_err();
    assert_eq!(
        e.to_string(),
        "command datagram: fields `version` and `channels` say 4 channels, this side has 8"
    );
    // a three-channel side: a version-2 datagram is another version, as it always was
    let e = Command::decode(&four).unwrap_err();
    assert_eq!(
        e.to_string(),
        "command datagram: field `version` is 2, this side speaks version 1"
    );
    let e = Command::decode_for(&three, ch(4)).unwrap_err();
    assert_eq!(
        e.to_string(),
        "command datagram: field `version` is 1, this side speaks version 2"
    );
    let s = status(1, BoxState::Idle).encode().unwrap();
    assert!(matches!(
        Status::decode_for(&s, ch(2)).unwrap_err(),
        WireError::WrongChannels {
            got: 1,
            expected: 2,
            ..
        }
    ));
    let mut v7 = four.to_vec();
    v7[2] = 7;
    reseal(&mut v7);
    assert_eq!(
        Command::decode_any(&v7).unwrap_err().to_string(),
        "command datagram: field `version` is 7, not 1 (three channels) or 2 (1 to 8 channels)"
    );
}

#[test]
fn reserved_bytes_and_the_counts_of_a_status_are_checked() {
    let good = command(4, CommandMode::Arm).encode().unwrap();
    for at in 17..20 {
        let mut b = good.to_vec();
        b[at] = 1;
        reseal(&mut b);
        let e = Command::decode_any(&b).unwrap_err();
        assert_eq!(
            e.to_string(),
            format!("command datagram: field `reserved` (byte {at}) is 0x01, must be 0")
        );
    }
    let mut b = status(4, BoxState::Idle).encode().unwrap().to_vec();
    b[15] = 0x80;
    reseal(&mut b);
    assert!(
        Status::decode_any(&b)
            .unwrap_err()
            .to_string()
            .contains("field `reserved` (byte 15)")
    );
    // measured and applied of different counts cannot be encoded
    let s = Status {
        applied: WirePressures::zeros(ch(3)),
        ..status(4, BoxState::Idle)
    };
    assert_eq!(
        s.encode().unwrap_err().to_string(),
        "status datagram: fields `measured` (4 values) and `applied` (3) must have one count"
    );
    // set-points and pressures of a version-2 datagram name their index
    let mut b = good.to_vec();
    b[20 + 4 * 3..24 + 4 * 3].copy_from_slice(&f32::NAN.to_le_bytes());
    reseal(&mut b);
    assert!(
        Command::decode_any(&b)
            .unwrap_err()
            .to_string()
            .contains("`setpoint[3]`")
    );
    let mut b = status(8, BoxState::Idle).encode().unwrap().to_vec();
    b[24 + 4 * 8 + 4 * 7..24 + 4 * 8 + 4 * 8].copy_from_slice(&5.0f32.to_le_bytes());
    reseal(&mut b);
    assert!(
        Status::decode_any(&b)
            .unwrap_err()
            .to_string()
            .contains("`applied[7]`")
    );
}

#[test]
fn every_single_byte_corruption_of_a_version_2_datagram_is_detected() {
    let mut checked = 0;
    for n in [1, 4, 8] {
        let c = command(n, CommandMode::Arm).encode().unwrap().to_vec();
        let s = status(n, BoxState::Armed).encode().unwrap().to_vec();
        for (bytes, kind) in [(c, Kind::Command), (s, Kind::Status)] {
            for at in 0..bytes.len() {
                for xor in 1..=255u8 {
                    let mut b = bytes.clone();
                    b[at] ^= xor;
                    let (any, only) = match kind {
                        Kind::Command => (
                            Command::decode_any(&b).err(),
                            Command::decode_for(&b, ch(n)).err(),
                        ),
                        Kind::Status => (
                            Status::decode_any(&b).err(),
                            Status::decode_for(&b, ch(n)).err(),
                        ),
                    };
                    for e in [any, only] {
                        let e = e.unwrap_or_else(|| {
                            panic!("{kind} n = {n}: byte {at} ^ {xor:#x} accepted")
                        });
                        assert!(!e.to_string().contains('\n'));
                    }
                    checked += 1;
                }
            }
        }
    }
    assert_eq!(checked, (28 + 36 + 40 + 60 + 56 + 92) * 255);
}

// ---------------------------------------------------------------- the link

/// A fake box of `n` channels on loopback: answers every datagram with a valid status of
/// its own count echoing the command (or nothing, if the command does not decode), and
/// records what it received.
fn fake_box(
    n: usize,
    answers: usize,
) -> (std::net::SocketAddr, std::thread::JoinHandle<Vec<Vec<u8>>>) {
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let addr = sock.local_addr().unwrap();
    let h = std::thread::spawn(move || {
        let mut got = Vec::new();
        let mut buf = [0u8; 256];
        for _ in 0..answers {
            let Ok((len, peer)) = sock.recv_from(&mut buf) else {
                break;
            };
            got.push(buf[..len].to_vec());
            if let Ok(c) = Command::decode_any(&buf[..len]) {
                let s = Status {
                    echo: c.seq,
                    ..status(n, BoxState::Idle)
                };
                sock.send_to(&s.encode().unwrap(), peer).unwrap();
            }
        }
        got
    });
    (addr, h)
}

fn link(addr: std::net::SocketAddr, n: usize) -> ValveLink {
    ValveLink::connect(
        addr,
        LinkConfig {
            reply_timeout: Duration::from_millis(500),
            channels: ch(n),
            ..LinkConfig::default()
        },
    )
    .unwrap()
}

#[test]
fn the_hello_tells_the_boxs_count_with_a_version_1_query() {
    for n in [1, 3, 4, 8] {
        let (addr, h) = fake_box(n, 1);
        // whatever the link's own count, the hello is a three-channel (version-1) QUERY
        let mut l = link(addr, 2);
        let s = l.hello().unwrap();
        assert_eq!(s.channels(), ch(n));
        let got = h.join().unwrap();
        let q = Command::decode(&got[0]).unwrap();
        assert_eq!((q.mode, got[0].len()), (CommandMode::Query, COMMAND_LEN));
    }
}

#[test]
fn a_link_speaks_its_count_and_refuses_another() {
    let (addr, h) = fake_box(4, 3);
    let mut l = link(addr, 4);
    let s = l
        .set_pressures(PressureCommand::saturate([10.0, 20.0, 30.0, 300.0], 241.0).unwrap())
        .unwrap();
    assert_eq!(s.channels(), ch(4));
    assert_eq!(l.vent().unwrap().channels(), ch(4));
    // a command for three chambers is refused before anything is sent
    let e = l
        .set_pressures(PressureCommand::saturate([1.0, 2.0, 3.0], 241.0).unwrap())
        .unwrap_err();
    assert!(
        matches!(
            e,
            LinkError::CommandChannels {
                found: 3,
                expected: 4,
                ..
            }
        ),
        "{e}"
    );
    assert!(
        e.to_string()
            .contains("a command for 3 chambers, but the box has 4 channels")
    );
    assert_eq!(l.stats().sent, 2);
    drop(l);
    let got = h.join().unwrap();
    assert_eq!(got.len(), 2);
    let arm = Command::decode_for(&got[0], ch(4)).unwrap();
    // saturated to [0, p_max] on the wire
    assert_eq!(arm.setpoints, [10.0, 20.0, 30.0, 241.0]);
    assert_eq!(
        Command::decode_for(&got[1], ch(4)).unwrap().mode,
        CommandMode::Vent
    );
}

#[test]
fn a_box_answering_for_another_count_is_a_mismatch_not_a_timeout() {
    // a three-channel link meets a four-channel box: the QUERY is answered (every box
    // answers a version-1 QUERY), for four channels
    let (addr, h) = fake_box(4, 1);
    let mut l = link(addr, 3);
    let e = l.query().unwrap_err();
    assert!(
        matches!(
            e,
            LinkError::BoxChannels {
                found: 4,
                expected: 3,
                ..
            }
        ),
        "{e}"
    );
    let msg = e.to_string();
    assert!(
        msg.contains("for 4 channels, but the link expects 3"),
        "{msg}"
    );
    assert!(!msg.contains('\n'));
    h.join().unwrap();
}

// ---------------------------------------------------------------- never a panic

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 2000,
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    #[test]
    fn random_bytes_never_panic_any_decoder(
        bytes in proptest::collection::vec(any::<u8>(), 0..120),
        n in 1usize..=8,
    ) {
        let _ = Command::decode_any(&bytes);
        let _ = Status::decode_any(&bytes);
        let _ = Command::decode_for(&bytes, ch(n));
        let _ = Status::decode_for(&bytes, ch(n));
    }

    /// Random bodies behind a valid version-2 header (any `channels` byte) and CRC: refused,
    /// or accepted and re-encoded to exactly the same bytes.
    #[test]
    fn sealed_random_version_2_bodies_decode_canonically(
        body in proptest::collection::vec(any::<u8>(), 92),
        count in 0u8..=10,
        len in 17usize..=92,
        flags in 0u8..16,
        state in 0u8..5,
    ) {
        let mut c = body[..len].to_vec();
        c[..3].copy_from_slice(b"VC\x02");
        c[3] = flags;
        c[16] = count;
        c[17..20.min(len)].fill(0);
        if len >= 21 {
            reseal(&mut c);
        }
        if let Ok(cmd) = Command::decode_any(&c) {
            prop_assert_eq!(cmd.encode().unwrap().to_vec(), c);
        }
        let mut s = body[..len].to_vec();
        s[..3].copy_from_slice(b"VS\x02");
        s[3] = state;
        s[12] &= 0x07;
        s[13] = 0;
        s[14] = count;
        s[15] = 0;
        if len >= 21 {
            reseal(&mut s);
        }
        if let Ok(st) = Status::decode_any(&s) {
            prop_assert_eq!(st.encode().unwrap().to_vec(), s);
        }
    }

    #[test]
    fn valid_commands_of_any_count_round_trip(
        seq in any::<u32>(), t in any::<u64>(), mode in 0usize..5,
        p in proptest::collection::vec(0.0f32..=241.0, 1..=8),
    ) {
        let c = Command { seq, timestamp_us: t, mode: MODES[mode], setpoints: WirePressures::from_slice(&p).unwrap() };
        let b = c.encode().unwrap();
        prop_assert_eq!(b.len(), command_len(ch(p.len())));
        prop_assert_eq!(Command::decode_any(&b).unwrap(), c);
        prop_assert_eq!(Command::decode_for(&b, ch(p.len())).unwrap(), c);
    }
}
