//! The valve-box link end to end on loopback, against the reference box: sequence numbers
//! wrap without a hiccup and only newer commands are applied; the box answers with the
//! simulator's own pneumatics (to f32 rounding), trips its watchdog within 200 ms (+ 100 ms
//! slack) and vents; a box that stops answering is a Timeout, and corrupted, reordered and
//! duplicated replies are refused and counted. The wire format alone is tested in
//! `crates/hw/tests/valvebox_wire.rs`.
//!
//! Timing: only the watchdog test has a wall-clock bound. Everything else compares on the
//! box's own clock (sim time, µs) or runs the box stepped by the commands' timestamps, so a
//! loaded machine makes the tests slower, not different.

use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use softctl_core::PressureCommand;
use softctl_emu::valvebox::{
    BoxConfig, Clocking, Faults, ServerThread, ValveBoxServer, ValveBoxSim,
};
use softctl_hw::valvebox::{
    BoxState, Command, CommandMode, LinkConfig, LinkError, Status, ValveLink, WireError,
};
use softctl_sim::{SimParams, Simulator};

const LOOPBACK: &str = "127.0.0.1:0";

fn server(params: SimParams, seed: u64, clocking: Clocking, faults: Faults) -> ServerThread {
    let sim = Simulator::new(params, seed).unwrap();
    let config = BoxConfig {
        clocking,
        ..BoxConfig::default()
    };
    let vb = ValveBoxSim::new(sim, config).unwrap();
    ValveBoxServer::bind(LOOPBACK.parse().unwrap(), vb, faults)
        .unwrap()
        .spawn()
        .unwrap()
}

fn link(addr: SocketAddr, timeout_ms: u64) -> ValveLink {
    ValveLink::connect(
        addr,
        LinkConfig {
            reply_timeout: Duration::from_millis(timeout_ms),
            ..LinkConfig::default()
        },
    )
    .unwrap()
}

fn kpa(p: [f64; 3]) -> PressureCommand {
    PressureCommand::saturate(p, 241.0).unwrap()
}

// ---------------------------------------------------------------- sequence numbers

#[test]
fn a_box_keeps_applying_as_sequence_numbers_wrap() {
    // a box that has applied u32::MAX − 5 … keeps applying through 0
    let srv = server(
        SimParams::default(),
        0,
        Clocking::Stepped,
        Faults::default(),
    );
    let mut link = ValveLink::connect(
        srv.addr(),
        LinkConfig {
            reply_timeout: Duration::from_secs(2),
            first_seq: u32::MAX - 5,
            ..LinkConfig::default()
        },
    )
    .unwrap();
    for k in 0..12u64 {
        let s = link
            .exchange_at(CommandMode::Arm, kpa([50.0, 0.0, 0.0]), k * 20_000)
            .unwrap();
        assert_eq!(s.echo, (u32::MAX - 5).wrapping_add(k as u32));
        assert!(!s.stale, "command {k} refused as stale: {s:?}");
        assert_eq!(s.state, BoxState::Armed);
    }
    assert_eq!(link.next_seq(), 6);
    let (summary, _) = srv.stop().unwrap();
    assert_eq!(summary.answered, 12);
}

