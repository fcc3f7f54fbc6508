#!/usr/bin/env python3
"""Two-grid (Galerkin coarse correction) experiments on the eliminated-front
reduced problem of an l3d-hdr `--dump-problem` dump.

FISTA and the problem are common.py's (row-sum metric x1.01, step gain
1.3, gradient restart; start clip(0)). The truncated Galerkin system,
the nested prolongations and the coarse quadratic's FISTA below are
shared by two_grid_smoothers.py and galerkin_cost.py.

At an iterate x (rear layers) with front clamp pattern D (front pixels
strictly inside their bounds), the reduced objective is exactly the quadratic
  f(x + d) = f(x) + g.d + 1/2 d^T Q d,
  Q = 2/R * (Pr^T Pr - V (S Pr)^T D (S Pr)),   S = mean over views,
as long as the front clamp pattern does not change (free front pixels
eliminated exactly, clamped ones constant).

Coarse spaces, per rear layer, separable P = Py (x) Px with coarsening c:
  linear : hat functions at nodes 0, c, 2c, ... (last node may lie past the
           edge: its column is restricted to the grid)
  bspline: cubic B-spline basis, nodes j*c, all nodes whose support meets the
           grid (j = -1 .. m+1): "natural" extension, no clamping; it spans
           all cubic splines on the grid, reproduces constants..cubics
  lagrange: 4-point cubic Lagrange interpolation kernel, same node set
  slow_<kind>: a single coarse field phi per node, mapped to
           (e1, e2) = (d2, -d1)/|.| phi  (the slow mode d1 e1 + d2 e2 = 0) only
  slowplus_<kind>: slow combination at factor c plus the other combination
           (d1, d2)/|.| at factor 2c
Truncated: P_F = diag(F) P, F = free rear pixels; columns of P_F that are
all zero are dropped. Coarse solve (P_F^T Q P_F) c = -P_F^T g exact (splu),
x' = clip(x + P_F c).

usage:
  two_grid.py PROBLEM.json oneshot [--long 4000] [--ks 50,100,150]
  two_grid.py PROBLEM.json cycle  [--long 4000] [--kinds bspline,linear]
                                 [--factors 4,8] [--nus 2,3,5] [--start 0]
"""
import argparse
import json
import math
import os
import sys
import time

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.optimize import minimize_scalar

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import Problem as _Problem, box_fista, fista, reference  # noqa: E402,F401


def Problem(path):
    """The reduced problem of a 3-layer dump (common.Problem)."""
    return _Problem(path).require_two_rear_layers()


# ---------------------------------------------------------------- coarse spaces

def kernel(kind, u):
    a = np.abs(u)
    if kind == "linear":
        return np.where(a < 1, 1 - a, 0.0)
    if kind == "bspline":
        return np.where(a < 1, 2 / 3 - a * a + a ** 3 / 2,
                        np.where(a < 2, (2 - a) ** 3 / 6, 0.0))
    if kind == "lagrange":
        return np.where(a <= 1, (a + 1) * (a - 1) * (a - 2) / 2,
                        np.where(a < 2, -(a - 1) * (a - 2) * (a - 3) / 6, 0.0))
    raise ValueError(kind)


def axis_P(nf, c, kind):
    """nf x m sparse prolongation along one axis; nodes at j*c for every j
    whose basis function is nonzero somewhere on 0..nf-1."""
    m = int(math.ceil((nf - 1) / c))
    js = np.arange(-2, m + 3)
    i = np.arange(nf)
    W = kernel(kind, (i[:, None] - c * js[None, :]) / c)
    W[np.abs(W) < 1e-14] = 0
    keep = np.abs(W).sum(0) > 0
    return sp.csr_matrix(W[:, keep])


def layer_P(pb, c, kind):
    return sp.kron(axis_P(pb.h, c, kind), axis_P(pb.w, c, kind), format="csr")


def coarse_space(pb, kind, c):
    d1, d2 = pb.depths[1], pb.depths[2]
    if kind.startswith("slowplus_"):
        base = kind[len("slowplus_"):]
        Ps = layer_P(pb, c, base)
        Po = layer_P(pb, 2 * c, base)
        vs = np.array([d2, -d1]) / math.hypot(d1, d2)
        vo = np.array([d1, d2]) / math.hypot(d1, d2)
        return sp.hstack([sp.vstack([vs[0] * Ps, vs[1] * Ps]),
                          sp.vstack([vo[0] * Po, vo[1] * Po])]).tocsr()
    if kind.startswith("slow_"):
        base = kind[len("slow_"):]
        Ps = layer_P(pb, c, base)
        vs = np.array([d2, -d1]) / math.hypot(d1, d2)
        return sp.vstack([vs[0] * Ps, vs[1] * Ps]).tocsr()
    P1 = layer_P(pb, c, kind)
    return sp.block_diag([P1] * pb.rl, format="csr")


