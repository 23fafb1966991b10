//! `softctl bench`: speed of the pieces that must be fast, measured on this machine.
//! (criterion benches in each crate measure the same with statistics.)

use std::time::Instant;

use anyhow::Result;
use serde::Serialize;
use softctl_core::identify::dataset::{Dataset, Sample};
use softctl_core::identify::excitation::{Staircase, StaircaseConfig};
use softctl_core::identify::residual::{fit_residual_model, residuals};
use softctl_core::identify::static_map::{equilibria, fit_static_map};
use softctl_core::{Plant, PressureCommand};
use softctl_sim::{SimParams, Simulator};

/// Arguments of `softctl bench`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Print one JSON object on stdout instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Simulated seconds per simulator run.
    #[arg(long, default_value_t = 100.0)]
    pub sim_seconds: f64,
}

#[derive(Debug, Serialize)]
struct Report {
    /// Simulated seconds per wall-clock second, full 1 kHz physics, one core (median of 5).
    sim_realtime_factor: f64,
    /// Wall time per 50 Hz plant step, ns (median of 5 runs).
    sim_step_ns: f64,
    /// Identification (equilibria, static map d = 2, residuals, EDMDc t_r = 2) of a
    /// 25,000-sample staircase record, ns (median of 11).
    identify_25k_ns: f64,
    /// The same against record length: (samples, ns).
    identify_scaling: Vec<(usize, f64)>,
    /// One full control step (GN inversion + feedback), ns (median of 100-step batches).
    control_step_ns: f64,
    /// One offline (multi-start) inversion, ns (median).
    inversion_offline_ns: f64,
    /// The same control step for a simulated actuator of six chambers, ns.
    control_step_n6_ns: f64,
    /// Identification (as `identify_scaling`) of 100k samples of the six-chamber actuator,
    /// ns.
    identify_100k_n6_ns: f64,
    /// One MPC period (`--controller mpc`, default settings, N = 15), ns: the median over
    /// a 60 s closed-loop run on the default simulated unit (3000 periods, a 50 mm/s helix).
    mpc_step_ns: f64,
    /// The longest MPC period of that run, ns (the budget is the 20 ms period). Wall time:
    /// on a busy machine it includes waits for a core.
    mpc_step_max_ns: f64,
    /// The same run's median thread CPU time per MPC period, ns.
    mpc_step_cpu_ns: f64,
    /// Its longest thread CPU time per MPC period, ns (the computation alone).
    mpc_step_cpu_max_ns: f64,
    /// The same MPC period for a simulated actuator of six chambers (unit 0, identified
    /// from its own staircase), median wall time, ns.
    mpc_step_n6_ns: f64,
    /// Its median thread CPU time, ns.
    mpc_step_n6_cpu_ns: f64,
    /// ρ(A_aug) of 10,000 random gain sets (default formulation, t_r = 2, one operating
    /// point), all cores, ns (median of 3).
    screen_10k_ns: f64,
}

/// A staircase record of `n` samples: a 500 s simulated record repeated end to end.
fn record(n: usize) -> Result<Dataset> {
    record_of(n, softctl_core::Channels::THREE)
}

/// [`record`] of a simulated actuator of `chambers` chambers.
fn record_of(n: usize, chambers: softctl_core::Channels) -> Result<Dataset> {
    let config = StaircaseConfig {
        channels: chambers,
        ..StaircaseConfig::default()
    };
    let stairs = Staircase::new(&config, 0.02)?;
    let mut sim = Simulator::new(SimParams::unit_with_channels(0, chambers), 0)?;
    let mut m = sim.info().initial;
    let mut base = Vec::with_capacity(stairs.len());
    for k in 0..stairs.len() {
        let cmd = PressureCommand::saturate(stairs.command(k), 241.0)?;
        base.push(Sample::new(&m, cmd));
        m = sim.step(cmd)?;
    }
    let samples = (0..n)
        .map(|k| Sample {
            t: k as f64 * 0.02,
            ..base[k % base.len()]
        })
        .collect();
    Ok(Dataset::from_samples(
        "bench",
        samples,
        0.02,
        softctl_core::identify::dataset::Layout::new(
            chambers,
            softctl_core::chambers::Outputs::SPATIAL,
        ),
    ))
}

