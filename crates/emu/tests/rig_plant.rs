//! `RigPlant` against the rig emulator (`RigSim`) on loopback, in real time: start-up, the
//! step on the mocap clock, and every fault the plant itself must turn into the right
//! outcome (a stale measurement, a timeout, a fault, survival).

use std::net::{Ipv4Addr, UdpSocket};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use nalgebra::Vector3;
use softctl_core::{Plant, PlantError, PressureCommand};
use softctl_emu::natnet_server::MulticastConfig;
use softctl_emu::rig::{Received, RigSim, RigSimConfig};
use softctl_emu::valvebox::{BoxConfig, Faults};
use softctl_hw::RigError;
use softctl_hw::natnet::MarkerId;
use softctl_hw::rig::{RigConfig, RigPlant};
use softctl_hw::valvebox::CommandMode;
use softctl_sim::{SimParams, Simulator};

fn emulator(config: RigSimConfig) -> RigSim {
    let sim = Simulator::new(SimParams::unit(0), 7).unwrap();
    RigSim::start(sim, config, None).unwrap()
}

fn quick(rig: &RigSim) -> RigConfig {
    let mut c = rig.rig_config(200.0);
    c.natnet.calibration_frames = 10;
    c
}

fn kpa(p: [f64; 3]) -> PressureCommand {
    PressureCommand::saturate(p, 241.0).unwrap()
}

/// The rig runs on the wall clock: its tests take turns, so they do not starve each other
/// of the machine's cores (a starved loop trips the box's 200 ms watchdog).
fn serial() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|e| e.into_inner())
}

#[test]
fn the_rig_steps_on_the_mocap_clock_and_moves_like_the_simulator() {
    let _serial = serial();
    let rig = emulator(RigSimConfig::default());
    let mut plant = RigPlant::open(&quick(&rig), "rig.toml").unwrap();
    let info = plant.info().clone();
    assert!((info.dt - 0.02).abs() < 1e-12 && (info.p_max - 200.0).abs() < 1e-12);
    assert!((plant.frame_period() - 0.02).abs() < 1e-6);
    let rest = info.initial.tip.expect("the rest pose is measured");
    // the simulator's own rest pose, through a calibrated base instead of a live one
    let sim = Simulator::new(SimParams::unit(0), 7).unwrap();
    let sim_rest = sim.info().initial.tip.unwrap();
    assert!((rest - sim_rest).norm() < 1.5, "{rest} vs {sim_rest}");

    let cmd = kpa([150.0, 0.0, 60.0]);
    let start = Instant::now();
    let mut last_t = info.initial.t;
    let mut tips = Vec::new();
    for _ in 0..75 {
        let m = plant.step(cmd).unwrap();
        assert!(m.t > last_t, "time advances: {} after {last_t}", m.t);
        last_t = m.t;
        tips.extend(m.tip);
    }
    let wall = start.elapsed().as_secs_f64();
    // 75 periods of 20 ms in real time (the loop is driven by the frames): never faster;
    // on a loaded machine slower, and frames that arrive together skip one (t jumps 40 ms)
    assert!((1.3..10.0).contains(&wall), "{wall} s");
    assert!((1.49..2.5).contains(&last_t), "t = {last_t}");
    let st = plant.stats();
    assert_eq!(st.stale, 0, "{st:?}");
    assert!(tips.len() >= 65, "{} tips in 75 steps", tips.len());

    // the same command on the in-process simulator for the same time
    let mut sim = sim;
    let mut end = Vector3::zeros();
    for _ in 0..75 {
        if let Some(p) = sim.step(cmd).unwrap().tip {
            end = p;
        }
    }
    let got = *tips.last().unwrap();
    assert!(
        (got - rest).norm() > 20.0,
        "the tip moved: {got} from {rest}"
    );
    assert!((got - end).norm() < 3.0, "rig {got} vs in-process {end}");
    let m = plant.step(cmd).unwrap();
    assert!((m.pressure[0] - 150.0).abs() < 10.0, "{:?}", m.pressure);
    plant.stop().unwrap();
    plant.stop().unwrap();
    assert!(plant.step(cmd).is_err(), "a stopped rig takes no steps");
    let s = rig.stop();
    assert!(s.frames > 80 && s.valvebox.watchdog_trips == 0, "{s:?}");
}

