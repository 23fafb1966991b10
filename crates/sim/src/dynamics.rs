//! The continuous plant: lumped mechanics in q = (s, θx, θy) (docs/simulator.md §2) coupled to
//! the n chamber pressures (§3), integrated with classical RK4 (§6).
//!
//! `M q̈ = Σ_i (A_eff p_i − F_i) J_i − ∂U_b/∂q + Q_g − C q̇`, `J_i = (1, −d cos φ_i, −d sin φ_i)`,
//! `Ṗ_i = (n R T / V_i) ṁ_i − n (P_i / V_i) V̇_i`.
//!
//! State layout (6 + 5n values, SI, pressure absolute; 21 for the paper's three bellows),
//! held in a [`State`] of [`MAX_STATE`] values of which the first [`Model::n_state`] are used:
//!
//! | index | symbol | meaning |
//! |---|---|---|
//! | 0..3 | q | s (m), θx, θy (rad) |
//! | 3..6 | q̇ | their rates |
//! | 6..6+3n | ξ_ij | Prony state of bellow i, branch j, at `6 + 3i + j` (m) |
//! | [`Model::w`]..+n | w_i | Bouc-Wen state of bellow i (`w = 6 + 3n`) |
//! | [`Model::p`]..+n | P_i | chamber pressure, Pa absolute (`p = 6 + 4n`) |

use softctl_core::chambers::{Channels, MAX_CHANNELS};

use crate::bellows::{Backbone, bouc_wen_rate};
use crate::kinematics::{Geometry, dsinc_over_th, sinc};
use crate::params::{C_SOUND, G, P_ATM, PerChamber, R_AIR, SimParams, T_AIR};
use crate::pneumatics::{iso6358, port_opening};

/// Number of continuous states of a three-bellows actuator.
pub const N_STATE: usize = state_len(3);
/// Room for the continuous states of the largest actuator (`MAX_CHANNELS` bellows).
pub const MAX_STATE: usize = state_len(MAX_CHANNELS);
/// The continuous state vector (layout in the module doc); entries from
/// [`Model::n_state`] on are unused and stay zero.
pub type State = [f64; MAX_STATE];

/// Index of q in the state.
pub const Q: usize = 0;
/// Index of q̇ in the state.
pub const QD: usize = 3;
/// Index of ξ in the state.
pub const XI: usize = 6;

/// Number of continuous states of an actuator of `n` bellows: 6 + 5n.
pub const fn state_len(n: usize) -> usize {
    6 + 5 * n
}

/// A bellow slot beyond n (never read).
const NO_BELLOW: Backbone = Backbone {
    k0: 0.0,
    e_ke: 0.0,
    l_e: 1.0,
    e_kc: 0.0,
    l_c: 1.0,
};

/// The parameters in the form the right-hand side uses, with the derived constants.
/// Per-bellow quantities hold n values.
#[derive(Debug, Clone)]
pub struct Model {
    /// Kinematic geometry (with the chamber count n).
    pub geometry: Geometry,
    /// n, as a count.
    pub n: usize,
    /// Number of continuous states used, 6 + 5n.
    pub n_state: usize,
    /// Index of the Bouc-Wen states w_i in the state, 6 + 3n.
    pub w: usize,
    /// Index of the chamber pressures P_i in the state, 6 + 4n.
    pub p: usize,
    /// Elastic backbone of each bellow (the first n are used).
    pub backbone: [Backbone; MAX_CHANNELS],
    /// Nominal linear-core stiffness (before aging), N/m.
    pub k0_nominal: PerChamber,
    /// Effective areas, m².
    pub a_eff: PerChamber,
    /// Prony strengths g_j.
    pub g: [f64; 3],
    /// Prony time constants τ_j, s.
    pub tau: [f64; 3],
    /// Hysteresis ratio α_h.
    pub alpha_h: f64,
    /// Bouc-Wen length δ_h, m.
    pub delta_h: f64,
    /// Axial mass, kg.
    pub m_ax: f64,
    /// Bending inertia, kg m².
    pub m_th: f64,
    /// Axial damping c_ax = 2ζ√(K_ax m_ax), N s/m.
    pub c_ax: f64,
    /// Bending damping c_θ = 2ζ√(K_θ m_θ), N m s.
    pub c_th: f64,
    /// Kelvin-Voigt damping η, s.
    pub eta: f64,
    /// n × mean EI, N m² (the bellows' summed bending stiffness).
    pub ei_sum: f64,
    /// m_g g g_sign, N.
    pub weight: f64,
    /// Polytropic exponent.
    pub n_poly: f64,
    /// Supply pressure, Pa abs.
    pub p_supply: f64,
    /// Dead volume of each chamber at zero elongation, m³ (V0 + tube + fittings).
    pub v_dead: PerChamber,
    /// Full-open conductance of each valve, m³/(s Pa).
    pub c_max: PerChamber,
    /// Leak conductance of each path, m³/(s Pa).
    pub c_leak: PerChamber,
    /// Critical ratio of each valve.
    pub b_crit: PerChamber,
    /// Spool overlap.
    pub lap: f64,
    /// Tube transport delay in 1 ms steps, at least 1.
    pub n_delay: usize,
    /// Rest-length offsets of the bellows (drift), m.
    pub e_off: PerChamber,
}

