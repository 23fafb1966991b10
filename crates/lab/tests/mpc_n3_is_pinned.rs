//! The MPC on the paper's actuator (n = 3 chambers, a tip in space) is pinned: a short
//! closed-loop run on the simulator must send the commands recorded in
//! `fixtures/mpc_n3_commands.csv` (to 1e-9 relative), so a change to the MPC's internals
//! (e.g. generalising it to n chambers) cannot move its n = 3 behaviour unnoticed.
//!
//! The fixture was recorded by this very test on the MPC as it was before it took any n
//! (commit 1f0ed89, where `Mpc::new` refused n ≠ 3):
//! `SOFTCTL_PIN_WRITE=1 cargo test -p softctl-lab --test mpc_n3_is_pinned`.
//! Re-record it only for an intended change of the n = 3 MPC, and say so in the commit.

use nalgebra::Vector3;
use softctl_core::Plant;
use softctl_core::control::inversion::RealTimeInverter;
use softctl_core::control::mpc::{Mpc, MpcConfig};
use softctl_core::identify::dataset::Dataset;
use softctl_core::identify::residual::{fit_residual_model, residuals};
use softctl_core::identify::static_map::{equilibria, fit_static_map};
use softctl_core::runtime::closed_loop::run_tracking;
use softctl_sim::{SimParams, Simulator};

const FIXTURE: &str = "tests/fixtures/mpc_n3_commands.csv";

/// The commands of two closed-loop runs (default settings; a short horizon with a tight
/// rate limit and the observer at 1), 200 periods each, on simulated unit 1 with noise
/// seed 7, the model fitted to the core's committed staircase of that unit.
fn commands() -> Vec<[f64; 3]> {
    let text = include_str!("../../core/tests/fixtures/staircase_unit1_150s.csv");
    let d = Dataset::parse_csv("fixture", text, 0.02).unwrap();
    let map = fit_static_map(
        &equilibria(&d.samples, d.dt),
        2,
        1e-4,
        241.0,
        softctl_core::chambers::Outputs::SPATIAL,
    )
    .unwrap();
    let r = residuals(&d.samples, &map);
    let model = fit_residual_model(
        &d.samples,
        &r,
        0..d.samples.len(),
        2,
        1e-4,
        softctl_core::chambers::Outputs::SPATIAL,
    )
    .unwrap();
    let centre = map.predict(&Vector3::new(110.0, 90.0, 100.0));
    let helix = move |t: f64| {
        let th = 2.0 * std::f64::consts::PI * 0.25 * t;
        centre + Vector3::new(25.0 * th.cos(), 25.0 * th.sin(), 4.0 * (0.5 * th).sin())
    };
    let mut out = Vec::new();
    for config in [
        MpcConfig::default(),
        MpcConfig {
            horizon: 6,
            rate_limit: 600.0,
            observer_gain: 1.0,
            lambda_dp: 1e4,
            ..MpcConfig::default()
        },
    ] {
        let mut sim = Simulator::new(SimParams::unit(1), 7).unwrap();
        assert_eq!(sim.info().channels().get(), 3);
        let mut mpc = Mpc::new(config, map.clone(), &model, RealTimeInverter::default()).unwrap();
        run_tracking(
            &mut sim,
            &mut mpc,
            &helix,
            200,
            0.0,
            None,
            &mut |row| {
                let c = row.command.as_slice();
                out.push([c[0], c[1], c[2]]);
                Ok::<(), std::io::Error>(())
            },
            None,
        )
        .unwrap();
        assert_eq!(mpc.stats.fallbacks, 0, "every QP solved");
    }
    out
}

#[test]
fn the_three_chamber_mpc_sends_the_recorded_commands() {
    let got = commands();
    assert_eq!(got.len(), 400);
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(FIXTURE);
    if std::env::var_os("SOFTCTL_PIN_WRITE").is_some() {
        let mut text = String::from(
            "# MPC n = 3 commands, kPa: tests/mpc_n3_is_pinned.rs (recorded at commit 1f0ed89, before the MPC took n chambers)\nP1,P2,P3\n",
        );
        for c in &got {
            // {:e} of an f64 round-trips exactly
            text.push_str(&format!("{:e},{:e},{:e}\n", c[0], c[1], c[2]));
        }
        std::fs::write(&path, text).unwrap();
        eprintln!("wrote {}", path.display());
        return;
    }
    let text = std::fs::read_to_string(&path).unwrap();
    let want: Vec<[f64; 3]> = text
        .lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with('P'))
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            [v[0], v[1], v[2]]
        })
        .collect();
    assert_eq!(want.len(), got.len());
    let mut worst = 0.0f64;
    for (k, (g, w)) in got.iter().zip(&want).enumerate() {
        for i in 0..3 {
            let rel = (g[i] - w[i]).abs() / w[i].abs().max(1.0);
            worst = worst.max(rel);
            assert!(
                rel <= 1e-9,
                "period {k}, chamber {}: {} kPa, recorded {} kPa",
                i + 1,
                g[i],
                w[i]
            );
        }
    }
    // the run is not trivial: the commands move over most of the range
    let spread = want.iter().map(|c| c[0]).fold(0.0f64, f64::max)
        - want.iter().map(|c| c[0]).fold(f64::INFINITY, f64::min);
    assert!(spread > 30.0, "P1 moves {spread} kPa");
    eprintln!("largest relative difference to the recording: {worst:e}");
}
