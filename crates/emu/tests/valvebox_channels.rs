//! The reference valve box with n ≠ 3 channels, on loopback: its hello tells the count, it
//! answers with the n-chamber simulator's own pneumatics (to f32 rounding), applies only
//! commands of its own count (but answers any, and applies any VENT), vents all n chambers
//! on its watchdog, and a three-channel box is untouched by any of it.

use std::net::{SocketAddr, UdpSocket};
use std::time::Duration;

use softctl_core::{Channels, PressureCommand};
use softctl_emu::valvebox::{
    BoxConfig, Clocking, Faults, ServerThread, ValveBoxServer, ValveBoxSim,
};
use softctl_hw::valvebox::{
    BoxState, Command, CommandMode, LinkConfig, LinkError, Status, ValveLink, WirePressures,
    command_len, status_len,
};
use softctl_sim::{SimParams, Simulator};

fn ch(n: usize) -> Channels {
    Channels::new(n).unwrap()
}

fn params(n: usize) -> SimParams {
    SimParams::unit_with_channels(0, ch(n)).noiseless()
}

fn server(n: usize) -> ServerThread {
    let sim = Simulator::new(params(n), 0).unwrap();
    let config = BoxConfig {
        clocking: Clocking::Stepped,
        ..BoxConfig::default()
    };
    let vb = ValveBoxSim::new(sim, config).unwrap();
    assert_eq!(vb.channels(), ch(n));
    ValveBoxServer::bind("127.0.0.1:0".parse().unwrap(), vb, Faults::default())
        .unwrap()
        .spawn()
        .unwrap()
}

fn link(addr: SocketAddr, n: usize) -> ValveLink {
    ValveLink::connect(
        addr,
        LinkConfig {
            reply_timeout: Duration::from_secs(2),
            channels: ch(n),
            ..LinkConfig::default()
        },
    )
    .unwrap()
}

fn kpa(p: &[f64]) -> PressureCommand {
    PressureCommand::saturate(p, 241.0).unwrap()
}

#[test]
fn the_hello_tells_each_boxs_count() {
    for n in [1, 3, 4, 8] {
        let srv = server(n);
        // a link of any count may ask: the hello is a version-1 QUERY every box answers
        let mut l = link(srv.addr(), 3);
        let s = l.hello().unwrap();
        assert_eq!((s.channels(), s.state), (ch(n), BoxState::Idle), "n = {n}");
        let s = l.hello().unwrap();
        assert_eq!(
            (s.state, s.box_time_us),
            (BoxState::Idle, 0),
            "a hello changes nothing"
        );
        let (summary, _) = srv.stop().unwrap();
        assert_eq!((summary.answered, summary.invalid), (2, 0));
    }
}

#[test]
#[allow(clippy::float_cmp)] // the box copies the set-points it applies exactly
fn an_n_channel_box_answers_with_the_n_chamber_simulators_pneumatics() {
    for n in [1, 4, 8] {
        let srv = server(n);
        let mut l = link(srv.addr(), n);
        assert_eq!(l.reset().unwrap().state, BoxState::Idle);
        // every chamber its own set-point
        let p: Vec<f64> = (0..n).map(|i| 120.0 - 12.0 * i as f64).collect();
        let mut reference = Simulator::new(params(n), 0).unwrap();
        let mut last = None;
        for k in 0..=200u64 {
            let s = l.exchange_at(CommandMode::Arm, kpa(&p), k * 1000).unwrap();
            assert_eq!(
                (s.state, s.stale, s.channels()),
                (BoxState::Armed, false, ch(n))
            );
            assert_eq!(s.applied_kpa().as_slice(), p.as_slice());
            // the box steps its simulator up to each command's time, then reads the sensor
            let want = reference.sensor_readings_kpa();
            for i in 0..n {
                let d = (f64::from(s.measured[i]) - want[i]).abs();
                assert!(
                    d < 1e-4,
                    "n = {n}, ms {k}, chamber {i}: {} vs {}",
                    s.measured[i],
                    want[i]
                );
            }
            reference.step_inner_kpa(&p);
            last = Some(s);
        }
        let last = last.unwrap();
        for (m, p) in last.measured.iter().zip(&p) {
            assert!(*m > 0.5 * *p as f32, "n = {n}: {last:?}");
        }
        let s = l.vent().unwrap();
        assert_eq!(
            (s.state, s.applied),
            (BoxState::Vented, WirePressures::zeros(ch(n)))
        );
        let (summary, _) = srv.stop().unwrap();
        assert_eq!(summary.invalid, 0);
    }
}

/// Sends a raw command, returns the answer (or `None` after 300 ms).
fn send(sock: &UdpSocket, to: SocketAddr, c: Command) -> Option<Vec<u8>> {
    sock.send_to(&c.encode().unwrap(), to).unwrap();
    let mut buf = [0u8; 256];
    sock.recv(&mut buf).ok().map(|n| buf[..n].to_vec())
}