def free_mask(pb, x, g, variant):
    inside = (x > pb.lo) & (x < pb.hi)
    if variant == "inside":
        return inside
    # "notbinding": inside, or at a bound with the gradient pointing inward
    at_lo = (x <= pb.lo) & (g < 0)
    at_hi = (x >= pb.hi) & (g > 0)
    return inside | at_lo | at_hi


def cond_estimate(A):
    """Dense spectrum (m <= 4500). Returns the raw condition number
    lmax/lmin, the one with eigenvalues below 1e-12 lmax (the exact gauge
    null vector (1,-1) x const and its truncations) left out, the same for
    the Jacobi-scaled matrix, and the three smallest eigenvalues / lmax."""
    m = A.shape[0]
    if m > 4500:
        return {}
    Ad = A.toarray()
    ev = np.linalg.eigvalsh(Ad)
    dg = np.sqrt(np.maximum(np.diag(Ad), 1e-300))
    evj = np.linalg.eigvalsh(Ad / dg[:, None] / dg[None, :])
    def eff(e):
        pos = e[e > 1e-12 * e[-1]]
        return float(e[-1] / pos[0]), int(np.sum(e <= 1e-12 * e[-1]))
    c_eff, nnull = eff(ev)
    cj_eff, nnullj = eff(evj)
    return {"cond_raw": float(ev[-1] / ev[0]) if ev[0] > 0 else float("inf"),
            "cond": c_eff, "n_null": nnull, "cond_jacobi": cj_eff,
            "n_null_jacobi": nnullj, "low_eigs_rel": [float(v / ev[-1]) for v in ev[:3]]}


def coarse_obstacles(pb, x, PF):
    """Kornhuber-style monotone coarse bounds: any c inside [clo, chi] keeps
    x + PF c inside the box (sufficient: each row p is a combination
    sum_j w_pj c_j with sum_j |w_pj| = S_p, so sign(w) c_j in
    [L_p/S_p, U_p/S_p] suffices)."""
    L = pb.lo - x
    U = pb.hi - x
    C = PF.tocoo()
    S = np.asarray(abs(PF).sum(1)).ravel()
    S[S == 0] = 1
    lo_p, hi_p = L[C.row] / S[C.row], U[C.row] / S[C.row]
    neg = C.data < 0
    lo_e = np.where(neg, -hi_p, lo_p)
    hi_e = np.where(neg, -lo_p, hi_p)
    m = PF.shape[1]
    clo = np.full(m, -np.inf)
    chi = np.full(m, np.inf)
    np.maximum.at(clo, C.col, lo_e)
    np.minimum.at(chi, C.col, hi_e)
    return clo, chi


def bounded_coarse_qp(A, b, clo, chi, c0=None):
    """min 1/2 c^T A c - b.c on [clo, chi] (L-BFGS-B, exact gradient)."""
    from scipy.optimize import minimize
    sc = 1.0 / np.sqrt(np.maximum(A.diagonal(), 1e-300))   # Jacobi scaling
    As = (sp.diags(sc) @ A @ sp.diags(sc)).tocsr()
    bs = sc * b
    def fg(z):
        Az = As @ z
        return 0.5 * z @ Az - bs @ z, Az - bs
    z0 = np.zeros(len(b)) if c0 is None else c0 / sc
    res = minimize(fg, np.clip(z0, clo / sc, chi / sc), jac=True, method="L-BFGS-B",
                   bounds=list(zip(clo / sc, chi / sc)),
                   options={"maxiter": 20000, "ftol": 1e-14, "gtol": 1e-14, "maxcor": 30})
    return sc * res.x, int(res.nit)


