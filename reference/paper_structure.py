#!/usr/bin/env python3
"""The paper structure of Kumar & Barth in numpy, for n chambers (1-8) and m tip coordinates (2, 3).

How it was made: written by hand from softctl's Rust code, which is the specification of the
equations here (crates/core/src/identify/{dataset,static_map,pipeline,residual}.rs, branch
`nchan`), re-expressed with whole-matrix numpy operations instead of softctl's streaming
loops, so that crates/core/tests/paper_structure_matches_numpy.rs (records on the grid)
and bruder_like_matches_numpy.rs (jittered records, resampled) can check softctl's
`identify` and `pooled_prediction_errors` against it to 1e-6 relative. It shares no code
with softctl. What it mirrors, step by step:

1. Reading the record (dataset.rs, `Dataset::parse_csv`). Header `t[,episode],
   P1_cmd..Pn_cmd[,P1..Pn],x,y[,z]` in any order, further columns ignored; n from the
   `P*_cmd` columns, m = 3 with a `z` column, else 2; measured pressures when P1..Pn are
   all there. Blank lines and a leading byte-order mark are skipped, fields are trimmed.
   An empty tip (every coordinate) is a dropout, empty pressures (all) a sample without
   them. Episodes are the blocks of rows with one `episode` label (the whole file without
   the column); nothing spans two. The period is --dt, else the median row interval within
   episodes (dataset.rs `median`: the mean of the middle two for an even count; 0.02 s
   without an interval). Then per episode (`on_grid`: an interval is k = round(interval /
   dt) >= 1 periods within 1 % of a period):
   - all intervals on the grid: the rows as they are, an interval of k >= 2 periods a gap
     of k - 1 samples with the previous row's command and pressures and no tip;
   - else (a jittered log, e.g. Bruder et al.'s): `check_rate` (the median of every 25
     intervals, windows moved by 5, within 20 % of dt, else refused), then `resample`
     onto t0 + j dt from the episode's first row, count = floor(span / dt + 1e-9) + 1
     samples: row a is the last with t_a <= t + 1e-9 dt; a grid time within 1e-9 dt of
     t_a, or after the last row, is row a as it is; else the command is a's and tip and
     pressures are interpolated linearly between a and the next row b when both have one
     and t_b - t_a <= 2.5 dt, else missing (see `resample`).
   The timing is counted as dataset.rs's `Timing` (intervals, median, min, max, share off
   the grid, episodes resampled, samples missing: filled gaps plus grid samples that lost
   their row a's tip), and more than 10 % missing samples is refused. The other input
   checks of softctl (magnitudes, field-level errors) are not repeated.
2. Equilibria (static_map.rs, `equilibria`): per episode, a hold is a maximal run of
   samples with the identical command (all n values equal); holds shorter than
   round(1 s / dt) samples are skipped; the equilibrium is the mean of the valid tips
   among the hold's last round(0.5 s / dt) samples, skipped if fewer than half are valid
   (every round() here is Rust's, halves away from zero).
3. The static points (pipeline.rs, `static_points`): q = C(d + n, n). The holds are used
   if there are more than q of them, or if the samples in holds of at least 1 s make up at
   least half of the record. Else the quasi-static samples: sample k (at least
   w = max(round(0.5 s / dt), 1) samples into its episode, with a tip) whose command moved
   by at most 0.05 P_max/s * 0.5 s (max over chambers) from sample k - w and by at most
   that from each sample to the next over k - w .. k; used if there are at least 4q + 1.
   Else every sample with a tip.
4. The static map (static_map.rs, `Basis::new`, `fit_static_map`): monomials of
   u = P/P_max of total degree <= d, graded; within a degree, fewer distinct variables
   first, then descending lexicographic exponents (u1, ..., un). Refused with fewer than
   q + 1 points, or a design matrix Phi of numerical rank < q (singular values relative to
   the largest, 1e-10). W = argmin ||Phi W - Y||^2 + lambda ||W||^2, q x m, solved as the
   least-squares problem [Phi; sqrt(lambda) I] W = [Y; 0].
5. Residuals and delay state (residual.rs): r_k = p_k - W^T Theta(P_cmd,k / P_max)
   (m components), z_k = [r_k; r_{k-1}; ...; r_{k-t_r}] (n_z = m (t_r + 1)).
6. EDMDc (residual.rs, `fit_residual_model_on` over the episodes): a snapshot pair
   (z_k, z_{k+1}, u_k = P_cmd,k in kPa) for every k with start + t_r <= k <= end - 2 in an
   episode [start, end) whose tip is measured at every sample k - t_r .. k + 1. At least
   4 (n_z + n) pairs. mu, s: mean and sample standard deviation (ddof = 1) of the Z1 and U
   snapshots; a signal with s <= 1e-9 max(|mu|, 1) (Z1) or s <= 1e-9 (U) is refused.
   Z1 and Z2 are normalised by (mu_z, s_z), U by (mu_u, s_u), Omega = [Z1~; U~],
   G = Z2~ Omega^T (Omega Omega^T + lambda I)^-1, A = G[:, :n_z], B = G[:, n_z:];
   mu_z_next is the (raw) mean of the Z2 snapshots. M = C S_z B S_u^-1 (m x n), rho(A).
7. Prediction errors (residual.rs, `pooled_prediction_errors`, each episode on its own,
   errors pooled): one step of the model in physical units is
   z' = mu_z_next + S_z (A S_z^-1 (z - mu_z) + B S_u^-1 (u - mu_u)). For every k of an
   episode [start, end): static_only compares every measured tip p_k with f(P_k). For
   k <= end - 2: if k >= start + t_r and r_{k-t_r..k} are all measured, z_k is the measured
   delay state; one_step compares p_{k+1} (if measured) with f(P_{k+1}) + C z'(z_k, P_k);
   the first such z_k starts the open-loop state, which from then on is stepped with every
   P_k (k up to end - 2) and compared, f(P_{k+1}) + C z_open, with every measured p_{k+1}.
   RMSE per axis sqrt(mean e^2) (0 with no samples), total = norm of the per-axis RMSEs.

The history t_r is given (softctl's cross-validated choice is not mirrored) and there is
no hold-out (the model is fitted on, and its errors measured over, the whole record: the
`identify` setting holdout = 0).

Output (JSON on stdout): the arguments (`args`, with the period used), n, m, the sample
count after gap filling and resampling, the episodes as [start, end) sample ranges, the
dropouts (samples without a tip, the filled gaps included), `n_equilibria` and
`static_source` (holds / quasi_static / all_samples), the basis `exponents`, W (q x m,
row-major lists), the snapshot count, A, B, mu_z, mu_z_next, s_z, mu_u, s_u, M, rho_A, and
`prediction_errors` ({static_only, one_step, open_loop}: per-axis RMSE (m entries), total,
samples compared). When an episode was resampled, also `timing` (as above) and `labels`.
With --predict OTHER.csv, `prediction`: OTHER's period, timing, samples, episodes, labels
and dropouts, and the fitted model's errors on it `pooled` over its episodes and
`per_episode` (each alone), OTHER read at --predict-dt or its own median interval. With
--record-only, only the record as read: dt, timing, episodes, labels, which were
resampled, and every sample (t, command, pressure, tip; null when missing).

Usage:
  python3 reference/paper_structure.py DATA.csv --p-max P --degree D --history H \\
      [--lambda-static 1e-4] [--lambda-edmd 1e-4] [--dt DT] \\
      [--predict OTHER.csv [--predict-dt DT]] > out.json
  python3 reference/paper_structure.py DATA.csv --record-only [--dt DT] > record.json
"""
import argparse
import json
import math
import sys