#[test]
fn a_120_hz_rig_steps_every_frame_at_its_own_period() {
    let _serial = serial();
    let period = 1.0 / 120.0;
    let sim = Simulator::with_camera_period(SimParams::unit(0), 7, period).unwrap();
    let rig = RigSim::start(sim, RigSimConfig::default(), None).unwrap();
    assert_eq!(rig.frame_period().to_bits(), period.to_bits());
    let c = quick(&rig);
    assert_eq!(
        c.dt.to_bits(),
        period.to_bits(),
        "the rig file's dt is the stream's"
    );
    let mut plant = RigPlant::open(&c, "rig.toml").unwrap();
    assert_eq!(plant.info().dt.to_bits(), period.to_bits());
    assert!((plant.frame_period() - period).abs() < 1e-9);
    let cmd = kpa([150.0, 0.0, 60.0]);
    let start = Instant::now();
    let mut t = vec![plant.info().initial.t];
    let mut tips = 0;
    for _ in 0..240 {
        let m = plant.step(cmd).unwrap();
        t.push(m.t);
        tips += usize::from(m.tip.is_some());
    }
    let wall = start.elapsed().as_secs_f64();
    // 240 periods of 8.3 ms on the mocap clock: 2 s, never faster than real time
    assert!((1.9..10.0).contains(&wall), "{wall} s");
    let gaps: Vec<f64> = t.windows(2).map(|w| (w[1] - w[0]) / period).collect();
    // every step one frame later (Motive's timestamps are exact multiples; measured 240 of
    // 240 on a loaded 2-core machine); under load a frame may be passed over (2 periods),
    // never a fraction of one
    assert!(
        gaps.iter()
            .all(|g| g.round() >= 1.0 && (g - g.round()).abs() < 1e-6),
        "{gaps:?}"
    );
    let single = gaps.iter().filter(|g| (*g - 1.0).abs() < 0.5).count();
    eprintln!("120 Hz: {single} of 240 steps one period apart, {wall:.2} s");
    assert!(single >= 200, "{single} of 240 steps one period apart");
    assert!(tips >= 220, "{tips} tips in 240 steps");
    let st = plant.stats();
    assert_eq!(st.stale, 0, "{st:?}");
    plant.stop().unwrap();
    // a 120 Hz stream under a 50 Hz rig file is refused at start, naming the fix
    let mut c = quick(&rig);
    c.dt = 0.02;
    let e = RigPlant::open(&c, "rig.toml").unwrap_err().to_string();
    assert!(e.contains("(120.0 Hz); dt = 0.02 s needs 50.0 Hz"), "{e}");
    let s = rig.stop();
    assert_eq!(s.valvebox.watchdog_trips, 0, "{s:?}");
}

#[test]
fn a_frozen_stream_is_stale_then_a_timeout() {
    let _serial = serial();
    let rig = emulator(RigSimConfig {
        freeze_after: Some(0.8),
        ..RigSimConfig::default()
    });
    let mut c = quick(&rig);
    c.natnet.lost_after = 0.5;
    let mut plant = RigPlant::open(&c, "rig.toml").unwrap();
    let cmd = kpa([30.0; 3]);
    let mut last = None;
    let mut stale = 0;
    let err = loop {
        match plant.step(cmd) {
            Ok(m) => {
                if let Some((t, _)) = last
                    && m.t <= t
                {
                    // a stale measurement: the last frame's time and no tip
                    assert!(m.tip.is_none());
                    assert!((m.t - t).abs() < 1e-12);
                    stale += 1;
                }
                last = Some((m.t, m.tip));
            }
            Err(e) => break e,
        }
        assert!(stale < 20, "never timed out");
    };
    assert!(stale >= 3, "{stale} stale steps before the timeout");
    assert!(matches!(err, PlantError::Timeout { .. }), "{err}");
    let text = err.to_string();
    assert!(text.contains("mocap stream frozen"), "{text}");
    assert!(!text.contains('\n'));
    // the plant vented the box on the way out
    std::thread::sleep(Duration::from_millis(50));
    let s = rig.stop();
    assert_eq!(
        s.valvebox.watchdog_trips, 0,
        "vented, not left to the watchdog"
    );
}

