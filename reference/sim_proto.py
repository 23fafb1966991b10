#!/usr/bin/env python3
# softctl: the numerical reference prototype of the simulated actuator (numpy only).
# Origin: copied unchanged, below this note, from the prototype that accompanied the
# simulator specification (shared/sim/proto.py outside this repository). docs/simulator.md
# restates the physics it implements; reference/sim_steps.py imports it to regenerate
# crates/sim/tests/fixtures/proto_steps.csv. Do not edit it to match the Rust simulator:
# it is the reference the Rust simulator is held to.
"""
Prototype simulator of a 3-bellow TPU soft pneumatic actuator (Kumar & Barth style).
Physics: constant-curvature kinematics, lumped (s, theta_x, theta_y) mechanics with
nonlinear (linear-core + exponential-knee) bellow springs, quasi-linear-viscoelastic Prony
branches (creep), force-proportional
Bouc-Wen rate-independent hysteresis, polytropic chamber pressure dynamics, ISO 6358
valve flow (Festo MPYE-5-M5-like), tube transport delay + volume, 1 kHz PI pressure
loop with SDE5-like sensor, OptiTrack-like 50 Hz marker measurement.

All arrays carry a leading batch dimension B (independent "fabricated units"/variants),
so many parameter sets can be simulated at the cost of one.

Usage:  python proto.py [T=500]    -> 500 s staircase validation (fits, extents, residual pole)
        step tests: t_steps.py ; modes: t_modes.py ; numerics/timing: t_num.py ; batches: run_batch.py
"""
import numpy as np
import time
import json
import sys

PATM = 101325.0
R_AIR = 287.05
T_AIR = 293.15
RHO0 = 1.185        # ISO 8778 ANR density [kg/m^3]
T0 = 293.15
KPA = 1000.0
P_MAX_G = 241e3     # 35 psi gauge


# ----------------------------------------------------------------------------------
# parameters
# ----------------------------------------------------------------------------------
NOMINAL = dict(
    # geometry
    L0=0.176,          # free bellow length [m]
    h_base=0.010,      # base plate thickness [m]
    h_tip=0.010,       # tip plate thickness [m] (tip point = top of tip plate)
    d=0.020,           # chamber-axis offset radius [m]
    phi_deg=(90.0, 210.0, 330.0),
    A_eff=5.3e-4,      # effective pressure area per bellow [m^2] (D_eff ~ 26 mm)
    # bellow axial spring: linear core + exponential stiffening past knees
    k0=1881.0,         # linear-core axial stiffness per bellow [N/m]
    e_knee_ext=0.030,  # extension beyond which folds are ~fully open [m]
    es_ext=0.008,      # exponential stiffening length, extension [m]
    e_knee_cmp=0.030,  # compression beyond which folds contact [m]
    es_cmp=0.008,      # stiffening length, compression [m]
    EI=0.008,          # bending stiffness of one bellow [N m^2]
    # viscoelastic Prony branches (QLV): F_j = g_j (f(e) - f(xi_j)), dxi_j = (e-xi_j)/tau_j
    g=(0.50, 0.08, 0.05),
    tau=(0.18, 10.0, 100.0),
    # hysteresis per bellow: F_h = alpha_h*|f(e)|*w ; dw = (de/delta_h)(1 - 0.5(|w| + sgn(de) w))
    alpha_h=0.17,      # loading/unloading force ratio half-width [-]
    delta_h=0.0015,    # Bouc-Wen transition (reversal) length [m]
    # inertia / damping / gravity
    m_ax=0.065,        # effective axial mass [kg]
    m_th=6.5e-4,       # effective bending inertia [kg m^2]
    zeta=0.30,         # q-space damping ratio ref. to linear-core stiffness
    eta=0.003,         # stiffness-proportional bellow damping [s]
    m_g=0.08,          # mass acting at tip for gravity [kg]
    g_sign=+1.0,       # +1: hanging (gravity along +z_base, tip down); -1: upright
    # pneumatics
    n_poly=1.2,
    P_s=6.0e5,         # supply [Pa abs]
    V0=80e-6,          # bellow inner volume at e=0 [m^3]
    L_tube=1.5,        # tube length [m]
    D_tube=0.004,      # tube ID [m]
    V_fit=2e-6,        # fittings/valve dead volume [m^3]
    # valve (MPYE-5-M5-like), ISO 6358
    C_max=3.8e-9,      # sonic conductance, fully open [m^3/(s Pa)]
    b_crit=0.35,       # critical pressure ratio
    C_leak_rel=0.01,   # centre leakage, each path, rel. to C_max
    lap=0.02,          # overlap (normalised spool)
    tau_v=0.0016,      # spool first-order time constant [s]
    null_off=0.0,      # spool null offset (normalised)
    # pressure sensor (SDE5-like) and PI
    sens_sigma=500.0,  # noise std [Pa]
    sens_off=0.0,      # offset [Pa]
    sens_gain=1.0,
    Kp=2.0e-5,         # [1/Pa]
    Ki=1.0e-4,         # [1/(Pa s)]
    # motion capture
    mc_sigma=0.15e-3,  # marker noise std per axis [m]
    mc_latency=0.008,  # [s]
    mc_drop=0.002,     # per-marker per-frame dropout probability (i.i.d.)
    mc_occ_rate=1/120.0,   # occlusion bursts per tip marker per second
    mc_occ_len=0.10,       # mean burst length [s] (geometric)
    # slow drift / aging (off = 0): k0(t) = k0*(1 - a_age*ln(1+t/t_age)) ; OU wander of rest lengths
    a_age=0.0,
    t_age=600.0,
    wander_sigma=0.0,  # stationary std of per-bellow rest-length wander [m]
    wander_tau=120.0,  # OU time constant [s]
    r_marker=0.035,    # marker radius on plates [m]
)


