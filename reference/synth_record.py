#!/usr/bin/env python3
"""A synthetic softctl dataset of the paper's structure, for any n (1-8) and m (2, 3).

Made for the fixtures of crates/core/tests/paper_structure_matches_numpy.rs, whose other
fixtures come from `softctl collect` (3 chambers, 3-D tip): this one exercises other chamber
counts, a planar tip, episodes whose time restarts, dropouts, missed frames (rows two or
more periods apart) and the three sources of the static map's points.

The plant (numpy, seeded): the tip is p_k = f(P_k) + r_k + noise, with
  f(P) = c + L u + sum_i Q_i u_i^2 + (cross terms u_i u_j),  u = P / P_max  (a known quadratic),
  r_{k+1} = F1 r_k + F2 r_{k-1} + H (P_k - P_max / 2)       (a known stable linear system)
in m coordinates, with white noise of --noise mm on the measured tip. The command is one of
  staircase: holds of 1.2 to 3 s at uniform random levels in [0, P_max] (some shorter
             holds of 0.3 to 0.8 s between them), the paper's excitation;
  ramps:     piecewise-linear ramps from level to level (each chamber moving by at most
             0.15 P_max), most at 0.045 P_max/s (quasi-static: under 0.05 P_max/s), one
             in five at 0.3 P_max/s, without any hold;
  steps:     random levels held 0.1 to 0.4 s: no hold and no quasi-static sample.
Each episode starts from rest (r = 0) and time restarts at 0. About --dropout of the tips
are missing (single samples and a burst of 8 per episode); after row 100 of each episode,
--missed rows are left out (a gap of whole periods the reader fills with tip-less samples).

Usage:
  python3 reference/synth_record.py --channels 2 --outputs 2 --episodes 3 --seconds 40 \\
      --excitation staircase --seed 1 > rec.csv
"""
import argparse
import sys

import numpy as np


def command_profile(kind, n, steps, dt, p_max, rng):
    P = np.zeros((steps, n))
    k = 0
    level = rng.uniform(0, p_max, n)
    while k < steps:
        if kind == "staircase":
            level = np.round(rng.uniform(0, p_max, n), 3)
            dur = rng.uniform(1.2, 3.0) if rng.random() < 0.85 else rng.uniform(0.3, 0.8)
            length = int(round(dur / dt))
            P[k:k + length] = level
        elif kind == "steps":
            level = np.round(rng.uniform(0, p_max, n), 3)
            length = int(round(rng.uniform(0.1, 0.4) / dt))
            P[k:k + length] = level
        elif kind == "ramps":
            target = np.clip(level + rng.uniform(-0.15, 0.15, n) * p_max, 0, p_max)
            rate = 0.045 * p_max if rng.random() < 0.8 else 0.3 * p_max  # per second
            dur = max(np.max(np.abs(target - level)) / rate, dt)
            length = max(int(round(dur / dt)), 1)
            s = np.arange(1, length + 1)[:, None] / length
            P[k:k + length] = (level + (target - level) * s)[: steps - k]
            level = target
        else:
            sys.exit(f"unknown excitation {kind}")
        k += length
    return P


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--channels", type=int, default=2)
    ap.add_argument("--outputs", type=int, default=2, choices=[2, 3])
    ap.add_argument("--episodes", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=40.0, help="per episode")
    ap.add_argument("--dt", type=float, default=0.02)
    ap.add_argument("--p-max", type=float, default=241.0)
    ap.add_argument("--excitation", default="staircase", choices=["staircase", "ramps", "steps"])
    ap.add_argument("--noise", type=float, default=0.05)
    ap.add_argument("--dropout", type=float, default=0.02)
    ap.add_argument("--missed", type=int, default=2)
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()
    n, m, dt, p_max = a.channels, a.outputs, a.dt, a.p_max
    rng = np.random.default_rng(a.seed)

    # the known static map: quadratic in u = P / P_max
    c = np.array([0.0, 0.0, 190.0])[:m] + rng.normal(0, 1, m)
    L = rng.normal(0, 20, (m, n))
    Q = rng.normal(0, 8, (m, n))
    pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
    X = rng.normal(0, 5, (m, len(pairs)))

    def f(P):
        u = P / p_max
        y = c + L @ u + Q @ (u ** 2)
        if pairs:
            y = y + X @ np.array([u[i] * u[j] for i, j in pairs])
        return y

    # the known residual system (history 1), stable
    F1 = 0.75 * np.eye(m) + rng.normal(0, 0.05, (m, m))
    F2 = 0.1 * np.eye(m) + rng.normal(0, 0.02, (m, m))
    H = rng.normal(0, 0.01, (m, n))

    header = ["t"] + (["episode"] if a.episodes > 1 else []) + [f"P{i + 1}_cmd" for i in range(n)]
    header += ["x", "y", "z"][:m]
    print(",".join(header))
    steps = int(round(a.seconds / dt))
    for e in range(a.episodes):
        P = command_profile(a.excitation, n, steps, dt, p_max, rng)
        r_prev, r = np.zeros(m), np.zeros(m)
        drop = rng.random(steps) < a.dropout
        burst = rng.integers(150, steps - 20)
        drop[burst:burst + 8] = True
        for k in range(steps):
            tip = f(P[k]) + r + rng.normal(0, a.noise, m)
            r_prev, r = r, F1 @ r + F2 @ r_prev + H @ (P[k] - p_max / 2)
            if 100 <= k < 100 + a.missed:
                continue  # a missed frame: no row at all
            fields = [f"{k * dt:.6f}"] + ([f"ep{e + 1}"] if a.episodes > 1 else [])
            fields += [f"{v:.3f}" for v in P[k]]
            fields += [""] * m if drop[k] else [f"{v:.4f}" for v in tip]
            print(",".join(fields))


if __name__ == "__main__":
    main()
