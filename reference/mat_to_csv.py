#!/usr/bin/env python3
"""Converts a MATLAB record of episodes (Bruder et al.'s layout) to softctl's dataset CSV.

The .mat file (MATLAB v5 to v7.2, read by scipy.io.loadmat; a v7.3 file is HDF5: save it
again with `save(..., '-v7')`) holds a variable that is a struct array of episodes (or a
cell array of structs, or a single struct), each with the fields
  t  (N x 1)  time, s (increasing within the episode; it may restart in each)
  u  (N x n)  the inputs, n = 1 to 8: written as P1_cmd..Pn_cmd
  y  (N x m)  the tip, m = 2 or 3: written as x, y[, z]; a row with NaN in every
              coordinate is a sample without a tip (written empty)
Bruder et al.'s files have two such variables, `train` and `val`: convert each to its own
CSV. The output is `t,episode,P1_cmd..Pn_cmd,x,y[,z]` (docs/datasets.md), the episode label
being the 1-based index in the array, every number written as the shortest text that reads
back as the same double (nothing is rounded).

Units: the inputs are written as they are, times --u-scale (Bruder's are in [0, 7]: keep
them and identify with `--p-max 7`); the tip times --y-scale (25.4 turns inches into mm).
softctl's identification works in any input unit given with --p-max, and reports positions
in the tip's unit.

Usage:
  python3 reference/mat_to_csv.py data.mat --var train > train.csv
  python3 reference/mat_to_csv.py data.mat --var val --y-scale 25.4 --out validate.csv
"""
import argparse
import sys

import numpy as np


def fmt(v):
    """The shortest text that reads back as v, without a trailing `.0`."""
    v = float(v) + 0.0  # no -0
    s = repr(v)
    return s[:-2] if s.endswith(".0") else s


def episodes_of(value, name):
    """The episodes of a loaded variable (simplify_cells): a list of dicts t, u, y."""
    if isinstance(value, dict):
        value = [value]
    elif isinstance(value, np.ndarray) and value.dtype == object:
        value = list(value.ravel())
    if not isinstance(value, list) or not value or not all(isinstance(e, dict) for e in value):
        sys.exit(f"variable `{name}` is not a struct array (or cell array of structs) of episodes")
    out = []
    for i, e in enumerate(value):
        missing = [f for f in ("t", "u", "y") if f not in e]
        if missing:
            sys.exit(f"{name}({i + 1}) has no field {', '.join(missing)} (it has {', '.join(e)})")
        t = np.asarray(e["t"], dtype=float).reshape(-1)
        u = np.asarray(e["u"], dtype=float)
        y = np.asarray(e["y"], dtype=float)
        u = u.reshape(len(t), -1) if u.ndim < 2 else u
        y = y.reshape(len(t), -1) if y.ndim < 2 else y
        if u.shape[0] != len(t) and u.shape[1] == len(t):
            u = u.T  # inputs as rows
        if y.shape[0] != len(t) and y.shape[1] == len(t):
            y = y.T
        if u.shape[0] != len(t) or y.shape[0] != len(t):
            sys.exit(
                f"{name}({i + 1}): t has {len(t)} samples, u is {u.shape[0]} x {u.shape[1]}, "
                f"y {y.shape[0]} x {y.shape[1]}"
            )
        if not 1 <= u.shape[1] <= 8:
            sys.exit(f"{name}({i + 1}): {u.shape[1]} inputs (softctl takes 1 to 8)")
        if y.shape[1] not in (2, 3):
            sys.exit(f"{name}({i + 1}): a tip of {y.shape[1]} coordinates (2 or 3)")
        if np.any(np.diff(t) <= 0):
            k = int(np.argmax(np.diff(t) <= 0)) + 1
            sys.exit(f"{name}({i + 1}): t does not increase at sample {k + 1} ({t[k - 1]} then {t[k]})")
        out.append((t, u, y))
    n, m = out[0][1].shape[1], out[0][2].shape[1]
    for i, (_, u, y) in enumerate(out):
        if (u.shape[1], y.shape[1]) != (n, m):
            sys.exit(f"{name}({i + 1}): {u.shape[1]} inputs and {y.shape[1]} tip coordinates, "
                     f"{name}(1) has {n} and {m}")
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("mat", help="the .mat file")
    ap.add_argument("--var", help="the variable (default: the file's only one)")
    ap.add_argument("--u-scale", type=float, default=1.0, help="factor on the inputs")
    ap.add_argument("--y-scale", type=float, default=1.0, help="factor on the tip")
    ap.add_argument("--out", help="output CSV (default: stdout)")
    a = ap.parse_args()
    import scipy.io

    mat = scipy.io.loadmat(a.mat, simplify_cells=True)
    names = [k for k in mat if not k.startswith("__")]
    if a.var is None:
        if len(names) != 1:
            sys.exit(f"{a.mat} holds {', '.join(names) or 'no variable'}: choose one with --var")
        a.var = names[0]
    if a.var not in mat:
        sys.exit(f"{a.mat} has no variable `{a.var}` (it has {', '.join(names)})")
    eps = episodes_of(mat[a.var], a.var)
    n, m = eps[0][1].shape[1], eps[0][2].shape[1]
    header = ["t", "episode"] + [f"P{i + 1}_cmd" for i in range(n)] + ["x", "y", "z"][:m]
    out = open(a.out, "w", encoding="utf-8", newline="\n") if a.out else sys.stdout
    out.write(",".join(header) + "\n")
    for e, (t, u, y) in enumerate(eps):
        u = u * a.u_scale if a.u_scale != 1.0 else u
        y = y * a.y_scale if a.y_scale != 1.0 else y
        for k in range(len(t)):
            if np.all(np.isnan(y[k])):
                tip = "," * (m - 1)
            elif np.any(np.isnan(y[k])):
                sys.exit(f"{a.var}({e + 1}) sample {k + 1}: a tip with some coordinates NaN")
            else:
                tip = ",".join(fmt(v) for v in y[k])
            if np.any(np.isnan(u[k])) or np.isnan(t[k]):
                sys.exit(f"{a.var}({e + 1}) sample {k + 1}: NaN in t or u")
            out.write(f"{fmt(t[k])},{e + 1},{','.join(fmt(v) for v in u[k])},{tip}\n")
    if a.out:
        out.close()
    print(f"{a.var}: {len(eps)} episodes, {sum(len(t) for t, _, _ in eps)} rows, "
          f"{n} inputs, {m} tip coordinates", file=sys.stderr)


if __name__ == "__main__":
    main()