#[test]
fn the_box_applies_only_newer_commands() {
    let srv = server(
        SimParams::default(),
        0,
        Clocking::Stepped,
        Faults::default(),
    );
    let sock = UdpSocket::bind(LOOPBACK).unwrap();
    sock.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
    let send = |seq: u32, mode: CommandMode| {
        let c = Command {
            seq,
            timestamp_us: u64::from(seq) * 1000,
            mode,
            setpoints: [40.0, 0.0, 0.0].into(),
        };
        sock.send_to(&c.encode().unwrap(), srv.addr()).unwrap();
        let mut buf = [0u8; 128];
        let n = sock.recv(&mut buf).unwrap();
        Status::decode(&buf[..n]).unwrap()
    };
    // garbage first: refused, not answered, box unchanged
    sock.send_to(b"not a command", srv.addr()).unwrap();
    let s = send(5, CommandMode::Arm);
    assert_eq!((s.echo, s.stale, s.state), (5, false, BoxState::Armed));
    let s = send(4, CommandMode::Disarm); // reordered
    assert_eq!((s.echo, s.stale, s.state), (4, true, BoxState::Armed));
    let s = send(5, CommandMode::Disarm); // duplicate
    assert_eq!((s.echo, s.stale, s.state), (5, true, BoxState::Armed));
    let s = send(6, CommandMode::Disarm);
    assert_eq!((s.echo, s.stale, s.state), (6, false, BoxState::Idle));
    let s = send(7, CommandMode::Arm);
    assert_eq!((s.echo, s.stale, s.state), (7, false, BoxState::Armed));
    // a VENT is applied whatever its sequence number, and does not move the numbering
    let s = send(3, CommandMode::Vent);
    assert_eq!((s.echo, s.stale, s.state), (3, false, BoxState::Vented));
    let s = send(7, CommandMode::Arm); // still a duplicate
    assert_eq!((s.echo, s.stale, s.state), (7, true, BoxState::Vented));
    let s = send(8, CommandMode::Arm);
    assert_eq!((s.echo, s.stale, s.state), (8, false, BoxState::Armed));
    let (summary, _) = srv.stop().unwrap();
    assert_eq!(summary.received, 9);
    assert_eq!(summary.invalid, 1);
    assert_eq!(summary.answered, 8);
}

/// Another local process sends one valid ARM with a sequence number far ahead of the
/// controller's. The controller's next ARM is then stale (it stops), and its VENT must
/// still vent the box at once, not wait for the 200 ms watchdog.
#[test]
#[allow(clippy::float_cmp)] // a vented box reports exactly 0 kPa applied
fn a_spoofed_arm_cannot_make_the_controllers_vent_stale() {
    let srv = server(
        SimParams::default(),
        0,
        Clocking::Stepped,
        Faults::default(),
    );
    let mut link = link(srv.addr(), 1000);
    assert_eq!(link.reset().unwrap().state, BoxState::Idle);
    let s = link
        .exchange_at(CommandMode::Arm, kpa([50.0, 50.0, 50.0]), 20_000)
        .unwrap();
    assert!(s.is_applying());
    // the spoofer: a valid datagram from another port, 1000 ahead
    let spoofer = UdpSocket::bind(LOOPBACK).unwrap();
    spoofer
        .set_read_timeout(Some(Duration::from_secs(2)))
        .unwrap();
    let spoof = Command {
        seq: link.next_seq().wrapping_add(1000),
        timestamp_us: 40_000,
        mode: CommandMode::Arm,
        setpoints: [200.0, 200.0, 200.0].into(),
    };
    spoofer
        .send_to(&spoof.encode().unwrap(), srv.addr())
        .unwrap();
    let mut buf = [0u8; 128];
    let n = spoofer.recv(&mut buf).unwrap();
    let s = Status::decode(&buf[..n]).unwrap();
    assert_eq!((s.state, s.applied), (BoxState::Armed, [200.0; 3].into()));
    // the controller's next ARM is refused as stale: it stops and vents
    let s = link
        .exchange_at(CommandMode::Arm, kpa([50.0, 50.0, 50.0]), 60_000)
        .unwrap();
    assert!(s.stale && !s.is_applying(), "{s:?}");
    let s = link
        .exchange_at(
            CommandMode::Vent,
            PressureCommand::zero(softctl_core::chambers::Channels::THREE),
            60_001,
        )
        .unwrap();
    assert!(!s.stale, "the VENT was refused as stale: {s:?}");
    assert_eq!(s.state, BoxState::Vented);
    assert!(!s.watchdog, "vented by the VENT, not by the watchdog");
    assert_eq!(s.applied, [0.0; 3]);
    // a monitor's query sees the box vented (the protocol has no authentication, so the
    // spoofer could arm it again: docs/valvebox.md, "Who may talk to the box")
    let q = link.query().unwrap();
    assert_eq!((q.state, q.applied), (BoxState::Vented, [0.0; 3].into()));
    // a copy of an old VENT (reordered, duplicated) vents too: it can only make it safer
    let s = link
        .exchange_at(
            CommandMode::Vent,
            PressureCommand::zero(softctl_core::chambers::Channels::THREE),
            60_002,
        )
        .unwrap();
    assert_eq!((s.stale, s.state), (false, BoxState::Vented));
    let (summary, _) = srv.stop().unwrap();
    assert_eq!(summary.invalid, 0);
}

