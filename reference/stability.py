#!/usr/bin/env python3
"""Independent numpy computations of the augmented closed-loop matrices (appendix of
Kumar & Barth, docs/conventions.md "Stability: A_aug", `paper` formulation) for softctl's tests:

    A_aug = [[A - B Su^-1 Kp~ C Sz,  B Su^-1 Ki~],
             [-dt C Sz,             I        ]],   K~ = M^+ K,  M^+ = M^T (M M^T + alpha I)^-1,
    M = C Sz B Su^-1,  alpha = 1e-4,  dt = 0.02.

A, B, S_z, S_u are those reference/identify.py computed on the committed fixture
(crates/core/tests/fixtures/reference_unit1_150s.json). Gains: diagonal sets around the
paper's magnitudes and full 3x3 sets drawn with a fixed seed.

The default (`jacobian`) formulation (docs/stability.md), state (dz, dP, dE):

    dp'  = J dP + C (Ap dz + Bp dP),        Ap = Sz A Sz^-1,  Bp = Sz B Su^-1
    dP'  = M^+ (-Kp dp' + Ki dE),           M = J (FF+FB), M^+ = M^T (M M^T + alpha I)^-1
    dE'  = dE - dt dp'
    dz'  = [dp' - J dP'; dz shifted by one block]

with J the analytic Jacobian of the d = 2 static map W of the same fixture (graded basis of
u = P/241, as reference/identify.py), at the operating pressures listed below.

Usage: python3 reference/stability.py > crates/core/tests/fixtures/stability_paper.json
       python3 reference/stability.py jacobian > crates/core/tests/fixtures/stability_jacobian.json
"""
import json
import os

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
REF = os.path.join(HERE, "..", "crates", "core", "tests", "fixtures", "reference_unit1_150s.json")


def a_aug(A, B, sz, su, Kp, Ki, dt=0.02, alpha=1e-4):
    nz = A.shape[0]
    C = np.hstack([np.eye(3), np.zeros((3, nz - 3))])
    Sz, Su_inv = np.diag(sz), np.diag(1.0 / su)
    M = C @ Sz @ B @ Su_inv
    Mp = M.T @ np.linalg.inv(M @ M.T + alpha * np.eye(3))
    Kpt, Kit = Mp @ Kp, Mp @ Ki
    top = np.hstack([A - B @ Su_inv @ Kpt @ C @ Sz, B @ Su_inv @ Kit])
    bot = np.hstack([-dt * C @ Sz, np.eye(3)])
    return np.vstack([top, bot])


def exponents2():
    # the basis order of reference/identify.py (the fixture's W is in it)
    import sys
    sys.path.insert(0, HERE)
    from identify import exponents
    return exponents(2)


def jacobian(W, P, pmax=241.0):
    u = np.asarray(P) / pmax
    J = np.zeros((3, 3))
    for row, e in zip(W, exponents2()):
        for j in range(3):
            if e[j] == 0:
                continue
            d = e[j] * u[j] ** (e[j] - 1) / pmax
            for k in range(3):
                if k != j:
                    d *= u[k] ** e[k]
            J[:, j] += np.asarray(row) * d
    return J


def a_aug_jacobian(A, B, sz, su, J, M, Kp, Ki, dt=0.02, alpha=1e-4):
    nz = A.shape[0]
    n = nz + 6
    C = np.hstack([np.eye(3), np.zeros((3, nz - 3))])
    Ap = np.diag(sz) @ A @ np.diag(1.0 / sz)
    Bp = np.diag(sz) @ B @ np.diag(1.0 / su)
    Mp = M.T @ np.linalg.inv(M @ M.T + alpha * np.eye(3))
    Y = np.hstack([C @ Ap, J + C @ Bp, np.zeros((3, 3))])
    U = -Mp @ Kp @ Y + np.hstack([np.zeros((3, nz + 3)), Mp @ Ki])
    E = -dt * Y + np.hstack([np.zeros((3, nz + 3)), np.eye(3)])
    R = Y - J @ U
    shift = np.zeros((nz - 3, n))
    shift[:, : nz - 3] = np.eye(nz - 3)
    return np.vstack([R, shift, U, E])


def main_jacobian():
    ref = json.load(open(REF))
    A, B = np.array(ref["A"]), np.array(ref["B"])
    sz, su = np.array(ref["s_z"]), np.array(ref["s_u"])
    W = np.array(ref["W"])
    assert len(exponents2()) == W.shape[0]
    rng = np.random.default_rng(12)
    out = []
    pressures = [[120.5, 120.5, 120.5], [60.0, 150.0, 200.0], [10.0, 230.0, 90.0]]
    gains = [(np.eye(3) * kp, np.eye(3) * ki) for kp, ki in [(0, 0), (2, 5), (2, 10), (5, 5), (10, 1)]]
    for mag in [(2, 10), (5, 5)]:
        for _ in range(2):
            gains.append((mag[0] * (np.eye(3) + 0.25 * rng.standard_normal((3, 3))),
                          mag[1] * (np.eye(3) + 0.25 * rng.standard_normal((3, 3)))))
    for P in pressures:
        J = jacobian(W, P)
        # FB-only mode inverts the cube centre's Jacobian instead
        for M, mode in [(J, "ff+fb"), (jacobian(W, [120.5] * 3), "fb")]:
            for Kp, Ki in gains:
                Mx = a_aug_jacobian(A, B, sz, su, J, M, Kp, Ki)
                out.append({"pressure": P, "mode": mode, "J": J.tolist(), "kp": Kp.tolist(), "ki": Ki.tolist(),
                            "rho": float(np.max(np.abs(np.linalg.eigvals(Mx)))),
                            "a_aug": Mx.tolist()})
    json.dump({"dt": 0.02, "alpha": 1e-4, "cases": out}, __import__("sys").stdout)
    print()


def main():
    ref = json.load(open(REF))
    A, B = np.array(ref["A"]), np.array(ref["B"])
    sz, su = np.array(ref["s_z"]), np.array(ref["s_u"])
    rng = np.random.default_rng(11)
    cases = []
    for kp, ki in [(0, 0), (2, 5), (2, 10), (5, 5), (10, 1), (0.01, 0.05), (0.05, 0.2)]:
        cases.append((np.eye(3) * kp, np.eye(3) * ki))
    for mag in [(0.02, 0.1), (2, 10)]:
        for _ in range(3):
            cases.append((mag[0] * (np.eye(3) + 0.3 * rng.standard_normal((3, 3))),
                          mag[1] * (np.eye(3) + 0.3 * rng.standard_normal((3, 3)))))
    out = []
    for Kp, Ki in cases:
        M = a_aug(A, B, sz, su, Kp, Ki)
        out.append({"kp": Kp.tolist(), "ki": Ki.tolist(), "rho": float(np.max(np.abs(np.linalg.eigvals(M)))),
                    "a_aug_00": float(M[0, 0]), "a_aug_0_nz": float(M[0, A.shape[0]])})
    json.dump({"dt": 0.02, "alpha": 1e-4, "cases": out}, __import__("sys").stdout, indent=1)
    print()


if __name__ == "__main__":
    import sys
    if sys.argv[1:] == ["jacobian"]:
        main_jacobian()
    else:
        main()
