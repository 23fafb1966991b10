//! A simulated actuator to task-space tracking in one program, through the library crates
//! only: a 500 s staircase (Section III-A) → identification (static map and residual model,
//! Section III) → the model's default PI gains (chosen on the model) → a helix at 10 mm/s
//! in the one closed loop (Section IV-A) → its RMSE. `cargo run -p softctl-examples --example helix`
use softctl_core::identify::dataset::{Layout, Sample};
use softctl_core::identify::excitation::{Staircase, StaircaseConfig};
use softctl_core::prelude::*;
use softctl_core::reference::trajectory::{Kind, TrajectoryConfig};
use softctl_core::runtime::closed_loop::run;
use softctl_sim::{SimParams, Simulator};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut sim = Simulator::new(SimParams::unit(0), 0)?; // the built-in simulator, unit 0
    let (dt, p_max) = (sim.dt(), sim.p_max());
    let mut m = sim.info().initial;
    let rest = m.tip.ok_or("the plant reports no rest pose")?;
    let stairs = Staircase::new(&StaircaseConfig::default(), dt)?;
    let mut samples = Vec::with_capacity(stairs.len());
    for k in 0..stairs.len() {
        let command = PressureCommand::saturate(stairs.command(k), p_max)?;
        samples.push(Sample::new(&m, command)); // (measurement_k, command_k)
        m = sim.step(command)?;
    }
    let data = Dataset::from_samples("staircase", samples, dt, Layout::PAPER);
    let settings = IdentifySettings::default();
    let provenance = Provenance::in_memory(&data.name, data.samples.len(), &settings);
    let mut model =
        identify(&data, &settings)?.into_model(RecordInfo { dt, p_max, rest }, provenance);
    if let Some(why) = choose_defaults(&mut model).controller {
        return Err(format!("no default gains: {why}").into());
    }
    let (ws, shape) = (model.workspace, TrajectoryConfig::default());
    let helix = Trajectory::generate(Kind::Helix, &ws, rest, 10.0, &shape)?;
    let mut pi = Controller::<RealTimeInverter>::from_model(&model, ControllerConfig::default())?;
    let steps = (helix.duration() / dt).round() as usize;
    let mut log = |_: &LogRow| Ok::<(), std::io::Error>(()); // a program would keep the rows
    let run = run(
        &mut sim,
        &mut pi,
        &|t| helix.position(t),
        steps,
        0.0,
        Some(&ws),
        &mut log,
    )?;
    let (kp, ki) = (pi.gains().k_p[(0, 0)], pi.gains().k_i[(0, 0)]);
    println!(
        "helix 10 mm/s, K_P {kp:.2}, K_I {ki:.2}: RMSE {:.2} mm",
        run.rmse
    );
    Ok(())
}