def make_params(B=1, seed=0, randomize=False, overrides=None, per_unit=None):
    """Return dict of per-unit parameter arrays (shape (B,) or (B,3)).
    overrides: dict applied to all units; per_unit: list of B dicts (one per unit)."""
    rng = np.random.default_rng(seed)
    p = {}
    ov = dict(overrides or {})
    for k, v in NOMINAL.items():
        v = ov.get(k, v)
        a = np.asarray(v, dtype=float)
        if a.ndim == 0:
            a = np.full((B,), float(a))
        else:
            a = np.broadcast_to(a, (B,) + a.shape).copy()
        if per_unit is not None:
            for b, pu in enumerate(per_unit):
                if k in pu:
                    a[b] = np.asarray(pu[k], dtype=float)
        p[k] = a
    # per-bellow arrays
    for k in ("k0", "e_knee_ext", "es_ext", "e_knee_cmp", "es_cmp", "EI", "A_eff", "V0", "C_max"):
        if p[k].ndim == 1:
            p[k] = np.repeat(p[k][:, None], 3, axis=1)
    if randomize:
        def mul(sig, shape):
            return np.exp(rng.normal(0.0, sig, shape))
        p["k0"] *= mul(0.12, (B, 1)) * mul(0.06, (B, 3))
        p["es_ext"] *= mul(0.10, (B, 1)) * mul(0.04, (B, 3))
        p["es_cmp"] *= mul(0.10, (B, 1))
        p["e_knee_ext"] *= mul(0.10, (B, 1)) * mul(0.04, (B, 3))
        p["e_knee_cmp"] *= mul(0.10, (B, 1))
        p["EI"] *= mul(0.20, (B, 1)) * mul(0.05, (B, 3))
        p["A_eff"] *= mul(0.04, (B, 1)) * mul(0.02, (B, 3))
        p["V0"] *= mul(0.05, (B, 3))
        p["d"] *= mul(0.03, (B,))
        p["L0"] += rng.normal(0, 0.002, B)
        p["phi_deg"] += rng.normal(0, 2.0, (B, 3))
        p["g"] *= mul(0.25, (B, 3))
        p["tau"] *= mul(0.25, (B, 3))
        p["alpha_h"] *= mul(0.30, B)
        p["delta_h"] *= mul(0.20, B)
        p["m_ax"] *= mul(0.10, B)
        p["m_th"] *= mul(0.10, B)
        p["zeta"] *= mul(0.30, B)
        p["eta"] *= mul(0.30, B)
        p["C_max"] *= mul(0.10, (B, 3))
        p["b_crit"] = np.clip(p["b_crit"] + rng.normal(0, 0.03, B), 0.2, 0.5)
        p["L_tube"] *= mul(0.15, B)
        p["null_off"] = p["null_off"] + rng.normal(0, 0.01, B)
        p["sens_off"] = p["sens_off"] + rng.normal(0, 2000.0, B)
        p["sens_gain"] = p["sens_gain"] * (1 + rng.normal(0, 0.01, B))
    # derived
    phi = np.deg2rad(p["phi_deg"])
    p["ci"], p["si"] = np.cos(phi), np.sin(phi)
    p["V_tube"] = np.pi * (p["D_tube"] / 2) ** 2 * p["L_tube"]
    p["n_delay"] = np.maximum(1, np.round(p["L_tube"] / 343.0 / 1e-3)).astype(int)  # in 1 ms steps
    k_inst = p["k0"].mean(1) * (1 + p["g"].sum(1))
    K_ax = 3 * k_inst
    K_th = 1.5 * k_inst * p["d"] ** 2 + 3 * p["EI"].mean(1) / p["L0"]
    p["c_ax"] = 2 * p["zeta"] * np.sqrt(K_ax * p["m_ax"])
    p["c_th"] = 2 * p["zeta"] * np.sqrt(K_th * p["m_th"])
    p["B"] = B
    return p


