#!/usr/bin/env python3
"""Independent numpy implementation of softctl's identification (Kumar & Barth eq. 1-11).

Written from the paper and the conventions of docs/conventions.md, not from the Rust code, to
produce reference values for crates/core/tests/identification_matches_reference.rs:

- equilibria: a hold is a maximal run of rows with identical command; holds shorter than
  1 s are skipped; the equilibrium is the mean of the valid tip samples among the hold's
  last 25 rows (0.5 s), skipped if fewer than half of them are valid;
- static map (eq. 1-5): basis of the scaled pressures u = P/241 in graded order (within a
  degree: fewer distinct variables first, then descending exponents lexicographically; for
  d = 2 the paper's 1, u1, u2, u3, u1², u2², u3², u1u2, u1u3, u2u3), ridge λ = 1e-4 on all
  coefficients, solved as the least-squares problem [Φ; √λ I] W = [Y; 0];
- RMSE: per axis, total = sqrt(x² + y² + z²); 5-fold CV with fold i % 5;
- residual (eq. 7): r_k = p_k − Wᵀ Θ(P_cmd,k / 241) with the d = 2 map;
- delay embedding (eq. 8): z_k = [r_k; r_{k-1}; …; r_{k-t_r}], a snapshot pair (z_k, z_{k+1})
  is used only if r_{k-t_r} … r_{k+1} are all measured; u_k = P_cmd,k in kPa;
- normalisation (eq. 10): mean and sample standard deviation (ddof = 1) of the Z1 columns and
  of the U columns, applied to Z1, Z2 and U;
- EDMDc (eq. 11): G = Z̃2 Ωᵀ (Ω Ωᵀ + λ I)⁻¹, λ = 1e-4, A = G[:, :n_z], B = G[:, n_z:];
- M = C S_z B S_u⁻¹ with C = [I₃ 0]; ρ(A) = max |eig(A)|.

Usage: python3 reference/identify.py DATA.csv > reference.json
"""
import json
import sys
from itertools import product

import numpy as np

P_MAX = 241.0
DT = 0.02
LAM = 1e-4


def exponents(deg):
    out = []
    for d in range(deg + 1):
        ex = [e for e in product(range(d + 1), repeat=3) if sum(e) == d]
        ex.sort(key=lambda e: tuple(-x for x in e))            # descending lexicographic
        ex.sort(key=lambda e: sum(1 for x in e if x > 0))       # stable: fewer variables first
        out += ex
    return out


def basis(U, deg):
    return np.stack([np.prod(U ** np.array(e), axis=1) for e in exponents(deg)], axis=1)


def ridge(Phi, Y, lam=LAM):
    q = Phi.shape[1]
    A = np.vstack([Phi, np.sqrt(lam) * np.eye(q)])
    b = np.vstack([Y, np.zeros((q, Y.shape[1]))])
    return np.linalg.lstsq(A, b, rcond=None)[0]


def rmse(E):
    ax = np.sqrt(np.mean(E ** 2, axis=0))
    return ax, float(np.sqrt(np.sum(ax ** 2)))


def load(path):
    d = np.genfromtxt(path, delimiter=",", names=True)
    cmd = np.stack([d["P1_cmd"], d["P2_cmd"], d["P3_cmd"]], 1)
    tip = np.stack([d["x"], d["y"], d["z"]], 1)
    return cmd, tip


def equilibria(cmd, tip):
    U, Y = [], []
    n = len(cmd)
    start = 0
    win = int(round(0.5 / DT))
    while start < n:
        end = start + 1
        while end < n and np.array_equal(cmd[end], cmd[start]):
            end += 1
        if end - start >= int(round(1.0 / DT)):
            t = tip[end - win:end]
            ok = ~np.isnan(t).any(1)
            if 2 * ok.sum() >= win:
                U.append(cmd[start])
                Y.append(t[ok].mean(0))
        start = end
    return np.array(U), np.array(Y)


def main():
    path = sys.argv[1]
    history = int(sys.argv[2]) if len(sys.argv) > 2 else 2
    cmd, tip = load(path)
    U, Y = equilibria(cmd, tip)
    out = {"n_equilibria": len(U), "static": {}, "static_cv": {}}
    for deg in (1, 2, 3, 4):
        Phi = basis(U / P_MAX, deg)
        W = ridge(Phi, Y)
        ax, tot = rmse(Y - Phi @ W)
        out["static"][str(deg)] = {"x": ax[0], "y": ax[1], "z": ax[2], "total": tot}
        pred = np.zeros_like(Y)
        folds = np.arange(len(U)) % 5
        for f in range(5):
            tr, te = folds != f, folds == f
            Wf = ridge(Phi[tr], Y[tr])
            pred[te] = Phi[te] @ Wf
        ax, tot = rmse(Y - pred)
        out["static_cv"][str(deg)] = {"x": ax[0], "y": ax[1], "z": ax[2], "total": tot}
        if deg == 2:
            W2 = W
    out["W"] = W2.tolist()
    r = tip - basis(cmd / P_MAX, 2) @ W2
    n = len(r)
    tr = history
    ok = ~np.isnan(r).any(1)
    Z1, Z2, UU = [], [], []
    for k in range(tr, n - 1):
        if ok[k - tr:k + 2].all():
            Z1.append(np.concatenate([r[k - j] for j in range(tr + 1)]))
            Z2.append(np.concatenate([r[k + 1 - j] for j in range(tr + 1)]))
            UU.append(cmd[k])
    Z1, Z2, UU = np.array(Z1).T, np.array(Z2).T, np.array(UU).T
    mz, sz = Z1.mean(1), Z1.std(1, ddof=1)
    mu, su = UU.mean(1), UU.std(1, ddof=1)
    Z1n = (Z1 - mz[:, None]) / sz[:, None]
    Z2n = (Z2 - mz[:, None]) / sz[:, None]
    Un = (UU - mu[:, None]) / su[:, None]
    Om = np.vstack([Z1n, Un])
    G = Z2n @ Om.T @ np.linalg.inv(Om @ Om.T + LAM * np.eye(Om.shape[0]))
    nz = Z1.shape[0]
    A, B = G[:, :nz], G[:, nz:]
    M = (np.diag(sz) @ B @ np.diag(1 / su))[:3]
    ev = np.linalg.eigvals(A)
    out.update({
        "history": tr, "n_snapshots": Z1.shape[1],
        "mu_z": mz.tolist(), "s_z": sz.tolist(), "mu_u": mu.tolist(), "s_u": su.tolist(),
        "A": A.tolist(), "B": B.tolist(), "M": M.tolist(), "rho_A": float(np.max(np.abs(ev))),
    })
    json.dump(out, sys.stdout, indent=1)
    print()


if __name__ == "__main__":
    main()