/// Median wall time of one full control step (real-time inversion, Jacobian, M⁺, PI,
/// saturation) along a circle reference, and of one offline inversion, ns.
fn control_ns(data: &Dataset) -> Result<(f64, f64)> {
    use nalgebra::Vector3;
    use softctl_core::control::controller::{Controller, ControllerConfig};
    use softctl_core::control::feedback::Gains;
    use softctl_core::control::inversion::{Inverter, OfflineInverter, RealTimeInverter};
    use softctl_core::identify::{IdentifySettings, identify};
    let id = identify(
        data,
        &IdentifySettings {
            holdout: 0.0,
            ..IdentifySettings::default()
        },
    )?;
    // the gains of the paper's Fig. 11a: the step's cost does not depend on them
    let mut c = Controller::new(
        ControllerConfig::default().with_gains(Gains::diagonal(2.0, 10.0)),
        id.map.clone(),
        id.residual.feedback_map_paper(),
        RealTimeInverter::default(),
    )?;
    let centre = Vector3::new(0.0, 0.0, 216.0);
    let refs: Vec<Vector3<f64>> = (0..2000)
        .map(|k| {
            let th = k as f64 * 0.02 * 0.2 * std::f64::consts::PI;
            centre + Vector3::new(40.0 * th.cos(), 40.0 * th.sin(), 0.0)
        })
        .collect();
    // warm up, then time batches of 100 steps
    for r in &refs[..200] {
        std::hint::black_box(c.control(r, Some(&(r + Vector3::new(0.5, -0.5, 0.2))), 0.02));
    }
    let mut batches = Vec::new();
    for chunk in refs.chunks(100) {
        let start = Instant::now();
        for r in chunk {
            std::hint::black_box(c.control(r, Some(&(r + Vector3::new(0.5, -0.5, 0.2))), 0.02));
        }
        batches.push(start.elapsed().as_secs_f64() * 1e9 / chunk.len() as f64);
    }
    let off = OfflineInverter::default();
    let mut offline = Vec::new();
    for r in refs.iter().step_by(40) {
        let start = Instant::now();
        std::hint::black_box(off.invert(
            &id.map,
            r,
            &softctl_core::chambers::Pressures::from(Vector3::repeat(100.0)),
        )?);
        offline.push(start.elapsed().as_secs_f64() * 1e9);
    }
    Ok((median(batches), median(offline)))
}

/// Median and longest wall time of one MPC period over a 60 s closed loop on the default
/// simulated unit (or, for another chamber count than the data's three, unit 0 with the
/// data's chambers), ns.
fn mpc_ns(data: &Dataset) -> Result<MpcTiming> {
    use softctl_core::control::inversion::OfflineInverter;
    use softctl_core::control::mpc::{Mpc, MpcConfig};
    use softctl_core::identify::{IdentifySettings, identify};
    use softctl_core::reference::trajectory::{Kind, Trajectory, TrajectoryConfig};
    use softctl_core::runtime::closed_loop::run_tracking;
    let id = identify(
        data,
        &IdentifySettings {
            holdout: 0.0,
            ..IdentifySettings::default()
        },
    )?;
    let chambers = data.layout.channels;
    let params = if chambers == softctl_core::Channels::THREE {
        SimParams::default()
    } else {
        SimParams::unit_with_channels(0, chambers)
    };
    let mut sim = Simulator::new(params, 0)?;
    let traj = Trajectory::generate(
        Kind::Helix,
        &id.workspace,
        sim.info()
            .initial
            .tip
            .unwrap_or_else(|| id.map.predict(&nalgebra::Vector3::zeros())),
        50.0,
        &TrajectoryConfig::default(),
    )?;
    let mpc = Mpc::new(
        MpcConfig::default(),
        id.map.clone(),
        &id.residual,
        OfflineInverter::default(),
    )?;
    let steps = 3000;
    let mut timed = softctl_lab::track::Timed::new(mpc, steps);
    run_tracking(
        &mut sim,
        &mut timed,
        &|t| traj.position(t),
        steps,
        0.0,
        Some(&id.workspace),
        &mut |_| Ok::<(), std::io::Error>(()),
        None,
    )?;
    anyhow::ensure!(
        timed.inner.stats.fallbacks == 0,
        "{} MPC periods fell back to the feedforward",
        timed.inner.stats.fallbacks
    );
    let (median, max, _) = softctl_lab::track::median_max(&timed.step_ns);
    let (cpu_median, cpu_max, _) = softctl_lab::track::median_max(&timed.step_cpu_ns);
    Ok(MpcTiming {
        median,
        max,
        cpu_median,
        cpu_max,
    })
}

