//! Simulator parameters: the nominal actuator of docs/simulator.md §7, per-unit fabrication
//! scatter (§5), drift (§5), and their validation.
//!
//! The simulator works in SI internally (m, Pa absolute, kg, s); the [`Plant`] interface
//! speaks kPa gauge and mm (docs/conventions.md). Every field documents its unit.
//!
//! [`Plant`]: softctl_core::Plant

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use softctl_core::chambers::{Channels, Pressures};

/// Atmospheric pressure, Pa absolute.
pub const P_ATM: f64 = 101_325.0;
/// Specific gas constant of air, J/(kg K).
pub const R_AIR: f64 = 287.05;
/// Air temperature, K.
pub const T_AIR: f64 = 293.15;
/// ISO 8778 (ANR) reference density, kg/m³.
pub const RHO0: f64 = 1.185;
/// Gravitational acceleration, m/s².
pub const G: f64 = 9.81;
/// Speed of sound used for the tube transport delay, m/s.
pub const C_SOUND: f64 = 343.0;

/// One value per chamber (bellow, valve, sensor), chamber i + 1 at index i: the core's
/// [`Pressures`], which holds any per-chamber quantity on the stack. Serialises as a list of
/// n numbers, so a three-chamber parameter file reads as it always did.
pub type PerChamber = Pressures;

/// Geometry and mechanics of the n bellows and the plates (docs/simulator.md §1, §2).
/// Per-bellow quantities are [`PerChamber`]: `[bellow 1, …, bellow n]`; the chamber count n
/// is their length (that of `phi_deg`), the same for every per-chamber field.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Mechanics {
    /// Free bellow length L0, m.
    pub l0: f64,
    /// Base plate thickness h_b, m.
    pub h_base: f64,
    /// Tip plate thickness h_t, m (the tip point is the top of the tip plate).
    pub h_tip: f64,
    /// Radius d of the circle carrying the bellow axes, m (0 for a single bellows, which
    /// sits on the axis).
    pub d: f64,
    /// Angular positions φ_i of the bellows about Z_A, degrees (bellow 1 on +Y_A; nominally
    /// `90° + (i − 1) 360°/n`).
    pub phi_deg: PerChamber,
    /// Effective pressure area A_eff per bellow, m².
    pub a_eff: PerChamber,
    /// Linear-core axial stiffness k0 per bellow, N/m.
    pub k0: PerChamber,
    /// Extension knee e_ke (folds fully open), m.
    pub e_knee_ext: PerChamber,
    /// Extension stiffening length ℓ_e, m.
    pub es_ext: PerChamber,
    /// Compression knee e_kc (folds touch), m.
    pub e_knee_cmp: PerChamber,
    /// Compression stiffening length ℓ_c, m.
    pub es_cmp: PerChamber,
    /// Bending stiffness EI of one bellow, N m².
    pub ei: PerChamber,
    /// Relative strengths g_j of the quasi-linear-viscoelastic Prony branches, 1.
    pub g: [f64; 3],
    /// Time constants τ_j of the Prony branches, s.
    pub tau: [f64; 3],
    /// Hysteresis force ratio α_h (loading/unloading branches f(1 ± α_h)), 1.
    pub alpha_h: f64,
    /// Bouc-Wen reversal length δ_h, m.
    pub delta_h: f64,
    /// Effective axial mass m_ax, kg.
    pub m_ax: f64,
    /// Effective bending inertia m_θ, kg m².
    pub m_th: f64,
    /// Structural damping ratio ζ (referred to the linear-core stiffness), 1.
    pub zeta: f64,
    /// Stiffness-proportional (Kelvin-Voigt) bellow damping η, s.
    pub eta: f64,
    /// Mass acting at the tip for gravity m_g, kg.
    pub m_g: f64,
    /// +1: the actuator hangs (gravity along +Z_A, tip down); −1: it stands upright.
    pub g_sign: f64,
}

