//! The MPC on simulated actuators of other structure than the paper's three bellows: four
//! and six chambers (`SimParams::unit_with_channels`), each identified from its own
//! staircase (static map d = 2, residual t_r = 2) and tracking a slow helix in closed loop
//! on the simulator with measurement noise, against the PI (FF + FB with the paper's gains
//! K_P 2, K_I 5) on the same plant, noise seed and helix.
//!
//! Checked: every command has n values within [0, P_max]; every chamber is used; every QP
//! solved; the MPC's tracking RMSE is below the PI's and under 2.5 mm (the measurement noise
//! alone is about 1.1 mm RMS). Measured when written (helix at 20 mm/s, about 36 s):
//! four chambers MPC 1.53 mm / PI 2.06 mm, six chambers MPC 1.41 mm / PI 2.04 mm.

use softctl_core::control::controller::TrackingController;
use softctl_core::control::controller::{Controller, ControllerConfig};
use softctl_core::control::feedback::Gains;
use softctl_core::control::inversion::RealTimeInverter;
use softctl_core::control::mpc::{Mpc, MpcConfig};
use softctl_core::identify::dataset::{Dataset, Layout, Sample};
use softctl_core::identify::excitation::{Staircase, StaircaseConfig};
use softctl_core::identify::{Identification, IdentifySettings, identify};
use softctl_core::reference::trajectory::{Kind, Trajectory, TrajectoryConfig};
use softctl_core::runtime::closed_loop::run_tracking;
use softctl_core::{Channels, Plant, PressureCommand};
use softctl_sim::{SimParams, Simulator};

const P_MAX: f64 = 241.0;

/// A 400 s staircase of simulated unit 0 with `n` chambers, identified.
fn identified(n: usize) -> Identification {
    let channels = Channels::new(n).unwrap();
    let config = StaircaseConfig {
        seconds: 400.0,
        channels,
        seed: 3,
        ..StaircaseConfig::default()
    };
    let stairs = Staircase::new(&config, 0.02).unwrap();
    let mut sim = Simulator::new(SimParams::unit_with_channels(0, channels), 1).unwrap();
    let mut m = sim.info().initial;
    let mut samples = Vec::with_capacity(stairs.len());
    for k in 0..stairs.len() {
        let cmd = PressureCommand::saturate(stairs.command(k), P_MAX).unwrap();
        samples.push(Sample::new(&m, cmd));
        m = sim.step(cmd).unwrap();
    }
    let data = Dataset::from_samples(
        "staircase",
        samples,
        0.02,
        Layout::new(channels, softctl_core::chambers::Outputs::SPATIAL),
    );
    identify(
        &data,
        &IdentifySettings {
            history: Some(2),
            holdout: 0.0,
            ..IdentifySettings::default()
        },
    )
    .unwrap()
}

struct Run {
    rmse: f64,
    commands: Vec<Vec<f64>>,
}

/// `controller` on unit 0 with `n` chambers (noise seed 11) along `traj`.
fn run(
    n: usize,
    controller: &mut dyn TrackingController,
    id: &Identification,
    traj: &Trajectory,
) -> Run {
    let mut sim = Simulator::new(
        SimParams::unit_with_channels(0, Channels::new(n).unwrap()),
        11,
    )
    .unwrap();
    let steps = (traj.duration() / 0.02).ceil() as usize;
    let mut commands = Vec::with_capacity(steps);
    let summary = run_tracking(
        &mut sim,
        controller,
        &|t| traj.position(t),
        steps,
        traj.tracking_start(),
        Some(&id.workspace),
        &mut |row| {
            commands.push(row.command.as_slice().to_vec());
            Ok::<(), std::io::Error>(())
        },
        None,
    )
    .unwrap();
    assert!(summary.trip.is_none(), "{:?}", summary.trip);
    assert_eq!(summary.steps, steps);
    Run {
        rmse: summary.rmse,
        commands,
    }
}

fn mpc_against_pi(n: usize, bound_mm: f64) {
    let id = identified(n);
    assert_eq!(id.map.channels().get(), n);
    // the plant's own rest pose (as `softctl track` starts from): the six-chamber map's
    // prediction at 0 kPa lies outside its fitted workspace
    let rest = Simulator::new(
        SimParams::unit_with_channels(0, Channels::new(n).unwrap()),
        11,
    )
    .unwrap()
    .info()
    .initial
    .tip
    .unwrap();
    let traj = Trajectory::generate(
        Kind::Helix,
        &id.workspace,
        rest,
        20.0,
        &TrajectoryConfig::default(),
    )
    .unwrap();
    let mut mpc = Mpc::new(
        MpcConfig::default(),
        id.map.clone(),
        &id.residual,
        RealTimeInverter::default(),
    )
    .unwrap();
    let m = run(n, &mut mpc, &id, &traj);
    assert_eq!(mpc.stats.fallbacks, 0, "every QP solved");
    let mut pi = Controller::new(
        ControllerConfig::default().with_gains(Gains::diagonal(2.0, 5.0)),
        id.map.clone(),
        id.residual.feedback_map_paper(),
        RealTimeInverter::default(),
    )
    .unwrap();
    let p = run(n, &mut pi, &id, &traj);
    eprintln!(
        "{n} chambers, helix 20 mm/s: MPC {:.2} mm, PI (2, 5) {:.2} mm ({} periods; QP iterations ≤ {})",
        m.rmse,
        p.rmse,
        m.commands.len(),
        mpc.stats.max_iterations
    );
    for (k, c) in m.commands.iter().enumerate() {
        assert_eq!(c.len(), n, "period {k}");
        assert!(
            c.iter().all(|v| (0.0..=P_MAX).contains(v)),
            "period {k}: {c:?}"
        );
    }
    // the MPC moves every chamber (not a degenerate plan on a subset)
    for i in 0..n {
        let (lo, hi) = m.commands.iter().fold((f64::MAX, f64::MIN), |(lo, hi), c| {
            (lo.min(c[i]), hi.max(c[i]))
        });
        assert!(hi - lo > 10.0, "chamber {}: {lo}..{hi} kPa", i + 1);
    }
    assert!(
        m.rmse < p.rmse,
        "{n} chambers: MPC {:.2} mm vs PI {:.2} mm",
        m.rmse,
        p.rmse
    );
    assert!(m.rmse < bound_mm, "{n} chambers: MPC {:.2} mm", m.rmse);
}

#[test]
fn four_chambers_track_a_slow_helix_with_the_mpc() {
    mpc_against_pi(4, 2.5);
}

#[test]
fn six_chambers_track_a_slow_helix_with_the_mpc() {
    mpc_against_pi(6, 2.5);
}
