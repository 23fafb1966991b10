//! Today's three-channel valve-box datagrams (protocol version 1, docs/valvebox.md), pinned
//! byte for byte before the protocol learnt other channel counts: every mode at the edges
//! of the sequence and time counters, a status in every state with every flag, and what a
//! [`ValveLink`] sends to a box. A box that speaks only version 1 keeps working because
//! these bytes do not change. (The golden datagrams of an independent Python encoder are in
//! `valvebox_wire.rs`.)

use std::net::UdpSocket;
use std::time::Duration;

use softctl_core::PressureCommand;
use softctl_hw::valvebox::{BoxState, Command, CommandMode, Fault, LinkConfig, Status, ValveLink};

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

fn unhex(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

const MODES: [CommandMode; 5] = [
    CommandMode::Disarm,
    CommandMode::Arm,
    CommandMode::Vent,
    CommandMode::Reset,
    CommandMode::Query,
];

type PinnedCommand = (usize, u32, u64, [f32; 3], &'static str);

const COMMANDS: [PinnedCommand; 15] = [
    (
        0,
        0x0,
        0x0,
        [0.0, 0.0, 0.0],
        "5643010000000000000000000000000000000000000000000000000076cfc605",
    ),
    (
        0,
        0xffffffff,
        0xffffffffffffffff,
        [241.0, 120.5, 1.5e-5],
        "56430100ffffffffffffffffffffffff000071430000f14282a87b37da4db25c",
    ),
    (
        0,
        0x80000000,
        0x4e20,
        [35.25, 0.0, 200.0],
        "5643010000000080204e00000000000000000d420000000000004843768d1326",
    ),
    (
        1,
        0x0,
        0x0,
        [0.0, 0.0, 0.0],
        "56430101000000000000000000000000000000000000000000000000785f4da0",
    ),
    (
        1,
        0xffffffff,
        0xffffffffffffffff,
        [241.0, 120.5, 1.5e-5],
        "56430101ffffffffffffffffffffffff000071430000f14282a87b37d4dd39f9",
    ),
    (
        1,
        0x80000000,
        0x4e20,
        [35.25, 0.0, 200.0],
        "5643010100000080204e00000000000000000d420000000000004843781d9883",
    ),
    (
        2,
        0x0,
        0x0,
        [0.0, 0.0, 0.0],
        "564301020000000000000000000000000000000000000000000000002be9a095",
    ),
    (
        2,
        0xffffffff,
        0xffffffffffffffff,
        [241.0, 120.5, 1.5e-5],
        "56430102ffffffffffffffffffffffff000071430000f14282a87b37876bd4cc",
    ),
    (
        2,
        0x80000000,
        0x4e20,
        [35.25, 0.0, 200.0],
        "5643010200000080204e00000000000000000d4200000000000048432bab75b6",
    ),
    (
        3,
        0x0,
        0x0,
        [0.0, 0.0, 0.0],
        "564301040000000000000000000000000000000000000000000000008d857bfe",
    ),
    (
        3,
        0xffffffff,
        0xffffffffffffffff,
        [241.0, 120.5, 1.5e-5],
        "56430104ffffffffffffffffffffffff000071430000f14282a87b3721070fa7",
    ),
    (
        3,
        0x80000000,
        0x4e20,
        [35.25, 0.0, 200.0],
        "5643010400000080204e00000000000000000d4200000000000048438dc7aedd",
    ),
    (
        4,
        0x0,
        0x0,
        [0.0, 0.0, 0.0],
        "56430108000000000000000000000000000000000000000000000000c15ccd29",
    ),
    (
        4,
        0xffffffff,
        0xffffffffffffffff,
        [241.0, 120.5, 1.5e-5],
        "56430108ffffffffffffffffffffffff000071430000f14282a87b376ddeb970",
    ),
    (
        4,
        0x80000000,
        0x4e20,
        [35.25, 0.0, 200.0],
        "5643010800000080204e00000000000000000d420000000000004843c11e180a",
    ),
];

#[test]
fn every_command_encodes_as_before_and_decodes_back() {
    for (mode, seq, timestamp_us, p, want) in COMMANDS {
        let c = Command {
            seq,
            timestamp_us,
            mode: MODES[mode],
            setpoints: p.into(),
        };
        let bytes = c.encode().unwrap();
        assert_eq!(hex(&bytes[..]), want, "{c:?}");
        assert_eq!(Command::decode(&unhex(want)).unwrap(), c);
    }
}

type PinnedStatus = (BoxState, Fault, bool, bool, bool, [f32; 3], &'static str);

const STATUSES: [PinnedStatus; 6] = [
    (
        BoxState::Idle,
        Fault::None,
        false,
        false,
        false,
        [0.0, 0.0, 0.0],
        "56530100efbeadde393000000000000074f3c8f4e500000066a6cac200007a440000003f000000000000000000000000481b2a58",
    ),
    (
        BoxState::Armed,
        Fault::None,
        false,
        true,
        true,
        [241.0, 0.0, 120.0],
        "56530101efbeadde393000000600000074f3c8f4e500000066a6cac200007a440000003f00007143000000000000f0429dd48640",
    ),
    (
        BoxState::Vented,
        Fault::None,
        true,
        false,
        false,
        [0.0, 0.0, 0.0],
        "56530102efbeadde393000000100000074f3c8f4e500000066a6cac200007a440000003f00000000000000000000000004990751",
    ),
    (
        BoxState::Fault,
        Fault::Overpressure,
        false,
        false,
        false,
        [0.0, 0.0, 0.0],
        "56530103efbeadde393000000001000074f3c8f4e500000066a6cac200007a440000003f00000000000000000000000015727fa8",
    ),
    (
        BoxState::Fault,
        Fault::Sensor,
        true,
        true,
        false,
        [0.0, 0.0, 0.0],
        "56530103efbeadde393000000302000074f3c8f4e500000066a6cac200007a440000003f000000000000000000000000f2374c47",
    ),
    (
        BoxState::Fault,
        Fault::Internal,
        false,
        false,
        false,
        [0.0, 0.0, 0.0],
        "56530103efbeadde393000000003000074f3c8f4e500000066a6cac200007a440000003f000000000000000000000000c45b32ec",
    ),
];

#[test]
fn every_status_encodes_as_before_and_decodes_back() {
    for (state, fault, watchdog, stale, clamped, applied, want) in STATUSES {
        let s = Status {
            echo: 0xdead_beef,
            box_seq: 12345,
            box_time_us: 987_654_321_012,
            state,
            watchdog,
            stale,
            clamped,
            fault,
            measured: [-101.325f32, 1000.0, 0.5].into(),
            applied: applied.into(),
        };
        assert_eq!(hex(&s.encode().unwrap()[..]), want, "{s:?}");
        assert_eq!(Status::decode(&unhex(want)).unwrap(), s);
    }
}

/// What a link sends to a three-channel box, exchange by exchange, is what it sent before
/// (set-points saturated to its `p_max` and rounded to the f32 at or below it).
#[test]
fn a_link_sends_the_same_bytes_to_a_three_channel_box() {
    let fake = UdpSocket::bind("127.0.0.1:0").unwrap();
    fake.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let addr = fake.local_addr().unwrap();
    let answer = std::thread::spawn(move || {
        let mut got = Vec::new();
        let mut buf = [0u8; 256];
        for _ in 0..4 {
            let (n, peer) = fake.recv_from(&mut buf).unwrap();
            let c = Command::decode(&buf[..n]).unwrap();
            got.push(hex(&buf[..n]));
            let s = Status {
                echo: c.seq,
                box_seq: 0,
                box_time_us: 0,
                state: BoxState::Idle,
                watchdog: false,
                stale: false,
                clamped: false,
                fault: Fault::None,
                measured: [0.0f32; 3].into(),
                applied: [0.0f32; 3].into(),
            };
            fake.send_to(&s.encode().unwrap()[..], peer).unwrap();
        }
        got
    });
    let mut link = ValveLink::connect(
        addr,
        LinkConfig {
            reply_timeout: Duration::from_secs(5),
            p_max: 240.3,
            first_seq: 41,
            ..LinkConfig::default()
        },
    )
    .unwrap();
    let zero = PressureCommand::zero(softctl_core::Channels::THREE);
    link.exchange_at(CommandMode::Reset, zero, 1_000).unwrap();
    let p = PressureCommand::saturate([241.0, 120.25, 0.0], 241.0).unwrap();
    link.exchange_at(CommandMode::Arm, p, 21_000).unwrap();
    link.exchange_at(CommandMode::Query, zero, 22_000).unwrap();
    link.exchange_at(CommandMode::Vent, zero, 41_000).unwrap();
    let got = answer.join().unwrap();
    assert_eq!(got, LINK_BYTES);
}

const LINK_BYTES: [&str; 4] = [
    "5643010429000000e80300000000000000000000000000000000000044c2fd29",
    "564301012a0000000852000000000000cc4c70430080f04200000000f30a95c5",
    "564301082b000000f055000000000000000000000000000000000000a176fb99",
    "564301022c00000028a00000000000000000000000000000000000004d9dcfeb",
];