# ----------------------------------------------------------------------------------
# kinematics
# ----------------------------------------------------------------------------------
def _S(th):      # sin(th)/th
    return np.where(th < 1e-3, 1 - th**2 / 6 + th**4 / 120, np.sin(th) / np.maximum(th, 1e-12))


def _Cc(th):     # (1-cos th)/th^2
    return np.where(th < 1e-3, 0.5 - th**2 / 24 + th**4 / 720,
                    (1 - np.cos(th)) / np.maximum(th, 1e-12) ** 2)


def _Sp_over_th(th):   # d/dth(sin th/th) / th = (th cos th - sin th)/th^3
    return np.where(th < 1e-2, -1.0 / 3 + th**2 / 30 - th**4 / 840,
                    (th * np.cos(th) - np.sin(th)) / np.maximum(th, 1e-12) ** 3)


def tip_pose(q, p):
    """q=(s,thx,thy) -> tip point (top centre of tip plate) and rotation, base frame
    (origin at top of base plate centre, z along undeformed axis away from base)."""
    s, tx, ty = q[:, 0], q[:, 1], q[:, 2]
    th = np.sqrt(tx**2 + ty**2)
    l = p["L0"] + s
    S, Cc = _S(th), _Cc(th)
    # arc end point
    px = l * Cc * tx
    py = l * Cc * ty
    pz = l * S
    # tangent
    t = np.stack([S * tx, S * ty, np.cos(th)], axis=1)
    # rotation R = Rz(phi) Ry(th) Rz(-phi) via Rodrigues about axis (-sin phi, cos phi, 0)
    kx = np.where(th > 1e-9, -ty / np.maximum(th, 1e-12), 0.0)
    ky = np.where(th > 1e-9, tx / np.maximum(th, 1e-12), 1.0)
    c, sn = np.cos(th), np.sin(th)
    Bn = q.shape[0]
    R = np.zeros((Bn, 3, 3))
    R[:, 0, 0] = c + kx * kx * (1 - c)
    R[:, 0, 1] = kx * ky * (1 - c)
    R[:, 0, 2] = ky * sn
    R[:, 1, 0] = kx * ky * (1 - c)
    R[:, 1, 1] = c + ky * ky * (1 - c)
    R[:, 1, 2] = -kx * sn
    R[:, 2, 0] = -ky * sn
    R[:, 2, 1] = kx * sn
    R[:, 2, 2] = c
    pt = np.stack([px, py, pz + p["h_base"]], axis=1) + p["h_tip"][:, None] * t
    return pt, R


def chamber_lengths_to_q(l, p):
    """Webster & Jones robot-specific mapping (inverse of e_i = s - d th.c_i)."""
    s = l.mean(1) - p["L0"]
    tx = -(2.0 / (3 * p["d"])) * (l * p["ci"]).sum(1)
    ty = -(2.0 / (3 * p["d"])) * (l * p["si"]).sum(1)
    return np.stack([s, tx, ty], 1)


