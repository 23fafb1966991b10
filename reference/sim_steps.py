#!/usr/bin/env python3
"""Reference trace of the numpy prototype (reference/sim_proto.py) for softctl's simulator test.

Runs the nominal unit with every random disturbance off (no sensor or marker noise, no
dropouts, no marker placement error) through 4 s of pressure-set-point steps and logs, every
10 ms: the set-point, the sensor reading the inner PI used, the true chamber pressures and
the noise-free motion-capture tip position. crates/sim/tests/matches_prototype.rs replays
the same profile on the Rust simulator and compares.

Usage (from the repository root):
    python3 reference/sim_steps.py > crates/sim/tests/fixtures/proto_steps.csv
"""
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import sim_proto as proto  # noqa: E402

# (start time s, set-point kPa gauge for chambers 1..3)
PROFILE = [(0.0, (0, 0, 0)), (0.2, (120, 0, 0)), (1.2, (60, 200, 30)),
           (2.2, (241, 241, 241)), (3.0, (0, 100, 0))]
T_END = 4.0


def setpoint(t):
    cur = PROFILE[0][1]
    for t0, p in PROFILE:
        if t >= t0 - 1e-12:
            cur = p
    return np.array(cur, dtype=float)[None, :] * 1e3


def main():
    p = proto.make_params(B=1, overrides=dict(sens_sigma=0.0, mc_sigma=0.0, mc_drop=0.0, mc_occ_rate=0.0))
    sim = proto.Sim(p, seed=0)
    # ideal marker placement (the prototype always draws a placement error)
    ang = np.deg2rad([0, 120, 240])
    r = p["r_marker"][:, None]
    sim.mk_local = np.stack([r * np.cos(ang), r * np.sin(ang), np.zeros((1, 3))], 2)
    sim.base_mk = sim.mk_local.copy()
    sim.base_mk[:, :, 2] = 0.0
    sim.tip_mk = sim.mk_local + np.array([0, 0, 0.006])
    print("t,P1_ref,P2_ref,P3_ref,P1_sensor,P2_sensor,P3_sensor,P1,P2,P3,x,y,z")
    n = int(round(T_END / 1e-3))
    for k in range(n):
        t = k * 1e-3
        pr = setpoint(t)
        pm = sim.step(pr)
        if (k + 1) % 10 == 0:
            y, _ = sim.mocap()
            P = (sim.X["P"][0] - proto.PATM) / 1e3
            row = [(k + 1) * 1e-3, *(pr[0] / 1e3), *(pm[0] / 1e3), *P, *(y[0] * 1e3)]
            print(",".join(f"{v:.12g}" for v in row))


if __name__ == "__main__":
    main()