/// What [`mpc_ns`] measured, ns.
struct MpcTiming {
    median: f64,
    max: f64,
    cpu_median: f64,
    cpu_max: f64,
}

/// Median wall time of screening 10,000 random gain sets (Section IV-C), ns.
fn screen_ns(data: &Dataset) -> Result<f64> {
    use nalgebra::Vector3;
    use rand::SeedableRng;
    use softctl_core::analysis::stability::{LoopPoint, draw_gains};
    use softctl_core::identify::{IdentifySettings, identify};
    let id = identify(
        data,
        &IdentifySettings {
            holdout: 0.0,
            ..IdentifySettings::default()
        },
    )?;
    let j = id.map.jacobian(&Vector3::repeat(120.5));
    let j = nalgebra::DMatrix::from_fn(3, 3, |r, c| j[(r, c)]);
    let point = LoopPoint {
        model: &id.residual,
        formulation: softctl_core::control::feedback::FeedbackMap::Jacobian,
        m: j.clone(),
        j,
        dt: data.dt,
        alpha: softctl_core::control::feedback::ALPHA,
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let sets: Vec<_> = (0..10_000)
        .map(|_| draw_gains(&mut rng, 3.0, 5.0, 0.25))
        .collect();
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut times = Vec::new();
    for _ in 0..3 {
        let start = Instant::now();
        let rho = point.rho_many(&sets, threads);
        anyhow::ensure!(rho.iter().all(|r| r.is_ok()), "an eigenvalue solve failed");
        std::hint::black_box(rho);
        times.push(start.elapsed().as_secs_f64() * 1e9);
    }
    Ok(median(times))
}

/// Median wall time of the paper's identification on `data`, ns.
fn identify_ns(data: &Dataset, runs: usize) -> Result<f64> {
    let mut times = Vec::with_capacity(runs);
    for _ in 0..runs {
        let start = Instant::now();
        let eq = equilibria(&data.samples, data.dt);
        let map = fit_static_map(
            &eq,
            2,
            1e-4,
            241.0,
            softctl_core::chambers::Outputs::SPATIAL,
        )?;
        let r = residuals(&data.samples, &map);
        let model = fit_residual_model(
            &data.samples,
            &r,
            0..data.samples.len(),
            2,
            1e-4,
            softctl_core::chambers::Outputs::SPATIAL,
        )?;
        std::hint::black_box(&model);
        times.push(start.elapsed().as_secs_f64() * 1e9);
    }
    Ok(median(times))
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Simulated seconds per wall second of the default unit under a staircase.
pub fn sim_realtime_factor(seconds: f64) -> Result<f64> {
    let mut sim = Simulator::new(SimParams::default(), 0)?;
    let steps = (seconds / sim.dt()).round() as usize;
    let levels = [
        [0.0, 0.0, 0.0],
        [200.0, 30.0, 120.0],
        [50.0, 241.0, 10.0],
        [141.0, 141.0, 141.0],
    ];
    let start = Instant::now();
    for k in 0..steps {
        let cmd = PressureCommand::saturate(levels[(k / 150) % levels.len()], 241.0)?;
        std::hint::black_box(sim.step(cmd)?);
    }
    Ok(seconds / start.elapsed().as_secs_f64())
}

/// `softctl bench`.
pub fn run(args: Args) -> Result<()> {
    anyhow::ensure!(
        args.sim_seconds.is_finite() && args.sim_seconds > 0.0,
        "--sim-seconds must be positive"
    );
    let runs: Vec<f64> = (0..5)
        .map(|_| sim_realtime_factor(args.sim_seconds))
        .collect::<Result<_>>()?;
    let factor = median(runs);
    let mut scaling = Vec::new();
    for (n, runs) in [(25_000, 11), (100_000, 5), (1_000_000, 3)] {
        scaling.push((n, identify_ns(&record(n)?, runs)?));
    }
    let (control_step_ns, inversion_offline_ns) = control_ns(&record(25_000)?)?;
    let six = softctl_core::Channels::new(6)?;
    let (control_step_n6_ns, _) = control_ns(&record_of(25_000, six)?)?;
    let identify_100k_n6_ns = identify_ns(&record_of(100_000, six)?, 5)?;
    let screen_10k_ns = screen_ns(&record(25_000)?)?;
    let mpc = mpc_ns(&record(25_000)?)?;
    let mpc6 = mpc_ns(&record_of(25_000, six)?)?;
    let report = Report {
        mpc_step_ns: mpc.median,
        mpc_step_max_ns: mpc.max,
        mpc_step_cpu_ns: mpc.cpu_median,
        mpc_step_cpu_max_ns: mpc.cpu_max,
        mpc_step_n6_ns: mpc6.median,
        mpc_step_n6_cpu_ns: mpc6.cpu_median,
        screen_10k_ns,
        control_step_ns,
        control_step_n6_ns,
        identify_100k_n6_ns,
        inversion_offline_ns,
        sim_realtime_factor: factor,
        sim_step_ns: 0.02 / factor * 1e9,
        identify_25k_ns: scaling[0].1,
        identify_scaling: scaling,
    };
    if args.json {
        outln!("{}", serde_json::to_string(&report)?)?;
    } else {
        outln!(
            "simulator, full 1 kHz physics: {:.0}x real time ({:.1} µs per 20 ms plant step)",
            factor,
            report.sim_step_ns / 1e3
        )?;
        outln!("  (500 s staircase in {:.2} s)", 500.0 / factor)?;
        outln!(
            "control step (GN inversion + feedback): {:.2} µs; offline inversion: {:.1} µs",
            report.control_step_ns / 1e3,
            report.inversion_offline_ns / 1e3
        )?;
        outln!(
            "six chambers: control step {:.2} µs; identification of 100k samples {:.1} ms",
            report.control_step_n6_ns / 1e3,
            report.identify_100k_n6_ns / 1e6
        )?;
        outln!(
            "MPC period (N = 15, 60 s closed loop): median {:.2} ms, longest {:.2} ms (thread CPU: {:.2} / {:.2} ms)",
            report.mpc_step_ns / 1e6,
            report.mpc_step_max_ns / 1e6,
            report.mpc_step_cpu_ns / 1e6,
            report.mpc_step_cpu_max_ns / 1e6
        )?;
        outln!(
            "six chambers: MPC period median {:.2} ms (thread CPU {:.2} ms)",
            report.mpc_step_n6_ns / 1e6,
            report.mpc_step_n6_cpu_ns / 1e6
        )?;
        outln!(
            "stability screening: ρ(A_aug) of 10,000 gain sets in {:.0} ms",
            report.screen_10k_ns / 1e6
        )?;
        outln!("identification (equilibria, static map d = 2, EDMDc t_r = 2):")?;
        outln!("  {:>9}  {:>9}  {:>12}", "samples", "time", "ns/sample")?;
        for (n, ns) in &report.identify_scaling {
            outln!("  {n:>9}  {:>6.2} ms  {:>12.1}", ns / 1e6, ns / *n as f64)?;
        }
    }
    Ok(())
}