# ----------------------------------------------------------------------------------
# ISO 6358 mass flow (bidirectional, laminar-linearised near r=1)
# ----------------------------------------------------------------------------------
def iso6358(C, b, Pu, Pd, blam=0.999):
    sgn = np.where(Pu >= Pd, 1.0, -1.0)
    Pup = np.maximum(Pu, Pd)
    Pdn = np.minimum(Pu, Pd)
    r = Pdn / Pup
    psi_lam_edge = np.sqrt(np.maximum(0.0, 1 - ((blam - b) / (1 - b)) ** 2))
    psi = np.where(r <= b, 1.0,
                   np.where(r < blam, np.sqrt(np.maximum(0.0, 1 - ((r - b) / (1 - b)) ** 2)),
                            psi_lam_edge * (1 - r) / (1 - blam)))
    return sgn * C * RHO0 * Pup * psi      # T_up = T0 assumed


# ----------------------------------------------------------------------------------
# plant RHS
# ----------------------------------------------------------------------------------
def _knee(e, k0, ek, es):
    """k0*e plus C1 exponential stiffening beyond knee ek (ek, es > 0), one-sided."""
    x = np.maximum(e - ek, 0.0) / es
    return k0 * es * (np.expm1(np.minimum(x, 30.0)) - x)


def fspring(e, p, k0=None, eke=None, ese=None, ekc=None, esc=None):
    """bellow elastic tension f(e): linear core k0 with exponential stiffening beyond
    e_knee_ext (extension, near full fold opening) and beyond e_knee_cmp (compression)."""
    k0 = p["k0"] if k0 is None else k0
    eke = p["e_knee_ext"] if eke is None else eke
    ese = p["es_ext"] if ese is None else ese
    ekc = p["e_knee_cmp"] if ekc is None else ekc
    esc = p["es_cmp"] if esc is None else esc
    return k0 * e + _knee(e, k0, eke, ese) - _knee(-e, k0, ekc, esc)


def rhs(X, xv_del, p, grav=True):
    """X: dict of state arrays. Returns dict of derivatives."""
    q, qd, xi, z, P = X["q"], X["qd"], X["xi"], X["z"], X["P"]
    ci, si, d = p["ci"], p["si"], p["d"][:, None]
    s, tx, ty = q[:, 0:1], q[:, 1:2], q[:, 2:3]
    e = s - d * (tx * ci + ty * si) - p.get("e_off", 0.0)   # (B,3) elongation vs. (wandering) rest length
    ed = qd[:, 0:1] - d * (qd[:, 1:2] * ci + qd[:, 2:3] * si)
    fe = fspring(e, p)
    # QLV Prony branches
    g = p["g"][:, None, :]
    fxi = fspring_b(xi, p)                                   # (B,3,3)
    Fv = (g * (fe[:, :, None] - fxi)).sum(2)
    dxi = (e[:, :, None] - xi) / p["tau"][:, None, :]
    # normalised Bouc-Wen state w in [-1,1] (n=1, A=1, beta=gamma=0.5), transition length delta_h
    dz = (ed / p["delta_h"][:, None]) * (1 - 0.5 * (np.abs(z) + np.sign(ed) * z))
    # tangent stiffness of the elastic backbone
    kt = p["k0"] * (np.exp(np.minimum(np.maximum(e - p["e_knee_ext"], 0) / p["es_ext"], 30))
                    + np.exp(np.minimum(np.maximum(-e - p["e_knee_cmp"], 0) / p["es_cmp"], 30)) - 1)
    # force-proportional (multiplicative, Mullins/friction-like) hysteresis: F_h = alpha |f(e)| w
    Fh = p["alpha_h"][:, None] * np.abs(fe) * z
    F = fe + Fv + Fh + p["eta"][:, None] * kt * ed           # bellow tension [N]
    Fp = p["A_eff"] * (P - PATM)                             # pressure push [N]
    Fn = Fp - F                                              # net along +e
    # generalized forces: de/dq = (1, -d ci, -d si)
    Qs = Fn.sum(1)
    Qx = -(d[:, 0]) * (Fn * ci).sum(1)
    Qy = -(d[:, 0]) * (Fn * si).sum(1)
    # bellow bending: E = 3/2 EI th^2 / l
    l = p["L0"] + q[:, 0]
    EI3 = 3 * p["EI"].mean(1)
    th2 = q[:, 1] ** 2 + q[:, 2] ** 2
    Qx -= EI3 * q[:, 1] / l
    Qy -= EI3 * q[:, 2] / l
    Qs += 0.5 * EI3 * th2 / l**2
    if grav:
        th = np.sqrt(th2)
        mg = p["m_g"] * 9.81 * p["g_sign"]
        S = _S(th)
        dz_dth = (l * _Sp_over_th(th) - p["h_tip"] * S)
        Qs += mg * S
        Qx += mg * dz_dth * q[:, 1]
        Qy += mg * dz_dth * q[:, 2]
    Qs -= p["c_ax"] * qd[:, 0]
    Qx -= p["c_th"] * qd[:, 1]
    Qy -= p["c_th"] * qd[:, 2]
    qdd = np.stack([Qs / p["m_ax"], Qx / p["m_th"], Qy / p["m_th"]], 1)
    # pneumatics
    V = p["V0"] + p["A_eff"] * e + (p["V_tube"] + p["V_fit"])[:, None]
    dV = p["A_eff"] * ed
    lap = p["lap"][:, None]
    xin = np.clip((xv_del - lap) / (1 - lap), 0, 1)
    xout = np.clip((-xv_del - lap) / (1 - lap), 0, 1)
    Cl = p["C_leak_rel"][:, None] * p["C_max"]
    b = p["b_crit"][:, None]
    mdot = iso6358(p["C_max"] * xin + Cl, b, p["P_s"][:, None], P) \
        - iso6358(p["C_max"] * xout + Cl, b, P, PATM)
    n = p["n_poly"][:, None]
    dP = n * R_AIR * T_AIR / V * mdot - n * P / V * dV
    return dict(q=qd, qd=qdd, xi=dxi, z=dz, P=dP)


