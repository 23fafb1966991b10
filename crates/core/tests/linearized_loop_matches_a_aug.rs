//! The finite-difference linearisation of a controller closed around the learned model
//! (`linearize::closed_loop_jacobian`) against two independent results: for the paper's
//! PI, the analytic A_aug of the default formulation (docs/stability.md); for the MPC, the
//! decay of a small perturbation of the real (unconstrained) loop, which goes as ρ^k.

use nalgebra::Vector3;
use softctl_core::analysis::learned_plant::LearnedPlant;
use softctl_core::analysis::linearize::{LoopState, closed_loop_jacobian};
use softctl_core::analysis::stability::LoopPoint;
use softctl_core::control::controller::{
    Controller, ControllerConfig, FeedforwardSolver, TrackingController,
};
use softctl_core::control::feedback::{FeedbackMap, Gains};
use softctl_core::control::inversion::OfflineInverter;
use softctl_core::control::mpc::{Mpc, MpcConfig};
use softctl_core::identify::dataset::Dataset;
use softctl_core::identify::{IdentifySettings, identify};
use softctl_core::model::{LearnedModel, Provenance, RecordInfo};
use softctl_core::{Plant, PressureCommand};

fn model(history: usize) -> LearnedModel {
    let text = include_str!("fixtures/staircase_unit1_150s.csv");
    let d = Dataset::parse_csv("fixture", text, 0.02).unwrap();
    let id = identify(
        &d,
        &IdentifySettings {
            history: Some(history),
            holdout: 0.0,
            ..IdentifySettings::default()
        },
    )
    .unwrap();
    let rest = d.samples[0].tip.unwrap();
    let provenance = Provenance::in_memory(&d.name, d.samples.len(), &IdentifySettings::default());
    id.into_model(
        RecordInfo {
            dt: d.dt,
            p_max: 241.0,
            rest,
        },
        provenance,
    )
}

#[test]
fn the_pi_loop_linearised_by_differences_is_a_aug() {
    for history in [0, 2, 5] {
        let m = model(history);
        let reference = m.map.predict(&Vector3::new(120.0, 90.0, 100.0));
        for (kp, ki) in [(2.0, 5.0), (2.0, 10.0), (1.0, 3.0), (5.0, 5.0)] {
            let gains = Gains::diagonal(kp, ki);
            let mut c = Controller::new(
                ControllerConfig::default().with_gains(gains),
                m.map.clone(),
                m.residual.feedback_map_paper(),
                OfflineInverter::default(),
            )
            .unwrap();
            let lin = closed_loop_jacobian(&m, &mut c, &reference, 20_000).unwrap();
            // A_aug at the same operating point: J at the equilibrium command, M at the
            // feedforward pressure the controller inverts
            // the feedforward the controller converged to: eq. (6) with its λ_ΔP term is
            // solved from the previous solution, as in the loop
            let mut inv = OfflineInverter::default();
            let mut p_ff = softctl_core::Pressures::zeros(m.map.channels());
            for _ in 0..3000 {
                p_ff = inv.solve(&m.map, &reference);
            }
            let point = LoopPoint {
                model: &m.residual,
                formulation: FeedbackMap::Jacobian,
                j: softctl_core::analysis::stability::map_jacobian(&m, &lin.pressure),
                m: softctl_core::analysis::stability::map_jacobian(&m, &p_ff),
                dt: m.dt,
                alpha: softctl_core::control::feedback::ALPHA,
            };
            let rho = point.rho(&gains).unwrap();
            if rho > 1.0 {
                // an unstable loop has no equilibrium to settle at: linearised wherever it
                // went, it must still be unstable
                assert!(
                    lin.rho > 1.0,
                    "t_r = {history}, ({kp}, {ki}): {} vs {rho}",
                    lin.rho
                );
                continue;
            }
            // 11 of the 12 cases agree to 1e-5; (5, 5) with t_r = 2, whose loop settles at a
            // command 100 kPa above the feedforward (the residual model's input-dependent
            // steady state) with a lightly damped pair at ρ ≈ 0.983, to 6e-4
            assert!(
                (lin.rho - rho).abs() < 1e-3,
                "t_r = {history}, ({kp}, {ki}): differences {} vs A_aug {rho}",
                lin.rho
            );
        }
    }
}

#[test]
fn a_perturbed_mpc_loop_decays_at_its_linearised_rho() {
    let m = model(2);
    let reference = m.map.predict(&Vector3::new(110.0, 100.0, 95.0));
    let mut mpc = Mpc::new(
        MpcConfig::default(),
        m.map.clone(),
        &m.residual,
        OfflineInverter::default(),
    )
    .unwrap();
    mpc.set_unconstrained(true);
    let lin = closed_loop_jacobian(&m, &mut mpc, &reference, 4000).unwrap();
    assert!(lin.rho < 1.0, "ρ = {}", lin.rho);
    // the real loop from the settled state, the MPC's and the plant's state nudged
    let mut plant = LearnedPlant::new(&m, 5.0);
    let settle = |mpc: &mut Mpc<OfflineInverter>, plant: &mut LearnedPlant| {
        mpc.reset();
        let mut tip = plant.info().initial.tip;
        for _ in 0..4000 {
            let out = mpc.step(&reference, &|_| reference, tip.as_ref(), m.dt);
            tip = plant.step(out.command).unwrap().tip;
        }
        (mpc.state(), plant.state())
    };
    let (xc, xp) = settle(&mut mpc, &mut plant);
    let run = |mpc: &mut Mpc<OfflineInverter>, plant: &mut LearnedPlant, nudge: f64| {
        mpc.set_state(&xc);
        let mut x = xp.clone();
        let n = x.len();
        x[n - 3] += nudge;
        plant.set_state(&x);
        let mut out = Vec::new();
        for _ in 0..400 {
            let y = Vector3::new(
                plant.state()[n - 3],
                plant.state()[n - 2],
                plant.state()[n - 1],
            );
            let c = mpc.step(&reference, &|_| reference, Some(&y), m.dt);
            plant.step(c.command).unwrap();
            out.push(plant.state());
        }
        out
    };
    let base = run(&mut mpc, &mut plant, 0.0);
    let nudged = run(&mut mpc, &mut plant, 0.01);
    let dist: Vec<f64> = base
        .iter()
        .zip(&nudged)
        .map(|(a, b)| {
            a.iter()
                .zip(b)
                .map(|(x, y)| (x - y).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .collect();
    // the asymptotic rate per period over the last 200 periods
    let rate = (dist[399] / dist[199]).powf(1.0 / 200.0);
    assert!(
        (rate - lin.rho).abs() < 5e-3,
        "perturbation decays at {rate} per period, linearised ρ = {}",
        lin.rho
    );
    let _ = PressureCommand::zero(softctl_core::chambers::Channels::THREE);
}
