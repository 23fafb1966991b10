//! The knobs of a zoo plant ([`ZooParams`]), their validation and the zoo's error type.
//!
//! Units are the project's (docs/conventions.md): pressure in kPa gauge, position in mm, time in s;
//! angles are in degrees where a person sets them (`phi0_deg`, `rotation_deg`) and in rad
//! where they enter the mechanics (`bend_gain`, `bend_max`). Every field states its unit.

use serde::{Deserialize, Serialize};

use super::members::NAMES;

/// Inner integration step and valve ring-buffer period, s (1 kHz).
pub const H: f64 = 1e-3;

/// Why a zoo plant could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ZooError {
    /// A knob is NaN, infinite or outside its range; `field` is its dotted path.
    #[error("zoo parameter `{field}` = {value} is invalid: {reason}")]
    InvalidParam {
        /// Dotted path of the knob, e.g. `valve.dead_time` or `statics.chamber_gain[1]`.
        field: String,
        /// The offending value.
        value: f64,
        /// What it must be.
        reason: &'static str,
    },
    /// [`ZooParams::named`] was given a name that is not in [`NAMES`].
    #[error("unknown zoo plant `{name}`; the members are {}", NAMES.join(", "))]
    UnknownName {
        /// The name asked for.
        name: String,
    },
}

/// Valve and pressure dynamics of each chamber: dead time, then a first-order lag.
///
/// `c(t) = sat(u(t − τ_d), 0, p_max)`, `dp/dt = (c − p)/τ` with `τ = tau_fill` while
/// `c > p` and `tau_exhaust` otherwise. The dead time is a ring buffer at 1 kHz, so it is
/// rounded to whole milliseconds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Valve {
    /// Pure dead time τ_d between a command and the valve acting on it, s (0 to 1; rounded
    /// to 1 ms).
    pub dead_time: f64,
    /// Time constant of the pressure lag while filling (command above pressure), s.
    pub tau_fill: f64,
    /// Time constant of the pressure lag while exhausting (command below pressure), s.
    pub tau_exhaust: f64,
}

/// Rate-independent hysteresis between chamber pressure and the pressure the structure
/// feels (Prandtl–Ishlinskii play operators, [`super::hysteresis`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Hysteresis {
    /// Loop width W, kPa: on a slow ramp over the whole range the effective pressure of
    /// the loading and unloading branches differs by W at p_max/2 (and by 4 s(1 − s) W at
    /// s = p/p_max: the loop closes at 0 and p_max). 0 switches hysteresis off. At most
    /// p_max/2.
    pub width: f64,
    /// Number of play operators, 1 to 16 (more: rounder loop corners).
    pub plays: u32,
}

/// The static equilibrium: a rigid link on a universal joint with a telescoping extension
/// (not constant curvature).
///
/// Chamber i sits at `φ_i = phi0_deg + 120°(i − 1)` about Z. Bending vector
/// `b = −bend_gain Σ m_i p̃_i (cos φ_i, sin φ_i)` (away from the pressurised chamber),
/// stiffened as `θ = bend_max tanh(|b|/bend_max)` along `b`; extension
/// `e = ext_gain Σ m_i p̃_i / 3 − ext_coupling θ²`; tip
/// `(0, 0, pivot_height) + (link_length + e)(sin θ cos ψ, sin θ sin ψ, cos θ)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Statics {
    /// Angle φ0 of chamber 1 about Z_A, degrees (chambers 2, 3 at +120°, +240°).
    pub phi0_deg: f64,
    /// Per-chamber gain mismatch m_i (effective area relative to nominal), 1; each 0.5 to 2.
    pub chamber_gain: [f64; 3],
    /// Small-signal bending per kPa of one chamber, rad/kPa.
    pub bend_gain: f64,
    /// Saturation of the bending angle θ (stiffening: θ → bend_max), rad, below π/2.
    pub bend_max: f64,
    /// Extension per kPa of mean (gain-weighted) pressure, mm/kPa.
    pub ext_gain: f64,
    /// Bending–extension coupling: the link shortens by this times θ², mm/rad².
    pub ext_coupling: f64,
    /// Length L of the link from the joint to the tip at zero extension, mm.
    pub link_length: f64,
    /// Height of the universal joint above the base (the frame origin), mm.
    pub pivot_height: f64,
}