// ---------------------------------------------------------------- physics

/// The in-process simulator's valve-end sensor during a 0 → `p` step on chamber 1 taken
/// after `idle` inner steps at 0 kPa: readings after each of `n` steps, kPa.
fn in_process_step(params: &SimParams, seed: u64, idle: u64, p: f64, n: usize) -> Vec<f64> {
    let mut sim = Simulator::new(params.clone(), seed).unwrap();
    for _ in 0..idle {
        sim.step_inner_kpa([0.0; 3]);
    }
    let mut out = vec![sim.sensor_reading_kpa().x];
    for _ in 0..n {
        sim.step_inner_kpa([p, 0.0, 0.0]);
        out.push(sim.sensor_reading_kpa().x);
    }
    out
}

/// f32 rounding of a pressure below 241 kPa is at most 7.6e-6 kPa.
const F32_TOL_KPA: f64 = 1e-4;

#[test]
fn stepped_box_answers_with_the_simulators_pneumatics() {
    // noiseless: τ63 is read off one trajectory; a seeded noisy run is checked below
    let params = SimParams::unit(0).noiseless();
    let srv = server(params.clone(), 0, Clocking::Stepped, Faults::default());
    let mut link = link(srv.addr(), 2000);
    let n = 400;
    let mut measured = Vec::new();
    for k in 0..=n as u64 {
        let s = link
            .exchange_at(CommandMode::Arm, kpa([120.0, 0.0, 0.0]), k * 1000)
            .unwrap();
        assert_eq!(s.box_time_us, k * 1000);
        assert_eq!(s.state, BoxState::Armed);
        measured.push(f64::from(s.measured[0]));
    }
    let reference = in_process_step(&params, 0, 0, 120.0, n);
    for (k, (a, b)) in measured.iter().zip(&reference).enumerate() {
        assert!(
            (a - b).abs() < F32_TOL_KPA,
            "{k} ms: box {a}, in-process {b}"
        );
    }
    // τ63 of the valve-end sensor: 42 ms in docs/simulator.md (37 ms in the chamber; the
    // tube's 4.4 ms transport delay lies between the two)
    let y0 = measured[0];
    let tau = measured
        .iter()
        .position(|&v| (v - y0) / (120.0 - y0) >= 0.632)
        .unwrap();
    eprintln!(
        "box step 0 → 120 kPa: τ63 at the sensor {tau} ms, matches in-process to {F32_TOL_KPA} kPa"
    );
    assert!((39..=45).contains(&tau), "τ63 = {tau} ms");
    assert!(measured[n] > 115.0, "{}", measured[n]);
}

