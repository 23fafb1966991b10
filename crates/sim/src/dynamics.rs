//! The continuous plant: lumped mechanics in q = (s, θx, θy) (docs/simulator.md §2) coupled to
//! the three chamber pressures (§3), integrated with classical RK4 (§6).
//!
//! `M q̈ = Σ_i (A_eff p_i − F_i) J_i − ∂U_b/∂q + Q_g − C q̇`, `J_i = (1, −d cos φ_i, −d sin φ_i)`,
//! `Ṗ_i = (n R T / V_i) ṁ_i − n (P_i / V_i) V̇_i`.
//!
//! State layout (21 values, SI, pressure absolute):
//!
//! | index | symbol | meaning |
//! |---|---|---|
//! | 0..3 | q | s (m), θx, θy (rad) |
//! | 3..6 | q̇ | their rates |
//! | 6..15 | ξ_ij | Prony state of bellow i, branch j, at `6 + 3i + j` (m) |
//! | 15..18 | w_i | Bouc-Wen state of bellow i |
//! | 18..21 | P_i | chamber pressure, Pa absolute |

use crate::bellows::{Backbone, bouc_wen_rate};
use crate::kinematics::{Geometry, dsinc_over_th, sinc};
use crate::params::{C_SOUND, G, P_ATM, R_AIR, SimParams, T_AIR};
use crate::pneumatics::{iso6358, port_opening};

/// Number of continuous states.
pub const N_STATE: usize = 21;
/// The continuous state vector (layout in the module doc).
pub type State = [f64; N_STATE];

/// Index of q in the state.
pub const Q: usize = 0;
/// Index of q̇ in the state.
pub const QD: usize = 3;
/// Index of ξ in the state.
pub const XI: usize = 6;
/// Index of w in the state.
pub const W: usize = 15;
/// Index of P in the state.
pub const P: usize = 18;

/// The parameters in the form the right-hand side uses, with the derived constants.
#[derive(Debug, Clone)]
pub struct Model {
    /// Kinematic geometry.
    pub geometry: Geometry,
    /// Elastic backbone of each bellow.
    pub backbone: [Backbone; 3],
    /// Nominal linear-core stiffness (before aging), N/m.
    pub k0_nominal: [f64; 3],
    /// Effective areas, m².
    pub a_eff: [f64; 3],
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
    /// 3 × mean EI, N m².
    pub ei3: f64,
    /// m_g g g_sign, N.
    pub weight: f64,
    /// Polytropic exponent.
    pub n_poly: f64,
    /// Supply pressure, Pa abs.
    pub p_supply: f64,
    /// Dead volume of each chamber at zero elongation, m³ (V0 + tube + fittings).
    pub v_dead: [f64; 3],
    /// Full-open conductance of each valve, m³/(s Pa).
    pub c_max: [f64; 3],
    /// Leak conductance of each path, m³/(s Pa).
    pub c_leak: [f64; 3],
    /// Critical ratio of each valve.
    pub b_crit: [f64; 3],
    /// Spool overlap.
    pub lap: f64,
    /// Tube transport delay in 1 ms steps, at least 1.
    pub n_delay: usize,
    /// Rest-length offsets of the bellows (drift), m.
    pub e_off: [f64; 3],
}

impl Model {
    /// Derives the model from validated parameters; `h` is the integration step, s.
    pub fn new(p: &SimParams, h: f64) -> Self {
        let m = &p.mechanics;
        let q = &p.pneumatics;
        let phi = m.phi_deg.map(f64::to_radians);
        let geometry = Geometry {
            l0: m.l0,
            h_base: m.h_base,
            h_tip: m.h_tip,
            d: m.d,
            cos_phi: phi.map(f64::cos),
            sin_phi: phi.map(f64::sin),
        };
        let backbone = std::array::from_fn(|i| Backbone {
            k0: m.k0[i],
            e_ke: m.e_knee_ext[i],
            l_e: m.es_ext[i],
            e_kc: m.e_knee_cmp[i],
            l_c: m.es_cmp[i],
        });
        let mean = |v: &[f64; 3]| (v[0] + v[1] + v[2]) / 3.0;
        // instantaneous (unrelaxed) linear stiffness, for the damping reference
        let k_inst = mean(&m.k0) * (1.0 + m.g.iter().sum::<f64>());
        let k_ax = 3.0 * k_inst;
        let k_th = 1.5 * k_inst * m.d * m.d + 3.0 * mean(&m.ei) / m.l0;
        let v_tube = std::f64::consts::PI * (q.d_tube / 2.0).powi(2) * q.l_tube;
        Self {
            geometry,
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
            ei3: 3.0 * mean(&m.ei),
            weight: m.m_g * G * m.g_sign,
            n_poly: q.n_poly,
            p_supply: q.p_supply,
            v_dead: q.v0.map(|v0| v0 + v_tube + q.v_fit),
            c_max: q.c_max,
            c_leak: q.c_max.map(|c| c * q.c_leak_rel),
            b_crit: q.b_crit,
            lap: q.lap,
            n_delay: ((q.l_tube / C_SOUND / h).round() as usize).max(1),
            e_off: [0.0; 3],
        }
    }

    /// The state at rest: straight, unpressurised, all memory states zero.
    pub fn rest_state(&self) -> State {
        let mut x = [0.0; N_STATE];
        x[P..P + 3].copy_from_slice(&[P_ATM; 3]);
        x
    }