def fspring_b(xi, p):
    a = lambda k: p[k][:, :, None]
    return fspring(xi, p, a("k0"), a("e_knee_ext"), a("es_ext"), a("e_knee_cmp"), a("es_cmp"))


def rk4(X, xv, p, h):
    k1 = rhs(X, xv, p)
    X2 = {k: X[k] + 0.5 * h * k1[k] for k in X}
    k2 = rhs(X2, xv, p)
    X3 = {k: X[k] + 0.5 * h * k2[k] for k in X}
    k3 = rhs(X3, xv, p)
    X4 = {k: X[k] + h * k3[k] for k in X}
    k4 = rhs(X4, xv, p)
    return {k: X[k] + h / 6 * (k1[k] + 2 * k2[k] + 2 * k3[k] + k4[k]) for k in X}


# ----------------------------------------------------------------------------------
# simulator with 1 kHz PI pressure loop and 50 Hz mocap
# ----------------------------------------------------------------------------------
class Sim:
    def __init__(self, p, seed=1, dt=1e-3):
        self.p, self.dt = p, dt
        B = p["B"]
        self.rng = np.random.default_rng(seed)
        self.X = dict(q=np.zeros((B, 3)), qd=np.zeros((B, 3)), xi=np.zeros((B, 3, 3)),
                      z=np.zeros((B, 3)), P=np.full((B, 3), PATM))
        self.xv = np.zeros((B, 3))
        self.integ = np.zeros((B, 3))
        nd = int(p["n_delay"].max())
        self.nd = nd
        self.xv_buf = np.zeros((B, 3, nd + 1))
        self.P_buf = np.full((B, 3, nd + 1), PATM)
        self.k = 0
        # marker geometry
        ang = np.deg2rad([0, 120, 240])
        r = p["r_marker"][:, None]
        self.mk_local = np.stack([r * np.cos(ang), r * np.sin(ang), np.zeros((B, 3))], 2)  # (B,3mk,3)
        self.mk_local = self.mk_local + self.rng.normal(0, 0.5e-3, self.mk_local.shape)
        self.base_mk = self.mk_local.copy()
        self.base_mk[:, :, 2] = 0.0
        self.tip_mk = self.mk_local + np.array([0, 0, 0.006])   # markers 6 mm above tip surface
        self.alpha_v = 1 - np.exp(-dt / p["tau_v"])
        self.last_valid = None
        self.occ = np.zeros((B, 3), bool)          # tip-marker occlusion state
        self.k0_nom = p["k0"].copy()
        self.L0_nom = p["L0"].copy()
        self.wander = np.zeros((B, 3))

    def step(self, P_ref_gauge, substeps=1):
        """advance one controller period dt (1 ms): PI (1 kHz) -> spool -> plant RK4
        (substeps RK4 sub-steps of dt/substeps, inputs held). P_ref_gauge (B,3) [Pa]."""
        p = self.p
        B = p["B"]
        idx_d = p["n_delay"]
        # sensor sees chamber pressure delayed by tube transit (sensor at valve side)
        Pdel = self.P_buf[np.arange(B)[:, None], np.arange(3)[None, :], idx_d[:, None]]
        Pm = p["sens_gain"][:, None] * (Pdel - PATM) + p["sens_off"][:, None] \
            + self.rng.normal(0, 1, (B, 3)) * p["sens_sigma"][:, None]
        err = P_ref_gauge - Pm
        u = p["Kp"][:, None] * err + self.integ + p["null_off"][:, None]
        u_sat = np.clip(u, -1, 1)
        # conditional integration anti-windup
        wind = (u != u_sat) & (np.sign(err) == np.sign(u))
        self.integ = self.integ + np.where(wind, 0.0, p["Ki"][:, None] * err * self.dt)
        self.xv = self.xv + self.alpha_v[:, None] * (u_sat - self.xv)
        # spool->chamber transport delay
        self.xv_buf = np.roll(self.xv_buf, 1, axis=2)
        self.xv_buf[:, :, 0] = self.xv
        xv_del = self.xv_buf[np.arange(B)[:, None], np.arange(3)[None, :], idx_d[:, None]]
        for _ in range(substeps):
            self.X = rk4(self.X, xv_del, p, self.dt / substeps)
        self.P_buf = np.roll(self.P_buf, 1, axis=2)
        self.P_buf[:, :, 0] = self.X["P"]
        self.k += 1
        if self.k % 1000 == 0:                      # 1 Hz update of slow drift / aging
            t = self.k * self.dt
            p["k0"][:] = self.k0_nom * (1 - p["a_age"][:, None] * np.log1p(t / p["t_age"][:, None]))
            a = np.exp(-1.0 / p["wander_tau"])[:, None]
            self.wander = a * self.wander + np.sqrt(1 - a**2) * p["wander_sigma"][:, None] \
                * self.rng.normal(0, 1, (B, 3))
            p["e_off"] = self.wander
        return Pm

    def mocap(self):
        """noisy marker-based tip position in base-marker frame (B,3), valid mask."""
        p = self.p
        B = p["B"]
        pt, R = tip_pose(self.X["q"], p)
        tip_w = pt[:, None, :] + np.einsum("bij,bmj->bmi", R, self.tip_mk)
        base_w = self.base_mk.copy()
        tip_w = tip_w + self.rng.normal(0, 1, tip_w.shape) * p["mc_sigma"][:, None, None]
        base_w = base_w + self.rng.normal(0, 1, base_w.shape) * p["mc_sigma"][:, None, None]
        # frame from base markers: origin centroid, x toward marker 0, z normal
        o = base_w.mean(1)
        ex = base_w[:, 0] - o
        ex /= np.linalg.norm(ex, axis=1, keepdims=True)
        ez = np.cross(base_w[:, 1] - base_w[:, 0], base_w[:, 2] - base_w[:, 0])
        ez /= np.linalg.norm(ez, axis=1, keepdims=True)
        ey = np.cross(ez, ex)
        Rb = np.stack([ex, ey, ez], 2)
        y = np.einsum("bji,bj->bi", Rb, tip_w.mean(1) - o)
        drop = self.rng.random((B, 6)) < p["mc_drop"][:, None]
        fr = 0.02
        start = self.rng.random((B, 3)) < p["mc_occ_rate"][:, None] * fr
        stop = self.rng.random((B, 3)) < fr / p["mc_occ_len"][:, None]
        self.occ = np.where(self.occ, ~stop, start)
        valid = ~(drop.any(1) | self.occ.any(1))
        if self.last_valid is None:
            self.last_valid = y.copy()
        y = np.where(valid[:, None], y, self.last_valid)
        self.last_valid = y.copy()
        return y, valid