import numpy as np

PERIOD_TOLERANCE = 0.01
RATE_WINDOW = 25
RATE_TOLERANCE = 0.2
MAX_INTERPOLATED_PERIODS = 2.5
MAX_MISSED_FRACTION = 0.1
MIN_HOLD_S = 1.0
EQUILIBRIUM_WINDOW_S = 0.5
QUASI_STATIC_RATE = 0.05
QUASI_STATIC_WINDOW_S = 0.5
RANK_TOLERANCE = 1e-10
MAX_BASIS = 210


def rust_round(x):
    """Rust's f64::round: halves away from zero (Python's round() rounds them to even)."""
    return int(math.copysign(math.floor(abs(x) + 0.5), x))


# ---------------------------------------------------------------------------------------
# 1. the record


def median(values):
    """dataset.rs `median`: the middle value, the mean of the middle two for an even count."""
    v = sorted(values)
    k = len(v) // 2
    return v[k] if len(v) % 2 == 1 else 0.5 * (v[k - 1] + v[k])


def on_grid(interval, dt):
    """dataset.rs `on_grid`: a whole number >= 1 of periods, within PERIOD_TOLERANCE."""
    periods = rust_round(interval / dt)
    return periods >= 1 and abs(interval - periods * dt) <= PERIOD_TOLERANCE * dt


