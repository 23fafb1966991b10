#!/usr/bin/env python3
"""A zoo plant in pure Python (stdlib only), speaking softctl's exec protocol.

An independent implementation of the equations of docs/zoo.md, written from the document
and not from the Rust code (crates/sim/src/zoo/), to cross-check it:
crates/cli/tests/zoo_python_matches_rust.rs drives this script and `ZooPlant` with the
same commands and requires the same measurements to 1e-6 mm with the noise off.

    python3 zoo_plant.py                      # the `modal` member, knobs built in below
    python3 zoo_plant.py --params knobs.json  # any knob set (the JSON layout of ZooParams)
    python3 zoo_plant.py --seed 3             # another noise stream
    python3 zoo_plant.py --noiseless          # no tip or pressure noise, no dropouts

    softctl collect --plant exec:"python3 crates/sim/zoo/zoo_plant.py" --out data.csv

The noise comes from Python's `random` (Mersenne Twister), not ChaCha8: with noise on, the
two implementations agree in distribution, not sample by sample.
"""
import json
import math
import random
import sys

H = 1e-3  # inner step, s (1 kHz)

# The `modal` member (docs/zoo.md): the zoo's defaults with the changes of that row.
MODAL = {
    "dt": 0.02,
    "p_max": 241.0,
    "valve": {"dead_time": 0.005, "tau_fill": 0.04, "tau_exhaust": 0.08},
    "hysteresis": {"width": 0.0, "plays": 4},
    "statics": {
        "phi0_deg": 90.0,
        "chamber_gain": [1.0, 0.96, 1.03],
        "bend_gain": 0.0045,
        "bend_max": 0.7,
        "ext_gain": 0.16,
        "ext_coupling": 20.0,
        "link_length": 160.0,
        "pivot_height": 30.0,
    },
    "modes": {"bend_freq": 2.0, "bend_zeta": 0.12, "axial_freq": 3.0, "axial_zeta": 0.2},
    "sensing": {"noise": 0.3, "pressure_noise": 0.2, "latency": 1, "dropout": 0.005},
    "frame": {"origin": "rest", "rotation_deg": 0.0},
}


class SecondOrder:
    """q'' + 2 zeta w q' + w^2 q = w^2 q_eq, stepped exactly over H with q_eq held."""

    def __init__(self, f_n, zeta):
        w = 2.0 * math.pi * f_n
        sig = zeta * w
        disc = zeta * zeta - 1.0
        if disc < -1e-12:
            wd = w * math.sqrt(-disc)
            c, s = math.cos(wd * H), math.sin(wd * H) / wd
        elif disc > 1e-12:
            kap = w * math.sqrt(disc)
            c, s = math.cosh(kap * H), math.sinh(kap * H) / kap
        else:
            c, s = 1.0, H
        e = math.exp(-sig * H)
        # exp(A H) = e^{-sig H} [c I + s (A + sig I)], A = [[0, 1], [-w^2, -2 sig]]
        self.a11 = e * (c + s * sig)
        self.a12 = e * s
        self.a21 = -e * s * w * w
        self.a22 = e * (c - s * sig)
        # input column (I - Phi) e1: (q_eq, 0) is the fixed point
        self.b1 = 1.0 - self.a11
        self.b2 = -self.a21

    def step(self, x, q_eq):
        q, v = x
        return [self.a11 * q + self.a12 * v + self.b1 * q_eq,
                self.a21 * q + self.a22 * v + self.b2 * q_eq]


