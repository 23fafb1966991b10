//! The divergence guard stops a run, vents the plant and keeps the log.
#![allow(clippy::float_cmp)] // the vent is exactly 0 kPa

use nalgebra::{DMatrix, Matrix3, Vector3};
use softctl_core::control::controller::{Controller, ControllerConfig};
use softctl_core::control::feedback::Gains;
use softctl_core::control::inversion::RealTimeInverter;
use softctl_core::identify::static_map::{Basis, StaticMap};
use softctl_core::runtime::closed_loop::{
    DivergenceGuard, GuardSettings, LogRow, TripReason, run_guarded,
};
use softctl_core::runtime::plant::{Measurement, Plant, PlantError, PlantInfo, PressureCommand};

/// A plant whose tip follows a scripted path whatever it is told, recording the commands.
struct Scripted {
    info: PlantInfo,
    k: usize,
    path: fn(usize) -> Vector3<f64>,
    commands: Vec<[f64; 3]>,
}

impl Scripted {
    fn new(path: fn(usize) -> Vector3<f64>) -> Self {
        Self {
            info: PlantInfo {
                dt: 0.02,
                p_max: 241.0,
                initial: Measurement {
                    t: 0.0,
                    tip: Some(path(0)),
                    pressure: softctl_core::Pressures::zeros(softctl_core::Channels::THREE),
                },
                description: "scripted".into(),
            },
            k: 0,
            path,
            commands: Vec::new(),
        }
    }
}

impl Plant for Scripted {
    fn info(&self) -> &PlantInfo {
        &self.info
    }
    fn step(&mut self, c: PressureCommand) -> Result<Measurement, PlantError> {
        self.commands.push(c.kpa_array::<3>().unwrap());
        self.k += 1;
        Ok(Measurement {
            t: self.k as f64 * 0.02,
            tip: Some((self.path)(self.k)),
            pressure: c.pressures(),
        })
    }
}

fn controller() -> Controller<RealTimeInverter> {
    let g = Matrix3::new(0.5, -0.2, 0.1, 0.1, 0.4, -0.3, 0.05, 0.06, 0.07);
    let p0 = Vector3::new(0.0, 0.0, 200.0);
    let w = DMatrix::from_fn(
        4,
        3,
        |r, c| if r == 0 { p0[c] } else { 241.0 * g[(c, r - 1)] },
    );
    let map = StaticMap {
        basis: Basis::new(softctl_core::chambers::Channels::THREE, 1),
        w,
        p_max: 241.0,
    };
    Controller::new(
        ControllerConfig::default().with_gains(Gains::default_jacobian()),
        map,
        nalgebra::DMatrix::zeros(3, 3),
        RealTimeInverter::default(),
    )
    .unwrap()
}

const REF: Vector3<f64> = Vector3::new(10.0, 5.0, 220.0);

fn go(
    plant: &mut Scripted,
    steps: usize,
) -> (softctl_core::runtime::closed_loop::RunSummary, Vec<LogRow>) {
    let mut c = controller();
    let mut guard = DivergenceGuard::new(GuardSettings::for_scale(100.0), 0.02);
    let mut rows = Vec::new();
    let s = run_guarded(
        plant,
        &mut c,
        &|_| REF,
        steps,
        0.0,
        None,
        &mut |r: &LogRow| -> Result<(), std::convert::Infallible> {
            rows.push(*r);
            Ok(())
        },
        Some(&mut guard),
    )
    .unwrap();
    (s, rows)
}

#[test]
fn a_growing_error_trips_vents_and_keeps_the_log() {
    // the error grows by 5 % per sample from 1 mm: above 60 mm from sample 85 on
    let mut plant = Scripted::new(|k| REF + Vector3::new(1.05f64.powi(k as i32), 0.0, 0.0));
    let (s, rows) = go(&mut plant, 1000);
    let trip = s.trip.expect("tripped");
    assert!(
        matches!(trip.reason, TripReason::Divergence { .. }),
        "{trip:?}"
    );
    // 60 mm is first exceeded at k = 84 (1.05^84 = 60.2); 10 samples in a row trip at 93
    assert_eq!(rows.len(), 94, "{trip:?}");
    assert_eq!(s.steps, 94);
    // the last command sent was the vent, in place of row 93's: 93 control commands before
    assert_eq!(plant.commands.len(), 94);
    assert_eq!(*plant.commands.last().unwrap(), [0.0; 3]);
    assert!(
        plant
            .commands
            .iter()
            .all(|c| c.iter().all(|p| (0.0..=241.0).contains(p)))
    );
    assert!((trip.t - rows.last().unwrap().t).abs() < 1e-12);
}

#[test]
fn a_sustained_oscillation_trips() {
    // 15 mm at 3 Hz: a high-passed RMS of about 10 mm, above the 5 mm floor of a 100 mm
    // workspace (the reference is constant: nothing of it explains the error)
    let mut plant = Scripted::new(|k| {
        REF + Vector3::new(
            15.0 * (std::f64::consts::TAU * 3.0 * k as f64 * 0.02).sin(),
            0.0,
            0.0,
        )
    });
    let (s, rows) = go(&mut plant, 1000);
    let trip = s.trip.expect("tripped");
    assert!(
        matches!(trip.reason, TripReason::Oscillation { .. }),
        "{trip:?}"
    );
    // the 1 s window is full at the 50th row, then 50 more rows above the limit: row 99
    assert_eq!(rows.len(), 99);
    assert_eq!(*plant.commands.last().unwrap(), [0.0; 3]);
}

#[test]
fn a_converging_run_is_not_stopped() {
    // a 1 mm error with 0.8 mm noise-like jitter: nothing trips
    let mut plant = Scripted::new(|k| {
        REF + Vector3::new(1.0 + 0.8 * ((k * 7919 % 13) as f64 / 6.0 - 1.0), 0.0, 0.0)
    });
    let (s, rows) = go(&mut plant, 600);
    assert!(s.trip.is_none());
    assert_eq!(rows.len(), 600);
}