/// Chambers, tubes and proportional valves (docs/simulator.md §3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pneumatics {
    /// Polytropic exponent n, 1.
    pub n_poly: f64,
    /// Supply pressure P_s, Pa absolute.
    pub p_supply: f64,
    /// Bellow inner volume at zero elongation V0, m³.
    pub v0: PerChamber,
    /// Tube length, m (sets the tube volume and the transport delay L/c).
    pub l_tube: f64,
    /// Tube inner diameter, m.
    pub d_tube: f64,
    /// Fittings and valve dead volume, m³.
    pub v_fit: f64,
    /// Sonic conductance C of the fully open valve, m³/(s Pa), per valve.
    pub c_max: PerChamber,
    /// Critical pressure ratio b of each valve, 1.
    pub b_crit: PerChamber,
    /// Centre-position leakage of each path, relative to C_max, 1.
    pub c_leak_rel: f64,
    /// Spool overlap x_lap (normalised spool position), 1.
    pub lap: f64,
    /// Spool first-order time constant τ_v, s.
    pub tau_v: f64,
    /// Spool null offset of each valve (normalised), 1.
    pub null_off: PerChamber,
}

/// The SDE5-like pressure sensors and the 1 kHz inner PI loop (docs/simulator.md §3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PressureLoop {
    /// Sensor noise standard deviation σ_p, Pa.
    pub sens_sigma: f64,
    /// Sensor offset b_s of each sensor, Pa.
    pub sens_off: PerChamber,
    /// Sensor gain (1 + ε_g) of each sensor, 1.
    pub sens_gain: PerChamber,
    /// Proportional gain K_p, 1/Pa (normalised spool per Pa of error).
    pub kp: f64,
    /// Integral gain K_i, 1/(Pa s).
    pub ki: f64,
}

/// The OptiTrack-like motion capture (docs/simulator.md §4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Mocap {
    /// Marker noise σ_m per marker and axis, m.
    pub sigma: f64,
    /// Delay from exposure to delivery, s.
    pub latency: f64,
    /// i.i.d. per-marker per-frame dropout probability, 1.
    pub drop: f64,
    /// Occlusion bursts per tip marker, 1/s.
    pub occ_rate: f64,
    /// Mean occlusion burst length, s (geometric).
    pub occ_len: f64,
    /// Radius of the marker circle on both plates, m.
    pub r_marker: f64,
    /// Height of the tip markers above the tip plate's top face, m.
    pub tip_marker_height: f64,
    /// Placement error of each base marker `[marker][axis]`, m (drawn per unit).
    pub base_marker_error: [[f64; 3]; 3],
    /// Placement error of each tip marker `[marker][axis]`, m (drawn per unit).
    pub tip_marker_error: [[f64; 3]; 3],
}

/// Slow drift (docs/simulator.md §5); all zero, i.e. off, by default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Drift {
    /// Aging amplitude a_age in k0(t) = k0 (1 − a_age ln(1 + t/t_age)), 1.
    pub a_age: f64,
    /// Aging time scale t_age, s.
    pub t_age: f64,
    /// Stationary standard deviation of each bellow's rest-length wander, m.
    pub wander_sigma: f64,
    /// Ornstein-Uhlenbeck time constant of the wander, s.
    pub wander_tau: f64,
}

/// All parameters of one simulated actuator ("unit").
///
/// `SimParams::default()` is the nominal actuator of docs/simulator.md §7 with ideally placed
/// markers: three bellows. [`SimParams::nominal`] is the same actuator with n bellows evenly
/// spaced on the circle of radius d; [`SimParams::unit`] and
/// [`SimParams::unit_with_channels`] fabricate unit `k` with the scatter of §5.
///
/// ```
/// use softctl_core::chambers::Channels;
/// use softctl_sim::SimParams;
/// let nominal = SimParams::default();
/// nominal.validate().unwrap();
/// let unit3 = SimParams::unit(3);
/// assert_ne!(nominal.mechanics.k0, unit3.mechanics.k0);
/// assert_eq!(SimParams::unit(0), nominal);
/// // six bellows, 60° apart from +Y on
/// let six = SimParams::unit_with_channels(3, Channels::new(6).unwrap());
/// assert_eq!(six.channels().get(), 6);
/// assert_eq!(SimParams::nominal(Channels::new(6).unwrap()).mechanics.phi_deg[1], 150.0);
/// six.validate().unwrap();
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimParams {
    /// Bellows, plates, inertia, damping, gravity.
    pub mechanics: Mechanics,
    /// Chambers, tubes, valves.
    pub pneumatics: Pneumatics,
    /// Sensors and the inner pressure loop.
    pub pressure_loop: PressureLoop,
    /// Motion capture.
    pub mocap: Mocap,
    /// Slow drift (off by default).
    pub drift: Drift,
}

