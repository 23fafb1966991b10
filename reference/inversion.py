#!/usr/bin/env python3
"""Independent scipy reference for softctl's static-map inversion (Kumar & Barth eq. 6).

Written from the paper and docs/conventions.md, not from the Rust code, to produce the
fixture of crates/core/tests/inversion_matches_scipy.rs.

Problem, in scaled pressures u = P / 241 (the regularizers act on P/P_max, docs/conventions.md):

    minimise  J(u) = ||f(u) - p_ref||^2 + lam_p ||u||^2 + lam_dp ||u - u_prev||^2
    subject to 0 <= u <= 1,

with f(u) = W^T Theta(u) in mm, Theta the d = 2 basis in the paper's order
1, u1, u2, u3, u1^2, u2^2, u3^2, u1u2, u1u3, u2u3, and W the identified coefficients of
crates/core/tests/fixtures/reference_unit1_150s.json ["W"] (made by reference/identify.py).
It is solved as the 9-residual least-squares problem
r(u) = [f(u) - p_ref; sqrt(lam_p) u; sqrt(lam_dp) (u - u_prev)] with the analytic
Jacobian, by scipy.optimize.least_squares(method="trf", bounds=(0, 1), x_scale="jac",
ftol = xtol = gtol = 1e-15; coordinates within 1e-9 of a bound are then snapped onto it
when that does not increase the cost), from many starts (the 27 points of {0.1, 0.5, 0.9}^3, the 8
cube corners, u_prev, and 20 seeded uniform points); the best is kept. The stored "cost"
is J = ||r||^2, the objective of eq. (6) (scipy's own `cost` is half of it).

Cases (seeded, numpy default_rng(6)): "inside" (p_ref = f(u*) for u* uniform in
[0.15, 0.85]^3, half of them with a 2 mm offset, and three points on the fold of the map
where it has two exact preimages), "edge" (u* on a face, edge or corner of
the cube), "outside" (far lateral, too high, too low: the optimum presses against the
bounds); u_prev either a warm start (u* plus 0.03 noise, the previous tracking step), a
cold one (0: the state after reset) or a random point; (lam_p, lam_dp) drawn from
{10, 0.1, 0} pairs.

Uniqueness ("unique" in the fixture): the distinct local minima the starts reached are
clustered (distance > 1e-3 in u); the optimum is unique if no other minimum has a cost
within 1e-7 relative + 1e-10 of the best, and the true Hessian of J (f is quadratic, so it
is exact: 2 (Jf^T Jf + sum_k e_k Hess f_k + (lam_p + lam_dp) I)) restricted to the
variables that are not strongly active (at a bound with |dJ/du_i| > 1e-6) has smallest
eigenvalue >= 1e-2 (mm^2 per unit u^2; "hessian_min_eig", null if every variable is
strongly active): otherwise a flat direction lets two exact solvers
stop at different u with the same cost.

Run (from the repository root, numpy 2.4, scipy 1.17):
    python3 reference/inversion.py > crates/core/tests/fixtures/inversion_cases.json
"""
import json
import sys
from itertools import product

import numpy as np
from scipy.optimize import least_squares

FIXTURE = "crates/core/tests/fixtures/reference_unit1_150s.json"
EXPONENTS = [(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1), (2, 0, 0), (0, 2, 0), (0, 0, 2),
             (1, 1, 0), (1, 0, 1), (0, 1, 1)]
TIE_REL, TIE_ABS = 1e-7, 1e-10
DISTINCT = 1e-3
LAMBDA_MIN_UNIQUE = 1e-2


def theta(u):
    return np.array([u[0] ** a * u[1] ** b * u[2] ** c for a, b, c in EXPONENTS])


def dtheta(u):
    d = np.zeros((len(EXPONENTS), 3))
    for i, e in enumerate(EXPONENTS):
        for v in range(3):
            if e[v]:
                x = float(e[v])
                for w in range(3):
                    x *= u[w] ** (e[w] - (1 if w == v else 0))
                d[i, v] = x
    return d


def hess_theta():
    """Second derivatives of each basis function (constant: the basis is quadratic)."""
    h = np.zeros((len(EXPONENTS), 3, 3))
    for i, e in enumerate(EXPONENTS):
        for v in range(3):
            for w in range(3):
                ee = list(e)
                c = ee[v]
                ee[v] -= 1
                if c == 0:
                    continue
                c *= ee[w]
                ee[w] -= 1
                if c and min(ee) >= 0:
                    h[i, v, w] = c
    return h