impl Model {
    /// Derives the model from validated parameters; `h` is the integration step, s.
    pub fn new(p: &SimParams, h: f64) -> Self {
        let m = &p.mechanics;
        let q = &p.pneumatics;
        let channels = p.channels();
        let n = channels.get();
        let phi = m.phi_deg.map(f64::to_radians);
        let geometry = Geometry {
            l0: m.l0,
            h_base: m.h_base,
            h_tip: m.h_tip,
            d: m.d,
            cos_phi: phi.map(f64::cos),
            sin_phi: phi.map(f64::sin),
        };
        let backbone = std::array::from_fn(|i| {
            if i < n {
                Backbone {
                    k0: m.k0[i],
                    e_ke: m.e_knee_ext[i],
                    l_e: m.es_ext[i],
                    e_kc: m.e_knee_cmp[i],
                    l_c: m.es_cmp[i],
                }
            } else {
                NO_BELLOW
            }
        });
        let nf = n as f64;
        let mean = |v: &PerChamber| v.iter().sum::<f64>() / nf;
        // instantaneous (unrelaxed) linear stiffness, for the damping reference
        let k_inst = mean(&m.k0) * (1.0 + m.g.iter().sum::<f64>());
        let k_ax = nf * k_inst;
        // Σ_i k d² cos² φ_i = (n/2) k d² for evenly spaced bellows (n ≥ 3); for two, the
        // mean of the stiff (2 k d²) and the free (0) bending direction; 0 for one (d = 0)
        let k_th = (nf / 2.0) * k_inst * m.d * m.d + nf * mean(&m.ei) / m.l0;
        let v_tube = std::f64::consts::PI * (q.d_tube / 2.0).powi(2) * q.l_tube;
        Self {
            geometry,
            n,
            n_state: state_len(n),
            w: XI + 3 * n,
            p: XI + 4 * n,
            backbone,
            k0_nominal: m.k0,
            a_eff: m.a_eff,
            g: m.g,
            tau: m.tau,
            alpha_h: m.alpha_h,
            delta_h: m.delta_h,
            m_ax: m.m_ax,
            m_th: m.m_th,
            c_ax: 2.0 * m.zeta * (k_ax * m.m_ax).sqrt(),
            c_th: 2.0 * m.zeta * (k_th * m.m_th).sqrt(),
            eta: m.eta,
            ei_sum: nf * mean(&m.ei),
            weight: m.m_g * G * m.g_sign,
            n_poly: q.n_poly,
            p_supply: q.p_supply,
            v_dead: q.v0.map(|v0| v0 + v_tube + q.v_fit),
            c_max: q.c_max,
            c_leak: q.c_max.map(|c| c * q.c_leak_rel),
            b_crit: q.b_crit,
            lap: q.lap,
            n_delay: ((q.l_tube / C_SOUND / h).round() as usize).max(1),
            e_off: PerChamber::zeros(channels),
        }
    }