impl Default for SimParams {
    /// The paper's actuator: [`SimParams::nominal`] with three bellows.
    fn default() -> Self {
        Self::nominal(Channels::THREE)
    }
}

/// The nominal angles of n evenly spaced bellows, degrees: `90° + (i − 1) 360°/n`
/// (bellow 1 on +Y; 90°, 210°, 330° for n = 3).
pub fn evenly_spaced_deg(channels: Channels) -> PerChamber {
    let n = channels.get() as f64;
    PerChamber::from_fn(channels, |i| 90.0 + i as f64 * 360.0 / n)
}

/// A parameter outside its physical range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("simulator parameter `{name}` = {value} is invalid: {reason}")]
pub struct InvalidParam {
    /// Dotted path of the field, e.g. `mechanics.k0[1]`.
    pub name: String,
    /// The offending value.
    pub value: f64,
    /// What it must be.
    pub reason: &'static str,
}

impl SimParams {
    /// The nominal actuator of docs/simulator.md §7 with `channels` = n bellows, each the
    /// paper's bellow with its own valve, tube and sensor, at the angles of
    /// [`evenly_spaced_deg`] on the circle of radius d = 20 mm. The plates, masses, damping
    /// ratio, tube length and motion capture are those of the three-bellows actuator.
    ///
    /// A single bellows (n = 1) sits on the axis (d = 0): it only extends. Two (n = 2) face
    /// each other across the axis on ±Y and bend the actuator in the y-z plane only. More
    /// than three bellows of the paper's size would not fit on a 20 mm circle; the model
    /// does not check the packing (set d for a buildable design).
    pub fn nominal(channels: Channels) -> Self {
        let each = |v: f64| PerChamber::repeat(channels, v);
        Self {
            mechanics: Mechanics {
                l0: 0.176,
                h_base: 0.010,
                h_tip: 0.010,
                d: if channels.get() == 1 { 0.0 } else { 0.020 },
                phi_deg: evenly_spaced_deg(channels),
                a_eff: each(5.3e-4),
                k0: each(1881.0),
                e_knee_ext: each(0.030),
                es_ext: each(0.008),
                e_knee_cmp: each(0.030),
                es_cmp: each(0.008),
                ei: each(0.008),
                g: [0.50, 0.08, 0.05],
                tau: [0.18, 10.0, 100.0],
                alpha_h: 0.17,
                delta_h: 0.0015,
                m_ax: 0.065,
                m_th: 6.5e-4,
                zeta: 0.30,
                eta: 0.003,
                m_g: 0.08,
                g_sign: 1.0,
            },
            pneumatics: Pneumatics {
                n_poly: 1.2,
                p_supply: 6.0e5,
                v0: each(80e-6),
                l_tube: 1.5,
                d_tube: 0.004,
                v_fit: 2e-6,
                c_max: each(3.8e-9),
                b_crit: each(0.35),
                c_leak_rel: 0.01,
                lap: 0.02,
                tau_v: 0.0016,
                null_off: each(0.0),
            },
            pressure_loop: PressureLoop {
                sens_sigma: 500.0,
                sens_off: each(0.0),
                sens_gain: each(1.0),
                kp: 2.0e-5,
                ki: 1.0e-4,
            },
            mocap: Mocap {
                sigma: 0.15e-3,
                latency: 0.008,
                drop: 0.002,
                occ_rate: 1.0 / 120.0,
                occ_len: 0.10,
                r_marker: 0.035,
                tip_marker_height: 0.006,
                base_marker_error: [[0.0; 3]; 3],
                tip_marker_error: [[0.0; 3]; 3],
            },
            drift: Drift {
                a_age: 0.0,
                t_age: 600.0,
                wander_sigma: 0.0,
                wander_tau: 120.0,
            },
        }
    }