#[test]
fn a_box_that_stops_answering_is_a_timeout_and_the_watchdog_vents() {
    let _serial = serial();
    let rig = emulator(RigSimConfig {
        box_faults: Faults {
            stop_answering_after: Some(41),
            ..Faults::default()
        },
        ..RigSimConfig::default()
    });
    let mut plant = RigPlant::open(&quick(&rig), "rig.toml").unwrap();
    let mut steps = 0;
    let t = Instant::now();
    let err = loop {
        match plant.step(kpa([80.0, 20.0, 20.0])) {
            Ok(_) => steps += 1,
            Err(e) => break e,
        }
        assert!(steps < 100);
    };
    // RESET and QUERY at start, then ARM + QUERY per step: the 41st datagram is step 20's
    // ARM; its QUERY goes unanswered (the step still returns, with the ARM answer's
    // pressures), and so do all of step 21's ARMs
    assert_eq!(steps, 20);
    assert_eq!(plant.stats().query_lost, 1);
    assert!(matches!(err, PlantError::Timeout { .. }), "{err}");
    let text = err.to_string();
    assert!(text.contains("stopped answering"), "{text}");
    assert!(t.elapsed() < Duration::from_secs(2));
    std::thread::sleep(Duration::from_millis(300));
    let s = rig.stop();
    assert_eq!(s.valvebox.watchdog_trips, 1, "the box vented itself");
}

#[test]
fn corrupted_duplicated_reordered_datagrams_are_survived() {
    let _serial = serial();
    let faults = |seed| Faults {
        drop: 0.03,
        duplicate: 0.05,
        reorder: 0.05,
        seed,
        ..Faults::default()
    };
    let rig = emulator(RigSimConfig {
        box_faults: Faults {
            corrupt: 0.05,
            ..faults(1)
        },
        mocap_faults: faults(2),
        ..RigSimConfig::default()
    });
    let mut plant = RigPlant::open(&quick(&rig), "rig.toml").unwrap();
    let mut last_t = 0.0;
    for k in 0..150 {
        let p = 60.0 + 40.0 * (k as f64 * 0.1).sin();
        let m = plant
            .step(kpa([p, 100.0 - p, 30.0]))
            .unwrap_or_else(|e| panic!("step {k}: {e}"));
        assert!(m.t >= last_t);
        last_t = m.t;
    }
    let (st, link) = (plant.stats(), plant.link_stats());
    eprintln!("rig {st:?}\nlink {link:?}");
    assert!(link.corrupt > 0 && link.lost > 0, "{link:?}");
    assert!(st.resent > 0, "lost ARM answers were sent again: {st:?}");
    assert!(
        st.old > 0,
        "duplicated or reordered frames were ignored: {st:?}"
    );
    assert!(st.frames > 130, "{st:?}");
    plant.stop().unwrap();
    let s = rig.stop();
    assert_eq!(s.valvebox.watchdog_trips, 0);
    assert!(s.mocap_injected.reordered > 0 && s.mocap_injected.duplicated > 0);
}

#[test]
fn a_late_step_finds_a_tripped_watchdog() {
    let _serial = serial();
    let rig = emulator(RigSimConfig::default());
    let mut plant = RigPlant::open(&quick(&rig), "rig.toml").unwrap();
    // an idle box has no watchdog: the first step may come late
    std::thread::sleep(Duration::from_millis(400));
    plant.step(kpa([50.0; 3])).unwrap();
    // an armed one has
    std::thread::sleep(Duration::from_millis(400));
    let e = plant.step(kpa([50.0; 3])).unwrap_err();
    assert!(matches!(e, PlantError::Fault(_)), "{e}");
    assert!(e.to_string().contains("watchdog tripped"), "{e}");
    let e = plant.step(kpa([50.0; 3])).unwrap_err();
    assert!(e.to_string().contains("failed earlier"), "{e}");
}

#[test]
fn a_box_in_fault_is_a_fault_naming_it() {
    let _serial = serial();
    // a box limited to 20 kPa with no overpressure margin: at the set-point its sensor
    // noise reads above the limit within milliseconds, an overpressure FAULT
    let rig = emulator(RigSimConfig {
        valvebox: BoxConfig {
            p_max: 20.0,
            overpressure_margin: 0.0,
            ..BoxConfig::default()
        },
        ..RigSimConfig::default()
    });
    let mut plant = RigPlant::open(&quick(&rig), "rig.toml").unwrap();
    let mut steps = 0;
    let e = loop {
        match plant.step(kpa([100.0, 0.0, 0.0])) {
            Ok(_) => steps += 1,
            Err(e) => break e,
        }
        assert!(steps < 200, "no fault");
    };
    assert!(matches!(e, PlantError::Fault(_)), "{e}");
    let text = e.to_string();
    assert!(text.contains("reports FAULT (overpressure)"), "{text}");
    drop(plant);
    // once the box has vented, a new session's RESET clears the latch (at once, a chamber
    // still near the limit may latch it again: the start then fails, naming the fault)
    std::thread::sleep(Duration::from_millis(500));
    let mut plant = RigPlant::open(&quick(&rig), "rig.toml").unwrap();
    plant.step(kpa([5.0; 3])).unwrap();
}