/// Second-order mechanics of the generalized coordinates q = (β_x, β_y, e): each follows
/// `q̈ + 2ζω q̇ + ω² q = ω² q_eq` (ω = 2π f_n), integrated exactly over each 1 ms step with
/// the equilibrium held.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Modes {
    /// Natural frequency of the two bending coordinates, Hz (0.1 to 50).
    pub bend_freq: f64,
    /// Damping ratio of the bending coordinates, 1 (0.01 to 5).
    pub bend_zeta: f64,
    /// Natural frequency of the axial coordinate, Hz (0.1 to 50).
    pub axial_freq: f64,
    /// Damping ratio of the axial coordinate, 1 (0.01 to 5).
    pub axial_zeta: f64,
}

/// What the measurement adds: noise, latency, dropouts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sensing {
    /// Standard deviation of the Gaussian tip noise, per axis, mm.
    pub noise: f64,
    /// Standard deviation of the Gaussian pressure-sensor noise, kPa.
    pub pressure_noise: f64,
    /// Tip latency in periods (0 to 10): the tip measured at t_{k+1} is the pose at
    /// t_{k+1−latency}. The pressure reading has none.
    pub latency: u32,
    /// Probability that a sample has no tip (a marker dropout), 0 to 0.5.
    pub dropout: f64,
}

/// Where the output frame's origin is, before the rotation about Z.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Origin {
    /// The base (the actuator frame of docs/conventions.md; the joint is `pivot_height` above).
    Base,
    /// The rest pose (zero pressure): the rest pose measures (0, 0, 0).
    Rest,
    /// The top of the workspace: the equilibrium with every chamber at p_max.
    Top,
    /// A point of the base frame, mm.
    Point([f64; 3]),
}

/// The output frame: `p_out = R_z(rotation) (p_base − origin)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Frame {
    /// The origin of the output frame.
    pub origin: Origin,
    /// Rotation of the coordinates about Z, degrees (positive: counter-clockwise).
    pub rotation_deg: f64,
}

/// Every knob of a zoo plant. Build one with [`ZooParams::named`] and change what you need;
/// [`ZooParams::validate`] (called by [`super::ZooPlant::new`]) checks them all.
///
/// ```
/// use softctl_sim::zoo::ZooParams;
/// let mut p = ZooParams::named("modal").unwrap();
/// p.valve.dead_time = 0.03;
/// assert!(p.validate().is_ok());
/// p.modes.bend_zeta = f64::NAN;
/// assert!(p.validate().unwrap_err().to_string().contains("modes.bend_zeta"));
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ZooParams {
    /// Sample period of [`softctl_core::Plant::step`], s: a whole number of 1 ms steps,
    /// 0.001 to 1.
    pub dt: f64,
    /// Pressure limit, kPa gauge (0 to 241): commands are saturated to it, and the plant's
    /// info reports it.
    pub p_max: f64,
    /// Valve dead time and pressure lag.
    pub valve: Valve,
    /// Pressure hysteresis.
    pub hysteresis: Hysteresis,
    /// The static equilibrium.
    pub statics: Statics,
    /// The modal mechanics.
    pub modes: Modes,
    /// Measurement noise, latency, dropouts.
    pub sensing: Sensing,
    /// The output frame.
    pub frame: Frame,
}