def correction(pb, x, j, g, a0, P, variant="inside", want_cond=False, Q=None, monotone=False):
    """Truncated Galerkin correction at x. Returns (x', info)."""
    if Q is None:
        Q = pb.hessian(a0)
    F = free_mask(pb, x, g, variant)
    PF = sp.diags(F.astype(float)) @ P
    colnorm = np.asarray(abs(PF).sum(0)).ravel()
    PF = PF[:, colnorm > 1e-12].tocsc()
    A = (PF.T @ (Q @ PF)).tocsc()
    A = 0.5 * (A + A.T)
    b = -(PF.T @ g)
    ridge = 1e-13 * A.diagonal().max()
    if monotone:
        clo, chi = coarse_obstacles(pb, x, PF)
        cc, nit = bounded_coarse_qp((A + ridge * sp.eye(A.shape[0])).tocsr(), b, clo, chi)
    else:
        lu = spla.splu((A + ridge * sp.eye(A.shape[0])).tocsc())
        cc = lu.solve(b)
    d = PF @ cc
    xn = np.clip(x + d, pb.lo, pb.hi)
    info = {"coarse_size": int(A.shape[0]),
            "predicted_drop": float(0.5 * b @ cc),
            "moved_out_of_box": float(np.abs(xn - (x + d)).max()),
            "frac_clipped": float(np.mean(np.abs(xn - (x + d)) > 0))}
    if monotone:
        info["coarse_qp_its"] = nit
        info["coarse_at_obstacle_pct"] = float(100 * np.mean((cc <= clo + 1e-15) | (cc >= chi - 1e-15)))
        info["obstacle_median_width"] = float(np.median(chi - clo))
    if want_cond:
        info.update(cond_estimate(A))
    return xn, d, info


def proves(pb, x, tol):
    """`J`, the gradient and the front at `x`, and whether the gap there
    proves `(J - J*) / J* <= tol`."""
    j, g, a0 = pb.evaluate(x)
    gs, _ = pb.gap(x, g, j)
    return j, g, a0, gs <= tol * max(j - gs, 1e-10)


def smooth(pb, x, nu, tol, pg=False):
    """Up to `nu` steps of the solver's FISTA from `x` with its momentum
    restarted (`pg`: projected gradient steps); the last iterate, the steps
    taken, and whether the gap at a step's point proved `tol`."""
    last = {"done": False}

    def grad(y):
        last["j"], g, _ = pb.evaluate(y)
        return g

    def visit(k, y, g, tk, xk):
        last["done"] = pb.proves(y, g, last["j"], tol)
        return last["done"]

    stats = {}
    xn = box_fista(grad, x, pb.lo, pb.hi, pb.metric, nu, visit=visit, momentum=not pg,
                   stats=stats)
    return xn, stats["evaluations"], last["done"]


def line_search(pb, x, d, hi=2.0):
    res = minimize_scalar(lambda a: pb.J(np.clip(x + a * d, pb.lo, pb.hi)),
                          bounds=(0.0, hi), method="bounded", options={"xatol": 1e-3})
    return float(res.x), float(res.fun)


# ---------------------------------------------------------------- Galerkin levels

TOL = 1e-3


class Counter:
    """Coarse products, weighted `4^-l` for level `l` and per level."""

    def __init__(self):
        self.w = 0.0
        self.n = [0] * 8


def galerkin_system(pb, x, g, a0, P):
    """The truncated Galerkin system at `x`: `P_F` (the rows of `P` at the
    rear pixels strictly inside their bounds, empty columns dropped),
    `A = P_F^T Q P_F` with `Q` the reduced Hessian of the front's clamp
    pattern `a0`, and `b = -P_F^T g`; `keep` are the columns of `P` kept."""
    Q = pb.hessian(a0)
    F = free_mask(pb, x, g, "inside")
    PF = sp.diags(F.astype(float)) @ P
    keep = np.flatnonzero(np.asarray(abs(PF).sum(0)).ravel() > 1e-12)
    PF = PF[:, keep].tocsc()
    A = (PF.T @ (Q @ PF)).tocsr()
    A = 0.5 * (A + A.T)
    return PF, keep, A, -(PF.T @ g)


def q_fista(A, b, k, cnt, lev, c0=None, lo=None, hi=None, metric=None, gain=1.3):
    """`k` steps of FISTA on `1/2 c^T A c - b^T c` (over `[lo, hi]` if
    given) from `c0` or zero, in the row sums of `|A|` unless `metric`;
    each product counted at level `lev`."""
    if metric is None:
        metric = np.asarray(abs(A).sum(1)).ravel() * 1.01
        metric[metric == 0] = 1.0
    if lo is None:
        lo, hi = -np.inf, np.inf

    def grad(c):
        cnt.w += 4.0 ** -lev
        cnt.n[lev] += 1
        return A @ c - b

    x0 = np.zeros(len(b)) if c0 is None else c0.copy()
    return box_fista(grad, x0, lo, hi, metric, k, gain=gain)


