#!/usr/bin/env python3
"""Independent numpy computation of the paper's augmented closed-loop matrix (appendix of
Kumar & Barth, DESIGN.md "Stability", `paper` formulation) for softctl's tests:

    A_aug = [[A - B Su^-1 Kp~ C Sz,  B Su^-1 Ki~],
             [-dt C Sz,             I        ]],   K~ = M^+ K,  M^+ = M^T (M M^T + alpha I)^-1,
    M = C Sz B Su^-1,  alpha = 1e-4,  dt = 0.02.

A, B, S_z, S_u are those reference/identify.py computed on the committed fixture
(crates/core/tests/fixtures/reference_unit1_150s.json). Gains: diagonal sets around the
paper's magnitudes and full 3x3 sets drawn with a fixed seed.

Usage: python3 reference/stability.py > crates/core/tests/fixtures/stability_paper.json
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
    main()