def run_profile(p, Pref_fn, T, seed=1, dt=1e-3, log_every=1, substeps=1):
    """Simulate for T seconds; Pref_fn(t)->(B,3) gauge Pa. Returns logs.
    mocap sampled at 50 Hz with latency (sample taken at t, stamped t+latency)."""
    sim = Sim(p, seed=seed, dt=dt)
    N = int(round(T / dt))
    B = p["B"]
    t_log, P_log, Pm_log, ref_log = [], [], [], []
    mc_t, mc_y, mc_true, mc_valid, mc_Pm = [], [], [], [], []
    for k in range(N):
        t = k * dt
        pr = Pref_fn(t)
        Pm = sim.step(pr, substeps)
        if k % log_every == 0:
            t_log.append(t + dt); P_log.append(sim.X["P"] - PATM); Pm_log.append(Pm); ref_log.append(pr)
        if (k + 1) % 20 == 0:
            y, v = sim.mocap()
            mc_t.append(t + dt + p["mc_latency"][0]); mc_y.append(y); mc_valid.append(v)
            mc_true.append(tip_pose(sim.X["q"], p)[0]); mc_Pm.append(Pm)
    return dict(t=np.array(t_log), P=np.array(P_log), Pm=np.array(Pm_log), ref=np.array(ref_log),
                mc_t=np.array(mc_t), mc_y=np.array(mc_y), mc_true=np.array(mc_true),
                mc_valid=np.array(mc_valid), mc_Pm=np.array(mc_Pm), sim=sim)


