#!/usr/bin/env python3
"""The settling time of a staircase record's steps, computed with numpy: the reference
of crates/core/src/identify/transient.rs (`settling_time`), written from its definition
(docs/stability.md, "Two fits of the dynamics"), not from the Rust code.

For every hold (a maximal run of identical commands) of at least 1 s that directly follows
another one, the tip's distance to the hold's settled value (the mean of the valid tips
over its final 0.5 s) divided by the step's size (settled value minus the previous hold's);
over the larger half of the steps, the settling time is the first period after the change
at which the median of that ratio is at most 5 %.

Usage: reference/settling_time.py RECORD.csv [DT]   (prints the periods)
The value for crates/core/tests/fixtures/staircase_unit1_150s.csv is pinned in
crates/core/tests/gains_are_checked_on_both_fits.rs.
"""
import sys

import numpy as np


def settling_periods(path, dt=0.02, min_hold=1.0, window=0.5, band=0.05):
    lines = open(path).read().splitlines()
    hdr = lines[0].split(",")
    cmd = [i for i, c in enumerate(hdr) if c.endswith("_cmd")]
    tip = [hdr.index(c) for c in ("x", "y", "z") if c in hdr]
    num = lambda s: float(s) if s else np.nan
    rows = [l.split(",") for l in lines[1:]]
    P = np.array([[float(r[i]) for i in cmd] for r in rows])
    Y = np.array([[num(r[i]) for i in tip] for r in rows])
    change = np.r_[True, np.any(P[1:] != P[:-1], axis=1)]
    starts = list(np.flatnonzero(change)) + [len(P)]
    holds = [(a, b) for a, b in zip(starts[:-1], starts[1:]) if b - a >= round(min_hold / dt)]
    w = round(window / dt)
    steps = []
    for (ps, pe), (s, e) in zip(holds[:-1], holds[1:]):
        if pe != s:
            continue
        before, after = np.nanmean(Y[pe - w:pe], 0), np.nanmean(Y[e - w:e], 0)
        size = np.linalg.norm(after - before)
        steps.append((size, np.linalg.norm(Y[s:e - w] - after, axis=1) / size))
    cut = np.sort([s for s, _ in steps])[len(steps) // 2]
    large = [d for s, d in steps if s >= cut]
    n = min(len(d) for d in large)
    for k in range(n):
        col = np.sort([d[k] for d in large if not np.isnan(d[k])])
        if len(col) >= 10 and col[len(col) // 2] <= band:
            return max(k, 1)
    return None


if __name__ == "__main__":
    print(settling_periods(sys.argv[1], float(sys.argv[2]) if len(sys.argv) > 2 else 0.02))
