//! Any controller closed around the learned model, linearised: the spectral radius of the
//! loop a controller really runs, without deriving its A_aug by hand.
//!
//! The closed loop of a [`TrackingController`] and the learned model run as a plant
//! ([`LearnedPlant`]: static map + EDMDc residual, eq. (1) and (9)) at a constant reference
//! is a map `x_{k+1} = Φ(x_k)` of the joint state (the controller's state, the model's
//! residual history and tip). Near an equilibrium at an interior pressure, with the
//! controller's constraints inactive, Φ is smooth and almost affine (its only nonlinearity
//! is the static map); its Jacobian, by central differences, has the eigenvalues of the
//! linearised loop, and ρ < 1 is local stability — the appendix's criterion for any
//! controller. For the paper's PI it reproduces ρ(A_aug) of the default formulation
//! (docs/stability.md; tested to 1e-6), which checks both; for the MPC (docs/mpc.md) it is
//! the spectral radius of the unconstrained MPC law on the learned dynamics.

use nalgebra::{DMatrix, Vector3};

use crate::analysis::learned_plant::LearnedPlant;
use crate::chambers::Pressures;
use crate::control::controller::TrackingController;
use crate::linalg::{EigenError, spectral_radius};
use crate::model::LearnedModel;
use crate::runtime::plant::{Plant, PlantError, PressureCommand};

/// Read and write access to everything a controller or plant carries from one period to
/// the next (what [`closed_loop_jacobian`] perturbs).
pub trait LoopState {
    /// The state as a flat vector.
    fn state(&self) -> Vec<f64>;
    /// Restores a state of [`LoopState::state`]'s layout.
    fn set_state(&mut self, x: &[f64]);
}

/// Why a loop could not be linearised.
#[derive(Debug, thiserror::Error)]
pub enum LinearizeError {
    /// The learned model failed (went non-finite) while settling.
    #[error("the learned model failed while the loop settled: {0}")]
    Plant(#[from] PlantError),
    /// The eigenvalues could not be computed.
    #[error(transparent)]
    Eigen(#[from] EigenError),
}

/// The linearised closed loop at one reference.
#[derive(Debug, Clone)]
pub struct Linearized {
    /// The Jacobian of Φ at the equilibrium.
    pub jacobian: DMatrix<f64>,
    /// Its spectral radius.
    pub rho: f64,
    /// The command at the equilibrium, kPa.
    pub pressure: Pressures,
}

/// Runs `controller` around the learned model at the constant `reference` (mm) for up to
/// `settle` periods from rest, then linearises the loop by central differences at the
/// state of the period whose state moved least with an interior, unsaturated command (a
/// settled loop's equilibrium). An unsettled loop is linearised there anyway — the
/// Jacobian of a nearly affine map is the same anywhere near the operating pressure — so an
/// unstable loop gets its ρ > 1 too, unless it left the model's range
/// ([`LinearizeError::Plant`]).
pub fn closed_loop_jacobian<C>(
    model: &LearnedModel,
    controller: &mut C,
    reference: &Vector3<f64>,
    settle: usize,
) -> Result<Linearized, LinearizeError>
where
    C: TrackingController + LoopState,
{
    closed_loop_jacobian_with_gain(model, controller, reference, settle, 1.0)
}

/// [`closed_loop_jacobian`] with the plant's response to the controller's command changes
/// scaled by `gain` about the equilibrium (the plant receives `P* + gain·(P − P*)`): the
/// linear loop with `gain` in it, whose ρ < 1 for `gain` = m is a gain margin of m — the
/// robustness measure the PI's default gains are chosen with, for any controller.
pub fn closed_loop_jacobian_with_gain<C>(
    model: &LearnedModel,
    controller: &mut C,
    reference: &Vector3<f64>,
    settle: usize,
    gain: f64,
) -> Result<Linearized, LinearizeError>
where
    C: TrackingController + LoopState,
{
    let dt = model.dt;
    let mut plant = LearnedPlant::new(model, 5.0);
    controller.reset();
    let r = *reference;
    let preview = move |_: usize| r;
    let mut tip = plant.info().initial.tip;
    let mut command = Pressures::zeros(model.map.channels());
    // settle: far from the bounds the loop converges (or, unstable, grows slowly enough
    // that the linearisation stays local); keep the last state whose move was small
    #[allow(clippy::type_complexity)] // (move, controller state, plant state, command)
    let mut best: Option<(f64, Vec<f64>, Vec<f64>, Pressures)> = None;
    for _ in 0..settle {
        let before = (controller.state(), plant.state());
        let out = controller.step(&r, &preview, tip.as_ref(), dt);
        command = out.command.pressures();
        tip = plant.step(out.command)?.tip;
        let change = before
            .0
            .iter()
            .zip(controller.state())
            .chain(before.1.iter().zip(plant.state()))
            .map(|(a, b)| (a - b).abs() / (1.0 + a.abs()))
            .fold(0.0, f64::max);
        // a saturated command can hold the state still too: only interior commands count
        let interior = !out.saturated
            && command
                .iter()
                .all(|p| *p > 1e-6 * model.p_max && *p < (1.0 - 1e-6) * model.p_max);
        if interior && best.as_ref().is_none_or(|b| change <= b.0) {
            best = Some((change, controller.state(), plant.state(), command));
        }
        if interior && change < 1e-12 {
            break;
        }
    }
    let (_, xc, xp, pressure) = best.unwrap_or((0.0, controller.state(), plant.state(), command));
    let nc = xc.len();
    let x0: Vec<f64> = xc.iter().chain(&xp).copied().collect();
    let n = x0.len();
    let mut phi = |x: &[f64]| -> Result<Vec<f64>, LinearizeError> {
        controller.set_state(&x[..nc]);
        plant.set_state(&x[nc..]);
        // the plant's state ends with the tip's m coordinates
        let m = model.residual.outputs();
        let y = Vector3::from_fn(|i, _| if i < m { x[n - m + i] } else { 0.0 });
        let out = controller.step(&r, &preview, Some(&y), dt);
        let sent = pressure + (out.command.pressures() - pressure) * gain;
        // deviations stay small: within the bounds of a PressureCommand at an interior P*
        let sent = PressureCommand::saturate(sent, model.p_max)?;
        plant.step(sent)?;
        Ok(controller
            .state()
            .into_iter()
            .chain(plant.state())
            .collect())
    };
    let mut jacobian = DMatrix::zeros(n, n);
    for j in 0..n {
        let h = 1e-5 * (1.0 + x0[j].abs());
        let mut up = x0.clone();
        up[j] += h;
        let fp = phi(&up)?;
        let mut down = x0.clone();
        down[j] -= h;
        let fm = phi(&down)?;
        for i in 0..n {
            jacobian[(i, j)] = (fp[i] - fm[i]) / (2.0 * h);
        }
    }
    // leave the controller and the plant where the loop settled
    controller.set_state(&xc);
    plant.set_state(&xp);
    let rho = spectral_radius(&jacobian)?;
    Ok(Linearized {
        jacobian,
        rho,
        pressure,
    })
}