def exact_solve(A, b):
    ridge = 1e-13 * A.diagonal().max()
    return spla.splu((A + ridge * sp.eye(A.shape[0])).tocsc()).solve(b)


def nested_R(pb, kind, c):
    """Full-node-set prolongation from factor 2c to factor c (block diag over
    rear layers): P_c R = P_2c exactly for nested spaces."""
    def ax(nf):
        Pa = axis_P(nf, c, kind).toarray()
        Pb = axis_P(nf, 2 * c, kind).toarray()
        R, *_ = np.linalg.lstsq(Pa, Pb, rcond=None)
        err = np.abs(Pa @ R - Pb).max()
        assert err < 1e-10, (kind, c, err)
        R[np.abs(R) < 1e-12] = 0
        return sp.csr_matrix(R)
    R1 = sp.kron(ax(pb.h), ax(pb.w), format="csr")
    return sp.block_diag([R1] * pb.rl, format="csr")


def flops_mm(A, B):
    """multiply-adds of the sparse product A @ B (Gustavson)."""
    A = A.tocsc()
    B = B.tocsr()
    return float(np.diff(A.indptr) @ np.diff(B.indptr))


def oneshot(pb, args, xs, js):
    ks = [int(k) for k in args.ks.split(",")]
    _, snaps, _ = fista(pb, np.zeros(pb.rl * pb.n), max(ks), snapshots=set(ks))
    kinds = args.kinds.split(",")
    factors = [int(c) for c in args.factors.split(",")]
    variants = args.variants.split(",")
    results = []
    for k in ks:
        x = snaps[k]
        j, g, a0 = pb.evaluate(x)
        Q = pb.hessian(a0)
        e0 = np.linalg.norm(x - xs)
        _, gb0 = pb.gap(x, g, j)
        fr0 = pb.front_free(a0)
        print(f"# K={k}: excess {(j - js) / js:.3e}, gap bound {gb0:.3e}, |e| {e0:.4e}", flush=True)
        if args.newton:
            F = free_mask(pb, x, g, "inside")
            idx = np.flatnonzero(F)
            QF = Q[idx][:, idx].tocsc()
            dn = np.zeros_like(x)
            dn[idx] = spla.splu(QF + 1e-13 * QF.diagonal().max() * sp.eye(len(idx), format="csc")).solve(-g[idx])
            pred = -0.5 * g[idx] @ dn[idx]
            print(json.dumps({"K": k, "fine_newton_on_F": True, "F_size": int(len(idx)),
                              "predicted_drop": float(pred), "excess_J_units": float(j - js),
                              "excess_unclamped": float((pb.J(x + dn) - js) / js),
                              "excess_clamped": float((pb.J(np.clip(x + dn, pb.lo, pb.hi)) - js) / js),
                              "max_out": float(np.abs(np.clip(x + dn, pb.lo, pb.hi) - x - dn).max()),
                              "err_removed_unclamped_pct": float(100 * (1 - np.linalg.norm(x + dn - xs) / e0))}), flush=True)
        for variant in variants:
            for kind in kinds:
                for c in factors:
                    t0 = time.time()
                    P = coarse_space(pb, kind, c)
                    want_cond = (k == max(ks) and variant == "inside" and args.cond)
                    xn, d, info = correction(pb, x, j, g, a0, P, variant, want_cond, Q, args.monotone)
                    jn, gn, a0n = pb.evaluate(xn)
                    _, gbn = pb.gap(xn, gn, jn)
                    alpha, jl = line_search(pb, x, d)
                    ju = pb.J(x + d)
                    # repeated corrections (no smoothing): each clips, the
                    # clipped pixels leave F, the next re-solves on the rest
                    rep = []
                    xr = xn
                    for _ in range(args.repeat):
                        jr, gr, a0r = pb.evaluate(xr)
                        xr2, _, _ = correction(pb, xr, jr, gr, a0r, P, variant, monotone=args.monotone)
                        if pb.J(xr2) > jr:
                            rep.append("up")
                            break
                        xr = xr2
                        rep.append(f"{(pb.J(xr) - js) / js:.2e}")
                    row = {"K": k, "variant": variant, "kind": kind, "c": c,
                           "excess_before": (j - js) / js, "excess_after": (jn - js) / js,
                           "excess_linesearch": (jl - js) / js, "alpha": alpha,
                           "excess_unclamped": (ju - js) / js, "repeated": rep,
                           "err_removed_pct": 100 * (1 - np.linalg.norm(xn - xs) / e0),
                           "gap_before": gb0, "gap_after": gbn,
                           "front_pattern_changed_pct": 100 * float(np.mean(pb.front_free(a0n) != fr0)),
                           "actual_drop": j - jn, **info, "secs": time.time() - t0}
                    results.append(row)
                    print(json.dumps(row), flush=True)
    return results