    /// The chamber count n: the length of the per-chamber fields (that of
    /// `mechanics.phi_deg`; [`SimParams::validate`] checks that the others agree).
    pub fn channels(&self) -> Channels {
        self.mechanics.phi_deg.channels()
    }

    /// Fabricates three-bellows unit `n`: unit 0 is the nominal actuator; every other `n`
    /// draws the per-unit scatter of docs/simulator.md §5 (lognormal multipliers, "global ×
    /// per-bellow" where the table says so) from a ChaCha8 stream seeded with `n`.
    ///
    /// Sensor offsets/gains, null offsets and critical ratios are drawn per valve or sensor
    /// (the prototype shares one per unit; three separate parts differ in reality). Marker
    /// placement errors are drawn per marker, N(0, 0.5 mm) on each axis.
    ///
    /// The same as `SimParams::unit_with_channels(n, Channels::THREE)`.
    pub fn unit(n: u64) -> Self {
        Self::unit_with_channels(n, Channels::THREE)
    }

    /// Fabricates unit `unit` of the n-bellows actuator ([`SimParams::nominal`]); unit 0 is
    /// the nominal one.
    ///
    /// The stream is drawn as for three bellows first, in the same order: a bellow beyond
    /// n (for n < 3) draws its values and drops them. Bellows 4 to n then draw theirs, each
    /// in the order of §5's table, with the global factors of the first pass. So every
    /// number of a three-bellows unit is the same as [`SimParams::unit`]'s always was, and
    /// unit k shares its plates, masses, tube and markers (and its first bellows) across n.
    pub fn unit_with_channels(unit: u64, channels: Channels) -> Self {
        let mut p = Self::nominal(channels);
        if unit == 0 {
            return p;
        }
        let n = channels.get();
        let mut rng =
            ChaCha8Rng::seed_from_u64(0x5eed_0fa1_u64 ^ unit.wrapping_mul(0x9e37_79b9_7f4a_7c15));
        let mut normal = move || -> f64 { StandardNormal.sample(&mut rng) };
        let mul = |sigma: f64, normal: &mut dyn FnMut() -> f64| (sigma * normal()).exp();
        // global factor × per-bellow factor for bellows 1..=3 (the three-bellows draws);
        // returns the global factor for the bellows beyond the third
        let global_and_each =
            |v: &mut PerChamber, sg: f64, sb: f64, normal: &mut dyn FnMut() -> f64| -> f64 {
                let g = (sg * normal()).exp();
                for i in 0..3 {
                    let f = g * if sb > 0.0 { (sb * normal()).exp() } else { 1.0 };
                    if i < v.len() {
                        v[i] *= f;
                    }
                }
                g
            };
        let m = &mut p.mechanics;
        let g_k0 = global_and_each(&mut m.k0, 0.12, 0.06, &mut normal);
        let g_ke = global_and_each(&mut m.e_knee_ext, 0.10, 0.04, &mut normal);
        let g_le = global_and_each(&mut m.es_ext, 0.10, 0.0, &mut normal);
        let g_lc = global_and_each(&mut m.es_cmp, 0.10, 0.0, &mut normal);
        let g_kc = global_and_each(&mut m.e_knee_cmp, 0.10, 0.0, &mut normal);
        let g_ei = global_and_each(&mut m.ei, 0.20, 0.05, &mut normal);
        let g_a = global_and_each(&mut m.a_eff, 0.04, 0.02, &mut normal);
        m.d *= mul(0.03, &mut normal);
        m.l0 += 0.002 * normal();
        for i in 0..3 {
            let dphi = 2.0 * normal();
            if i < n {
                m.phi_deg[i] += dphi;
            }
        }
        for x in m.g.iter_mut().chain(m.tau.iter_mut()) {
            *x *= mul(0.25, &mut normal);
        }
        m.alpha_h *= mul(0.30, &mut normal);
        m.delta_h *= mul(0.20, &mut normal);
        m.m_ax *= mul(0.10, &mut normal);
        m.m_th *= mul(0.10, &mut normal);
        m.zeta *= mul(0.30, &mut normal);
        m.eta *= mul(0.30, &mut normal);
        // valve, tube and sensor of chamber i: drawn whether or not it exists
        let valve = |q: &mut Pneumatics, i: usize, normal: &mut dyn FnMut() -> f64| {
            let v0 = mul(0.05, normal);
            let c = mul(0.10, normal);
            let db = 0.03 * normal();
            let du = 0.01 * normal();
            if i < n {
                q.v0[i] *= v0;
                q.c_max[i] *= c;
                q.b_crit[i] = (q.b_crit[i] + db).clamp(0.2, 0.5);
                q.null_off[i] += du;
            }
        };
        let sensor = |s: &mut PressureLoop, i: usize, normal: &mut dyn FnMut() -> f64| {
            let off = 2000.0 * normal();
            let gain = 1.0 + 0.01 * normal();
            if i < n {
                s.sens_off[i] += off;
                s.sens_gain[i] *= gain;
            }
        };
        for i in 0..3 {
            valve(&mut p.pneumatics, i, &mut normal);
        }
        p.pneumatics.l_tube *= mul(0.15, &mut normal);
        for i in 0..3 {
            sensor(&mut p.pressure_loop, i, &mut normal);
        }
        let mc = &mut p.mocap;
        for e in mc
            .base_marker_error
            .iter_mut()
            .chain(mc.tip_marker_error.iter_mut())
        {
            for x in e.iter_mut() {
                *x = 0.5e-3 * normal();
            }
        }
        // bellows 4..=n, after every three-bellows draw
        for i in 3..n {
            let m = &mut p.mechanics;
            m.k0[i] *= g_k0 * mul(0.06, &mut normal);
            m.e_knee_ext[i] *= g_ke * mul(0.04, &mut normal);
            m.es_ext[i] *= g_le;
            m.es_cmp[i] *= g_lc;
            m.e_knee_cmp[i] *= g_kc;
            m.ei[i] *= g_ei * mul(0.05, &mut normal);
            m.a_eff[i] *= g_a * mul(0.02, &mut normal);
            m.phi_deg[i] += 2.0 * normal();
            valve(&mut p.pneumatics, i, &mut normal);
            sensor(&mut p.pressure_loop, i, &mut normal);
        }
        p
    }

