//! The plant interface: apply a pressure command for one sample period, get a measurement.
//!
//! Every plant — the built-in simulator, an `exec:` process speaking the JSON-lines protocol,
//! a real valve box with motion capture — implements [`Plant`]. The timing convention is the
//! dataset's (docs/conventions.md): the measurement returned by [`Plant::step`] is the one taken at
//! `t_{k+1}`, after the command has acted for one period `dt`.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::chambers::{Channels, ChannelsError, Pressures};

/// A pressure command for the n chambers, kPa gauge, finite and within `[0, p_max]`.
///
/// The only ways to build one check or enforce the bounds, so a command that leaves the
/// library is always valid (docs/conventions.md, "Pressures and limits").
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PressureCommand(Pressures);

impl PressureCommand {
    /// All `n` chambers vented (0 kPa).
    pub fn zero(n: Channels) -> Self {
        Self(Pressures::zeros(n))
    }

    /// Saturates `p` (kPa, one value per chamber) to `[0, p_max]`.
    ///
    /// Returns [`PlantError::NonFiniteCommand`] if any entry is NaN or infinite: a NaN is a
    /// bug upstream, and sending 0 or `p_max` in its place would hide it; and
    /// [`PlantError::Channels`] for no or more than eight values.
    ///
    /// ```
    /// use softctl_core::PressureCommand;
    /// let c = PressureCommand::saturate([-5.0, 120.0, 300.0], 241.0).unwrap();
    /// assert_eq!(c.kpa(), [0.0, 120.0, 241.0]);
    /// assert!(PressureCommand::saturate([f64::NAN, 0.0, 0.0], 241.0).is_err());
    /// ```
    pub fn saturate(p: impl AsRef<[f64]>, p_max: f64) -> Result<Self, PlantError> {
        let p = p.as_ref();
        if let Some(i) = p.iter().position(|v| !v.is_finite()) {
            return Err(PlantError::NonFiniteCommand {
                channel: i + 1,
                value: p[i],
            });
        }
        let v = Pressures::from_slice(p)?;
        Ok(Self(v.map(|v| v.clamp(0.0, p_max))))
    }

    /// Accepts `p` (kPa) only if it is finite and within `[0, p_max]`.
    pub fn checked(p: impl AsRef<[f64]>, p_max: f64) -> Result<Self, PlantError> {
        let p = p.as_ref();
        let c = Self::saturate(p, p_max)?;
        // exact comparison on purpose: any change by the clamp means out of range
        #[allow(clippy::float_cmp)]
        if let Some(i) = (0..p.len()).find(|&i| c.0[i] != p[i]) {
            return Err(PlantError::CommandOutOfRange {
                channel: i + 1,
                value: p[i],
                p_max,
            });
        }
        Ok(c)
    }

    /// The command in kPa gauge, one value per chamber.
    pub fn kpa(&self) -> &[f64] {
        self.0.as_slice()
    }

    /// The command as an array of `N` values, kPa gauge, for a plant of `N` chambers;
    /// [`PlantError::WrongChannels`] for a command of another count.
    pub fn kpa_array<const N: usize>(&self) -> Result<[f64; N], PlantError> {
        <[f64; N]>::try_from(self.kpa()).map_err(|_| PlantError::WrongChannels {
            expected: N,
            found: self.kpa().len(),
        })
    }

    /// The command as a vector, kPa gauge.
    pub fn pressures(&self) -> Pressures {
        self.0
    }

    /// The chamber count.
    pub fn channels(&self) -> Channels {
        self.0.channels()
    }
}

impl AsRef<[f64]> for Pressures {
    fn as_ref(&self) -> &[f64] {
        self.as_slice()
    }
}

/// One sample of the plant's outputs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Measurement {
    /// Time of the sample, s since the plant started.
    pub t: f64,
    /// Tip position in the actuator frame, mm; `None` when the motion capture lost a marker.
    pub tip: Option<Vector3<f64>>,
    /// Measured chamber pressures, kPa gauge (the command when the plant measures none).
    pub pressure: Pressures,
}

/// What a plant tells about itself when it starts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlantInfo {
    /// Sample period, s.
    pub dt: f64,
    /// Largest pressure the plant accepts, kPa gauge.
    pub p_max: f64,
    /// The measurement at `t = 0`, before any command.
    pub initial: Measurement,
    /// A human-readable description ("sim unit 0", "exec: python3 rig.py").
    pub description: String,
}

