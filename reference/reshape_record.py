#!/usr/bin/env python3
"""Cuts, thins and splits a softctl dataset CSV into another one (for test fixtures).

Keeps the data rows `--skip` to `--skip + --rows` (the header is not counted), then every
`--every`-th of them (a record at a longer period: 2 makes 25 Hz of 50 Hz), drops the
columns named by `--drop` (e.g. `z` for a planar tip, `P1,P2,P3` for no measured
pressures), and with `--episodes E > 1` splits the kept rows into E consecutive episodes of
equal length with an `episode` column (labels e1..eE) and the time restarting at 0 in each
(t minus the episode's first t, written to 1 µs like softctl's writer). Values are copied as
text, so nothing is rounded again.

Usage:
  python3 reference/reshape_record.py IN.csv --skip 3500 --rows 5400 --episodes 3 \\
      --drop P1,P2,P3,z > OUT.csv
"""
import argparse


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("data")
    ap.add_argument("--skip", type=int, default=0)
    ap.add_argument("--rows", type=int, default=None)
    ap.add_argument("--every", type=int, default=1)
    ap.add_argument("--episodes", type=int, default=1)
    ap.add_argument("--drop", default="")
    a = ap.parse_args()
    with open(a.data, encoding="utf-8") as f:
        lines = [l.rstrip("\r\n") for l in f if l.strip()]
    names = lines[0].split(",")
    drop = {c for c in a.drop.split(",") if c}
    missing = drop - set(names)
    if missing:
        raise SystemExit(f"no column {sorted(missing)} in {a.data}")
    keep = [i for i, c in enumerate(names) if c not in drop]
    t_col = names.index("t")
    body = lines[1 + a.skip:]
    if a.rows is not None:
        body = body[: a.rows]
    body = body[:: a.every]
    out = [names[i] for i in keep]
    if a.episodes > 1:
        out.insert(1, "episode")
    print(",".join(out))
    per = len(body) // a.episodes
    for e in range(a.episodes):
        rows = body[e * per:(e + 1) * per] if e < a.episodes - 1 else body[e * per:]
        t0 = float(rows[0].split(",")[t_col])
        for row in rows:
            fields = row.split(",")
            vals = [fields[i] for i in keep]
            if a.episodes > 1:
                vals[keep.index(t_col)] = f"{float(fields[t_col]) - t0:.6f}"
                vals.insert(1, f"e{e + 1}")
            print(",".join(vals))


if __name__ == "__main__":
    main()
