//! `softctl valvebox-sim` is the reference valve box on UDP: it prints its address first,
//! answers a `ValveLink` with rising pressures, honours its fault flags, ends by itself
//! after `--duration` with a summary, and refuses bad flags with one line.

mod common;

use std::io::{BufRead, BufReader, Read};
use std::net::SocketAddr;
use std::process::{Child, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use common::{assert_no_panic, assert_one_error_line, output_bounded, run, show, softctl};
use softctl_core::PressureCommand;
use softctl_hw::valvebox::{BoxState, CommandMode, LinkConfig, LinkError, ValveLink};

/// Starts `softctl valvebox-sim ARGS` and reads the address from its first stdout line.
fn spawn_box(args: &[&str]) -> (Child, SocketAddr) {
    let mut child = softctl(["valvebox-sim", "--bind", "127.0.0.1:0"].iter().chain(args))
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("cannot start softctl valvebox-sim");
    let stdout = child.stdout.take().unwrap();
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let mut r = BufReader::new(stdout);
        let mut line = String::new();
        let _ = r.read_line(&mut line);
        let _ = tx.send(line);
        // keep draining so the child never blocks on stdout
        let _ = r.read_to_end(&mut Vec::new());
    });
    let line = rx
        .recv_timeout(Duration::from_secs(10))
        .expect("valvebox-sim printed no address within 10 s");
    let addr = line
        .trim()
        .parse()
        .unwrap_or_else(|e| panic!("first line {line:?} is not an address: {e}"));
    (child, addr)
}

fn link(addr: SocketAddr) -> ValveLink {
    ValveLink::connect(
        addr,
        LinkConfig {
            reply_timeout: Duration::from_millis(1000),
            ..LinkConfig::default()
        },
    )
    .unwrap()
}

fn kpa(p: [f64; 3]) -> PressureCommand {
    PressureCommand::saturate(p, 241.0).unwrap()
}

#[test]
fn serves_a_pressure_step_in_real_time_and_stops_by_itself() {
    let (child, addr) = spawn_box(&["--unit", "1", "--seed", "3", "--duration", "3"]);
    assert!(addr.ip().is_loopback() && addr.port() != 0, "{addr}");
    let mut link = link(addr);
    assert_eq!(link.reset().unwrap().state, BoxState::Idle);
    let begin = Instant::now();
    let mut last = None;
    while begin.elapsed() < Duration::from_millis(400) {
        let s = link.set_pressures(kpa([120.0, 0.0, 0.0])).unwrap();
        assert_eq!(s.state, BoxState::Armed);
        last = Some(s);
        std::thread::sleep(Duration::from_millis(10));
    }
    let s = last.unwrap();
    assert!(s.measured[0] > 90.0, "{s:?}");
    assert!(s.measured[1].abs() < 10.0, "{s:?}");
    assert_eq!(link.vent().unwrap().state, BoxState::Vented);
    let out = output_bounded(child, Duration::from_secs(10));
    assert!(out.status.success(), "{}", show(&out));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_no_panic("", &stderr);
    assert!(
        stderr.starts_with("valvebox-sim: ") && stderr.contains("0 watchdog trips"),
        "{stderr}"
    );
    assert_eq!(link.stats().lost, 0);
}

#[test]
fn a_deaf_box_is_a_timeout() {
    // deaf after two datagrams: the third exchange is a Timeout
    let (child, addr) = spawn_box(&[
        "--stepped",
        "--stop-answering-after",
        "2",
        "--duration",
        "2",
    ]);
    let mut link = ValveLink::connect(
        addr,
        LinkConfig {
            reply_timeout: Duration::from_millis(300),
            ..LinkConfig::default()
        },
    )
    .unwrap();
    link.exchange_at(CommandMode::Arm, kpa([10.0; 3]), 0)
        .unwrap();
    link.exchange_at(CommandMode::Arm, kpa([10.0; 3]), 20_000)
        .unwrap();
    let e = link
        .exchange_at(CommandMode::Arm, kpa([10.0; 3]), 40_000)
        .unwrap_err();
    assert!(matches!(e, LinkError::Timeout { seq: 2, .. }), "{e}");
    let out = output_bounded(child, Duration::from_secs(10));
    assert!(out.status.success(), "{}", show(&out));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("1 ignored"),
        "{}",
        show(&out)
    );
}

#[test]
fn corrupted_replies_are_refused_and_counted() {
    let (child, addr) = spawn_box(&["--stepped", "--corrupt", "1", "--duration", "2"]);
    let mut link = ValveLink::connect(
        addr,
        LinkConfig {
            reply_timeout: Duration::from_millis(300),
            ..LinkConfig::default()
        },
    )
    .unwrap();
    for k in 0..3 {
        let e = link
            .exchange_at(
                CommandMode::Query,
                PressureCommand::zero(softctl_core::chambers::Channels::THREE),
                k * 20_000,
            )
            .unwrap_err();
        assert!(matches!(e, LinkError::Timeout { .. }), "{e}");
    }
    assert_eq!(link.stats().corrupt, 3, "{:?}", link.stats());
    let out = output_bounded(child, Duration::from_secs(10));
    assert!(out.status.success(), "{}", show(&out));
}

#[test]
fn refuses_bad_flags_with_one_line() {
    for (args, needle) in [
        (vec!["--corrupt", "1.5"], "--corrupt"),
        (vec!["--drop=-0.1"], "--drop"),
        (vec!["--p-max", "300"], "--p-max"),
        (vec!["--duration", "0"], "--duration"),
    ] {
        let mut all = vec!["valvebox-sim"];
        all.extend(&args);
        let out = run(&all);
        assert_eq!(out.status.code(), Some(1), "{args:?}: {}", show(&out));
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_one_error_line(&stderr, &[needle]);
        assert!(out.stdout.is_empty(), "{args:?}: {}", show(&out));
    }
}

#[test]
fn serves_four_channels_with_chambers_4() {
    let (child, addr) = spawn_box(&["--chambers", "4", "--stepped", "--duration", "3"]);
    let four = softctl_core::Channels::new(4).unwrap();
    let mut link = ValveLink::connect(
        addr,
        LinkConfig {
            reply_timeout: Duration::from_millis(1000),
            channels: four,
            ..LinkConfig::default()
        },
    )
    .unwrap();
    assert_eq!(link.hello().unwrap().channels(), four);
    assert_eq!(link.reset().unwrap().state, BoxState::Idle);
    let p = PressureCommand::saturate([0.0, 0.0, 0.0, 120.0], 241.0).unwrap();
    let mut last = None;
    for k in 0..=300u64 {
        last = Some(link.exchange_at(CommandMode::Arm, p, k * 1000).unwrap());
    }
    let s = last.unwrap();
    assert_eq!((s.state, s.channels()), (BoxState::Armed, four));
    assert!(s.measured[3] > 90.0 && s.measured[0].abs() < 10.0, "{s:?}");
    assert_eq!(link.vent().unwrap().state, BoxState::Vented);
    let out = output_bounded(child, Duration::from_secs(10));
    assert!(out.status.success(), "{}", show(&out));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("; 4 channels; vented"), "{stderr}");
    // and a count softctl does not handle is refused with one line
    let out = run(["valvebox-sim", "--chambers", "9", "--duration", "1"]);
    assert!(!out.status.success());
    assert_one_error_line(&String::from_utf8_lossy(&out.stderr), &["chambers", "9"]);
}