class Plant:
    def __init__(self, k, seed):
        self.k = k
        st = k["statics"]
        self.dt = k["dt"]
        self.p_max = k["p_max"]
        self.n_inner = int(round(self.dt / H))
        self.n_dead = int(round(k["valve"]["dead_time"] / H))
        self.fifo = [[0.0, 0.0, 0.0] for _ in range(self.n_dead)]
        self.decay_fill = math.exp(-H / k["valve"]["tau_fill"])
        self.decay_exh = math.exp(-H / k["valve"]["tau_exhaust"])
        self.p = [0.0, 0.0, 0.0]
        w, n = k["hysteresis"]["width"], k["hysteresis"]["plays"]
        self.r = [0.5 * w * (2 * j - 1) / n for j in range(1, n + 1)]
        self.y = [[0.0] * n for _ in range(3)]
        self.peff = [0.0, 0.0, 0.0]
        self.angles = [math.radians(st["phi0_deg"] + 120.0 * i) for i in range(3)]
        self.bend = SecondOrder(k["modes"]["bend_freq"], k["modes"]["bend_zeta"])
        self.axial = SecondOrder(k["modes"]["axial_freq"], k["modes"]["axial_zeta"])
        rest = self.q_eq([0.0, 0.0, 0.0])
        self.x = [[rest[0], 0.0], [rest[1], 0.0], [rest[2], 0.0]]
        origin = k["frame"]["origin"]
        if origin == "base":
            self.o = [0.0, 0.0, 0.0]
        elif origin == "rest":
            self.o = self.tip_base(rest)
        elif origin == "top":
            self.o = self.tip_base(self.q_eq([self.p_max] * 3))
        else:
            self.o = list(origin["point"])
        a = math.radians(k["frame"]["rotation_deg"])
        self.ca, self.sa = math.cos(a), math.sin(a)
        self.n = 0
        sens = k["sensing"]
        self.history = [self.out(self.tip_base(rest))] * (sens["latency"] + 1)
        self.rng = random.Random(seed)

    def q_eq(self, peff):
        st = self.k["statics"]
        bx = by = total = 0.0
        for m, p, ang in zip(st["chamber_gain"], peff, self.angles):
            bx -= st["bend_gain"] * m * p * math.cos(ang)
            by -= st["bend_gain"] * m * p * math.sin(ang)
            total += m * p
        mag = math.hypot(bx, by)
        if mag > 0.0:
            theta = st["bend_max"] * math.tanh(mag / st["bend_max"])
            bx, by = bx * theta / mag, by * theta / mag
        else:
            theta = 0.0
        return [bx, by, st["ext_gain"] * total / 3.0 - st["ext_coupling"] * theta * theta]

    def tip_base(self, q):
        st = self.k["statics"]
        theta = math.hypot(q[0], q[1])
        length = st["link_length"] + q[2]
        if theta > 0.0:
            horiz = length * math.sin(theta) / theta
        else:
            horiz = length
        return [horiz * q[0], horiz * q[1], st["pivot_height"] + length * math.cos(theta)]

    def out(self, pb):
        dx, dy, dz = pb[0] - self.o[0], pb[1] - self.o[1], pb[2] - self.o[2]
        return [self.ca * dx - self.sa * dy, self.sa * dx + self.ca * dy, dz]

    def inner(self, u):
        self.fifo.append(u)
        c = self.fifo.pop(0)
        for i in range(3):
            decay = self.decay_fill if c[i] > self.p[i] else self.decay_exh
            self.p[i] = c[i] + (self.p[i] - c[i]) * decay
            ys = self.y[i]
            for j, r in enumerate(self.r):
                ys[j] = max(self.p[i] - r, min(self.p[i] + r, ys[j]))
            lag = self.p[i] - sum(ys) / len(ys)
            s = self.p[i] / self.p_max
            self.peff[i] = self.p[i] - 4.0 * s * (1.0 - s) * lag
        eq = self.q_eq(self.peff)
        self.x[0] = self.bend.step(self.x[0], eq[0])
        self.x[1] = self.bend.step(self.x[1], eq[1])
        self.x[2] = self.axial.step(self.x[2], eq[2])

    def sample(self):
        """The measured tip (or None) and pressures now."""
        sens = self.k["sensing"]
        truth = self.history[0]
        tip = [v + sens["noise"] * self.rng.gauss(0.0, 1.0) for v in truth]
        dropped = self.rng.random() < sens["dropout"]
        press = [v + sens["pressure_noise"] * self.rng.gauss(0.0, 1.0) for v in self.p]
        return (None if dropped else tip), press

    def step(self, cmd):
        u = [min(max(v, 0.0), self.p_max) for v in cmd]
        for _ in range(self.n_inner):
            self.inner(u)
        self.n += 1
        self.history.append(self.out(self.tip_base([x[0] for x in self.x])))
        self.history.pop(0)
        return self.sample()


def main(argv):
    knobs, seed = MODAL, 0
    name = "zoo:modal (python)"
    noiseless = False
    i = 0
    while i < len(argv):
        if argv[i] == "--params":
            with open(argv[i + 1]) as f:
                knobs = json.load(f)
            name = "zoo (python) " + argv[i + 1]
            i += 2
        elif argv[i] == "--seed":
            seed = int(argv[i + 1])
            i += 2
        elif argv[i] == "--noiseless":
            noiseless = True
            i += 1
        else:
            sys.stderr.write("usage: zoo_plant.py [--params FILE.json] [--seed N] [--noiseless]\n")
            return 2
    if noiseless:
        knobs = json.loads(json.dumps(knobs))
        knobs["sensing"].update({"noise": 0.0, "pressure_noise": 0.0, "dropout": 0.0})
    plant = Plant(knobs, seed)
    tip, press = plant.sample()
    if tip is None:  # the first sample always has a tip
        tip = list(plant.history[0])
    out = sys.stdout
    out.write(json.dumps({"type": "hello", "dt": plant.dt, "p_max_kpa": plant.p_max,
                          "channels": 3, "t": 0.0, "tip_mm": tip, "pressure_kpa": press,
                          "name": name}) + "\n")
    out.flush()
    for line in sys.stdin:
        if not line.strip():
            continue
        msg = json.loads(line)
        if msg["type"] == "stop":
            break
        tip, press = plant.step(msg["pressure_cmd_kpa"])
        out.write(json.dumps({"type": "measurement", "t": plant.n * plant.dt, "tip_mm": tip,
                              "pressure_kpa": press}) + "\n")
        out.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
