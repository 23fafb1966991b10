#!/usr/bin/env python3
"""The lag plant of lag_plant.py that also writes every line it receives to a log file.

Usage: recording_plant.py LOG [SEED]. Each received line is appended to LOG and flushed
before the plant answers, so the log holds everything softctl sent even if softctl dies
right after. With SOFTCTL_TEST_SLOW=1 each step takes 20 ms (a plant in real time).

RECORDING_PLANT_FAULT=KIND@N injects a fault from step N on (1-based), still logging every
line received: `bad_line` answers step N with a line that is not a measurement (a protocol
error), `null_tip` answers with no tip from then on (a marker dropout), `absurd_tip` with a
finite tip 10^7 mm away (a glitching bridge), `silent` stops answering (a timeout).
"""
import json
import math
import os
import random
import sys
import time

DT = 0.02
PMAX = 241.0
PHI = [math.radians(a) for a in (90.0, 210.0, 330.0)]
log = open(sys.argv[1], "a", buffering=1)
rng = random.Random(int(sys.argv[2]) if len(sys.argv) > 2 else 7)
slow = os.environ.get("SOFTCTL_TEST_SLOW") == "1"
fault, _, fault_at = os.environ.get("RECORDING_PLANT_FAULT", "").partition("@")
fault_at = int(fault_at) if fault_at else 0


def equilibrium(p):
    bx = -0.5 * sum(pi * math.cos(f) for pi, f in zip(p, PHI))
    by = -0.5 * sum(pi * math.sin(f) for pi, f in zip(p, PHI))
    ext = 0.18 * sum(p) / 3.0
    return [bx, by, 202.0 + ext - 0.002 * (bx * bx + by * by)]


def main():
    t = 0.0
    pressure = [0.0, 0.0, 0.0]
    tip = equilibrium(pressure)
    out = sys.stdout
    out.write(json.dumps({"type": "hello", "dt": DT, "p_max_kpa": PMAX, "channels": 3, "t": 0.0,
                          "tip_mm": tip, "pressure_kpa": pressure, "name": "recording plant"}) + "\n")
    out.flush()
    a_p = 1.0 - math.exp(-DT / 0.05)
    a_x = 1.0 - math.exp(-DT / 0.08)
    step = 0
    for line in sys.stdin:
        log.write(line if line.endswith("\n") else line + "\n")
        log.flush()
        msg = json.loads(line)
        if msg["type"] == "stop":
            break
        step += 1
        faulty = fault and step >= fault_at
        if faulty and fault == "silent":
            continue
        if faulty and fault == "bad_line" and step == fault_at:
            out.write('{"type":"measurement","oops":true}\n')
            out.flush()
            continue
        if slow:
            time.sleep(DT)
        cmd = msg["pressure_cmd_kpa"]
        pressure = [p + a_p * (c - p) for p, c in zip(pressure, cmd)]
        eq = equilibrium(pressure)
        measured = [x + rng.gauss(0.0, 0.2) for x in tip]
        tip = [x + a_x * (e - x) for x, e in zip(tip, eq)]
        t += DT
        if faulty and fault == "null_tip":
            measured = None
        elif faulty and fault == "absurd_tip":
            measured = [1.0e7, 0.0, 200.0]
        out.write(json.dumps({"type": "measurement", "t": round(t, 9), "tip_mm": measured,
                              "pressure_kpa": pressure}) + "\n")
        out.flush()


if __name__ == "__main__":
    main()