impl PlantInfo {
    /// The plant's chamber count (that of its first measurement's pressures).
    pub fn channels(&self) -> Channels {
        self.initial.pressure.channels()
    }
}

/// Why a plant could not take a step.
#[derive(Debug, thiserror::Error)]
pub enum PlantError {
    /// A command with no or too many chambers.
    #[error("pressure command: {0}")]
    Channels(#[from] ChannelsError),
    /// A command entry was NaN or infinite.
    #[error("pressure command for chamber {channel} is not finite ({value})")]
    NonFiniteCommand {
        /// Chamber, 1-based.
        channel: usize,
        /// The offending value.
        value: f64,
    },
    /// A command for another chamber count than the plant's.
    #[error("a pressure command for {found} chambers sent to a plant with {expected}")]
    WrongChannels {
        /// The plant's chamber count.
        expected: usize,
        /// The command's.
        found: usize,
    },
    /// A command entry was outside `[0, p_max]`.
    #[error("pressure command for chamber {channel} is {value} kPa, outside [0, {p_max}]")]
    CommandOutOfRange {
        /// Chamber, 1-based.
        channel: usize,
        /// The offending value, kPa.
        value: f64,
        /// The limit, kPa.
        p_max: f64,
    },
    /// The plant did not answer in time.
    #[error("plant did not answer within {seconds} s ({context})")]
    Timeout {
        /// The time limit, s.
        seconds: f64,
        /// What we were waiting for.
        context: String,
    },
    /// The plant broke the protocol: the protocol's own error (softctl-hw's
    /// `ProtocolError`, which names the line and quotes it), kept whole as the source.
    #[error("{0}")]
    Protocol(#[source] Cause),
    /// The plant process ended, its pipe broke, its link or stream went away.
    ///
    /// The message is `context`, followed by `": "` and the cause when there is one (an
    /// I/O error, a link error, the earlier failure); `context` alone without a cause, the
    /// cause alone when `context` is empty. Built with [`PlantError::disconnected`] and
    /// [`PlantError::disconnected_by`].
    #[error("{}", join(context, source.as_deref()))]
    Disconnected {
        /// What was being done, or what happened when there is no cause
        /// ("could not start `sh -c rig.py`", "the rig was stopped").
        context: String,
        /// The typed cause, kept for [`std::error::Error::source`].
        #[source]
        source: Option<Cause>,
    },
    /// The plant's physics or state went bad (a simulator diverged, a rig reported a
    /// fault): a description, there is no error underneath.
    #[error("{0}")]
    Fault(String),
    /// The safety supervisor vented the plant and stopped it.
    #[error("safety trip: {0}")]
    Tripped(crate::runtime::supervisor::TripReason),
}

/// The cause of a [`PlantError`] that comes from outside the core: a protocol error, an
/// I/O error, a link error. Any error type that is `Send + Sync` converts into it with
/// `?`/`Box::new`/`.into()`, and stays reachable by [`std::error::Error::source`] and by
/// downcasting (`cause.downcast_ref::<std::io::Error>()`).
pub type Cause = Box<dyn std::error::Error + Send + Sync + 'static>;

impl PlantError {
    /// A [`PlantError::Disconnected`] that has no error underneath: `what` is the message.
    pub fn disconnected(what: impl Into<String>) -> Self {
        PlantError::Disconnected {
            context: what.into(),
            source: None,
        }
    }

    /// A [`PlantError::Disconnected`] caused by `source`: the message is
    /// `"{context}: {source}"`, or the source's alone when `context` is empty.
    pub fn disconnected_by(context: impl Into<String>, source: impl Into<Cause>) -> Self {
        PlantError::Disconnected {
            context: context.into(),
            source: Some(source.into()),
        }
    }

    /// A [`PlantError::Protocol`] from the protocol's error `source`.
    pub fn protocol(source: impl Into<Cause>) -> Self {
        PlantError::Protocol(source.into())
    }
}

/// The message of [`PlantError::Disconnected`].
fn join(context: &str, source: Option<&(dyn std::error::Error + Send + Sync + 'static)>) -> String {
    match source {
        None => context.to_string(),
        Some(s) if context.is_empty() => s.to_string(),
        Some(s) => format!("{context}: {s}"),
    }
}

/// A plant: something that takes a pressure command for one period and returns a
/// measurement.
///
/// One required method advances and measures; [`Plant::info`] is what the plant said when
/// it started.
pub trait Plant {
    /// Static facts about the plant and its first measurement.
    fn info(&self) -> &PlantInfo;

    /// Holds `command` for one period `dt` and returns the measurement taken at the end of
    /// it.
    fn step(&mut self, command: PressureCommand) -> Result<Measurement, PlantError>;

    /// Sample period, s.
    fn dt(&self) -> f64 {
        self.info().dt
    }

    /// Pressure limit, kPa gauge.
    fn p_max(&self) -> f64 {
        self.info().p_max
    }

    /// The noise-free tip behind the last returned measurement, mm, when the plant knows it
    /// (a simulator). For diagnostics only — how much of a tracking error is measurement
    /// noise — never for control.
    fn ground_truth(&self) -> Option<Vector3<f64>> {
        None
    }

    /// Ends the session cleanly (an external plant is told to stop). Safe to call twice.
    fn stop(&mut self) -> Result<(), PlantError> {
        Ok(())
    }
}

impl<P: Plant + ?Sized> Plant for Box<P> {
    fn info(&self) -> &PlantInfo {
        (**self).info()
    }
    fn step(&mut self, command: PressureCommand) -> Result<Measurement, PlantError> {
        (**self).step(command)
    }
    fn stop(&mut self) -> Result<(), PlantError> {
        (**self).stop()
    }
    fn ground_truth(&self) -> Option<Vector3<f64>> {
        (**self).ground_truth()
    }
}

/// A planar view of a plant (docs/conventions.md "Outputs"): the tip's x and y as the
/// plant measures them, z = 0 (as a camera looking along the actuator's axis, or a
/// planar robot). Everything else passes through. It is how a model of a planar tip
/// (m = 2) is identified and run on a plant that measures a tip in space, such as the
/// simulator (`--outputs 2`).
#[derive(Debug)]
pub struct PlanarView<P> {
    plant: P,
    info: PlantInfo,
}

impl<P: Plant> PlanarView<P> {
    /// The planar view of `plant`.
    pub fn new(plant: P) -> Self {
        let mut info = plant.info().clone();
        info.initial.tip = info.initial.tip.map(flatten);
        info.description = format!("{} (planar view: x, y)", info.description);
        Self { plant, info }
    }

    /// The plant behind the view.
    pub fn into_inner(self) -> P {
        self.plant
    }
}

/// `(x, y, 0)`.
fn flatten(p: Vector3<f64>) -> Vector3<f64> {
    Vector3::new(p.x, p.y, 0.0)
}

impl<P: Plant> Plant for PlanarView<P> {
    fn info(&self) -> &PlantInfo {
        &self.info
    }
    fn step(&mut self, command: PressureCommand) -> Result<Measurement, PlantError> {
        let mut m = self.plant.step(command)?;
        m.tip = m.tip.map(flatten);
        Ok(m)
    }
    fn stop(&mut self) -> Result<(), PlantError> {
        self.plant.stop()
    }
    fn ground_truth(&self) -> Option<Vector3<f64>> {
        self.plant.ground_truth().map(flatten)
    }
}

#[cfg(test)]
#[allow(clippy::float_cmp)] // exact results of a clamp
mod tests {
    use super::*;

    #[test]
    fn saturate_clamps_and_rejects_nan() {
        let c = PressureCommand::saturate([-1.0, 100.0, 1e9], 241.0).unwrap();
        assert_eq!(c.kpa(), [0.0, 100.0, 241.0]);
        let e = PressureCommand::saturate([0.0, f64::INFINITY, 0.0], 241.0).unwrap_err();
        assert!(matches!(e, PlantError::NonFiniteCommand { channel: 2, .. }));
    }

    #[test]
    fn checked_refuses_out_of_range() {
        assert!(PressureCommand::checked([0.0, 241.0, 12.5], 241.0).is_ok());
        let e = PressureCommand::checked([0.0, 241.5, 12.5], 241.0).unwrap_err();
        assert!(matches!(
            e,
            PlantError::CommandOutOfRange { channel: 2, .. }
        ));
        assert!(PressureCommand::checked([-0.1, 0.0, 0.0], 241.0).is_err());
    }
}