def cycle(pb, args, xs, js):
    tol = 1e-3
    start = args.start
    x0 = np.zeros(pb.rl * pb.n)
    if start > 0:
        x0, _, _ = fista(pb, x0, start)
    pb.applies = 0
    _, _, proof = fista(pb, x0, 5000, tol=tol)
    print(json.dumps({"method": "fista", "start": start, "iterations_to_proof": proof}), flush=True)
    out = []
    for kind in args.kinds.split(","):
        for c in [int(c) for c in args.factors.split(",")]:
            P = coarse_space(pb, kind, c)
            for smoother in args.smoothers.split(","):
                for nu in [int(v) for v in args.nus.split(",")]:
                    t0 = time.time()
                    x = np.clip(x0, pb.lo, pb.hi)
                    pb.applies = 0
                    smooth_steps = corr = 0
                    proved = None
                    hist = []
                    for cyc in range(args.max_cycles):
                        # smoothing: nu steps (FISTA restarted, or projected gradient)
                        x, steps, done = smooth(pb, x, nu, tol, pg=smoother == "pg")
                        smooth_steps += steps
                        if done:
                            proved = ("smooth", cyc)
                            break
                        j, g, a0, done = proves(pb, x, tol)
                        if done:
                            proved = ("pre-correction", cyc)
                            break
                        xn, d, info = correction(pb, x, j, g, a0, P, args.variant, monotone=args.monotone)
                        corr += 1
                        jn = pb.J(xn)
                        if jn > j:   # never accept an uphill correction
                            alpha, jl = line_search(pb, x, d, 1.0)
                            xn = np.clip(x + alpha * d, pb.lo, pb.hi)
                            jn = jl
                        hist.append((j - js) / js)
                        x = xn
                    row = {"method": "twogrid", "start": start, "kind": kind, "c": c,
                           "smoother": smoother, "nu": nu, "monotone": args.monotone, "cycles": cyc + 1 if proved else None,
                           "proved_at": proved, "smoothing_steps": smooth_steps, "corrections": corr,
                           "fine_applies": smooth_steps + 2 * corr,  # correction = gradient before it + Galerkin product
                           "counted_evaluations": pb.applies,  # incl. J after each correction and line searches
                           "excess_history_first10": [f"{v:.2e}" for v in hist[:10]],
                           "secs": time.time() - t0}
                    print(json.dumps(row), flush=True)
                    out.append(row)
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("problem")
    ap.add_argument("mode", choices=["oneshot", "cycle", "ref"])
    ap.add_argument("--long", type=int, default=4000)
    ap.add_argument("--ks", default="50,100,150")
    ap.add_argument("--kinds", default="linear,bspline,lagrange,slow_bspline,slowplus_bspline")
    ap.add_argument("--factors", default="2,4,8")
    ap.add_argument("--variants", default="inside,notbinding")
    ap.add_argument("--variant", default="inside")
    ap.add_argument("--cond", action="store_true")
    ap.add_argument("--repeat", type=int, default=4)
    ap.add_argument("--newton", action="store_true")
    ap.add_argument("--monotone", action="store_true",
                    help="coarse correction as a bound-constrained coarse QP with monotone obstacles")
    ap.add_argument("--smoothers", default="fista,pg")
    ap.add_argument("--nus", default="2,3,5")
    ap.add_argument("--start", type=int, default=0)
    ap.add_argument("--max-cycles", type=int, default=200)
    ap.add_argument("--out")
    args = ap.parse_args()
    t0 = time.time()
    pb = Problem(args.problem)
    xs, js, gbs = reference(pb, args.problem, args.long)
    print(json.dumps({"size": f"{pb.w}x{pb.h}", "long": args.long, "J*": js,
                      "ref_gap_bound": gbs, "setup_s": time.time() - t0}), flush=True)
    if args.mode == "oneshot":
        res = oneshot(pb, args, xs, js)
    elif args.mode == "cycle":
        res = cycle(pb, args, xs, js)
    else:
        res = []
    if args.out:
        json.dump(res, open(args.out, "w"), indent=1)


if __name__ == "__main__":
    main()