#[test]
fn real_time_box_matches_the_simulator_on_its_own_clock() {
    // with sensor noise: the box draws the same noise stream as the in-process simulator
    let params = SimParams::unit(2);
    let srv = server(params.clone(), 7, Clocking::RealTime, Faults::default());
    let mut link = link(srv.addr(), 2000);
    let mut samples = Vec::new();
    let begin = Instant::now();
    while begin.elapsed() < Duration::from_millis(300) {
        let s = link.set_pressures(kpa([120.0, 0.0, 0.0])).unwrap();
        assert_eq!(s.state, BoxState::Armed);
        samples.push((s.box_time_us, f64::from(s.measured[0])));
        std::thread::sleep(Duration::from_millis(5));
    }
    let (summary, _) = srv.stop().unwrap();
    assert_eq!(summary.watchdog_trips, 0);
    let applied_at = samples[0].0 / 1000;
    let last = samples.last().unwrap().0 / 1000;
    let reference = in_process_step(&params, 7, applied_at, 120.0, (last - applied_at) as usize);
    for &(t, v) in &samples {
        let want = reference[(t / 1000 - applied_at) as usize];
        assert!(
            (v - want).abs() < F32_TOL_KPA,
            "box time {t} µs: box {v}, in-process {want}"
        );
    }
    eprintln!(
        "real time: {} statuses over {} ms of box time match in-process to {F32_TOL_KPA} kPa",
        samples.len(),
        last - applied_at
    );
    assert!(samples.len() > 10, "only {} samples", samples.len());
}

// ---------------------------------------------------------------- watchdog

#[test]
fn watchdog_vents_within_200_ms_and_latches() {
    let srv = server(SimParams::unit(0), 1, Clocking::RealTime, Faults::default());
    let mut link = link(srv.addr(), 1000);
    assert_eq!(link.reset().unwrap().state, BoxState::Idle);
    let p = kpa([100.0, 100.0, 100.0]);
    let mut last_sent = Instant::now();
    let mut last = link.set_pressures(p).unwrap();
    let begin = Instant::now();
    while begin.elapsed() < Duration::from_millis(400) {
        std::thread::sleep(Duration::from_millis(10));
        last_sent = Instant::now();
        last = link.set_pressures(p).unwrap();
        assert_eq!(last.state, BoxState::Armed);
    }
    let armed = last.measured_kpa();
    assert!(armed.iter().all(|&v| v > 80.0), "{armed:?}");
    // stop commanding; queries do not feed the watchdog
    let tripped = loop {
        let q = link.query().unwrap();
        let since_apply = q.box_time_us - last.box_time_us;
        if q.watchdog {
            break q;
        }
        assert_eq!(q.state, BoxState::Armed);
        assert!(since_apply < 200_000, "not tripped {since_apply} µs after");
        assert!(
            last_sent.elapsed() < Duration::from_millis(1000),
            "no trip after 1 s"
        );
        std::thread::sleep(Duration::from_millis(2));
    };
    let waited = last_sent.elapsed();
    eprintln!(
        "watchdog: vented {} ms after the last command was sent ({} ms on the box clock)",
        waited.as_millis(),
        (tripped.box_time_us - last.box_time_us) / 1000
    );
    assert!(
        waited <= Duration::from_millis(300),
        "vented {} ms after the last command (200 ms + 100 ms slack)",
        waited.as_millis()
    );
    assert!(tripped.box_time_us - last.box_time_us >= 200_000);
    assert_eq!(tripped.state, BoxState::Vented);
    assert!(tripped.applied.iter().all(|&v| v == 0.0));
    // pressures fall (exhaust τ63 is 132 ms)
    std::thread::sleep(Duration::from_millis(400));
    let later = link.query().unwrap().measured_kpa();
    for i in 0..3 {
        assert!(
            later[i] < 0.5 * armed[i],
            "chamber {i}: {armed:?} → {later:?}"
        );
    }
    // latched: ARM is refused until RESET
    let s = link.set_pressures(p).unwrap();
    assert_eq!((s.state, s.watchdog), (BoxState::Vented, true));
    assert!(!s.is_applying());
    assert!(s.applied.iter().all(|&v| v == 0.0));
    assert_eq!(link.reset().unwrap().state, BoxState::Idle);
    assert!(link.set_pressures(p).unwrap().is_applying());
    assert_eq!(link.vent().unwrap().state, BoxState::Vented);
    let (summary, vb) = srv.stop().unwrap();
    assert_eq!(summary.watchdog_trips, 1);
    assert_eq!(vb.state(), BoxState::Vented);
}

// ---------------------------------------------------------------- fault injection