# ----------------------------------------------------------------------------------
# static equilibrium (for nominal map / reach) by long settling without noise
# ----------------------------------------------------------------------------------
def static_tip(p, Pg, T=2.0, dt=1e-3):
    """Long-term elastic equilibrium (no creep branches, no hysteresis) by damped relaxation
    with pressures imposed directly. Pg: (B,3) gauge."""
    B = p["B"]
    X = dict(q=np.zeros((B, 3)), qd=np.zeros((B, 3)), xi=np.zeros((B, 3, 3)), z=np.zeros((B, 3)),
             P=PATM + Pg)
    pp = dict(p)
    pp["g"] = np.zeros_like(p["g"]); pp["alpha_h"] = np.zeros_like(p["alpha_h"])
    pp["c_ax"] = p["c_ax"] * 4; pp["c_th"] = p["c_th"] * 4
    for _ in range(int(T / dt)):
        Xn = rk4(X, np.zeros((B, 3)), pp, dt)
        Xn["P"] = PATM + Pg          # hold pressure
        Xn["xi"] = X["xi"]; Xn["z"] = X["z"]
        X = Xn
    return tip_pose(X["q"], p)[0], X["q"]


# ----------------------------------------------------------------------------------
# analysis helpers
# ----------------------------------------------------------------------------------
def monomials(U, deg):
    from itertools import combinations_with_replacement
    cols = [np.ones(len(U))]
    for dg in range(1, deg + 1):
        for c in combinations_with_replacement(range(U.shape[1]), dg):
            cols.append(np.prod(U[:, list(c)], axis=1))
    return np.stack(cols, 1)


def ridge_fit(U, Y, deg, lam=1e-4):
    X = monomials(U, deg)
    W = np.linalg.solve(X.T @ X + lam * np.eye(X.shape[1]), X.T @ Y)
    return W


def poly_rmse(U, Y, deg, lam=1e-4, cv=0):
    W = ridge_fit(U, Y, deg, lam)
    E = Y - monomials(U, deg) @ W
    tot = np.sqrt(np.mean(np.sum(E**2, 1)))
    ax = np.sqrt(np.mean(E**2, 0))
    out = dict(total=tot, axes=ax)
    if cv:
        idx = np.arange(len(U)); rng = np.random.default_rng(0); rng.shuffle(idx)
        folds = np.array_split(idx, cv); se = []
        for f in folds:
            tr = np.setdiff1d(idx, f)
            Wf = ridge_fit(U[tr], Y[tr], deg, lam)
            se.append(np.sum((Y[f] - monomials(U[f], deg) @ Wf) ** 2, 1))
        out["cv_total"] = np.sqrt(np.mean(np.concatenate(se)))
    return out


