//! The members of the zoo: named knob sets, each stressing the method in another way
//! (docs/zoo.md has the table and the reasons).

use super::params::{Origin, ZooError, ZooParams};

/// The members' names, in the order of docs/zoo.md.
pub const NAMES: &[&str] = &[
    "modal",
    "deadtime",
    "slowvalve",
    "hysteretic",
    "lowpressure",
    "topframe",
    "stiff4hz",
];

impl ZooParams {
    /// The member `name` (one of [`NAMES`]); [`ZooError::UnknownName`] lists the members.
    ///
    /// Each starts from [`ZooParams::default`] and changes what makes it different:
    ///
    /// | member | what differs |
    /// |---|---|
    /// | `modal` | bending ζ 0.12 at 2 Hz, axial ζ 0.2 at 3 Hz; gain mismatch; origin at the rest pose |
    /// | `deadtime` | 60 ms dead time; stiffer (less bending, tighter saturation) and slower (ζ 0.9 at 1.2 Hz); chambers at 30°, 150°, 270° |
    /// | `slowvalve` | pressure lag 150 ms filling, 250 ms exhausting |
    /// | `hysteretic` | hysteresis loop 50 kPa wide (≈19 mm lateral at mid range) |
    /// | `lowpressure` | p_max 120 kPa, gains doubled (same workspace at half the pressure) |
    /// | `topframe` | origin at the top of the workspace, frame rotated 30° about Z, dt 0.01 s |
    /// | `stiff4hz` | bending ζ 0.3 at 4 Hz, axial ζ 0.3 at 5 Hz, strong gain mismatch |
    ///
    /// ```
    /// use softctl_sim::zoo::{NAMES, ZooParams};
    /// for name in NAMES {
    ///     ZooParams::named(name).unwrap().validate().unwrap();
    /// }
    /// assert!(ZooParams::named("nope").unwrap_err().to_string().contains("modal, deadtime"));
    /// ```
    pub fn named(name: &str) -> Result<Self, ZooError> {
        let mut p = Self::default();
        match name {
            "modal" => {
                p.modes.bend_freq = 2.0;
                p.modes.bend_zeta = 0.12;
                p.modes.axial_freq = 3.0;
                p.modes.axial_zeta = 0.2;
                p.statics.chamber_gain = [1.0, 0.96, 1.03];
                p.frame.origin = Origin::Rest;
            }
            "deadtime" => {
                p.valve.dead_time = 0.06;
                p.statics.phi0_deg = 30.0;
                p.statics.bend_gain = 0.0035;
                p.statics.bend_max = 0.6;
                p.modes.bend_freq = 1.2;
                p.modes.bend_zeta = 0.9;
                p.modes.axial_freq = 1.5;
                p.modes.axial_zeta = 0.9;
            }
            "slowvalve" => {
                p.valve.tau_fill = 0.15;
                p.valve.tau_exhaust = 0.25;
                p.statics.chamber_gain = [0.97, 1.0, 1.02];
            }
            "hysteretic" => {
                p.hysteresis.width = 50.0;
                p.modes.bend_zeta = 0.4;
            }
            "lowpressure" => {
                p.p_max = 120.0;
                p.statics.bend_gain = 0.009;
                p.statics.ext_gain = 0.32;
                p.statics.phi0_deg = -90.0;
            }
            "topframe" => {
                p.dt = 0.01;
                p.frame.origin = Origin::Top;
                p.frame.rotation_deg = 30.0;
            }
            "stiff4hz" => {
                p.modes.bend_freq = 4.0;
                p.modes.bend_zeta = 0.3;
                p.modes.axial_freq = 5.0;
                p.modes.axial_zeta = 0.3;
                p.statics.chamber_gain = [1.08, 0.95, 1.0];
            }
            _ => {
                return Err(ZooError::UnknownName {
                    name: name.to_owned(),
                });
            }
        }
        Ok(p)
    }
}
