#!/usr/bin/env python3
"""A small jittered record with the corner cases of softctl's resampling (dataset.rs).

For crates/core/tests/bruder_like_matches_numpy.rs, which compares softctl's resampled
samples with those of `reference/paper_structure.py --record-only` one by one. The record
(3 chambers, measured pressures, a 3-D tip, deterministic) has three episodes:

  a: 12 Hz-like rows (0.08 s median) starting at t = 12.345 s, the intervals scattered
     from 0.05 to 0.19 s, with
     - two rows closer than a period (a row the grid passes over: its command never shows),
     - an interval of 2.4 periods (interpolated) and one of 2.6 (its grid times have no
       tip and no pressure: longer than MAX_INTERPOLATED_PERIODS),
     - dropouts on both sides of rows that fall on the grid, and a dropout next to an
       interpolated grid time,
     - rows without measured pressures (the pressure of the grid times next to them is
       missing, the tip is not);
  b: rows every 0.08 s exactly (on the grid: read as they are), one missed frame (0.16 s);
  c: jittered again, starting at 0, ending 1e-12 s short of a whole number of periods
     (the last grid time is within 1e-9 dt of the last row: the last row, as it is).

Usage:
  python3 reference/jitter_edges.py > crates/core/tests/fixtures/bruder_like_edges.csv
"""
import math

DT = 0.08


def row(t, label, k, tip=True, pressure=True):
    cmd = [round(3.5 + 3.0 * math.sin(0.3 * k + i), 4) for i in range(3)]
    p = [round(c * 0.9 + 0.01 * k, 3) for c in cmd] if pressure else ["", "", ""]
    y = [round(10 * math.sin(0.21 * k), 3), round(5 * math.cos(0.17 * k), 3),
         round(150 + 0.1 * k, 3)] if tip else ["", "", ""]
    return f"{t:.6f},{label}," + ",".join(map(str, cmd + p + y))


def main():
    out = ["t,episode,P1_cmd,P2_cmd,P3_cmd,P1,P2,P3,x,y,z"]
    # a: intervals in periods of 0.08 s (most whole: on the grid from the first row)
    t = 12.345
    steps = ([1.0] * 6 + [0.75, 0.625] + [1.0] * 4 + [2.4] + [1.0] * 5 + [1.15, 0.85]
             + [1.0] * 4 + [2.6] + [1.0] * 6 + [1.3, 0.7, 1.0, 1.2, 0.8] + [1.0] * 8
             + [0.9, 1.1] + [1.0] * 6)
    no_tip = {3, 4, 14, 20, 21, 31}
    no_pressure = {9, 10, 25}
    for k in range(len(steps) + 1):
        out.append(row(t, "a", k, tip=k not in no_tip, pressure=k not in no_pressure))
        if k < len(steps):
            t += steps[k] * DT
    # b: on the grid, a missed frame
    for k in range(30):
        if k == 12:
            continue
        out.append(row(k * DT, "b", k, tip=k != 5))
    # c: jittered, the last row 1e-12 s short of the grid time
    t = 0.0
    steps_c = [1.0, 1.0, 1.2, 0.8, 1.0, 1.0, 0.95, 1.05, 1.0, 1.0, 1.0, 1.0]
    times = [0.0]
    for s in steps_c:
        t += s * DT
        times.append(t)
    times[-1] = len(steps_c) * DT - 1e-12
    for k, t in enumerate(times):
        out.append(f"{t!r},c," + row(0.0, "c", k).split(",", 2)[2])
    print("\n".join(out))


if __name__ == "__main__":
    main()
