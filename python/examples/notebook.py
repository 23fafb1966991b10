"""softctl from a notebook: simulate → identify → track → plot (CI runs this).

    python3 python/examples/notebook.py [--out helix.png] [--seconds 150]

A staircase on the simulated actuator, a model identified from it (Table I, ρ(A)), the
model's predicted stability for the paper's gains, a helix tracked with the model's own
gains, and Fig. 7 (desired and measured tip) and Fig. 8 (x, y, z over time) as one PNG.
"""

from __future__ import annotations

import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import softctl  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="helix.png", help="PNG to write")
    parser.add_argument("--seconds", type=float, default=150.0, help="staircase length, s")
    args = parser.parse_args()

    sim = softctl.Simulator(unit=0, seed=0)
    data = sim.collect(seconds=args.seconds, hold=3)
    print(f"collected {len(data)} samples, columns {', '.join(data.columns)}")

    model = softctl.identify(data)
    print(model)
    print("Table I (static map RMSE, mm):")
    print(model.table_i[["rmse_mm", "cv_rmse_mm"]].round(2).to_string())
    print(f"rho(A) = {model.rho_a:.3f}, default gains K_P {model.gains[0]:.2f}, K_I {model.gains[1]:.2f}")
    paper = model.stability(2.0, 5.0)
    print(f"paper's gains K_P 2, K_I 5: rho(A_aug) = {paper['rho_A_aug']:.3f} ({paper['regime']})")

    log, summary = softctl.track(model, sim, "helix", speed=10)
    print(f"helix at 10 mm/s: RMSE {summary['rmse_mm']:.2f} mm "
          f"(vs noise-free tip {summary['rmse_true_mm']:.2f} mm), max {summary['max_error_mm']:.1f} mm")

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    ax = axes[0]
    ax.plot(log["x_ref"], log["y_ref"], "k--", lw=1, label="desired")
    ax.plot(log["x"], log["y"], lw=0.8, label="measured")
    ax.set_xlabel("$X_A$ (mm)")
    ax.set_ylabel("$Y_A$ (mm)")
    ax.set_aspect("equal")
    ax.legend()
    ax.set_title("Fig. 7: helix at 10 mm/s")
    ax = axes[1]
    for axis in "xyz":
        ax.plot(log["t"], log[f"{axis}_ref"], "k--", lw=0.8)
        ax.plot(log["t"], log[axis], lw=0.8, label=axis)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("tip (mm)")
    ax.legend()
    ax.set_title(f"Fig. 8: RMSE {summary['rmse_mm']:.2f} mm")
    fig.tight_layout()
    fig.savefig(args.out, dpi=120)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