impl Default for ZooParams {
    /// The zoo's common base: a moderately damped, 241 kPa, 50 Hz plant in the base frame
    /// (every member changes some of it, see [`ZooParams::named`]).
    fn default() -> Self {
        Self {
            dt: 0.02,
            p_max: 241.0,
            valve: Valve {
                dead_time: 0.005,
                tau_fill: 0.04,
                tau_exhaust: 0.08,
            },
            hysteresis: Hysteresis {
                width: 0.0,
                plays: 4,
            },
            statics: Statics {
                phi0_deg: 90.0,
                chamber_gain: [1.0, 1.0, 1.0],
                bend_gain: 0.0045,
                bend_max: 0.7,
                ext_gain: 0.16,
                ext_coupling: 20.0,
                link_length: 160.0,
                pivot_height: 30.0,
            },
            modes: Modes {
                bend_freq: 2.5,
                bend_zeta: 0.5,
                axial_freq: 4.0,
                axial_zeta: 0.6,
            },
            sensing: Sensing {
                noise: 0.3,
                pressure_noise: 0.2,
                latency: 1,
                dropout: 0.005,
            },
            frame: Frame {
                origin: Origin::Base,
                rotation_deg: 0.0,
            },
        }
    }
}

fn check(field: &str, value: f64, ok: bool, reason: &'static str) -> Result<(), ZooError> {
    if value.is_finite() && ok {
        Ok(())
    } else {
        Err(ZooError::InvalidParam {
            field: field.to_owned(),
            value,
            reason,
        })
    }
}

fn within(field: &str, value: f64, lo: f64, hi: f64, reason: &'static str) -> Result<(), ZooError> {
    check(field, value, (lo..=hi).contains(&value), reason)
}

impl ZooParams {
    /// The same plant with every random disturbance off: no tip or pressure noise, no
    /// dropouts (latency, frame and dynamics unchanged).
    pub fn noiseless(mut self) -> Self {
        self.sensing.noise = 0.0;
        self.sensing.pressure_noise = 0.0;
        self.sensing.dropout = 0.0;
        self
    }

    /// Inner 1 ms steps per period.
    pub fn steps_per_period(&self) -> usize {
        (self.dt / H).round() as usize
    }

    /// Dead time in 1 ms steps.
    pub fn dead_time_steps(&self) -> usize {
        (self.valve.dead_time / H).round() as usize
    }