#[test]
fn a_box_that_stops_answering_is_a_timeout() {
    let faults = Faults {
        stop_answering_after: Some(3),
        ..Faults::default()
    };
    let srv = server(SimParams::default(), 0, Clocking::Stepped, faults);
    let mut link = link(srv.addr(), 200);
    for k in 0..3 {
        link.exchange_at(CommandMode::Arm, kpa([30.0; 3]), k * 20_000)
            .unwrap();
    }
    for k in 3..5 {
        let t = Instant::now();
        let e = link
            .exchange_at(CommandMode::Arm, kpa([30.0; 3]), k * 20_000)
            .unwrap_err();
        let waited = t.elapsed();
        assert!(
            matches!(e, LinkError::Timeout { seq, .. } if u64::from(seq) == k),
            "{e}"
        );
        assert!(waited >= Duration::from_millis(200), "{waited:?}");
        assert!(waited < Duration::from_millis(1500), "{waited:?}");
        assert!(e.to_string().contains("did not answer"), "{e}");
    }
    let st = link.stats();
    assert_eq!((st.sent, st.answered, st.lost), (5, 3, 2));
    let (summary, _) = srv.stop().unwrap();
    assert_eq!(summary.injected.ignored, 2);
}

#[test]
fn nothing_listening_is_refused_or_a_timeout() {
    let port = UdpSocket::bind(LOOPBACK).unwrap().local_addr().unwrap();
    // the socket is closed now: nothing listens on that port
    let mut link = link(port, 300);
    let t = Instant::now();
    let e = link.query().unwrap_err();
    assert!(
        matches!(e, LinkError::Refused { .. } | LinkError::Timeout { .. }),
        "{e}"
    );
    assert!(t.elapsed() < Duration::from_millis(1500));
    assert_eq!(link.stats().lost, 1);
}

#[test]
fn corrupted_and_dropped_replies_are_counted_and_never_accepted() {
    let faults = Faults {
        corrupt: 0.25,
        drop: 0.15,
        seed: 11,
        ..Faults::default()
    };
    let srv = server(SimParams::default(), 0, Clocking::Stepped, faults);
    let mut link = link(srv.addr(), 250);
    let n = 16u64;
    for k in 0..n {
        match link.exchange_at(CommandMode::Arm, kpa([20.0, 40.0, 60.0]), k * 20_000) {
            Ok(s) => assert_eq!(u64::from(s.echo), k),
            Err(e) => assert!(matches!(e, LinkError::Timeout { .. }), "{e}"),
        }
    }
    let (summary, _) = srv.stop().unwrap();
    let st = link.stats();
    let inj = summary.injected;
    eprintln!("corrupt/drop: link {st:?}, injected {inj:?}");
    assert!(inj.corrupted > 0 && inj.dropped > 0, "{inj:?}");
    assert_eq!(st.corrupt, inj.corrupted, "{st:?} {inj:?}");
    assert_eq!(st.lost, inj.corrupted + inj.dropped, "{st:?} {inj:?}");
    assert_eq!(st.answered + st.lost, n);
    assert!(matches!(
        link.last_wire_error(),
        Some(WireError::Crc { .. } | WireError::Magic { .. } | WireError::Version { .. })
    ));
}

#[test]
fn reordered_replies_are_late_and_never_accepted() {
    let faults = Faults {
        reorder: 0.25,
        seed: 5,
        ..Faults::default()
    };
    let srv = server(SimParams::default(), 0, Clocking::Stepped, faults);
    let mut link = link(srv.addr(), 250);
    let n = 20u64;
    for k in 0..n {
        match link.exchange_at(CommandMode::Arm, kpa([20.0, 40.0, 60.0]), k * 20_000) {
            Ok(s) => assert_eq!(u64::from(s.echo), k, "accepted a reply to another command"),
            Err(e) => assert!(matches!(e, LinkError::Timeout { .. }), "{e}"),
        }
    }
    std::thread::sleep(Duration::from_millis(50));
    link.drain().unwrap();
    let (summary, _) = srv.stop().unwrap();
    let st = link.stats();
    let held = summary.injected.reordered;
    eprintln!("reorder: link {st:?}, held back {held}");
    assert!(held > 0, "{summary:?}");
    // a held reply goes out after the next one, once the link has given up on it
    assert_eq!(st.lost, held, "{st:?}");
    assert!(st.late == held || st.late + 1 == held, "{st:?} held {held}");
    assert_eq!(st.answered + st.lost, n);
}

