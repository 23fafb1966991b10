//! The default formulation's A_aug is the closed loop softctl really runs: the real
//! `Controller` (FF+FB, Jacobian map, anti-windup) closed around a plant that *is* the
//! learned model (the fixture's EDMDc model, read causally as docs/stability.md derives,
//! on a linear static map so the loop is exactly linear away from the bounds) shows the
//! transient decay or growth rate that ρ(A_aug) predicts.
//!
//! For a linear time-invariant loop with a constant reference, the one-step differences
//! of the measurement `y_{k+1} − y_k` evolve with A_aug itself, so their norm shrinks or
//! grows like ρ^k whatever the equilibrium: `(‖Δy_{k2}‖ / ‖Δy_{k1}‖)^{1/(k2−k1)} → ρ`.

use nalgebra::{DMatrix, DVector, Vector3};
use serde_json::Value;
use softctl_core::analysis::stability::spectral_radius_jacobian;
use softctl_core::control::controller::{Controller, ControllerConfig, FeedforwardSolver};
use softctl_core::control::feedback::Gains;
use softctl_core::identify::residual::ResidualModel;
use softctl_core::identify::static_map::{Basis, StaticMap};
use softctl_core::runtime::closed_loop::run;
use softctl_core::runtime::plant::{Measurement, Plant, PlantError, PlantInfo, PressureCommand};

fn matrix(v: &Value) -> DMatrix<f64> {
    let rows: Vec<Vec<f64>> = serde_json::from_value(v.clone()).unwrap();
    DMatrix::from_fn(rows.len(), rows[0].len(), |i, j| rows[i][j])
}

fn fixture() -> (ResidualModel, StaticMap) {
    let r: Value =
        serde_json::from_str(include_str!("fixtures/reference_unit1_150s.json")).unwrap();
    let a = matrix(&r["A"]);
    let nz = a.nrows();
    let vec = |k: &str| -> Vec<f64> { serde_json::from_value(r[k].clone()).unwrap() };
    let su = vec("s_u");
    let model = ResidualModel {
        history: nz / 3 - 1,
        a,
        b: matrix(&r["B"]),
        mu_z: DVector::from_vec(vec("mu_z")),
        mu_z_next: DVector::from_vec(vec("mu_z")),
        s_z: DVector::from_vec(vec("s_z")),
        mu_u: nalgebra::DVector::from_vec(vec("mu_u")),
        s_u: nalgebra::DVector::from_vec(vec![su[0], su[1], su[2]]),
        lambda: 1e-4,
        n_snapshots: 0,
    };
    // the d = 2 map of the fixture, linearised at the cube centre: a linear map with the
    // same Jacobian there
    let quad = StaticMap {
        basis: Basis::new(softctl_core::chambers::Channels::THREE, 2),
        w: matrix(&r["W"]),
        p_max: 241.0,
    };
    let c = Vector3::repeat(120.5);
    let (f, j) = quad.predict_with_jacobian(&c);
    let p0 = f - j * c;
    let w = DMatrix::from_fn(4, 3, |row, col| {
        if row == 0 {
            p0[col]
        } else {
            241.0 * j[(col, row - 1)]
        }
    });
    (
        model,
        StaticMap {
            basis: Basis::new(softctl_core::chambers::Channels::THREE, 1),
            w,
            p_max: 241.0,
        },
    )
}

/// The learned model as a plant: `y_{k+1} = f(P_k) + C ẑ_{k+1}` with `ẑ_{k+1}` the model's
/// prediction from `z_k` and `P_k`, and `z_{k+1} = [y_{k+1} − f(P_{k+1}); z_k shifted]`.
struct ModelPlant {
    model: ResidualModel,
    map: StaticMap,
    z: DVector<f64>,
    y: Vector3<f64>,
    t: f64,
    info: PlantInfo,
}

impl ModelPlant {
    /// Starts at rest at pressure `p0` with the training mean as residual history.
    fn new(model: ResidualModel, map: StaticMap, p0: Vector3<f64>) -> Self {
        let z = DVector::from_fn(model.n_z(), |i, _| model.mu_z[i]);
        let y = map.predict(&p0) + z.fixed_rows::<3>(0);
        let m = Measurement {
            t: 0.0,
            tip: Some(y),
            pressure: p0.into(),
        };
        Self {
            model,
            map,
            z,
            y,
            t: 0.0,
            info: PlantInfo {
                dt: 0.02,
                p_max: 241.0,
                initial: m,
                description: "the learned model".into(),
            },
        }
    }
}

