#!/usr/bin/env python3
"""A dataset in the shape of Bruder et al.'s pneumatic-arm data, made with softctl's simulator.

Bruder et al. (RSS 2019, T-RO 2021) published their soft arm's records as MATLAB struct
arrays of episodes (`train`, 13 of them, and `val`, 4) with fields `t`, `u` (3 pressure
inputs in [0, 7], their unit) and `y` (a planar tip), logged at about 12 Hz with jitter:
row intervals from 0.054 to 0.182 s around a 0.083 s median, 11 % of them more than 1 %
off it; the inputs ramp between random levels (no holds). This script makes a record of
that shape from `softctl serve-plant` (docs/protocol.md), so that softctl's reading of
jittered records (crates/core/src/identify/dataset.rs, resampling) and its identification
can be checked on it against reference/paper_structure.py.

How an episode is made:

1. Its row times are drawn first: intervals of g 50 Hz periods (0.02 s), g from 3 to 9,
   in the shares of GAP_PROBABILITIES (89 % are 4 = 0.08 s, so the median interval is
   0.08 s, the nearest the 0.02 s grid comes to 0.083 s; 11 % are 0.06 to 0.18 s, for
   Bruder's 0.054 to 0.182 s and 11 % off the median), in random order, as many as fill
   the episode's duration (uniform in [--seconds-min, --seconds-max]).
2. Per chamber, a piecewise-linear ramp from 0 kPa (the plant starts vented) through
   random levels uniform in [0, 241] kPa, each reached after a random 1-4 s
   (--ramp-min/--ramp-max). The command of row j is the ramp at the row's time, as the
   input u = 7 P / 241 rounded to 4 decimals (the kPa sent to the plant are 241 u / 7, so
   the logged input is exactly the one applied).
3. The plant is driven at 50 Hz with each row's command held until the next row (a 12 Hz
   controller's zero-order hold), after 3 s (--settle) at 0 kPa; every 50 Hz measurement is
   kept (--full-rate writes them), the rows are the measurements at the row times. Row j
   holds the tip measured at t_j and the command applied from t_j to t_{j+1}: softctl's
   convention (docs/conventions.md).
4. The tip keeps x and y (mm, actuator frame, rounded to 1 um); z is dropped. A sample
   without a tip (the simulated motion capture loses markers) is an empty tip.

By default one serve-plant runs all episodes, venting to 0 kPa for --settle s before each;
--restart starts a fresh one per episode instead (noise seed --seed + episode index).

Output (in --out): train.csv (--train episodes, labels 1..), validate.csv (--validate
episodes), both `t,episode,P1_cmd,P2_cmd,P3_cmd,x,y` with the time restarting at 0 in each
episode; bruder_like.mat (MATLAB v5: struct arrays `train` and `val`, fields t (N x 1),
u (N x 3), y (N x 2) per episode, Bruder's layout; `reference/mat_to_csv.py` converts it
back to train.csv / validate.csv byte for byte); with --full-rate train_50hz.csv and
validate_50hz.csv (softctl's own layout, kPa and 3-D tip, every 50 Hz sample). The interval
statistics are printed on stderr.

Usage:
  cargo build --release -p softctl
  python3 reference/bruder_like.py ./target/release/softctl --out /tmp/bruder --seed 1
"""
import argparse
import json
import os
import subprocess
import sys

import numpy as np

DT = 0.02
P_MAX_KPA = 241.0
U_MAX = 7.0
CHANNELS = 3

# intervals of g 50 Hz periods: P(g). 89 % are 0.08 s (the median), the rest 0.06 to 0.18 s
# (Bruder's 0.054 to 0.182 s on the 0.02 s grid), 11 % off the median in all.
GAP_PROBABILITIES = {3: 0.030, 4: 0.890, 5: 0.045, 6: 0.020, 7: 0.008, 8: 0.004, 9: 0.003}


def fmt(v):
    """The shortest text that reads back as v, without a trailing `.0` (mat_to_csv.py's)."""
    v = float(v) + 0.0  # no -0
    s = repr(v)
    return s[:-2] if s.endswith(".0") else s