#[test]
fn duplicated_replies_are_counted_once_each() {
    let faults = Faults {
        duplicate: 1.0,
        ..Faults::default()
    };
    let srv = server(SimParams::default(), 0, Clocking::Stepped, faults);
    let mut link = link(srv.addr(), 1000);
    for k in 0..10u64 {
        let s = link
            .exchange_at(CommandMode::Arm, kpa([20.0, 40.0, 60.0]), k * 20_000)
            .unwrap();
        assert_eq!(u64::from(s.echo), k);
    }
    std::thread::sleep(Duration::from_millis(50));
    link.drain().unwrap();
    let st = link.stats();
    assert_eq!(
        (st.answered, st.duplicate, st.lost, st.late),
        (10, 10, 0, 0)
    );
    let (summary, _) = srv.stop().unwrap();
    assert_eq!(summary.injected.duplicated, 10);
    assert_eq!(summary.sent, 20);
}

// ---------------------------------------------------------------- observer

/// The mode of each datagram (`None`: invalid) and whether it was answered.
type SeenLog = std::sync::Arc<std::sync::Mutex<Vec<(Option<CommandMode>, bool)>>>;

/// Records what an [`Observer`] sees.
#[derive(Debug, Default)]
struct Seen {
    log: SeenLog,
    advances: std::sync::Arc<std::sync::atomic::AtomicU64>,
}

impl softctl_emu::valvebox::Observer for Seen {
    fn received(&mut self, datagram: &[u8], _: &ValveBoxSim, status: Option<&Status>) {
        let mode = Command::decode(datagram).ok().map(|c| c.mode);
        self.log.lock().unwrap().push((mode, status.is_some()));
    }
    fn advanced(&mut self, _: &ValveBoxSim) {
        self.advances
            .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    }
}

#[test]
fn the_observer_sees_every_datagram_and_the_clock() {
    let seen = Seen::default();
    let (log, advances) = (seen.log.clone(), seen.advances.clone());
    let sim = Simulator::new(SimParams::default(), 0).unwrap();
    let vb = ValveBoxSim::new(sim, BoxConfig::default()).unwrap();
    let faults = Faults {
        stop_answering_after: Some(3),
        ..Faults::default()
    };
    let srv = ValveBoxServer::bind(LOOPBACK.parse().unwrap(), vb, faults)
        .unwrap()
        .with_observer(Box::new(seen))
        .spawn()
        .unwrap();
    let mut link = link(srv.addr(), 200);
    link.reset().unwrap();
    link.set_pressures(kpa([40.0; 3])).unwrap();
    // an invalid datagram: answered by nobody, but seen
    let raw = UdpSocket::bind(LOOPBACK).unwrap();
    raw.send_to(b"not a command", srv.addr()).unwrap();
    std::thread::sleep(Duration::from_millis(50));
    link.query().unwrap_err(); // the box went deaf after 3 datagrams
    let _ = srv.stop().unwrap();
    let log = log.lock().unwrap().clone();
    assert_eq!(
        log,
        vec![
            (Some(CommandMode::Reset), true),
            (Some(CommandMode::Arm), true),
            (None, false),
            (Some(CommandMode::Query), false),
        ]
    );
    // real time: the clock advanced every few milliseconds over some 250 ms (socket
    // timeouts are rounded up to the kernel's tick, 1-4 ms)
    let n = advances.load(std::sync::atomic::Ordering::Relaxed);
    assert!(n > 25, "{n} advances");
}