    /// Time derivative of the state for the delayed spool positions `xv` (held over the
    /// step).
    pub fn rhs(&self, x: &State, xv: &[f64; 3]) -> State {
        let mut dx = [0.0; N_STATE];
        let geo = &self.geometry;
        let (s, tx, ty) = (x[Q], x[Q + 1], x[Q + 2]);
        let (sd, txd, tyd) = (x[QD], x[QD + 1], x[QD + 2]);
        let (mut qs, mut qx, mut qy) = (0.0, 0.0, 0.0);
        let ta = self.g;
        for i in 0..3 {
            let (c, sn) = (geo.cos_phi[i], geo.sin_phi[i]);
            let bb = &self.backbone[i];
            // bellow elongation and its rate (exact under constant curvature)
            let e = s - geo.d * (tx * c + ty * sn) - self.e_off[i];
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
            let w = x[W + i];
            dx[W + i] = bouc_wen_rate(w, ed, self.delta_h);
            let fh = self.alpha_h * fe.abs() * w;
            let tension = fe + fv + fh + self.eta * bb.stiffness(e) * ed;
            let p_i = x[P + i];
            let net = self.a_eff[i] * (p_i - P_ATM) - tension;
            // generalised forces through J_i = (1, −d cos φ_i, −d sin φ_i)
            qs += net;
            qx -= geo.d * net * c;
            qy -= geo.d * net * sn;
            // pneumatics: V = V_dead + A e, V̇ = A ė
            let v = self.v_dead[i] + self.a_eff[i] * e;
            let vd = self.a_eff[i] * ed;
            let c_in = self.c_max[i] * port_opening(xv[i], self.lap) + self.c_leak[i];
            let c_out = self.c_max[i] * port_opening(-xv[i], self.lap) + self.c_leak[i];
            let mdot = iso6358(c_in, self.b_crit[i], self.p_supply, p_i)
                - iso6358(c_out, self.b_crit[i], p_i, P_ATM);
            dx[P + i] = self.n_poly * R_AIR * T_AIR / v * mdot - self.n_poly * p_i / v * vd;
        }
        // bellow bending energy U_b = (3/2) EI θ² / l
        let l = geo.l0 + s;
        let th2 = tx * tx + ty * ty;
        qx -= self.ei3 * tx / l;
        qy -= self.ei3 * ty / l;
        qs += 0.5 * self.ei3 * th2 / (l * l);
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
        dx
    }

    /// One classical RK4 step of length `h` with the spool positions held (ZOH).
    pub fn rk4(&self, x: &State, xv: &[f64; 3], h: f64) -> State {
        let k1 = self.rhs(x, xv);
        let k2 = self.rhs(&axpy(x, 0.5 * h, &k1), xv);
        let k3 = self.rhs(&axpy(x, 0.5 * h, &k2), xv);
        let k4 = self.rhs(&axpy(x, h, &k3), xv);
        std::array::from_fn(|i| x[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]))
    }
}

#[inline]
fn axpy(x: &State, a: f64, k: &State) -> State {
    std::array::from_fn(|i| x[i] + a * k[i])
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
    fn potential(m: &Model, q: &[f64; 3], p_gauge: &[f64; 3]) -> f64 {
        let e = m.geometry.elongations(q);
        let mut u = 0.0;
        for i in 0..3 {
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
        u += 0.5 * m.ei3 * (q[1] * q[1] + q[2] * q[2]) / l;
        u - m.weight * m.geometry.tip_pose(q).0.z
    }

    #[test]
    fn generalised_forces_are_minus_the_energy_gradient() {
        // with ξ = e (relaxed branches), w = 0 and q̇ = 0, M q̈ = −∂U/∂q: check by finite differences
        let m = model();
        let q = [0.012, 0.35, -0.2];
        let pg = [150e3, 40e3, 90e3];
        let mut x = m.rest_state();
        x[..3].copy_from_slice(&q);
        let e = m.geometry.elongations(&q);
        for i in 0..3 {
            for j in 0..3 {
                x[XI + 3 * i + j] = e[i];
            }
            x[P + i] = P_ATM + pg[i];
        }
        let dx = m.rhs(&x, &[0.0; 3]);
        let inertia = [m.m_ax, m.m_th, m.m_th];
        for k in 0..3 {
            let h = 1e-6;
            let (mut qp, mut qm) = (q, q);
            qp[k] += h;
            qm[k] -= h;
            let grad = (potential(&m, &qp, &pg) - potential(&m, &qm, &pg)) / (2.0 * h);
            assert_relative_eq!(
                dx[QD + k] * inertia[k],
                -grad,
                max_relative = 1e-5,
                epsilon = 1e-6
            );
        }
    }

    #[test]
    fn closed_chamber_is_polytropic() {
        // valve closed, no leak: P V^n is constant while the bellow moves
        let mut p = SimParams::default();
        p.pneumatics.c_leak_rel = 0.0;
        let m = Model::new(&p, 1e-3);
        let mut x = m.rest_state();
        x[P] = P_ATM + 100e3;
        x[QD] = 0.05; // extending at 5 cm/s
        let xv = [0.0; 3]; // inside the overlap: both ports shut
        let e = m.geometry.elongations(&[x[Q], x[Q + 1], x[Q + 2]]);
        let ed = m.geometry.elongations(&[x[QD], x[QD + 1], x[QD + 2]]);
        let v = m.v_dead[0] + m.a_eff[0] * e[0];
        let dx = m.rhs(&x, &xv);
        // d/dt(P V^n) = 0  →  Ṗ = −n P V̇ / V
        assert_relative_eq!(
            dx[P],
            -m.n_poly * x[P] * m.a_eff[0] * ed[0] / v,
            max_relative = 1e-12
        );
    }

    #[test]
    fn tube_delay_is_four_steps_for_1_5_m() {
        assert_eq!(model().n_delay, 4);
    }
}