class Plant:
    """`softctl serve-plant` over a pipe."""

    def __init__(self, binary, unit, seed):
        self.proc = subprocess.Popen(
            [binary, "serve-plant", "--unit", str(unit), "--seed", str(seed)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            bufsize=1,
        )
        hello = json.loads(self.proc.stdout.readline())
        if hello.get("type") != "hello" or abs(hello["dt"] - DT) > 1e-9:
            sys.exit(f"unexpected hello {hello}")
        if hello["p_max_kpa"] < P_MAX_KPA or hello["channels"] != CHANNELS:
            sys.exit(f"the plant must take {CHANNELS} chambers up to {P_MAX_KPA} kPa: {hello}")
        self.last = hello

    def run(self, commands, chunk=200):
        """Sends each command (kPa) for one period; returns the measurement after each."""
        out = []
        for a in range(0, len(commands), chunk):
            block = commands[a:a + chunk]
            self.proc.stdin.write(
                "".join(
                    json.dumps({"type": "step", "pressure_cmd_kpa": [float(p) for p in c]}) + "\n"
                    for c in block
                )
            )
            self.proc.stdin.flush()
            for _ in block:
                line = self.proc.stdout.readline()
                if not line:
                    sys.exit("serve-plant ended early")
                m = json.loads(line)
                if m.get("type") != "measurement":
                    sys.exit(f"unexpected line {line!r}")
                out.append(m)
        if out:
            self.last = out[-1]
        return out

    def close(self):
        self.proc.stdin.write(json.dumps({"type": "stop"}) + "\n")
        self.proc.stdin.close()
        self.proc.wait(timeout=10)


def ramps(rng, seconds, ramp_min, ramp_max):
    """Knot times and levels (kPa) of each chamber's piecewise-linear ramp, from 0 kPa."""
    out = []
    for _ in range(CHANNELS):
        times, levels = [0.0], [0.0]
        while times[-1] < seconds:
            times.append(times[-1] + rng.uniform(ramp_min, ramp_max))
            levels.append(rng.uniform(0.0, P_MAX_KPA))
        out.append((np.array(times), np.array(levels)))
    return out


def gaps(rng, seconds):
    """Row indices (in 50 Hz periods from the episode's start) of an episode of about
    `seconds`: its K intervals hold each gap g in the share GAP_PROBABILITIES[g] (counts
    rounded, the rest 4 periods), in random order, so that every episode has the quoted
    statistics rather than a draw around them."""
    mean = sum(g * p for g, p in GAP_PROBABILITIES.items())
    k = max(int(round(seconds / (mean * DT))), 1)
    pool = []
    for g, p in GAP_PROBABILITIES.items():
        if g != 4:
            pool += [g] * int(round(p * k))
    pool += [4] * max(k - len(pool), 0)
    pool = rng.permutation(np.array(pool, dtype=int))
    return np.concatenate([[0], np.cumsum(pool)])


def episode(plant, rng, a):
    """One episode: rows (t, u, y), and the 50 Hz record (t, command kPa, pressure, tip)."""
    seconds = rng.uniform(a.seconds_min, a.seconds_max)
    rows = gaps(rng, seconds)
    t_rows = rows * DT
    knots = ramps(rng, t_rows[-1] + 1.0, a.ramp_min, a.ramp_max)
    u = np.column_stack([np.interp(t_rows, kt, kl) for kt, kl in knots]) * (U_MAX / P_MAX_KPA)
    u = np.clip(np.round(u, 4), 0.0, U_MAX)
    p_rows = u * (P_MAX_KPA / U_MAX)  # the kPa applied: exactly the logged input
    # settle vented, then each row's command held until the next row's time
    settle = int(round(a.settle / DT))
    plant.run([[0.0] * CHANNELS] * settle)
    first = plant.last
    held = np.repeat(p_rows[:-1], np.diff(rows), axis=0)
    measured = [first] + plant.run(held.tolist())
    assert len(measured) == rows[-1] + 1
    t0 = first["t"]
    for k, m in enumerate(measured):
        if abs(m["t"] - t0 - k * DT) > DT / 2:
            sys.exit(f"the plant's time {m['t']} is not the period's")
    tips = [m["tip_mm"] for m in measured]
    y = np.array(
        [[round(tips[i][0], 3), round(tips[i][1], 3)] if tips[i] is not None else [np.nan] * 2
         for i in rows]
    )
    t = np.round(t_rows, 2)
    full = {
        "t": np.round(np.arange(len(measured)) * DT, 2),
        "cmd": np.vstack([held, p_rows[-1:]]),
        "pressure": np.array([m["pressure_kpa"] for m in measured]),
        "tip": tips,
    }
    return {"t": t, "u": u, "y": y}, full


def write_csv(path, episodes):
    with open(path, "w", encoding="utf-8", newline="\n") as f:
        f.write("t,episode," + ",".join(f"P{i + 1}_cmd" for i in range(CHANNELS)) + ",x,y\n")
        for e, ep in enumerate(episodes):
            for t, u, y in zip(ep["t"], ep["u"], ep["y"]):
                tip = ",".join(fmt(v) for v in y) if not np.isnan(y[0]) else ","
                f.write(f"{fmt(t)},{e + 1},{','.join(fmt(v) for v in u)},{tip}\n")


def write_full_rate(path, records):
    with open(path, "w", encoding="utf-8", newline="\n") as f:
        f.write("t,episode,P1_cmd,P2_cmd,P3_cmd,P1,P2,P3,x,y,z\n")
        for e, r in enumerate(records):
            for t, c, p, tip in zip(r["t"], r["cmd"], r["pressure"], r["tip"]):
                tip = ",".join(f"{v:.4f}" for v in tip) if tip is not None else ",,"
                f.write(
                    f"{t:.6f},{e + 1},{','.join(f'{v:.3f}' for v in c)},"
                    f"{','.join(f'{v:.3f}' for v in p)},{tip}\n"
                )


def struct_array(episodes):
    """A 1 x K MATLAB struct array with fields t (N x 1), u (N x n), y (N x m)."""
    arr = np.empty((1, len(episodes)), dtype=[("t", "O"), ("u", "O"), ("y", "O")])
    for e, ep in enumerate(episodes):
        arr[0, e] = (ep["t"].reshape(-1, 1), ep["u"], ep["y"])
    return arr


def interval_stats(episodes):
    iv = np.concatenate([np.diff(ep["t"]) for ep in episodes])
    med = float(np.median(iv))
    periods = np.round(iv / med)
    return {
        "intervals": int(len(iv)),
        "min": float(iv.min()),
        "max": float(iv.max()),
        "median": med,
        "mean": float(iv.mean()),
        "off_median": float(np.mean(np.abs(iv - med) > 0.01 * med)),
        "off_period": float(
            np.mean((periods < 1) | (np.abs(iv - periods * med) > 0.01 * med))
        ),
        "histogram_periods": {
            str(g): int(np.sum(np.round(iv / DT) == g)) for g in sorted(GAP_PROBABILITIES)
        },
        "rows": int(sum(len(ep["t"]) for ep in episodes)),
        "dropouts": int(sum(np.isnan(ep["y"][:, 0]).sum() for ep in episodes)),
        "seconds": [round(float(ep["t"][-1]), 2) for ep in episodes],
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("softctl", help="path to the softctl binary")
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--unit", type=int, default=0)
    ap.add_argument("--train", type=int, default=13)
    ap.add_argument("--validate", type=int, default=4)
    ap.add_argument("--seconds-min", type=float, default=60.0)
    ap.add_argument("--seconds-max", type=float, default=100.0)
    ap.add_argument("--ramp-min", type=float, default=1.0)
    ap.add_argument("--ramp-max", type=float, default=4.0)
    ap.add_argument("--settle", type=float, default=3.0)
    ap.add_argument("--restart", action="store_true", help="a new serve-plant per episode")
    ap.add_argument("--full-rate", action="store_true", help="also write the 50 Hz records")
    a = ap.parse_args()
    if not 0 < a.seconds_min <= a.seconds_max or not 0 < a.ramp_min <= a.ramp_max:
        sys.exit("need 0 < --seconds-min <= --seconds-max and 0 < --ramp-min <= --ramp-max")
    os.makedirs(a.out, exist_ok=True)

    total = a.train + a.validate
    rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(a.seed).spawn(total)]
    plant = None if a.restart else Plant(a.softctl, a.unit, a.seed)
    rows, full = [], []
    for e in range(total):
        if a.restart:
            plant = Plant(a.softctl, a.unit, a.seed + e)
        r, f = episode(plant, rngs[e], a)
        rows.append(r)
        full.append(f)
        if a.restart:
            plant.close()
        print(f"episode {e + 1}/{total}: {len(r['t'])} rows, {r['t'][-1]:.2f} s", file=sys.stderr)
    if not a.restart:
        plant.close()

    train, val = rows[:a.train], rows[a.train:]
    write_csv(os.path.join(a.out, "train.csv"), train)
    write_csv(os.path.join(a.out, "validate.csv"), val)
    import scipy.io

    scipy.io.savemat(
        os.path.join(a.out, "bruder_like.mat"),
        {"train": struct_array(train), "val": struct_array(val)},
        format="5",
        oned_as="column",
    )
    if a.full_rate:
        write_full_rate(os.path.join(a.out, "train_50hz.csv"), full[:a.train])
        write_full_rate(os.path.join(a.out, "validate_50hz.csv"), full[a.train:])
    stats = {"train": interval_stats(train), "validate": interval_stats(val),
             "all": interval_stats(rows)}
    json.dump(stats, sys.stderr, indent=1)
    print(file=sys.stderr)


if __name__ == "__main__":
    main()