#[test]
#[allow(clippy::float_cmp)] // exact set-points and zeros
fn a_box_applies_only_its_own_count_but_answers_any_and_vents_on_any_vent() {
    let srv = server(4);
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.set_read_timeout(Some(Duration::from_millis(300)))
        .unwrap();
    let c = |seq: u32, mode: CommandMode, p: WirePressures| Command {
        seq,
        timestamp_us: u64::from(seq) * 1000,
        mode,
        setpoints: p,
    };
    let four = WirePressures::from([40.0, 30.0, 20.0, 10.0]);
    let three = WirePressures::from([200.0, 200.0, 200.0]);
    // its own count: applied, answered with 4 channels, version 2
    let a = send(&sock, srv.addr(), c(1, CommandMode::Arm, four)).unwrap();
    assert_eq!((a.len(), a[2]), (status_len(ch(4)), 2));
    let s = Status::decode_for(&a, ch(4)).unwrap();
    assert_eq!((s.state, s.applied), (BoxState::Armed, four));
    // a three-channel ARM (a controller for another actuator): answered, not applied
    let a = send(&sock, srv.addr(), c(2, CommandMode::Arm, three)).unwrap();
    let s = Status::decode_for(&a, ch(4)).unwrap();
    assert_eq!((s.echo, s.state, s.applied), (2, BoxState::Armed, four));
    assert!(
        Status::decode(&a).is_err(),
        "a three-channel side cannot read it"
    );
    // … nor does it move the numbering: seq 2 in four channels is still new
    let s = Status::decode_for(
        &send(
            &sock,
            srv.addr(),
            c(2, CommandMode::Arm, four.map(|v| v + 1.0)),
        )
        .unwrap(),
        ch(4),
    )
    .unwrap();
    assert_eq!((s.stale, s.applied[0]), (false, 41.0));
    // a three-channel VENT vents (an emergency stop from any tool)
    let s = Status::decode_for(
        &send(
            &sock,
            srv.addr(),
            c(3, CommandMode::Vent, WirePressures::zeros(ch(3))),
        )
        .unwrap(),
        ch(4),
    )
    .unwrap();
    assert_eq!(
        (s.state, s.applied),
        (BoxState::Vented, WirePressures::zeros(ch(4)))
    );
    // garbage of a version-2 header with a bad count: refused, not answered
    let mut bad = c(4, CommandMode::Arm, four).encode().unwrap().to_vec();
    bad[16] = 9;
    sock.send_to(&bad, srv.addr()).unwrap();
    let mut buf = [0u8; 256];
    assert!(
        sock.recv(&mut buf).is_err(),
        "a malformed datagram is not answered"
    );
    let (summary, vb) = srv.stop().unwrap();
    assert_eq!(
        (summary.received, summary.invalid, summary.answered),
        (5, 1, 4)
    );
    assert_eq!(vb.state(), BoxState::Vented);
    assert_eq!(command_len(ch(4)), 40);
}

#[test]
fn a_link_for_three_meets_a_four_channel_box_and_says_so() {
    let srv = server(4);
    let mut l = link(srv.addr(), 3);
    let e = l.reset().unwrap_err();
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
    assert!(!e.to_string().contains('\n'));
    // armed first by a four-channel link, the box stays armed: the RESET was not applied
    let mut four = link(srv.addr(), 4);
    four.exchange_at(CommandMode::Arm, kpa(&[9.0; 4]), 1000)
        .unwrap();
    let e = l.reset().unwrap_err();
    assert!(matches!(e, LinkError::BoxChannels { .. }), "{e}");
    let s = four.query().unwrap();
    assert_eq!(
        (s.state, s.applied),
        (BoxState::Armed, WirePressures::from([9.0; 4]))
    );
    srv.stop().unwrap();
}

#[test]
fn the_watchdog_vents_all_n_chambers() {
    let srv = server(8);
    let mut l = link(srv.addr(), 8);
    l.exchange_at(CommandMode::Reset, PressureCommand::zero(ch(8)), 0)
        .unwrap();
    let p = [100.0; 8];
    for k in 1..=150u64 {
        l.exchange_at(CommandMode::Arm, kpa(&p), k * 1000).unwrap();
    }
    // 250 ms of controller silence, then an ARM: the box tripped before applying it
    let s = l.exchange_at(CommandMode::Arm, kpa(&p), 400_000).unwrap();
    assert_eq!((s.state, s.watchdog), (BoxState::Vented, true));
    assert!(s.applied.iter().all(|&v| v == 0.0), "{s:?}");
    let (summary, _) = srv.stop().unwrap();
    assert_eq!(summary.watchdog_trips, 1);
}