def check_rate(label, times, period):
    """dataset.rs `check_rate`: the median of every RATE_WINDOW intervals (windows moved by
    ceil(w / 5), the last one ending at the last interval) within RATE_TOLERANCE of period."""
    intervals = [b - a for a, b in zip(times, times[1:])]
    w = min(RATE_WINDOW, len(intervals))
    start = 0
    while start + w <= len(intervals):
        local = median(intervals[start:start + w]) if w > 0 else period
        if abs(local - period) > RATE_TOLERANCE * period:
            sys.exit(
                f"episode {label!r}: rows {local} s apart at row {start + 1}, against {period} s "
                "over the record: the rate changes within the episode"
            )
        if start + w == len(intervals):
            break
        start = min(start + -(-w // 5), len(intervals) - w)


def lerp(x, y, w):
    """x + (y - x) w, entry by entry, in nalgebra's order of operations."""
    return [a + (b - a) * w for a, b in zip(x, y)]


def resample(rows, dt):
    """dataset.rs `resample`: the rows (t, command, pressure or None, tip or None) of a
    jittered episode on the grid t0 + j dt, j < count = floor(span / dt + 1e-9) + 1.

    Grid time t takes row a, the last row with t_a <= t + 1e-9 dt. If |t - t_a| <= 1e-9 dt
    (the row is at the grid time) or a is the episode's last row, the sample is row a
    (command, pressure and tip as they are). Else, with b the next row, the command is a's
    (held until b) and the pressure and tip are a + (b - a)(t - t_a)/(t_b - t_a) when both
    rows have one and t_b - t_a <= MAX_INTERPOLATED_PERIODS dt, else missing. Returns the
    samples and how many lost a tip that row a had (Timing::missed)."""
    t0 = rows[0][0]
    span = rows[-1][0] - t0
    count = math.floor(span / dt + 1e-9) + 1
    out, missed, k = [], 0, 0
    for j in range(count):
        t = t0 + j * dt
        while k + 1 < len(rows) and rows[k + 1][0] <= t + 1e-9 * dt:
            k += 1
        ta, cmd, pa, ya = rows[k]
        if abs(t - ta) <= 1e-9 * dt or k + 1 == len(rows):
            p, y = pa, ya
        else:
            tb, _, pb, yb = rows[k + 1]
            gap = tb - ta
            w = (t - ta) / gap
            close = gap <= MAX_INTERPOLATED_PERIODS * dt
            p = lerp(pa, pb, w) if close and pa is not None and pb is not None else None
            y = lerp(ya, yb, w) if close and ya is not None and yb is not None else None
        if y is None and ya is not None:
            missed += 1
        out.append((t, cmd, p, y))
    return out, missed


def read_record(path, dt=None):
    """The record on the period's grid: commands (N x n), tips (N x m, NaN rows for a
    dropout), episodes [(start, end)], dt, and what dataset.rs's `Timing` reports (with the
    episode labels, which were resampled, and the measured pressures, N x n or None)."""
    with open(path, encoding="utf-8") as f:
        text = f.read()
    if text.startswith("\ufeff"):
        text = text[1:]
    lines = [l.rstrip("\r") for l in text.split("\n")]
    lines = [l for l in lines if l.strip()]
    names = [c.strip() for c in lines[0].split(",")]
    col = {c: i for i, c in enumerate(names)}
    n = 0
    while f"P{n + 1}_cmd" in col:
        n += 1
    if n == 0:
        sys.exit("no command column P1_cmd")
    tip_names = ["x", "y", "z"] if "z" in col else ["x", "y"]
    m = len(tip_names)
    ep_col = col.get("episode")
    p_names = [f"P{i + 1}" for i in range(n)]
    has_p = all(c in col for c in p_names)

    rows = []  # (label, t, command, tip or None, pressure or None)
    for l in lines[1:]:
        fields = [c.strip() for c in l.split(",")]
        if len(fields) != len(names):
            sys.exit(f"a row with {len(fields)} fields, the header has {len(names)}")
        label = fields[ep_col] if ep_col is not None else ""
        t = float(fields[col["t"]])
        cmd = [float(fields[col[f"P{i + 1}_cmd"]]) for i in range(n)]
        raw_tip = [fields[col[c]] for c in tip_names]
        if all(v == "" for v in raw_tip):
            tip = None
        else:
            tip = [float(v) for v in raw_tip]
        pressure = None
        if has_p:
            raw_p = [fields[col[c]] for c in p_names]
            if not all(v == "" for v in raw_p):
                pressure = [float(v) for v in raw_p]
        rows.append((label, t, cmd, tip, pressure))

    # episodes: blocks of one label
    blocks = []
    for i, row in enumerate(rows):
        if not blocks or blocks[-1][0] != row[0]:
            if any(b[0] == row[0] for b in blocks):
                sys.exit(f"episode {row[0]!r} comes back after another one")
            blocks.append([row[0], i, i + 1])
        else:
            blocks[-1][2] = i + 1
    for label, a, b in blocks:
        for i in range(a + 1, b):
            if rows[i][1] <= rows[i - 1][1]:
                sys.exit(f"episode {label!r}: t = {rows[i][1]} s does not increase")

    intervals = [rows[i + 1][1] - rows[i][1] for _, a, b in blocks for i in range(a, b - 1)]
    med = median(intervals) if intervals else None
    given = dt is not None
    if dt is None:
        dt = med if med is not None else 0.02

    commands, tips, pressures, episodes, resampled = [], [], [], [], []
    times_out = []
    missed = off = 0
    for label, a, b in blocks:
        start = len(commands)
        times = [rows[i][1] for i in range(a, b)]
        grid = [on_grid(y - x, dt) for x, y in zip(times, times[1:])]
        off += grid.count(False)
        regular = all(grid)
        if regular:
            for i in range(a, b):
                _, t, cmd, tip, pressure = rows[i]
                if i > a:
                    periods = rust_round((t - rows[i - 1][1]) / dt)
                    for j in range(1, periods):  # a gap: the command held, no tip
                        missed += 1
                        commands.append(rows[i - 1][2])
                        tips.append([math.nan] * m)
                        pressures.append(rows[i - 1][4])
                        times_out.append(rows[i - 1][1] + j * dt)
                commands.append(cmd)
                tips.append(tip if tip is not None else [math.nan] * m)
                pressures.append(pressure)
                times_out.append(t)
        else:
            check_rate(label, times, dt)
            grid_rows, lost = resample([(r[1], r[2], r[4], r[3]) for r in rows[a:b]], dt)
            missed += lost
            for t, cmd, pressure, tip in grid_rows:
                times_out.append(t)
                commands.append(cmd)
                tips.append(tip if tip is not None else [math.nan] * m)
                pressures.append(pressure)
        episodes.append((start, len(commands)))
        resampled.append(not regular)
    if missed > MAX_MISSED_FRACTION * len(commands):
        sys.exit(f"{missed} of {len(commands)} samples missing: is the period right?")
    timing = {
        "dt": dt,
        "given": given,
        "intervals": len(intervals),
        "median": med if med is not None else dt,
        "min": min(intervals) if intervals else dt,
        "max": max(intervals) if intervals else dt,
        "off_period": off / max(len(intervals), 1),
        "resampled": sum(resampled),
        "missed": missed,
    }
    info = {
        "labels": [label if label else path for label, _, _ in blocks],
        "resampled": resampled,
        "timing": timing,
        "times": times_out,
        "pressures": (
            np.array([p if p is not None else [math.nan] * n for p in pressures], dtype=float)
            if has_p
            else None
        ),
    }
    return np.array(commands, dtype=float), np.array(tips, dtype=float), episodes, dt, info


# ---------------------------------------------------------------------------------------
# 2.-4. the static map


def exponents(n, degree):
    """Exponent vectors of the basis: graded; fewer distinct variables first; descending lex."""

    def compositions(total, parts):
        if parts == 1:
            yield (total,)
            return
        for a in range(total + 1):
            for rest in compositions(total - a, parts - 1):
                yield (a,) + rest

    out = []
    for d in range(degree + 1):
        group = sorted(compositions(d, n), reverse=True)  # descending lexicographic
        group.sort(key=lambda e: sum(1 for x in e if x > 0))  # stable: fewer variables first
        out += group
    return np.array(out, dtype=int)


def basis(U, ex):
    """Theta(u) of each row of U (N x n): N x q."""
    return np.prod(U[:, None, :] ** ex[None, :, :], axis=2)


def holds(commands, start, end):
    """Maximal runs [a, b) of identical commands within [start, end)."""
    out = []
    a = start
    for k in range(start + 1, end + 1):
        if k == end or not np.array_equal(commands[k], commands[a]):
            out.append((a, k))
            a = k
    return out


def equilibria(commands, tips, episodes, dt):
    window = rust_round(EQUILIBRIUM_WINDOW_S / dt)
    min_len = rust_round(MIN_HOLD_S / dt)
    P, Y = [], []
    for start, end in episodes:
        for a, b in holds(commands, start, end):
            if b - a < min_len:
                continue
            tail = tips[b - window:b]
            valid = tail[~np.isnan(tail[:, 0])]
            if 2 * len(valid) >= window:
                P.append(commands[a])
                Y.append(valid.mean(axis=0))
    return np.array(P).reshape(-1, commands.shape[1]), np.array(Y).reshape(-1, tips.shape[1])


def static_points(commands, tips, episodes, dt, degree, p_max):
    n = commands.shape[1]
    q = math.comb(degree + n, n)
    P, Y = equilibria(commands, tips, episodes, dt)
    min_len = rust_round(MIN_HOLD_S / dt)
    held = sum(b - a for s, e in episodes for a, b in holds(commands, s, e) if b - a >= min_len)
    total = sum(e - s for s, e in episodes)
    if len(P) > q or 2 * held >= total:
        return P, Y, "holds"
    w = max(rust_round(QUASI_STATIC_WINDOW_S / dt), 1)
    limit = QUASI_STATIC_RATE * p_max * QUASI_STATIC_WINDOW_S
    step = np.zeros(len(commands))  # step[j] = max |P_{j+1} - P_j|
    step[:-1] = np.max(np.abs(np.diff(commands, axis=0)), axis=1)
    measured = ~np.isnan(tips[:, 0])
    quasi = []
    for s, e in episodes:
        for k in range(s + w, e):
            moved = np.max(np.abs(commands[k] - commands[k - w]))
            if moved <= limit and np.all(step[k - w:k] <= limit) and measured[k]:
                quasi.append(k)
    if len(quasi) >= 4 * q + 1:
        return commands[quasi], tips[quasi], "quasi_static"
    every = [k for s, e in episodes for k in range(s, e) if measured[k]]
    return commands[every], tips[every], "all_samples"


def fit_static_map(P, Y, degree, lam, p_max):
    n = P.shape[1]
    ex = exponents(n, degree)
    q = len(ex)
    if q > MAX_BASIS:
        sys.exit(f"a basis of {q} functions is larger than softctl's {MAX_BASIS}")
    if len(P) < q + 1:
        sys.exit(f"{len(P)} static points are too few for q = {q}")
    Phi = basis(P / p_max, ex)
    sv = np.linalg.svd(Phi, compute_uv=False)
    if np.sum(sv > RANK_TOLERANCE * sv.max()) < q:
        sys.exit("the static points do not excite every basis function")
    A = np.vstack([Phi, math.sqrt(lam) * np.eye(q)])
    b = np.vstack([Y, np.zeros((q, Y.shape[1]))])
    return np.linalg.lstsq(A, b, rcond=None)[0], ex


def predict(W, ex, P, p_max):
    return basis(np.atleast_2d(P) / p_max, ex) @ W


# ---------------------------------------------------------------------------------------
# 5.-6. the residual model


def delay_state(r, k, h):
    """z_k = [r_k; r_{k-1}; ...; r_{k-h}]."""
    return np.concatenate([r[k - j] for j in range(h + 1)])


def fit_edmdc(commands, r, episodes, h, lam):
    m = r.shape[1]
    n = commands.shape[1]
    nz = m * (h + 1)
    measured = ~np.isnan(r[:, 0])
    ks = [
        k
        for s, e in episodes
        for k in range(s + h, e - 1)
        if measured[k - h:k + 2].all()
    ]
    if len(ks) < 4 * (nz + n):
        sys.exit(f"{len(ks)} snapshot pairs are too few (4 (n_z + n) = {4 * (nz + n)})")
    Z1 = np.array([delay_state(r, k, h) for k in ks]).T  # n_z x K
    Z2 = np.array([delay_state(r, k + 1, h) for k in ks]).T
    U = commands[ks].T  # n x K
    mu_z, s_z = Z1.mean(axis=1), Z1.std(axis=1, ddof=1)
    mu_u, s_u = U.mean(axis=1), U.std(axis=1, ddof=1)
    if np.any(s_z <= 1e-9 * np.maximum(np.abs(mu_z), 1.0)) or np.any(s_u <= 1e-9):
        sys.exit("a residual or an input is constant over the snapshots")
    Z1n = (Z1 - mu_z[:, None]) / s_z[:, None]
    Z2n = (Z2 - mu_z[:, None]) / s_z[:, None]
    Un = (U - mu_u[:, None]) / s_u[:, None]
    Omega = np.vstack([Z1n, Un])
    # G (Omega Omega^T + lam I) = Z2~ Omega^T, the Gram matrix is symmetric
    G = np.linalg.solve(Omega @ Omega.T + lam * np.eye(nz + n), Omega @ Z2n.T).T
    return {
        "A": G[:, :nz],
        "B": G[:, nz:],
        "mu_z": mu_z,
        "mu_z_next": Z2.mean(axis=1),
        "s_z": s_z,
        "mu_u": mu_u,
        "s_u": s_u,
        "n_snapshots": len(ks),
    }


def step(model, z, u):
    zn = (z - model["mu_z"]) / model["s_z"]
    un = (u - model["mu_u"]) / model["s_u"]
    return model["mu_z_next"] + model["s_z"] * (model["A"] @ zn + model["B"] @ un)


# ---------------------------------------------------------------------------------------
# 7. prediction errors


def rmse(errors, m):
    E = np.array(errors).reshape(-1, m)
    axis = np.sqrt(np.sum(E ** 2, axis=0) / max(len(E), 1))
    return {"axis": axis.tolist(), "total": float(np.linalg.norm(axis)), "samples": len(E)}


def prediction_errors(commands, tips, episodes, W, ex, p_max, model, h):
    m = tips.shape[1]
    f = predict(W, ex, commands, p_max)  # f(P_k) for every k
    r = tips - f
    measured = ~np.isnan(tips[:, 0])
    e_static, e_one, e_open = [], [], []
    for s, e in episodes:
        e_static += [tips[k] - f[k] for k in range(s, e) if measured[k]]
        z_open = None
        for k in range(s, e - 1):
            if k >= s + h and measured[k - h:k + 1].all():
                z = delay_state(r, k, h)
                if z_open is None:
                    z_open = z
                if measured[k + 1]:
                    e_one.append(tips[k + 1] - (f[k + 1] + step(model, z, commands[k])[:m]))
            if z_open is not None:
                z_open = step(model, z_open, commands[k])
                if measured[k + 1]:
                    e_open.append(tips[k + 1] - (f[k + 1] + z_open[:m]))
    return {
        "static_only": rmse(e_static, m),
        "one_step": rmse(e_one, m),
        "open_loop": rmse(e_open, m),
    }


# ---------------------------------------------------------------------------------------


def record_json(path, dt):
    """The record as read_record leaves it: per sample t (the grid's), command, measured
    pressure (null when missing or not in the record) and tip (null for a dropout)."""
    commands, tips, episodes, dt, info = read_record(path, dt)
    pressures = info["pressures"]
    times = info["times"]

    def vec(v):
        return None if np.isnan(v[0]) else v.tolist()

    return {
        "generator": "reference/paper_structure.py --record-only",
        "data": path,
        "dt": dt,
        "timing": info["timing"],
        "episodes": [list(e) for e in episodes],
        "labels": info["labels"],
        "resampled": info["resampled"],
        "samples": [
            {
                "t": times[k],
                "command": commands[k].tolist(),
                "pressure": vec(pressures[k]) if pressures is not None else None,
                "tip": vec(tips[k]),
            }
            for k in range(len(commands))
        ],
    }


def score_other(path, dt, W, ex, p_max, model, h, n, m):
    """The fitted model's prediction errors on another record, pooled over its episodes and
    episode by episode (residual.rs `pooled_prediction_errors` over all of its episodes'
    sample ranges, and over each one alone)."""
    commands, tips, episodes, dt, info = read_record(path, dt)
    if commands.shape[1] != n or tips.shape[1] != m:
        sys.exit(f"{path}: {commands.shape[1]} chambers and {tips.shape[1]} tip coordinates, "
                 f"the model has {n} and {m}")
    return {
        "data": path,
        "dt": dt,
        "timing": info["timing"],
        "samples": len(commands),
        "episodes": [list(e) for e in episodes],
        "labels": info["labels"],
        "dropouts": int(np.isnan(tips[:, 0]).sum()),
        "pooled": prediction_errors(commands, tips, episodes, W, ex, p_max, model, h),
        "per_episode": [
            prediction_errors(commands, tips, [e], W, ex, p_max, model, h) for e in episodes
        ],
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("data")
    ap.add_argument("--p-max", type=float)
    ap.add_argument("--degree", type=int)
    ap.add_argument("--history", type=int)
    ap.add_argument("--lambda-static", type=float, default=1e-4)
    ap.add_argument("--lambda-edmd", type=float, default=1e-4)
    ap.add_argument("--dt", type=float, default=None)
    ap.add_argument(
        "--predict",
        metavar="OTHER.csv",
        help="also score the fitted model on this record (its own period), pooled and per episode",
    )
    ap.add_argument("--predict-dt", type=float, default=None, help="OTHER.csv's period")
    ap.add_argument(
        "--record-only",
        action="store_true",
        help="print the record as read (the samples on the grid and the timing) and stop",
    )
    a = ap.parse_args()
    if a.record_only:
        json.dump(record_json(a.data, a.dt), sys.stdout, indent=1)
        print()
        return
    if a.p_max is None or a.degree is None or a.history is None:
        ap.error("--p-max, --degree and --history are required (except with --record-only)")
    if not 1 <= a.degree <= 6:
        sys.exit("degree must be 1 to 6")

    commands, tips, episodes, dt, info = read_record(a.data, a.dt)
    n, m = commands.shape[1], tips.shape[1]
    if any(e - s < a.history + 2 for s, e in episodes):
        sys.exit("an episode is shorter than t_r + 2 samples")
    P, Y, source = static_points(commands, tips, episodes, dt, a.degree, a.p_max)
    W, ex = fit_static_map(P, Y, a.degree, a.lambda_static, a.p_max)
    r = tips - predict(W, ex, commands, a.p_max)
    model = fit_edmdc(commands, r, episodes, a.history, a.lambda_edmd)
    M = (model["s_z"][:m, None] * model["B"][:m, :]) / model["s_u"][None, :]
    errors = prediction_errors(commands, tips, episodes, W, ex, a.p_max, model, a.history)

    out = {
        "generator": "reference/paper_structure.py",
        "args": {
            "data": a.data,
            "p_max": a.p_max,
            "degree": a.degree,
            "history": a.history,
            "lambda_static": a.lambda_static,
            "lambda_edmd": a.lambda_edmd,
            "dt": dt,
        },
        "n": n,
        "m": m,
        "samples": len(commands),
        "episodes": [list(e) for e in episodes],
        "dropouts": int(np.isnan(tips[:, 0]).sum()),
        "n_equilibria": len(P),
        "static_source": source,
        "exponents": ex.tolist(),
        "W": W.tolist(),
        "n_snapshots": model["n_snapshots"],
        "A": model["A"].tolist(),
        "B": model["B"].tolist(),
        "mu_z": model["mu_z"].tolist(),
        "mu_z_next": model["mu_z_next"].tolist(),
        "s_z": model["s_z"].tolist(),
        "mu_u": model["mu_u"].tolist(),
        "s_u": model["s_u"].tolist(),
        "M": M.tolist(),
        "rho_A": float(np.max(np.abs(np.linalg.eigvals(model["A"])))),
        "prediction_errors": errors,
    }
    if info["timing"]["resampled"] > 0:
        out["timing"] = info["timing"]
        out["labels"] = info["labels"]
    if a.predict:
        out["prediction"] = score_other(a.predict, a.predict_dt, W, ex, a.p_max, model, a.history, n, m)
    json.dump(out, sys.stdout, indent=1)
    print()


if __name__ == "__main__":
    main()