    /// The chamber count n.
    pub fn channels(&self) -> Channels {
        self.geometry.channels()
    }

    /// The state at rest: straight, unpressurised, all memory states zero.
    pub fn rest_state(&self) -> State {
        let mut x = [0.0; MAX_STATE];
        x[self.p..self.p + self.n].fill(P_ATM);
        x
    }

    /// Time derivative of the state for the delayed spool positions `xv` (held over the
    /// step), one per bellow.
    ///
    /// # Panics
    ///
    /// If `xv` holds fewer than n values.
    pub fn rhs(&self, x: &State, xv: &[f64]) -> State {
        let mut dx = [0.0; MAX_STATE];
        softctl_core::with_channels!(self.channels(), N => self.rhs_n::<N>(x, xv, &mut dx));
        dx
    }

    /// [`Model::rhs`] for `N = n` bellows into `dx` (its first 6 + 5N entries, each
    /// written): fixed-size loops, so the three-bellows path is the same unrolled code as
    /// before any other n existed.
    #[inline(always)]
    fn rhs_n<const N: usize>(&self, x: &State, xv: &[f64], dx: &mut State) {
        let (w0, p0) = (XI + 3 * N, XI + 4 * N);
        let xv: &[f64; N] = xv.first_chunk().expect("one spool position per bellow");
        let (cos_phi, sin_phi) = (
            each::<N>(&self.geometry.cos_phi),
            each::<N>(&self.geometry.sin_phi),
        );
        let (e_off, a_eff, v_dead) = (
            each::<N>(&self.e_off),
            each::<N>(&self.a_eff),
            each::<N>(&self.v_dead),
        );
        let (c_max, c_leak, b_crit) = (
            each::<N>(&self.c_max),
            each::<N>(&self.c_leak),
            each::<N>(&self.b_crit),
        );
        let backbone: &[Backbone; N] = self.backbone.first_chunk().expect("N ≤ MAX_CHANNELS");
        let geo = &self.geometry;
        let (s, tx, ty) = (x[Q], x[Q + 1], x[Q + 2]);
        let (sd, txd, tyd) = (x[QD], x[QD + 1], x[QD + 2]);
        let (mut qs, mut qx, mut qy) = (0.0, 0.0, 0.0);
        let ta = self.g;
        for i in 0..N {
            let (c, sn) = (cos_phi[i], sin_phi[i]);
            let bb = &backbone[i];
            // bellow elongation and its rate (exact under constant curvature)
            let e = s - geo.d * (tx * c + ty * sn) - e_off[i];
            let ed = sd - geo.d * (txd * c + tyd * sn);
            let fe = bb.force(e);
            // QLV Prony branches: F_v = Σ_j g_j (f(e) − f(ξ_j)), ξ̇_j = (e − ξ_j)/τ_j
            let mut fv = 0.0;
            for j in 0..3 {
                let xi = x[XI + 3 * i + j];
                fv += ta[j] * (fe - bb.force(xi));
                dx[XI + 3 * i + j] = (e - xi) / self.tau[j];
            }
            // force-proportional Bouc-Wen hysteresis
            let w = x[w0 + i];
            dx[w0 + i] = bouc_wen_rate(w, ed, self.delta_h);
            let fh = self.alpha_h * fe.abs() * w;
            let tension = fe + fv + fh + self.eta * bb.stiffness(e) * ed;
            let p_i = x[p0 + i];
            let net = a_eff[i] * (p_i - P_ATM) - tension;
            // generalised forces through J_i = (1, −d cos φ_i, −d sin φ_i)
            qs += net;
            qx -= geo.d * net * c;
            qy -= geo.d * net * sn;
            // pneumatics: V = V_dead + A e, V̇ = A ė
            let v = v_dead[i] + a_eff[i] * e;
            let vd = a_eff[i] * ed;
            let c_in = c_max[i] * port_opening(xv[i], self.lap) + c_leak[i];
            let c_out = c_max[i] * port_opening(-xv[i], self.lap) + c_leak[i];
            let mdot = iso6358(c_in, b_crit[i], self.p_supply, p_i)
                - iso6358(c_out, b_crit[i], p_i, P_ATM);
            dx[p0 + i] = self.n_poly * R_AIR * T_AIR / v * mdot - self.n_poly * p_i / v * vd;
        }
        // bellow bending energy U_b = (n/2) EI θ² / l
        let l = geo.l0 + s;
        let th2 = tx * tx + ty * ty;
        qx -= self.ei_sum * tx / l;
        qy -= self.ei_sum * ty / l;
        qs += 0.5 * self.ei_sum * th2 / (l * l);
        // gravity Q_g = m_g g ∂z_tip/∂q, z_tip = h_b + l S(θ) + h_t cos θ
        let th = th2.sqrt();
        let sinc_th = sinc(th);
        let dz_dth_over_th = l * dsinc_over_th(th) - geo.h_tip * sinc_th;
        qs += self.weight * sinc_th;
        qx += self.weight * dz_dth_over_th * tx;
        qy += self.weight * dz_dth_over_th * ty;
        // structural damping
        qs -= self.c_ax * sd;
        qx -= self.c_th * txd;
        qy -= self.c_th * tyd;
        dx[Q] = sd;
        dx[Q + 1] = txd;
        dx[Q + 2] = tyd;
        dx[QD] = qs / self.m_ax;
        dx[QD + 1] = qx / self.m_th;
        dx[QD + 2] = qy / self.m_th;
    }