impl Plant for ModelPlant {
    fn info(&self) -> &PlantInfo {
        &self.info
    }
    fn step(&mut self, command: PressureCommand) -> Result<Measurement, PlantError> {
        let p = command.pressures().fixed::<3>();
        // the newest residual, against the command now applied
        let r = self.y - self.map.predict(&p);
        self.z.rows_mut(0, 3).copy_from(&r);
        let next = self.model.step(&self.z, &p);
        self.y = self.map.predict(&p) + next.fixed_rows::<3>(0);
        let nz = self.z.len();
        for i in (3..nz).rev() {
            self.z[i] = self.z[i - 3];
        }
        self.t += 0.02;
        Ok(Measurement {
            t: self.t,
            tip: Some(self.y),
            pressure: p.into(),
        })
    }
}

/// The exact inverse of the linear map, clamped (the reference is well inside).
struct Exact(StaticMap);
impl FeedforwardSolver for Exact {
    fn solve(&mut self, _: &StaticMap, r: &Vector3<f64>) -> softctl_core::Pressures {
        let c = Vector3::repeat(120.5);
        let (f, j) = self.0.predict_with_jacobian(&c);
        (c + j.try_inverse().unwrap() * (r - f))
            .map(|v| v.clamp(0.0, 241.0))
            .into()
    }
}

/// ρ(A_aug) and the loop's observed rate over steps `from..steps` (short enough that the
/// differences stay far above the rounding floor: 0.96^230 ≈ 1e-4).
fn observed_rate(gains: Gains, steps: usize, from: usize) -> (f64, f64) {
    let (model, map) = fixture();
    let j = map.jacobian(&Vector3::repeat(120.5));
    let j = nalgebra::DMatrix::from_fn(3, 3, |r, c| j[(r, c)]);
    let rho = spectral_radius_jacobian(&model, &j, &j, &gains, 0.02, 1e-4).unwrap();
    let p0 = Vector3::new(125.0, 118.0, 121.0);
    let mut plant = ModelPlant::new(model.clone(), map.clone(), p0);
    let config = ControllerConfig::default().with_gains(gains);
    let mut c = Controller::new(
        config,
        map.clone(),
        nalgebra::DMatrix::zeros(3, 3),
        Exact(map.clone()),
    )
    .unwrap();
    // the reference is the starting tip: the transient is only the model settling from
    // its training-mean history, and the loop never reaches the pressure bounds
    let reference = plant.info.initial.tip.unwrap();
    let mut ys: Vec<Vector3<f64>> = Vec::new();
    let mut saturated = false;
    run(
        &mut plant,
        &mut c,
        &|_| reference,
        steps,
        0.0,
        None,
        &mut |row| -> Result<(), std::convert::Infallible> {
            ys.push(row.tip.unwrap());
            if row.saturated && !saturated {
                eprintln!(
                    "saturated at t = {} with command {:?}, tip {:?}",
                    row.t, row.command, row.tip
                );
            }
            saturated |= row.saturated;
            Ok(())
        },
    )
    .unwrap();
    assert!(!saturated, "the check needs a loop that stays linear");
    let d = |k: usize| (ys[k + 1] - ys[k]).norm();
    // average the log-rate over a window to wash out the beat of a complex pair
    let n = 40;
    let mean_log = |k: usize| (k..k + n).map(|i| d(i).ln()).sum::<f64>() / n as f64;
    let k2 = steps - n - 2;
    let rate = ((mean_log(k2) - mean_log(from)) / (k2 - from) as f64).exp();
    (rho, rate)
}

#[test]
fn a_stable_loop_decays_at_the_predicted_rate() {
    for (kp, ki) in [(2.0, 5.0), (2.0, 10.0), (1.0, 3.0)] {
        let (rho, rate) = observed_rate(Gains::diagonal(kp, ki), 300, 20);
        assert!(rho < 1.0, "({kp}, {ki}): rho {rho}");
        assert!(
            (rate - rho).abs() < 3e-3,
            "K_P {kp}, K_I {ki}: A_aug predicts ρ = {rho:.5}, the loop decays at {rate:.5} per step"
        );
    }
}

#[test]
fn an_unstable_loop_grows_at_the_predicted_rate() {
    // the paper's "marginal" magnitudes, just unstable on this model; 250 steps keep the
    // growth far from the pressure bounds
    let gains = Gains::diagonal(5.0, 5.0);
    let (rho, rate) = observed_rate(gains, 250, 20);
    assert!(rho > 1.0, "rho {rho}");
    assert!(
        (rate - rho).abs() < 3e-3,
        "A_aug predicts ρ = {rho:.5}, the loop grows at {rate:.5} per step"
    );
}
