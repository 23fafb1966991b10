//! The fault catalogue (docs/supervisor.md) on the simulated actuator, through the same supervisor
//! (`Supervised`) and guards (`DivergenceGuard`, `StopFlag`) `softctl track` uses. Each
//! case checks: no NaN or out-of-range command ever reached the plant, the right trip (or
//! none), and a log that is intact (every line complete) up to the fault.
//!
//! Rig-level faults (corrupted, reordered and duplicated datagrams, a valve box that stops
//! answering over UDP, a frozen NatNet stream from a real server) are exercised end to end
//! in `rig_end_to_end.rs`; here the same faults are injected at the plant interface.
#![allow(clippy::float_cmp)] // the vent is exactly 0 kPa

use std::sync::atomic::AtomicBool;

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use softctl_core::control::controller::{Controller, ControllerConfig};
use softctl_core::control::feedback::Gains;
use softctl_core::control::inversion::RealTimeInverter;
use softctl_core::identify::dataset::{Dataset, Sample};
use softctl_core::identify::excitation::{Staircase, StaircaseConfig};
use softctl_core::identify::{Identification, IdentifySettings, identify};
use softctl_core::runtime::closed_loop::{
    DivergenceGuard, Guard, GuardSettings, Guards, LOG_HEADER, LogRow, RunSummary, StopFlag,
    TripReason, run_guarded,
};
use softctl_core::runtime::plant::{Measurement, Plant, PlantError, PlantInfo, PressureCommand};
use softctl_core::runtime::supervisor::{Supervised, SupervisorConfig};
use softctl_sim::{SimParams, Simulator};