    /// One classical RK4 step of length `h` with the spool positions held (ZOH).
    ///
    /// # Panics
    ///
    /// If `xv` holds fewer than n values.
    pub fn rk4(&self, x: &State, xv: &[f64], h: f64) -> State {
        softctl_core::with_channels!(self.channels(), N => self.rk4_n::<N>(x, xv, h))
    }

    /// [`Model::rk4`] for `N = n` bellows, in place: `k` holds the stage derivative,
    /// `y` the stage state and `out` the running sum k1 + 2 k2 + 2 k3 + k4 (summed in that
    /// order) until it becomes the result.
    fn rk4_n<const N: usize>(&self, x: &State, xv: &[f64], h: f64) -> State {
        let m = state_len(N);
        let (mut k, mut y, mut out) = ([0.0; MAX_STATE], [0.0; MAX_STATE], [0.0; MAX_STATE]);
        self.rhs_n::<N>(x, xv, &mut k);
        for i in 0..m {
            out[i] = k[i];
            y[i] = x[i] + 0.5 * h * k[i];
        }
        self.rhs_n::<N>(&y, xv, &mut k);
        for i in 0..m {
            out[i] += 2.0 * k[i];
            y[i] = x[i] + 0.5 * h * k[i];
        }
        self.rhs_n::<N>(&y, xv, &mut k);
        for i in 0..m {
            out[i] += 2.0 * k[i];
            y[i] = x[i] + h * k[i];
        }
        self.rhs_n::<N>(&y, xv, &mut k);
        for i in 0..m {
            out[i] = x[i] + h / 6.0 * (out[i] + k[i]);
        }
        out
    }
}

