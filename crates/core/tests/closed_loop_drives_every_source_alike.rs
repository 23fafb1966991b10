//! The one closed loop driven two ways — the closure entry point `run` and a
//! [`ClosedLoop`] whose chain is the trajectory and the workspace — gives the same rows and
//! scores. With an obstacle, the log gains its columns and the reference moves away from
//! the obstacle.

use nalgebra::Vector3;
use softctl_core::control::controller::{Controller, ControllerConfig};
use softctl_core::control::feedback::Gains;
use softctl_core::control::inversion::RealTimeInverter;
use softctl_core::identify::dataset::Dataset;
use softctl_core::identify::static_map::{StaticMap, equilibria, fit_static_map};
use softctl_core::reference::chain::{ReferenceChain, SharedPoint};
use softctl_core::reference::obstacle::ObstacleConfig;
use softctl_core::reference::trajectory::Trajectory;
use softctl_core::reference::workspace::HalfEllipsoid;
use softctl_core::runtime::closed_loop::{
    ClosedLoop, LOG_HEADER, LogRow, LoopRow, OBSTACLE_COLUMNS, RunError, RunSummary,
    obstacle_log_header, run,
};
use softctl_core::{Measurement, Plant, PlantError, PlantInfo, PressureCommand};

fn map() -> StaticMap {
    let text = include_str!("fixtures/staircase_unit1_150s.csv");
    let d = Dataset::parse_csv("fixture", text, 0.02).unwrap();
    fit_static_map(
        &equilibria(&d.samples, d.dt),
        2,
        1e-4,
        241.0,
        softctl_core::chambers::Outputs::SPATIAL,
    )
    .unwrap()
}

/// A first-order lag towards the static map: p_{k+1} = p_k + 0.3 (f(P_k) − p_k).
struct Lag {
    map: StaticMap,
    info: PlantInfo,
    tip: Vector3<f64>,
    t: f64,
}

impl Lag {
    fn new() -> Self {
        let map = map();
        let tip = map.predict(&Vector3::zeros());
        let info = PlantInfo {
            dt: 0.02,
            p_max: 241.0,
            initial: Measurement {
                t: 0.0,
                tip: Some(tip),
                pressure: softctl_core::Pressures::zeros(softctl_core::Channels::THREE),
            },
            description: "lag".into(),
        };
        Self {
            map,
            info,
            tip,
            t: 0.0,
        }
    }
}

impl Plant for Lag {
    fn info(&self) -> &PlantInfo {
        &self.info
    }
    fn step(&mut self, command: PressureCommand) -> Result<Measurement, PlantError> {
        let p = command.pressures().fixed::<3>();
        self.tip += 0.3 * (self.map.predict(&p) - self.tip);
        self.t += 0.02;
        Ok(Measurement {
            t: self.t,
            tip: Some(self.tip),
            pressure: p.into(),
        })
    }
}

fn workspace() -> HalfEllipsoid {
    HalfEllipsoid::new(
        Vector3::new(0.1, 1.1, 173.4),
        Vector3::new(102.0, 102.0, 64.0),
    )
    .unwrap()
}

/// `steps` periods of the one loop with `chain`, every row to `sink`.
fn run_chain(
    plant: &mut Lag,
    chain: ReferenceChain<'_>,
    steps: usize,
    score_from: f64,
    sink: &mut dyn FnMut(&LoopRow) -> Result<(), std::io::Error>,
) -> Result<RunSummary, RunError<std::io::Error>> {
    let mut lp = ClosedLoop::new(&*plant, controller(), chain, score_from);
    lp.run(plant, steps, sink)
}

fn controller() -> Controller<RealTimeInverter> {
    Controller::new(
        ControllerConfig::default().with_gains(Gains::default_jacobian()),
        map(),
        nalgebra::DMatrix::zeros(3, 3),
        RealTimeInverter::default(),
    )
    .unwrap()
}

#[test]
fn without_an_obstacle_the_rows_are_those_of_closed_loop_run() {
    let traj = Trajectory::circle(&workspace(), Lag::new().tip, 0.1).unwrap();
    let steps = 900;
    let mut a: Vec<LogRow> = Vec::new();
    let mut plant = Lag::new();
    let sa = run(
        &mut plant,
        &mut controller(),
        &|t| traj.position(t),
        steps,
        traj.tracking_start(),
        Some(&workspace()),
        &mut |r: &LogRow| -> Result<(), std::io::Error> {
            a.push(*r);
            Ok(())
        },
    )
    .unwrap();
    let mut b: Vec<String> = Vec::new();
    let mut plant = Lag::new();
    let chain = ReferenceChain::new(Box::new(traj.clone())).with_workspace(workspace());
    let sb = run_chain(
        &mut plant,
        chain,
        steps,
        traj.tracking_start(),
        &mut |r| -> Result<(), std::io::Error> {
            b.push(r.to_csv_line(false));
            Ok(())
        },
    )
    .unwrap();
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(&x.to_csv_line(), y);
    }
    assert_eq!(sa, sb);
}

#[test]
fn an_obstacle_on_the_path_keeps_the_tip_away_and_adds_the_columns() {
    let rest = Lag::new().tip;
    let traj = Trajectory::circle(&workspace(), rest, 0.1).unwrap();
    // the obstacle sits on the circle, where the reference passes once per turn
    let start = traj.tracking_start();
    let on_path = traj.position(start + 2.5);
    let obstacle = SharedPoint::new(Some(on_path));
    let chain = ReferenceChain::new(Box::new(traj.clone()))
        .with_obstacle(Box::new(obstacle), ObstacleConfig::paper())
        .unwrap()
        .with_workspace(workspace());
    let mut rows = Vec::new();
    let mut plant = Lag::new();
    run_chain(
        &mut plant,
        chain,
        ((start + 12.0) / 0.02) as usize,
        start,
        &mut |r| -> Result<(), std::io::Error> {
            rows.push(*r);
            Ok(())
        },
    )
    .unwrap();
    let min_l = rows
        .iter()
        .filter(|r| r.row.t > start)
        .filter_map(|r| r.tip_obstacle_distance())
        .fold(f64::INFINITY, f64::min);
    assert!(min_l > 20.0, "closest approach {min_l} mm");
    let max_w = rows
        .iter()
        .map(|r| r.reference.weight())
        .fold(0.0, f64::max);
    assert!(max_w > 0.5);
    let line = rows[0].to_csv_line(true);
    assert_eq!(
        line.trim_end().split(',').count(),
        obstacle_log_header().split(',').count()
    );
    assert_eq!(
        obstacle_log_header(),
        format!("{LOG_HEADER},{OBSTACLE_COLUMNS}")
    );
    assert!(obstacle_log_header().starts_with(LOG_HEADER));
}