/// A model identified from a 300 s staircase of the default unit.
fn model() -> Identification {
    let stairs = Staircase::new(
        &StaircaseConfig {
            seconds: 300.0,
            ..StaircaseConfig::default()
        },
        0.02,
    )
    .unwrap();
    let mut sim = Simulator::new(SimParams::default(), 7).unwrap();
    let mut m = sim.info().initial;
    let mut samples = Vec::with_capacity(stairs.len());
    for k in 0..stairs.len() {
        let c = PressureCommand::saturate(stairs.command(k), 241.0).unwrap();
        samples.push(Sample::new(&m, c));
        m = sim.step(c).unwrap();
    }
    let data = Dataset::from_samples(
        "fault catalogue",
        samples,
        0.02,
        softctl_core::identify::dataset::Layout::PAPER,
    );
    identify(
        &data,
        &IdentifySettings {
            holdout: 0.0,
            ..IdentifySettings::default()
        },
    )
    .unwrap()
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Fault {
    None,
    /// 5 % of the measurements lose the tip, at random.
    RandomDropouts,
    /// 0.5 s without a tip every 3 s.
    DropoutBursts,
    /// From 4 s on the motion capture repeats its last frame.
    Frozen,
    /// From 4 s on the plant stops answering (a valve box gone silent).
    Silent,
    /// At 4 s the plant process dies.
    Dies,
}

/// The simulator with a fault injected between it and the supervisor; records every
/// command it is sent.
struct Faulty {
    sim: Simulator,
    fault: Fault,
    rng: ChaCha8Rng,
    frozen: Option<Measurement>,
    commands: Vec<[f64; 3]>,
}

impl Plant for Faulty {
    fn info(&self) -> &PlantInfo {
        self.sim.info()
    }
    fn step(&mut self, c: PressureCommand) -> Result<Measurement, PlantError> {
        self.commands.push(c.kpa_array::<3>().unwrap());
        let mut m = self.sim.step(c)?;
        let t = m.t - self.sim.info().initial.t;
        match self.fault {
            Fault::RandomDropouts if self.rng.random::<f64>() < 0.05 => m.tip = None,
            Fault::DropoutBursts if (t % 3.0) > 2.5 => m.tip = None,
            Fault::Frozen if t > 4.0 => m = *self.frozen.get_or_insert(m),
            Fault::Silent if t > 4.0 => {
                return Err(PlantError::Timeout {
                    seconds: 0.2,
                    context: "the valve box's answer".into(),
                });
            }
            Fault::Dies if t > 4.0 => {
                return Err(PlantError::disconnected("plant process exited"));
            }
            _ => {}
        }
        Ok(m)
    }
    fn ground_truth(&self) -> Option<Vector3<f64>> {
        self.sim.ground_truth()
    }
}

struct Outcome {
    result: Result<RunSummary, String>,
    log: String,
    commands: Vec<[f64; 3]>,
}

fn run_case(id: &Identification, fault: Fault, gains: Gains, seconds: f64) -> Outcome {
    let sim = Simulator::new(SimParams::default(), 11).unwrap();
    let faulty = Faulty {
        sim,
        fault,
        rng: ChaCha8Rng::seed_from_u64(3),
        frozen: None,
        commands: Vec::new(),
    };
    let mut plant = Supervised::new(faulty, SupervisorConfig::default()).unwrap();
    let mut c = Controller::new(
        ControllerConfig {
            gains: Some(gains),
            ..ControllerConfig::default()
        },
        id.map.clone(),
        id.residual.feedback_map_paper(),
        RealTimeInverter::default(),
    )
    .unwrap();
    // a slow circle about the workspace axis at mid height
    let (c0, sa) = (id.workspace.center, id.workspace.semi_axes);
    let centre = Vector3::new(c0[0], c0[1], c0[2] + 0.6 * sa[2]);
    let reference = move |t: f64| {
        let w = std::f64::consts::TAU * 0.1 * t;
        centre + Vector3::new(30.0 * w.cos(), 30.0 * w.sin(), 0.0)
    };
    let mut log = format!("{LOG_HEADER}\n");
    let flag = AtomicBool::new(false);
    let mut stop = StopFlag(&flag);
    let mut divergence = DivergenceGuard::new(GuardSettings::for_scale(100.0), 0.02);
    let mut guards = Guards(vec![&mut stop as &mut dyn Guard, &mut divergence]);
    let result = run_guarded(
        &mut plant,
        &mut c,
        &reference,
        (seconds / 0.02) as usize,
        2.0,
        Some(&id.workspace),
        &mut |row: &LogRow| -> Result<(), std::convert::Infallible> {
            log.push_str(&row.to_csv_line());
            Ok(())
        },
        Some(&mut guards),
    )
    .map_err(|e| e.to_string());
    Outcome {
        result,
        log,
        commands: plant.inner().commands.clone(),
    }
}

/// Every command finite and within [0, 241] kPa; every log line complete; returns the rows.
fn check_common(o: &Outcome) -> Vec<Vec<String>> {
    for c in &o.commands {
        assert!(
            c.iter().all(|p| p.is_finite() && (0.0..=241.0).contains(p)),
            "{c:?}"
        );
    }
    let mut lines = o.log.lines();
    assert_eq!(lines.next(), Some(LOG_HEADER));
    let n = LOG_HEADER.split(',').count();
    lines
        .map(|l| {
            let f: Vec<String> = l.split(',').map(str::to_string).collect();
            assert_eq!(f.len(), n, "{l}");
            for v in &f[..4] {
                assert!(v.parse::<f64>().is_ok_and(f64::is_finite), "{l}");
            }
            f
        })
        .collect()
}

#[test]
fn the_fault_catalogue() {
    let id = model();
    let gains = softctl_core::control::feedback::Gains::default_jacobian();

    // baseline: no fault, no trip
    let o = run_case(&id, Fault::None, gains, 12.0);
    let s = o.result.as_ref().unwrap();
    let rows = check_common(&o);
    assert!(s.trip.is_none());
    assert_eq!(rows.len(), 600);
    let baseline = s.rmse;
    eprintln!("baseline: RMSE {baseline:.2} mm");

    // 5 % random dropouts: the controller holds through each, no trip, the same tracking
    let o = run_case(&id, Fault::RandomDropouts, gains, 12.0);
    let s = o.result.as_ref().unwrap();
    let rows = check_common(&o);
    assert!(s.trip.is_none(), "{:?}", s.trip);
    let missing = rows.iter().filter(|r| r[4].is_empty()).count();
    assert!((15..=50).contains(&missing), "{missing} dropouts");
    assert!(s.rmse < baseline + 0.5, "{} vs {baseline}", s.rmse);
    eprintln!("5 % dropouts: {missing} missing, RMSE {:.2} mm", s.rmse);

    // 0.5 s bursts every 3 s: held, not vented (the vent is for 1 s)
    let o = run_case(&id, Fault::DropoutBursts, gains, 12.0);
    let s = o.result.as_ref().unwrap();
    check_common(&o);
    assert!(s.trip.is_none(), "{:?}", s.trip);
    assert!(s.rmse < baseline + 2.0, "{} vs {baseline}", s.rmse);
    eprintln!("0.5 s bursts: RMSE {:.2} mm", s.rmse);

    // a frozen stream: hold after 0.1 s, vent at 0.5 s, `trip:stale` in the log
    let o = run_case(&id, Fault::Frozen, gains, 12.0);
    let s = o.result.as_ref().unwrap();
    let rows = check_common(&o);
    let trip = s.trip.expect("tripped");
    assert!(matches!(trip.reason, TripReason::Stale { .. }), "{trip:?}");
    assert!((4.4..=4.7).contains(&trip.t), "{trip:?}");
    assert_eq!(rows.last().unwrap()[19], "trip:stale");
    assert_eq!(*o.commands.last().unwrap(), [0.0; 3], "vented");
    eprintln!("frozen stream: tripped at {:.2} s", trip.t);

    // a plant that stops answering, or dies: the error is passed on, a vent was tried,
    // the log holds every row before it and ends with the row of the failure
    for fault in [Fault::Silent, Fault::Dies] {
        let o = run_case(&id, fault, gains, 12.0);
        let err = o.result.as_ref().unwrap_err();
        let rows = check_common(&o);
        assert!(err.contains("plant failed at t = 4.0"), "{err}");
        assert!((200..=203).contains(&rows.len()), "{}", rows.len());
        assert_eq!(rows.last().unwrap()[19], "trip:plant_failure", "{fault:?}");
        assert_eq!(&rows.last().unwrap()[13..16], &["0.000", "0.000", "0.000"]);
        assert_eq!(*o.commands.last().unwrap(), [0.0; 3], "vent attempted");
        eprintln!("{fault:?}: {err}; {} rows kept", rows.len());
    }

    // gains that diverge: the guard vents within seconds
    let o = run_case(&id, Fault::None, Gains::diagonal(10.0, 1.0), 12.0);
    let s = o.result.as_ref().unwrap();
    let rows = check_common(&o);
    let trip = s.trip.expect("tripped");
    assert!(
        matches!(
            trip.reason,
            TripReason::Oscillation { .. } | TripReason::Divergence { .. }
        ),
        "{trip:?}"
    );
    assert!(trip.t < 6.0, "{trip:?}");
    assert!(rows.last().unwrap()[19].starts_with("trip:"));
    assert_eq!(*o.commands.last().unwrap(), [0.0; 3], "vented");
    eprintln!("diverging gains: {} at {:.2} s", trip.reason, trip.t);
}