/// The n values of a per-bellow quantity as an array of `N = n`.
#[inline]
fn each<const N: usize>(v: &PerChamber) -> &[f64; N] {
    v.as_slice().first_chunk().expect("one value per bellow")
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn model() -> Model {
        Model::new(&SimParams::default(), 1e-3)
    }

    /// Total potential energy of the mechanics with the memory states frozen at zero
    /// hysteresis and relaxed Prony branches: Σ ∫f(e) − Σ A p e + U_b − m g z.
    fn potential(m: &Model, q: &[f64; 3], p_gauge: &[f64]) -> f64 {
        let e = m.geometry.elongations(q);
        let mut u = 0.0;
        for i in 0..m.n {
            // ∫0^e f by Simpson with many panels
            let n = 2000;
            let hh = e[i] / n as f64;
            let mut acc = m.backbone[i].force(0.0) + m.backbone[i].force(e[i]);
            for k in 1..n {
                acc += if k % 2 == 1 { 4.0 } else { 2.0 } * m.backbone[i].force(k as f64 * hh);
            }
            u += acc * hh / 3.0 - m.a_eff[i] * p_gauge[i] * e[i];
        }
        let l = m.geometry.l0 + q[0];
        u += 0.5 * m.ei_sum * (q[1] * q[1] + q[2] * q[2]) / l;
        u - m.weight * m.geometry.tip_pose(q).0.z
    }

    /// M q̈ at rest velocity with relaxed branches (ξ = e), no hysteresis (w = 0), and the
    /// gauge pressures `pg`, against −∂U/∂q by central differences.
    fn check_energy_gradient(m: &Model, q: [f64; 3], pg: &[f64]) {
        let mut x = m.rest_state();
        x[..3].copy_from_slice(&q);
        let e = m.geometry.elongations(&q);
        for i in 0..m.n {
            for j in 0..3 {
                x[XI + 3 * i + j] = e[i];
            }
            x[m.p + i] = P_ATM + pg[i];
        }
        let dx = m.rhs(&x, &[0.0; MAX_CHANNELS]);
        let inertia = [m.m_ax, m.m_th, m.m_th];
        for k in 0..3 {
            let h = 1e-6;
            let (mut qp, mut qm) = (q, q);
            qp[k] += h;
            qm[k] -= h;
            let grad = (potential(m, &qp, pg) - potential(m, &qm, pg)) / (2.0 * h);
            assert_relative_eq!(
                dx[QD + k] * inertia[k],
                -grad,
                max_relative = 1e-5,
                epsilon = 1e-6
            );
        }
    }

    #[test]
    fn generalised_forces_are_minus_the_energy_gradient() {
        // with ξ = e (relaxed branches), w = 0 and q̇ = 0, M q̈ = −∂U/∂q: check by finite differences
        check_energy_gradient(&model(), [0.012, 0.35, -0.2], &[150e3, 40e3, 90e3]);
    }

    #[test]
    fn generalised_forces_are_minus_the_energy_gradient_for_every_chamber_count() {
        for n in 1..=MAX_CHANNELS {
            let c = Channels::new(n).unwrap();
            let m = Model::new(&SimParams::unit_with_channels(2, c), 1e-3);
            assert_eq!(
                (m.n, m.n_state, m.w, m.p),
                (n, 6 + 5 * n, 6 + 3 * n, 6 + 4 * n)
            );
            let pg: Vec<f64> = (0..n).map(|i| 30e3 + 25e3 * i as f64).collect();
            check_energy_gradient(&m, [0.012, 0.35, -0.2], &pg);
        }
    }

    #[test]
    fn closed_chamber_is_polytropic() {
        // valve closed, no leak: P V^n is constant while the bellow moves
        for n in [3, 1, 5] {
            let mut p = SimParams::nominal(Channels::new(n).unwrap());
            p.pneumatics.c_leak_rel = 0.0;
            let m = Model::new(&p, 1e-3);
            let mut x = m.rest_state();
            x[m.p] = P_ATM + 100e3;
            x[QD] = 0.05; // extending at 5 cm/s
            let xv = [0.0; MAX_CHANNELS]; // inside the overlap: both ports shut
            let e = m.geometry.elongations(&[x[Q], x[Q + 1], x[Q + 2]]);
            let ed = m.geometry.elongations(&[x[QD], x[QD + 1], x[QD + 2]]);
            let v = m.v_dead[0] + m.a_eff[0] * e[0];
            let dx = m.rhs(&x, &xv);
            // d/dt(P V^n) = 0  →  Ṗ = −n P V̇ / V
            assert_relative_eq!(
                dx[m.p],
                -m.n_poly * x[m.p] * m.a_eff[0] * ed[0] / v,
                max_relative = 1e-12
            );
        }
    }

    #[test]
    fn the_state_layout_of_three_bellows_is_the_documented_21() {
        let m = model();
        assert_eq!((m.n_state, m.w, m.p), (N_STATE, 15, 18));
        assert_eq!(N_STATE, 21);
    }

    #[test]
    fn tube_delay_is_four_steps_for_1_5_m() {
        assert_eq!(model().n_delay, 4);
    }
}