class Problem:
    def __init__(self, W, p_ref, u_prev, lam_p, lam_dp):
        self.W, self.p_ref, self.u_prev = W, np.asarray(p_ref), np.asarray(u_prev)
        self.lp, self.ld = lam_p, lam_dp

    def f(self, u):
        return self.W.T @ theta(u)

    def jf(self, u):
        return self.W.T @ dtheta(u)

    def residual(self, u):
        return np.concatenate([self.f(u) - self.p_ref, np.sqrt(self.lp) * u,
                               np.sqrt(self.ld) * (u - self.u_prev)])

    def jac(self, u):
        return np.vstack([self.jf(u), np.sqrt(self.lp) * np.eye(3), np.sqrt(self.ld) * np.eye(3)])

    def cost(self, u):
        r = self.residual(u)
        return float(r @ r)

    def grad(self, u):
        return 2.0 * self.jac(u).T @ self.residual(u)

    def hessian(self, u):
        e = self.f(u) - self.p_ref
        jf = self.jf(u)
        s = np.einsum("k,ik,ivw->vw", e, self.W, hess_theta())
        return 2.0 * (jf.T @ jf + s + (self.lp + self.ld) * np.eye(3))


def solve(prob, x0):
    s = least_squares(prob.residual, x0, jac=prob.jac, bounds=(0.0, 1.0), method="trf",
                      x_scale="jac", ftol=1e-15, xtol=1e-15, gtol=1e-15, max_nfev=5000)
    u = np.clip(s.x, 0.0, 1.0)
    # trf stays strictly inside the box: snap coordinates within 1e-9 of a bound onto it
    # when that does not increase the cost
    for i in range(3):
        for b in (0.0, 1.0):
            if abs(u[i] - b) < 1e-9:
                v = u.copy()
                v[i] = b
                if prob.cost(v) <= prob.cost(u):
                    u = v
    return u, prob.cost(u)


def best_of_starts(prob, rng):
    grid = [np.array(p) for p in product((0.1, 0.5, 0.9), repeat=3)]
    corners = [np.array(p, dtype=float) for p in product((0.0, 1.0), repeat=3)]
    starts = grid + corners + [prob.u_prev] + list(rng.uniform(0.0, 1.0, (20, 3)))
    found = sorted((solve(prob, x0) for x0 in starts), key=lambda t: t[1])
    minima = []
    for u, c in found:
        if all(np.linalg.norm(u - m[0]) > DISTINCT for m in minima):
            minima.append((u, c))
    return minima


def projected_gradient(prob, u):
    g = prob.grad(u)
    return float(np.max(np.abs(np.clip(u - g, 0.0, 1.0) - u)))


def uniqueness(prob, minima):
    u, c = minima[0]
    ties = [m for m in minima[1:] if m[1] <= c * (1 + TIE_REL) + TIE_ABS]
    g = prob.grad(u)
    strong = [(u[i] <= 0.0 and g[i] > 1e-6) or (u[i] >= 1.0 and g[i] < -1e-6) for i in range(3)]
    free = [i for i in range(3) if not strong[i]]
    if free:
        h = prob.hessian(u)[np.ix_(free, free)]
        lam_min = float(np.linalg.eigvalsh(0.5 * (h + h.T)).min())
    else:
        lam_min = None                                  # every variable strongly active
    unique = not ties and (lam_min is None or lam_min >= LAMBDA_MIN_UNIQUE)
    return unique, len(ties), lam_min