    /// The same actuator with every random disturbance switched off: no sensor noise, no
    /// marker noise, no dropouts or occlusions. Used by the physics tests and the
    /// comparison against the prototype.
    pub fn noiseless(mut self) -> Self {
        self.pressure_loop.sens_sigma = 0.0;
        self.mocap.sigma = 0.0;
        self.mocap.drop = 0.0;
        self.mocap.occ_rate = 0.0;
        self.drift.wander_sigma = 0.0;
        self
    }

    /// Checks every parameter against its physical range.
    pub fn validate(&self) -> Result<(), InvalidParam> {
        let m = &self.mechanics;
        let q = &self.pneumatics;
        let s = &self.pressure_loop;
        let c = &self.mocap;
        let d = &self.drift;
        fn check(
            name: &str,
            value: f64,
            ok: bool,
            reason: &'static str,
        ) -> Result<(), InvalidParam> {
            if value.is_finite() && ok {
                Ok(())
            } else {
                Err(InvalidParam {
                    name: name.to_owned(),
                    value,
                    reason,
                })
            }
        }
        let pos = |name: &str, v: f64| check(name, v, v > 0.0, "must be positive");
        let nonneg = |name: &str, v: f64| check(name, v, v >= 0.0, "must be zero or positive");
        let pos_each = |name: &str, v: &[f64]| -> Result<(), InvalidParam> {
            for (i, &x) in v.iter().enumerate() {
                pos(&format!("{name}[{i}]"), x)?;
            }
            Ok(())
        };
        // every per-chamber field has one value per chamber: as many as phi_deg
        let n = self.channels().get();
        for (name, v) in [
            ("mechanics.a_eff", &m.a_eff),
            ("mechanics.k0", &m.k0),
            ("mechanics.e_knee_ext", &m.e_knee_ext),
            ("mechanics.es_ext", &m.es_ext),
            ("mechanics.e_knee_cmp", &m.e_knee_cmp),
            ("mechanics.es_cmp", &m.es_cmp),
            ("mechanics.ei", &m.ei),
            ("pneumatics.v0", &q.v0),
            ("pneumatics.c_max", &q.c_max),
            ("pneumatics.b_crit", &q.b_crit),
            ("pneumatics.null_off", &q.null_off),
            ("pressure_loop.sens_off", &s.sens_off),
            ("pressure_loop.sens_gain", &s.sens_gain),
        ] {
            if v.len() != n {
                return Err(InvalidParam {
                    name: name.to_owned(),
                    value: v.len() as f64,
                    reason: "must have one value per chamber (as many as mechanics.phi_deg)",
                });
            }
        }
        pos("mechanics.l0", m.l0)?;
        nonneg("mechanics.h_base", m.h_base)?;
        nonneg("mechanics.h_tip", m.h_tip)?;
        if n == 1 {
            check(
                "mechanics.d",
                m.d,
                m.d == 0.0,
                "must be 0: a single bellows sits on the axis",
            )?;
        } else {
            pos("mechanics.d", m.d)?;
        }
        for (i, &x) in m.phi_deg.iter().enumerate() {
            check(
                &format!("mechanics.phi_deg[{i}]"),
                x,
                (-360.0..=720.0).contains(&x),
                "must be an angle in degrees",
            )?;
        }
        let (ci, si) = (
            m.phi_deg.map(|a| a.to_radians().cos()),
            m.phi_deg.map(|a| a.to_radians().sin()),
        );
        if n == 2 {
            // the inverse map and the planar bending assume two bellows facing each other
            let facing = ci[0] * ci[1] + si[0] * si[1];
            check(
                "mechanics.phi_deg",
                facing,
                facing < -(30f64.to_radians().cos()),
                "two bellows must face each other across the axis (180° ± 30° apart)",
            )?;
        } else if n >= 3 {
            // the bending map needs the bellows spread around the axis: the smaller
            // eigenvalue of Σ u_i u_iᵀ (u_i = (cos φ_i, sin φ_i)) per bellow is 1/2 when they
            // are evenly spaced and 0 when they are collinear
            let (a, b, c) = (ci.dot(&ci), ci.dot(&si), si.dot(&si));
            let spread = (0.5 * (a + c) - (0.25 * (a - c).powi(2) + b * b).sqrt()) / n as f64;
            check(
                "mechanics.phi_deg",
                spread,
                spread > 0.1,
                "bellows must be spread around the axis",
            )?;
        }
        pos_each("mechanics.a_eff", m.a_eff.as_slice())?;
        pos_each("mechanics.k0", m.k0.as_slice())?;
        pos_each("mechanics.e_knee_ext", m.e_knee_ext.as_slice())?;
        pos_each("mechanics.es_ext", m.es_ext.as_slice())?;
        pos_each("mechanics.e_knee_cmp", m.e_knee_cmp.as_slice())?;
        pos_each("mechanics.es_cmp", m.es_cmp.as_slice())?;
        pos_each("mechanics.ei", m.ei.as_slice())?;
        for (i, &x) in m.g.iter().enumerate() {
            nonneg(&format!("mechanics.g[{i}]"), x)?;
        }
        pos_each("mechanics.tau", &m.tau)?;
        check(
            "mechanics.alpha_h",
            m.alpha_h,
            (0.0..1.0).contains(&m.alpha_h),
            "must be in [0, 1)",
        )?;
        pos("mechanics.delta_h", m.delta_h)?;
        pos("mechanics.m_ax", m.m_ax)?;
        pos("mechanics.m_th", m.m_th)?;
        nonneg("mechanics.zeta", m.zeta)?;
        nonneg("mechanics.eta", m.eta)?;
        nonneg("mechanics.m_g", m.m_g)?;
        check(
            "mechanics.g_sign",
            m.g_sign,
            m.g_sign.abs() <= 1.0,
            "must be in [-1, 1]",
        )?;
        check(
            "pneumatics.n_poly",
            q.n_poly,
            (1.0..=1.4).contains(&q.n_poly),
            "must be in [1, 1.4]",
        )?;
        check(
            "pneumatics.p_supply",
            q.p_supply,
            q.p_supply > P_ATM + 241e3,
            "must exceed atmosphere + 241 kPa",
        )?;
        pos_each("pneumatics.v0", q.v0.as_slice())?;
        pos("pneumatics.l_tube", q.l_tube)?;
        pos("pneumatics.d_tube", q.d_tube)?;
        nonneg("pneumatics.v_fit", q.v_fit)?;
        pos_each("pneumatics.c_max", q.c_max.as_slice())?;
        for (i, &b) in q.b_crit.iter().enumerate() {
            check(
                &format!("pneumatics.b_crit[{i}]"),
                b,
                b > 0.0 && b < 0.99,
                "must be in (0, 0.99)",
            )?;
        }
        check(
            "pneumatics.c_leak_rel",
            q.c_leak_rel,
            (0.0..1.0).contains(&q.c_leak_rel),
            "must be in [0, 1)",
        )?;
        check(
            "pneumatics.lap",
            q.lap,
            (0.0..0.5).contains(&q.lap),
            "must be in [0, 0.5)",
        )?;
        pos("pneumatics.tau_v", q.tau_v)?;
        for (i, &x) in q.null_off.iter().enumerate() {
            check(
                &format!("pneumatics.null_off[{i}]"),
                x,
                x.abs() < 0.5,
                "must be in (-0.5, 0.5)",
            )?;
        }
        nonneg("pressure_loop.sens_sigma", s.sens_sigma)?;
        for i in 0..n {
            check(
                &format!("pressure_loop.sens_off[{i}]"),
                s.sens_off[i],
                s.sens_off[i].abs() < 50e3,
                "must be below 50 kPa",
            )?;
            pos(&format!("pressure_loop.sens_gain[{i}]"), s.sens_gain[i])?;
        }
        pos("pressure_loop.kp", s.kp)?;
        nonneg("pressure_loop.ki", s.ki)?;
        nonneg("mocap.sigma", c.sigma)?;
        check(
            "mocap.latency",
            c.latency,
            (0.0..1.0).contains(&c.latency),
            "must be in [0, 1) s",
        )?;
        check(
            "mocap.drop",
            c.drop,
            (0.0..=1.0).contains(&c.drop),
            "must be a probability",
        )?;
        nonneg("mocap.occ_rate", c.occ_rate)?;
        check(
            "mocap.occ_len",
            c.occ_len,
            c.occ_len >= 0.02,
            "must be at least one frame (0.02 s)",
        )?;
        pos("mocap.r_marker", c.r_marker)?;
        nonneg("mocap.tip_marker_height", c.tip_marker_height)?;
        for (i, e) in c
            .base_marker_error
            .iter()
            .chain(c.tip_marker_error.iter())
            .enumerate()
        {
            for &x in e {
                check(
                    &format!("mocap.marker_error[{i}]"),
                    x,
                    x.abs() < 0.5 * c.r_marker,
                    "must be small against the marker radius",
                )?;
            }
        }
        check(
            "drift.a_age",
            d.a_age,
            (0.0..0.5).contains(&d.a_age),
            "must be in [0, 0.5)",
        )?;
        pos("drift.t_age", d.t_age)?;
        nonneg("drift.wander_sigma", d.wander_sigma)?;
        pos("drift.wander_tau", d.wander_tau)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nominal_is_valid_and_units_are_valid() {
        SimParams::default().validate().unwrap();
        for n in 1..40 {
            SimParams::unit(n)
                .validate()
                .unwrap_or_else(|e| panic!("unit {n}: {e}"));
        }
    }

    #[test]
    fn units_scatter_within_tolerance() {
        // k0: 12 % global x 6 % per bellow, so log(k0/k0_nom) has sd sqrt(.12²+.06²) = 0.134
        let logs: Vec<f64> = (1..=400)
            .flat_map(|n| SimParams::unit(n).mechanics.k0.as_slice().to_vec())
            .map(|k| (k / 1881.0).ln())
            .collect();
        let mean = logs.iter().sum::<f64>() / logs.len() as f64;
        let sd = (logs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / logs.len() as f64).sqrt();
        assert!(mean.abs() < 0.03, "mean {mean}");
        assert!((sd - 0.134).abs() < 0.02, "sd {sd}");
        assert_ne!(SimParams::unit(1), SimParams::unit(2));
        assert_eq!(SimParams::unit(7), SimParams::unit(7));
    }

    #[test]
    fn validate_names_the_field() {
        let mut p = SimParams::default();
        p.mechanics.k0[1] = -3.0;
        let e = p.validate().unwrap_err();
        assert_eq!(e.name, "mechanics.k0[1]");
        let mut p = SimParams::default();
        p.mocap.drop = f64::NAN;
        assert_eq!(p.validate().unwrap_err().name, "mocap.drop");
    }

    #[test]
    fn every_chamber_count_has_a_valid_nominal_with_evenly_spaced_bellows() {
        for n in 1..=softctl_core::chambers::MAX_CHANNELS {
            let c = Channels::new(n).unwrap();
            let p = SimParams::nominal(c);
            p.validate().unwrap_or_else(|e| panic!("n = {n}: {e}"));
            assert_eq!(p.channels(), c);
            assert_eq!(p.pneumatics.v0.len(), n);
            for (i, &phi) in p.mechanics.phi_deg.iter().enumerate() {
                assert!((phi - (90.0 + 360.0 * i as f64 / n as f64)).abs() < 1e-12);
            }
            let d: f64 = if n == 1 { 0.0 } else { 0.020 };
            assert_eq!(p.mechanics.d.to_bits(), d.to_bits());
        }
        assert_eq!(SimParams::nominal(Channels::THREE), SimParams::default());
        assert_eq!(
            SimParams::default().mechanics.phi_deg.as_slice(),
            &[90.0, 210.0, 330.0]
        );
    }

    #[test]
    fn chamber_counts_must_agree_and_suit_the_geometry() {
        // a per-chamber field of another length than phi_deg
        let mut p = SimParams::default();
        p.pneumatics.c_max = PerChamber::from_slice(&[3.8e-9; 4]).unwrap();
        let e = p.validate().unwrap_err();
        assert_eq!((e.name.as_str(), e.value), ("pneumatics.c_max", 4.0));
        // a single bellows off the axis
        let mut p = SimParams::nominal(Channels::new(1).unwrap());
        p.mechanics.d = 0.01;
        assert_eq!(p.validate().unwrap_err().name, "mechanics.d");
        // two bellows side by side instead of facing each other
        let mut p = SimParams::nominal(Channels::new(2).unwrap());
        p.mechanics.phi_deg[1] = 150.0;
        assert_eq!(p.validate().unwrap_err().name, "mechanics.phi_deg");
        // four bellows bunched on one line
        let mut p = SimParams::nominal(Channels::new(4).unwrap());
        p.mechanics.phi_deg = PerChamber::from_slice(&[0.0, 2.0, 180.0, 182.0]).unwrap();
        assert_eq!(p.validate().unwrap_err().name, "mechanics.phi_deg");
        // a six-bellows file reads back, and a three-bellows file is a list of three
        let six = SimParams::unit_with_channels(4, Channels::new(6).unwrap());
        let back: SimParams = serde_json::from_str(&serde_json::to_string(&six).unwrap()).unwrap();
        assert_eq!(back, six);
        let text = serde_json::to_string(&SimParams::default()).unwrap();
        assert!(text.contains("\"phi_deg\":[90.0,210.0,330.0]"), "{text}");
    }

    #[test]
    fn serde_round_trip_and_unknown_fields() {
        let p = SimParams::unit(5);
        let text = serde_json::to_string(&p).unwrap();
        let back: SimParams = serde_json::from_str(&text).unwrap();
        assert_eq!(p, back);
        let bad = text.replacen("\"k0\"", "\"k_zero\"", 1);
        assert!(serde_json::from_str::<SimParams>(&bad).is_err());
    }
}