def staircase(B, T=500.0, hold=3.0, seed=7):
    rng = np.random.default_rng(seed)
    nh = int(np.ceil(T / hold))
    levels = rng.uniform(0, P_MAX_G, (nh, B, 3))
    return levels, (lambda t: levels[min(int(t / hold), nh - 1)])


def tau63(t, y, t0, y0, y1):
    """first time after t0 at which y crosses 63.2% of the step y0->y1."""
    frac = (y - y0) / (y1 - y0)
    i = np.where((t >= t0) & (frac >= 0.632))[0]
    return t[i[0]] - t0 if len(i) else np.nan


def equilibria(out, levels, hold=3.0, b=0, win=0.5):
    """mean of mocap samples (by acquisition time) over the final `win` s of each hold (first hold skipped)."""
    mt = out["mc_t"] - NOMINAL["mc_latency"]
    y = out["mc_y"][:, b] * 1e3
    U, Y = [], []
    for h in range(1, len(levels)):
        te = (h + 1) * hold
        m = (mt >= te - win) & (mt < te)
        if m.sum() >= 5:
            U.append(levels[h, b]); Y.append(y[m].mean(0))
    return np.array(U) / P_MAX_G, np.array(Y)


def hold_residual_rho(out, levels, hold=3.0, b=0, nd=3):
    """spectral radius of a 3-delay linear model (50 Hz) of the tip deviation from the hold-end equilibrium,
    with measured-pressure inputs (EDMDc-like residual dynamics with hysteresis offsets removed)."""
    mt = out["mc_t"] - NOMINAL["mc_latency"]
    y = out["mc_y"][:, b] * 1e3
    pm = out["mc_Pm"][:, b] / P_MAX_G
    hidx = np.minimum((mt / hold).astype(int), len(levels) - 1)
    yeq = np.full((len(levels), 3), np.nan)
    for h in range(len(levels)):
        m = (mt >= (h + 1) * hold - 0.5) & (mt < (h + 1) * hold)
        if m.sum():
            yeq[h] = y[m].mean(0)
    r = y - yeq[hidx]
    ok = ~np.isnan(r).any(1) & (mt > hold)
    r, pm = r[ok], pm[ok]
    X = np.array([np.concatenate([r[k], r[k - 1], r[k - 2], pm[k], pm[k - 1], [1.0]]) for k in range(2, len(r) - 1)])
    Th = np.linalg.lstsq(X, r[3:], rcond=None)[0].T
    A = np.zeros((9, 9)); A[:3] = Th[:, :9]; A[3:6, 0:3] = np.eye(3); A[6:9, 3:6] = np.eye(3)
    return np.max(np.abs(np.linalg.eigvals(A)))


if __name__ == "__main__":
    # validation suite: 500 s staircase (3 s holds, U(0,241 kPa) per chamber) on the nominal unit
    T = float(sys.argv[1]) if len(sys.argv) > 1 else 500.0
    p = make_params(B=1)
    levels, fn = staircase(1, T=T, hold=3.0, seed=7)
    t0 = time.time()
    out = run_profile(p, fn, T, seed=3, log_every=10)
    print(f"simulated {T:.0f} s in {time.time() - t0:.0f} s wall")
    U, Y = equilibria(out, levels)
    print(f"{len(U)} equilibria; extents [mm] x,y,z =", np.round(Y.max(0) - Y.min(0), 1))
    for dgr in (1, 2, 3, 4):
        r = poly_rmse(U, Y, dgr, lam=1e-4, cv=5)
        print(f"  degree {dgr}: total RMSE {r['total']:.2f} mm (5-fold CV {r['cv_total']:.2f}), per axis",
              np.round(r["axes"], 2))
    rho = hold_residual_rho(out, levels)
    print(f"hold-relative residual dynamics: spectral radius {rho:.3f} (tau = {-0.02 / np.log(rho):.2f} s)")