    /// Checks every knob; the error names the first bad one by its dotted path.
    pub fn validate(&self) -> Result<(), ZooError> {
        within("dt", self.dt, H, 1.0, "must be 0.001 to 1 s")?;
        let steps = self.dt / H;
        check(
            "dt",
            self.dt,
            (steps - steps.round()).abs() < 1e-6,
            "must be a whole number of 1 ms steps",
        )?;
        check(
            "p_max",
            self.p_max,
            self.p_max > 0.0 && self.p_max <= softctl_core::P_MAX_KPA,
            "must be above 0 and at most 241 kPa",
        )?;
        let v = &self.valve;
        within("valve.dead_time", v.dead_time, 0.0, 1.0, "must be 0 to 1 s")?;
        within(
            "valve.tau_fill",
            v.tau_fill,
            1e-4,
            10.0,
            "must be 1e-4 to 10 s",
        )?;
        within(
            "valve.tau_exhaust",
            v.tau_exhaust,
            1e-4,
            10.0,
            "must be 1e-4 to 10 s",
        )?;
        let h = &self.hysteresis;
        within(
            "hysteresis.width",
            h.width,
            0.0,
            self.p_max / 2.0,
            "must be 0 to p_max/2 kPa",
        )?;
        within(
            "hysteresis.plays",
            f64::from(h.plays),
            1.0,
            16.0,
            "must be 1 to 16",
        )?;
        let s = &self.statics;
        within(
            "statics.phi0_deg",
            s.phi0_deg,
            -360.0,
            360.0,
            "must be an angle in degrees, -360 to 360",
        )?;
        for (i, &m) in s.chamber_gain.iter().enumerate() {
            within(
                &format!("statics.chamber_gain[{i}]"),
                m,
                0.5,
                2.0,
                "must be 0.5 to 2",
            )?;
        }
        check(
            "statics.bend_gain",
            s.bend_gain,
            s.bend_gain > 0.0 && s.bend_gain < 0.1,
            "must be positive and below 0.1 rad/kPa",
        )?;
        check(
            "statics.bend_max",
            s.bend_max,
            s.bend_max > 0.0 && s.bend_max < std::f64::consts::FRAC_PI_2,
            "must be positive and below pi/2 rad",
        )?;
        within(
            "statics.ext_gain",
            s.ext_gain,
            0.0,
            10.0,
            "must be 0 to 10 mm/kPa",
        )?;
        within(
            "statics.ext_coupling",
            s.ext_coupling,
            0.0,
            1e4,
            "must be 0 to 1e4 mm/rad^2",
        )?;
        check(
            "statics.link_length",
            s.link_length,
            s.link_length > 0.0 && s.link_length <= 1e4,
            "must be positive, at most 1e4 mm",
        )?;
        check(
            "statics.ext_coupling",
            s.ext_coupling,
            s.ext_coupling * s.bend_max * s.bend_max < 0.5 * s.link_length,
            "must shorten the link by less than half its length at bend_max",
        )?;
        within(
            "statics.pivot_height",
            s.pivot_height,
            0.0,
            1e4,
            "must be 0 to 1e4 mm",
        )?;
        let m = &self.modes;
        within(
            "modes.bend_freq",
            m.bend_freq,
            0.1,
            50.0,
            "must be 0.1 to 50 Hz",
        )?;
        within(
            "modes.bend_zeta",
            m.bend_zeta,
            0.01,
            5.0,
            "must be 0.01 to 5",
        )?;
        within(
            "modes.axial_freq",
            m.axial_freq,
            0.1,
            50.0,
            "must be 0.1 to 50 Hz",
        )?;
        within(
            "modes.axial_zeta",
            m.axial_zeta,
            0.01,
            5.0,
            "must be 0.01 to 5",
        )?;
        let n = &self.sensing;
        within("sensing.noise", n.noise, 0.0, 100.0, "must be 0 to 100 mm")?;
        within(
            "sensing.pressure_noise",
            n.pressure_noise,
            0.0,
            100.0,
            "must be 0 to 100 kPa",
        )?;
        within(
            "sensing.latency",
            f64::from(n.latency),
            0.0,
            10.0,
            "must be 0 to 10 periods",
        )?;
        within("sensing.dropout", n.dropout, 0.0, 0.5, "must be 0 to 0.5")?;
        if let Origin::Point(o) = self.frame.origin {
            for (i, &x) in o.iter().enumerate() {
                within(
                    &format!("frame.origin.point[{i}]"),
                    x,
                    -1e4,
                    1e4,
                    "must be -1e4 to 1e4 mm",
                )?;
            }
        }
        within(
            "frame.rotation_deg",
            self.frame.rotation_deg,
            -360.0,
            360.0,
            "must be -360 to 360 degrees",
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_valid_and_round_trips() {
        let p = ZooParams::default();
        p.validate().unwrap();
        let text = serde_json::to_string(&p).unwrap();
        let back: ZooParams = serde_json::from_str(&text).unwrap();
        assert_eq!(back, p);
    }

    #[test]
    fn unknown_fields_are_refused() {
        let mut v = serde_json::to_value(ZooParams::default()).unwrap();
        v["valve"]["deadtime"] = serde_json::json!(0.01);
        let e = serde_json::from_value::<ZooParams>(v)
            .unwrap_err()
            .to_string();
        assert!(e.contains("deadtime"), "{e}");
    }

    #[test]
    fn origin_spellings() {
        let o: Origin = serde_json::from_str("\"rest\"").unwrap();
        assert_eq!(o, Origin::Rest);
        let o: Origin = serde_json::from_str("{\"point\":[1,2,3]}").unwrap();
        assert_eq!(o, Origin::Point([1.0, 2.0, 3.0]));
    }

    #[test]
    fn dt_must_be_whole_milliseconds() {
        let p = ZooParams {
            dt: 0.0125,
            ..ZooParams::default()
        };
        let e = p.validate().unwrap_err();
        assert!(matches!(e, ZooError::InvalidParam { ref field, .. } if field == "dt"));
    }
}