def cases(W, rng):
    f = lambda u: W.T @ theta(np.asarray(u, dtype=float))
    lams = [(10.0, 10.0), (0.1, 0.1), (0.0, 0.0), (10.0, 0.1), (0.1, 10.0), (0.0, 10.0),
            (10.0, 0.0)]
    out = []
    # inside the workspace: p_ref = f(u*) (+ a 2 mm offset for odd i)
    for i in range(14):
        u_star = rng.uniform(0.15, 0.85, 3)
        p_ref = f(u_star)
        if i % 2:
            d = rng.normal(size=3)
            p_ref = p_ref + 2.0 * d / np.linalg.norm(d)
        if i % 3 == 2:
            u_prev, start = np.zeros(3), "cold"
        else:
            u_prev, start = np.clip(u_star + rng.normal(0.0, 0.03, 3), 0.0, 1.0), "warm"
        lp, ld = lams[i % len(lams)]
        out.append({"name": f"inside_{i}_{start}", "kind": "inside", "p_ref": p_ref.tolist(),
                    "u_prev": u_prev.tolist(), "lambda_p": lp, "lambda_dp": ld,
                    "u_star": u_star.tolist()})
    # inside, on the fold of the identified map (det Jf = 0 crosses the cube near u1 = 0.9):
    # without regularization two exact preimages, found by a multi-start scan
    for i, (u_star, lp, ld) in enumerate([
            ([0.8379553074247124, 0.4663643141616919, 0.2556018893574735], 0.0, 0.0),
            ([0.8118561975875778, 0.217256033122618, 0.130458874694029], 0.0, 0.0),
            ([0.8118561975875778, 0.217256033122618, 0.130458874694029], 0.1, 0.1)]):
        u_star = np.array(u_star)
        u_prev = np.clip(u_star + rng.normal(0.0, 0.01, 3), 0.0, 1.0)
        out.append({"name": f"fold_{i}_warm", "kind": "inside", "p_ref": f(u_star).tolist(),
                    "u_prev": u_prev.tolist(), "lambda_p": lp, "lambda_dp": ld,
                    "u_star": u_star.tolist()})
    # on the boundary of the cube: the optimum sits on a bound
    for i, u_star in enumerate([[0.0, 0.4, 0.7], [1.0, 0.3, 0.2], [0.0, 0.0, 0.6],
                                [0.0, 0.0, 0.0], [1.0, 1.0, 1.0]]):
        u_star = np.array(u_star)
        lp, ld = [(0.0, 0.0), (0.1, 0.1), (10.0, 10.0), (0.0, 0.0), (0.0, 0.0)][i]
        u_prev = np.clip(u_star + rng.normal(0.0, 0.05, 3), 0.0, 1.0)
        out.append({"name": f"edge_{i}", "kind": "edge", "p_ref": f(u_star).tolist(),
                    "u_prev": u_prev.tolist(), "lambda_p": lp, "lambda_dp": ld,
                    "u_star": u_star.tolist()})
    # outside: far lateral, too high, too low, beneath the base
    targets = [[300.0, 0.0, 150.0], [-250.0, 150.0, 180.0], [0.0, -300.0, 200.0],
               [0.0, 0.0, 320.0], [40.0, 40.0, 300.0], [0.0, 0.0, 60.0],
               [0.0, 0.0, 140.0], [120.0, -120.0, 250.0], [-200.0, -200.0, 100.0],
               [0.0, 150.0, 120.0], [500.0, 500.0, 500.0], [-1000.0, 0.0, -1000.0]]
    for i, p_ref in enumerate(targets):
        lp, ld = lams[i % len(lams)]
        kind = i % 3
        u_prev = [np.zeros(3), rng.uniform(0.0, 1.0, 3), np.full(3, 0.5)][kind]
        out.append({"name": f"outside_{i}_{['cold', 'random', 'centre'][kind]}",
                    "kind": "outside", "p_ref": p_ref, "u_prev": u_prev.tolist(),
                    "lambda_p": lp, "lambda_dp": ld})
    return out


def main():
    W = np.array(json.load(open(FIXTURE))["W"])
    rng = np.random.default_rng(6)
    result = []
    for case in cases(W, rng):
        prob = Problem(W, case["p_ref"], case["u_prev"], case["lambda_p"], case["lambda_dp"])
        minima = best_of_starts(prob, rng)
        u, c = minima[0]
        unique, ties, lam_min = uniqueness(prob, minima)
        case.update({
            "u": u.tolist(), "cost": c, "unique": unique, "ties": ties,
            "hessian_min_eig": lam_min, "local_minima": len(minima),
            "projected_gradient": projected_gradient(prob, u),
        })
        result.append(case)
        print(f"{case['name']:>20} J={c:<14.8g} u={np.round(u, 5)} minima={len(minima)} "
              f"unique={unique} eig={lam_min if lam_min is None else round(lam_min, 1)} pg={case['projected_gradient']:.1e}",
              file=sys.stderr)
    json.dump({"W": W.tolist(), "p_max": 241.0, "cases": result}, sys.stdout, indent=1,
              allow_nan=False)
    print()


if __name__ == "__main__":
    main()
