"""What one `Controller.step` costs from Python, µs per call.

    python3 python/bench/controller_step.py [--calls N]

Identifies a model from a short simulated record, then steps the paper's controller
(feedforward inversion + task-space PI) along a circle of references with a measured tip
each period, as a notebook or a Python rig loop would. Reports the median over repeats
of the mean time per call, with the tip given as a NumPy array and as a dropout (None),
for the real-time inversion (`Controller.from_model`'s default) and the offline one
(`track`'s default, the library's multi-start solve: its cost is the solve's, not the
binding's).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

import softctl


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=20000, help="calls per repeat")
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()

    model = softctl.identify(softctl.Simulator(seed=0).collect(seconds=150, hold=3))
    rest = model.rest
    angles = np.linspace(0.0, 2 * np.pi, args.calls, endpoint=False)
    refs = [rest + np.array([30 * np.cos(a), 30 * np.sin(a), -10.0]) for a in angles]
    tips = [r + np.array([0.5, -0.3, 0.2]) for r in refs]

    def run(controller: softctl.Controller, with_tip: bool) -> float:
        controller.reset()
        step = controller.step
        start = time.perf_counter()
        if with_tip:
            for r, m in zip(refs, tips):
                step(r, m)
        else:
            for r in refs:
                step(r, None)
        return (time.perf_counter() - start) / args.calls * 1e6

    for inversion in ("realtime", "offline"):
        controller = softctl.Controller.from_model(model, inversion=inversion)
        run(controller, True)  # warm-up
        for label, with_tip in (("measured tip", True), ("dropout", False)):
            times = [run(controller, with_tip) for _ in range(args.repeats)]
            print(
                f"Controller.step, {inversion} inversion, {label}: "
                f"{statistics.median(times):.2f} µs/call "
                f"(median of {args.repeats} × {args.calls} calls; min {min(times):.2f})"
            )


if __name__ == "__main__":
    main()
