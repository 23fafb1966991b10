#!/usr/bin/env python3
"""A plant of another structure than softctl's simulator, for the exec-protocol tests.

No bellows, no valves: pressures follow their commands through a first-order lag
(tau 50 ms), the tip follows an algebraic "bend + extend" map through a second lag
(tau 80 ms), the measurement is one sample late, with 0.2 mm Gaussian noise and 1 %
dropouts. Deterministic (fixed seed). Speaks docs/protocol.md on stdin/stdout.
"""
import json
import math
import random
import sys

DT = 0.02
PMAX = 241.0
PHI = [math.radians(a) for a in (90.0, 210.0, 330.0)]
rng = random.Random(int(sys.argv[1]) if len(sys.argv) > 1 else 7)


def equilibrium(p):
    bx = -0.5 * sum(pi * math.cos(f) for pi, f in zip(p, PHI))
    by = -0.5 * sum(pi * math.sin(f) for pi, f in zip(p, PHI))
    ext = 0.18 * sum(p) / 3.0
    return [bx, by, 202.0 + ext - 0.002 * (bx * bx + by * by)]


def main():
    t = 0.0
    pressure = [0.0, 0.0, 0.0]
    tip = equilibrium(pressure)
    last = list(tip)
    out = sys.stdout
    out.write(json.dumps({"type": "hello", "dt": DT, "p_max_kpa": PMAX, "channels": 3, "t": 0.0,
                          "tip_mm": last, "pressure_kpa": pressure, "name": "lag plant"}) + "\n")
    out.flush()
    a_p = 1.0 - math.exp(-DT / 0.05)
    a_x = 1.0 - math.exp(-DT / 0.08)
    for line in sys.stdin:
        msg = json.loads(line)
        if msg["type"] == "stop":
            break
        cmd = msg["pressure_cmd_kpa"]
        pressure = [p + a_p * (c - p) for p, c in zip(pressure, cmd)]
        eq = equilibrium(pressure)
        measured = [x + rng.gauss(0.0, 0.2) for x in tip]   # the pose before this period
        tip = [x + a_x * (e - x) for x, e in zip(tip, eq)]
        t += DT
        seen = None if rng.random() < 0.01 else measured
        out.write(json.dumps({"type": "measurement", "t": round(t, 9), "tip_mm": seen,
                              "pressure_kpa": pressure}) + "\n")
        out.flush()


if __name__ == "__main__":
    main()
