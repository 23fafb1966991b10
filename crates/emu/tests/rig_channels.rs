//! `RigPlant` with n ≠ 3 chambers against the rig emulator, in real time: the rig file's
//! `channels` must be the valve box's (its hello), a mismatch either way is refused with one
//! line before anything is commanded, the plant reports n channels and steps with n
//! set-points, and a command of another count fails the step and vents.

use std::sync::{Arc, Mutex};

use softctl_core::{Channels, Plant, PlantError, PressureCommand};
use softctl_emu::rig::{Received, RigSim, RigSimConfig};
use softctl_hw::RigError;
use softctl_hw::rig::{RigConfig, RigPlant};
use softctl_hw::valvebox::{Command, CommandMode, Status};
use softctl_sim::{SimParams, Simulator};

fn ch(n: usize) -> Channels {
    Channels::new(n).unwrap()
}

type Log = Arc<Mutex<Vec<Received>>>;

/// A rig emulator of `n` chambers, logging every datagram its box receives.
fn emulator(n: usize) -> (RigSim, Log) {
    let log: Log = Arc::default();
    let sink = Arc::clone(&log);
    let sim = Simulator::new(SimParams::unit_with_channels(0, ch(n)), 7).unwrap();
    let rig = RigSim::start(
        sim,
        RigSimConfig::default(),
        Some(Box::new(move |r: &Received| sink.lock().unwrap().push(*r))),
    )
    .unwrap();
    assert_eq!(rig.channels(), ch(n));
    (rig, log)
}

fn quick(rig: &RigSim) -> RigConfig {
    let mut c = rig.rig_config(200.0);
    c.natnet.calibration_frames = 10;
    c
}

fn serial() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|e| e.into_inner())
}

fn modes(log: &Log) -> Vec<CommandMode> {
    log.lock()
        .unwrap()
        .iter()
        .map(|r| r.command.unwrap().mode)
        .collect()
}

#[test]
fn a_four_chamber_rig_reports_and_steps_four_channels() {
    let _serial = serial();
    let (rig, log) = emulator(4);
    let config = quick(&rig);
    assert_eq!(config.channels, ch(4));
    let mut plant = RigPlant::open(&config, "rig.toml").unwrap();
    let info = plant.info().clone();
    assert_eq!(info.channels(), ch(4));
    assert_eq!(info.initial.pressure.len(), 4);
    let p = [120.0, 0.0, 60.0, 90.0];
    let mut last = None;
    for _ in 0..40 {
        let m = plant
            .step(PressureCommand::saturate(p, 241.0).unwrap())
            .unwrap();
        assert_eq!(m.pressure.len(), 4);
        last = Some(m);
    }
    let last = last.unwrap();
    for (i, want) in p.iter().enumerate() {
        assert!(
            (last.pressure[i] - want).abs() < 0.25 * want.max(20.0),
            "chamber {i}: {:?}",
            last.pressure
        );
    }
    let rest = info.initial.tip.unwrap();
    assert!((last.tip.unwrap() - rest).norm() > 5.0, "the tip moved");
    // a three-channel ARM from another tool while the box is armed: answered (for four
    // channels), not applied, and logged so
    let sock = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.set_read_timeout(Some(std::time::Duration::from_secs(1)))
        .unwrap();
    let stray = Command {
        seq: 0xabcd_0000,
        timestamp_us: 0,
        mode: CommandMode::Arm,
        setpoints: [200.0, 200.0, 200.0].into(),
    };
    sock.send_to(&stray.encode().unwrap(), rig.valvebox_addr())
        .unwrap();
    let mut buf = [0u8; 128];
    let n = sock.recv(&mut buf).unwrap();
    let answer = Status::decode_for(&buf[..n], ch(4)).unwrap();
    assert_eq!(answer.applied.as_slice(), &[120.0, 0.0, 60.0, 90.0]);
    // a command for three chambers: refused, and the box vented
    let e = plant
        .step(PressureCommand::saturate([1.0, 2.0, 3.0], 241.0).unwrap())
        .unwrap_err();
    assert!(
        matches!(
            e,
            PlantError::WrongChannels {
                expected: 4,
                found: 3
            }
        ),
        "{e}"
    );
    drop(plant);
    rig.stop();
    let modes = modes(&log);
    // the hello (a QUERY) comes before the RESET, the first command
    assert_eq!(&modes[..2], &[CommandMode::Query, CommandMode::Reset]);
    assert_eq!(*modes.last().unwrap(), CommandMode::Vent);
    let log = log.lock().unwrap();
    let first = log[0].command.unwrap();
    assert_eq!(
        first.channels(),
        Channels::THREE,
        "the hello is a version-1 QUERY"
    );
    for r in log.iter().skip(1) {
        let c = r.command.unwrap();
        assert!(c.channels() == ch(4) || c.seq == 0xabcd_0000, "{r:?}");
    }
    assert_eq!(log.iter().filter(|r| r.applied).count(), 40);
    let r = log
        .iter()
        .find(|r| r.command.is_ok_and(|c| c.seq == 0xabcd_0000))
        .unwrap();
    assert!(r.answered && !r.applied, "{r:?}");
}

#[test]
fn a_box_of_another_count_is_refused_before_anything_is_commanded() {
    let _serial = serial();
    // a three-channel rig file, a four-channel box: the RESET, the first datagram as
    // always, is answered for four channels and not applied
    let (rig, log) = emulator(4);
    let mut config = quick(&rig);
    config.channels = Channels::THREE;
    let e = RigPlant::open(&config, "rig.toml").unwrap_err();
    assert!(
        matches!(
            e,
            RigError::Channels {
                configured: 3,
                found: 4,
                ..
            }
        ),
        "{e}"
    );
    let msg = e.to_string();
    assert!(
        msg.starts_with("rig.toml: channels: 3, but the valve box ")
            && msg.contains("has 4 pressure channels (nothing was commanded"),
        "{msg}"
    );
    assert!(!msg.contains('\n'));
    rig.stop();
    {
        let log = log.lock().unwrap();
        assert_eq!(log.len(), 1, "{log:?}");
        assert_eq!(log[0].command.unwrap().mode, CommandMode::Reset);
        assert!(log[0].answered && !log[0].applied);
    }

    // a four-channel rig file, a three-channel box (as a version-1-only box would answer):
    // its hello is the only datagram
    let (rig, log) = emulator(3);
    let mut config = quick(&rig);
    config.channels = ch(4);
    let e = RigPlant::open(&config, "rig.toml").unwrap_err();
    assert!(
        matches!(
            e,
            RigError::Channels {
                configured: 4,
                found: 3,
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("set `channels = 3`"), "{e}");
    rig.stop();
    assert_eq!(modes(&log), vec![CommandMode::Query]);
}