#[test]
fn missing_markers_and_dead_ends_are_one_line_errors() {
    let _serial = serial();
    let rig = emulator(RigSimConfig::default());
    let mut c = quick(&rig);
    c.natnet.tip_markers = Some(vec![
        MarkerId::new(2, 1),
        MarkerId::new(2, 4),
        MarkerId::new(2, 3),
    ]);
    let e = RigPlant::open(&c, "rig.toml").unwrap_err();
    assert!(matches!(e, RigError::Missing { .. }), "{e}");
    let text = e.to_string();
    assert!(
        text.starts_with("rig.toml: natnet.tip_markers: marker \"2:4\" is not in Motive's model definitions (rigid bodies 1 `base` (3 markers), 2 `tip` (3 markers))"),
        "{text}"
    );
    let mut c = quick(&rig);
    c.natnet.tip_markers = None;
    c.natnet.tip_rigid_body = Some(9);
    let e = RigPlant::open(&c, "rig.toml").unwrap_err().to_string();
    assert!(
        e.contains("natnet.tip_rigid_body: rigid body 9 is not"),
        "{e}"
    );
    // nothing listens where the box should be
    let mut c = quick(&rig);
    c.valvebox.address = UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap();
    let e = RigPlant::open(&c, "rig.toml").unwrap_err().to_string();
    assert!(
        e.starts_with(&format!("valve box {}", c.valvebox.address)),
        "{e}"
    );
    // no Motive
    let mut c = quick(&rig);
    c.natnet.command_port = UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let e = RigPlant::open(&c, "rig.toml").unwrap_err().to_string();
    assert!(e.contains("NatNet server") && e.contains("connect"), "{e}");
    assert!(!e.contains('\n'));
}

#[test]
fn the_rig_runs_over_multicast_and_with_rigid_bodies() {
    let _serial = serial();
    let port = UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let rig = emulator(RigSimConfig {
        multicast: Some(MulticastConfig {
            port,
            ..MulticastConfig::default()
        }),
        ..RigSimConfig::default()
    });
    let mut c = quick(&rig);
    assert_eq!(c.natnet.multicast_interface, Ipv4Addr::LOCALHOST);
    c.natnet.base_markers = None;
    c.natnet.base_rigid_body = Some(1);
    c.natnet.tip_markers = None;
    c.natnet.tip_rigid_body = Some(2);
    let mut plant = RigPlant::open(&c, "rig.toml").unwrap();
    for _ in 0..20 {
        plant.step(kpa([0.0; 3])).unwrap();
    }
    assert_eq!(plant.natnet_stats().keep_alives, 0, "multicast needs none");
    assert!(plant.stats().frames >= 19);
    let rest = plant.info().initial.tip.unwrap();
    assert!((rest.z - 202.0).abs() < 3.0, "{rest}");
}

#[test]
fn the_emulator_logs_every_set_point_it_received() {
    let _serial = serial();
    let log: Arc<Mutex<Vec<Received>>> = Arc::default();
    let sink = Arc::clone(&log);
    let sim = Simulator::new(SimParams::unit(0), 7).unwrap();
    let rig = RigSim::start(
        sim,
        RigSimConfig::default(),
        Some(Box::new(move |r: &Received| sink.lock().unwrap().push(*r))),
    )
    .unwrap();
    let mut plant = RigPlant::open(&quick(&rig), "rig.toml").unwrap();
    for k in 0..10 {
        plant.step(kpa([10.0 * f64::from(k), 250.0, 0.0])).unwrap();
    }
    plant.stop().unwrap();
    drop(plant);
    rig.stop();
    let log = log.lock().unwrap();
    let modes: Vec<CommandMode> = log.iter().map(|r| r.command.unwrap().mode).collect();
    assert_eq!(modes[0], CommandMode::Reset);
    assert_eq!(modes.iter().filter(|&&m| m == CommandMode::Arm).count(), 10);
    assert_eq!(*modes.last().unwrap(), CommandMode::Vent);
    for r in log.iter().filter(|r| r.applied) {
        let p = r.command.unwrap().setpoints;
        // saturated to the rig's 200 kPa limit before it left the plant
        assert!(p.iter().all(|v| (0.0..=200.0).contains(v)), "{p:?}");
    }
}
