//! A learned model's defaults: the PI gains and the MPC weights softctl runs when the user
//! gives none, both chosen on the model alone (no plant) and stored in it.

use crate::analysis::tuning::{SelectError, default_settings, select_default, select_mpc};
use crate::model::LearnedModel;

/// What [`choose_defaults`] could not choose, and why; a default that was chosen is in
/// the model.
#[derive(Debug, Default)]
pub struct Unchosen {
    /// Why the model has no default PI gains (no diagonal set keeps the margins).
    pub controller: Option<SelectError>,
    /// Why the model has no default MPC (no weights are predicted stable).
    pub mpc: Option<SelectError>,
}

/// Chooses and stores `model`'s default PI gains ([`select_default`] with
/// [`default_settings`]) and its default MPC ([`select_mpc`]); what could not be chosen is
/// left `None` in the model and returned with its reason.
pub fn choose_defaults(model: &mut LearnedModel) -> Unchosen {
    let mut unchosen = Unchosen::default();
    match select_default(model, &default_settings()) {
        Ok(c) => model.controller = Some(c),
        Err(e) => unchosen.controller = Some(e),
    }
    match select_mpc(model) {
        Ok(m) => model.mpc = Some(m),
        Err(e) => unchosen.mpc = Some(e),
    }
    unchosen
}
