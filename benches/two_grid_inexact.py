#!/usr/bin/env python3
"""Two-grid and V-cycle corrections with inexact coarse solves (the coarse
systems of two_grid.py solved approximately).

Fine level exactly as two_grid.py `cycle`: nu steps of the solver's FISTA
(row-sum metric x1.01, gain 1.3, gradient restart, restarted each cycle),
gradient at the smoothed x, truncated Galerkin coarse system
  A = P_F^T Q_K P_F,  b = -P_F^T g   (P_F = diag(F) P, F = rear pixels strictly
inside their box, Q_K = reduced Hessian of the current front clamp pattern),
approximate solve, x' = clip(x + P_F c); if J(x') > J(x): bounded line search
on a in [0,1] of J(clip(x + a P_F c)).  Stop when the FW gap proves 0.1 %.

Coarse solvers (--solver):
  exact      splu (as two_grid.py)
  fista      k steps FISTA on 1/2 c'Ac - b'c, unconstrained, c0 = 0, metric =
             row sums of |A| x1.01, gain 1.3, gradient restart (same as fine)
  fistabox   same, projected onto coarse bounds (--boxmode):
               mean  : c_j in [sum_p w_pj (lo_p-x_p) / sum_p w_pj, same hi]
                       (weighted mean of the fine slacks over node j's free
                       support; approximate, clamp afterwards)
               minmax: c_j in [max_p (lo_p-x_p), min_p (hi_p-x_p)] over the
                       free support (P_F rows are a partition of unity with
                       w >= 0, so this is sufficient = monotone/Kornhuber)
  cg         k steps CG, Jacobi preconditioner, c0 = 0
  vcycle     --vcycles V(k,k) cycles on the coarse quadratic over --levels
             Galerkin levels below the fine one (level l = factor 2^l):
             A_{l+1} = R_l^T A_l R_l, R_l the nested 2:1 prolongation
             (lstsq of the per-axis P's, exact for linear and cubic
             B-splines) restricted to the kept (truncated) nodes of level l,
             zero columns dropped; smoother = the same FISTA (k steps pre,
             k post), exact splu at the coarsest level.

Cost (fine-equivalent applications): pb.applies (every fine evaluate or J:
smoothing, the gradient before each correction, the J check after it, line
search evaluations) + sum over coarse matvecs of 4^-l (level l matrix,
assumed assembled).  Assembly of A (and of the deeper levels) is reported
separately in flops (`assembly` mode).

usage:
  two_grid_inexact.py PROBLEM.json run --kinds linear,bspline --nus 3,5 \
       --solvers fista,fistabox,cg --ks 5,10,20,40 [--exact] [--vcycle]
  two_grid_inexact.py PROBLEM.json assembly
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

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from two_grid import Problem, fista, axis_P, coarse_space, free_mask, line_search, proves, reference  # noqa
from two_grid import smooth as smooth_steps  # noqa

TOL = 1e-3


class Counter:
    def __init__(self):
        self.w = 0.0      # weighted coarse matvecs
        self.n = [0] * 8  # per level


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
    if metric is None:
        metric = np.asarray(abs(A).sum(1)).ravel() * 1.01
        metric[metric == 0] = 1.0
    x = np.zeros(len(b)) if c0 is None else c0.copy()
    if lo is not None:
        x = np.clip(x, lo, hi)
    y, tk = x.copy(), 1.0
    for _ in range(k):
        g = A @ y - b
        cnt.w += 4.0 ** -lev
        cnt.n[lev] += 1
        xn = y - gain * g / metric
        if lo is not None:
            xn = np.clip(xn, lo, hi)
        if g @ (xn - x) > 0:
            y, tk = x.copy(), 1.0
            continue
        tn = (1 + math.sqrt(1 + 4 * tk * tk)) / 2
        y = xn + (tk - 1) / tn * (xn - x)
        if lo is not None:
            y = np.clip(y, lo, hi)
        x, tk = xn, tn
    return x


def q_cg(A, b, k, cnt, lev):
    dg = A.diagonal().copy()
    dg[dg <= 0] = 1.0
    x = np.zeros(len(b))
    r = b.copy()
    z = r / dg
    p = z.copy()
    rz = r @ z
    for _ in range(k):
        Ap = A @ p
        cnt.w += 4.0 ** -lev
        cnt.n[lev] += 1
        pAp = p @ Ap
        if pAp <= 0:
            break
        a = rz / pAp
        x += a * p
        r -= a * Ap
        z = r / dg
        rzn = r @ z
        p = z + (rzn / rz) * p
        rz = rzn
    return x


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


def coarse_box(pb, x, PF, mode):
    L = pb.lo - x
    U = pb.hi - x
    C = PF.tocoo()
    m = PF.shape[1]
    if mode == "mean":
        W = np.bincount(C.col, C.data, minlength=m)
        W[W == 0] = 1
        return (np.bincount(C.col, C.data * L[C.row], minlength=m) / W,
                np.bincount(C.col, C.data * U[C.row], minlength=m) / W)
    clo = np.full(m, -np.inf)
    chi = np.full(m, np.inf)
    nz = C.data > 1e-14
    np.maximum.at(clo, C.col[nz], L[C.row[nz]])
    np.minimum.at(chi, C.col[nz], U[C.row[nz]])
    return clo, chi


def vsolve(levels, b, lev, k, cnt, c0=None):
    A = levels[lev]["A"]
    if lev == len(levels) - 1:
        return exact_solve(A, b)
    met = levels[lev]["metric"]
    c = q_fista(A, b, k, cnt, lev + 1, c0=c0, metric=met)
    r = b - A @ c
    cnt.w += 4.0 ** -(lev + 1)
    cnt.n[lev + 1] += 1
    R = levels[lev]["R"]
    c = c + R @ vsolve(levels, R.T @ r, lev + 1, k, cnt)
    return q_fista(A, b, k, cnt, lev + 1, c0=c, metric=met)


def build_levels(A1, keep1, Rfull):
    levels = [{"A": A1}]
    keep = keep1
    for Rf in Rfull:
        R = Rf[keep, :]
        kn = np.flatnonzero(np.asarray(abs(R).sum(0)).ravel() > 1e-12)
        R = R[:, kn].tocsr()
        A = levels[-1]["A"]
        levels[-1]["R"] = R
        An = (R.T @ (A @ R)).tocsr()
        levels.append({"A": 0.5 * (An + An.T)})
        keep = kn
    for L in levels:
        m = np.asarray(abs(L["A"]).sum(1)).ravel() * 1.01
        m[m == 0] = 1
        L["metric"] = m
    return levels


def run_one(pb, x0, P, solver, k, nu, js, args, Rfull=None, boxmode="mean", vcycles=1):
    x = np.clip(x0, pb.lo, pb.hi)
    pb.applies = 0
    cnt = Counter()
    smooth = corr = ls = 0
    proved = None
    hist = []
    limit = args.cost_limit
    t0 = time.time()
    for cyc in range(args.max_cycles):
        x, steps, done = smooth_steps(pb, x, nu, TOL)
        smooth += steps
        if done:
            proved = ("smooth", cyc)
            break
        j, g, a0, done = proves(pb, x, TOL)
        if done:
            proved = ("pre-correction", cyc)
            break
        if pb.applies + cnt.w > limit:
            break
        PF, keep, A, b = galerkin_system(pb, x, g, a0, P)
        if solver == "exact":
            cc = exact_solve(A, b)
        elif solver == "fista":
            cc = q_fista(A, b, k, cnt, 1)
        elif solver == "fistabox":
            lo, hi = coarse_box(pb, x, PF, boxmode)
            cc = q_fista(A, b, k, cnt, 1, lo=lo, hi=hi)
        elif solver == "cg":
            cc = q_cg(A, b, k, cnt, 1)
        elif solver == "vcycle":
            levels = build_levels(A, keep, Rfull)
            cc = None
            for _ in range(vcycles):
                cc = vsolve(levels, b, 0, k, cnt, c0=cc)
        else:
            raise ValueError(solver)
        d = PF @ cc
        xn = np.clip(x + d, pb.lo, pb.hi)
        corr += 1
        jn = pb.J(xn)
        if jn > j:
            a0c = pb.applies
            if args.ls == "golden":
                alpha, jl = line_search(pb, x, d, 1.0)
            else:   # backtracking: a = 1/2, 1/4, 1/8
                alpha, jl = 0.0, j
                for a in (0.5, 0.25, 0.125):
                    ja = pb.J(np.clip(x + a * d, pb.lo, pb.hi))
                    if ja < j:
                        alpha, jl = a, ja
                        break
            ls += pb.applies - a0c
            if jl < j:
                xn = np.clip(x + alpha * d, pb.lo, pb.hi)
                jn = jl
            else:
                xn, jn = x, j
        hist.append((j - js) / js)
        x = xn
    cost = pb.applies + cnt.w
    return {"cycles": cyc + 1 if proved else None, "proved_at": proved,
            "smooth": smooth, "corr": corr, "ls_evals": ls,
            "fine_evals": pb.applies, "coarse_weighted": round(cnt.w, 2),
            "coarse_mv_per_level": cnt.n[:4],
            "cost": round(cost, 2) if proved else f">{cost:.0f}",
            "cost_lean": round(cost - corr, 2) if proved else None,
            "excess_hist": [f"{v:.1e}" for v in hist[:12]],
            "secs": round(time.time() - t0, 1)}


def flops_mm(A, B):
    """multiply-adds of the sparse product A @ B (Gustavson)."""
    A = A.tocsc()
    B = B.tocsr()
    return float(np.diff(A.indptr) @ np.diff(B.indptr))


def assembly(pb, args, js):
    """Cost of forming Q_K, A1 = P_F^T Q P_F and the deeper Galerkin levels
    at a typical iterate (FISTA 50 and 150), relative to a fine application
    (Pr r and Pr^T e: 2 nnz(Pr) multiply-adds)."""
    fine = 2.0 * pb.pr.nnz
    out = []
    _, snaps, _ = fista(pb, np.zeros(pb.rl * pb.n), 150, snapshots={60})
    for it, x in sorted(snaps.items()):
        j, g, a0 = pb.evaluate(x)
        D = sp.diags(pb.front_free(a0).astype(float))
        DS = (D @ pb.spr).tocsr()
        q_fl = flops_mm(pb.spr.T, DS) + pb.h0.nnz
        Q = pb.hessian(a0)
        F = free_mask(pb, x, g, "inside")
        for kind in args.kinds.split(","):
            P = coarse_space(pb, kind, 2)
            PF = sp.diags(F.astype(float)) @ P
            keep = np.flatnonzero(np.asarray(abs(PF).sum(0)).ravel() > 1e-12)
            PF = PF[:, keep].tocsc()
            QP = (Q @ PF).tocsr()
            f1 = flops_mm(Q, PF) + flops_mm(PF.T, QP)
            A = (PF.T @ QP).tocsr()
            # alternative route without forming Q: h0 fixed, A1 = PF'h0 PF - V (S Pr PF)' D (S Pr PF)
            H0P = (pb.h0 @ PF).tocsr()
            SP = (pb.spr @ PF).tocsr()
            DSP = (D @ SP).tocsr()
            f_alt = (flops_mm(pb.h0, PF) + flops_mm(PF.T, H0P) + flops_mm(pb.spr, PF)
                     + flops_mm(SP.T, DSP))
            Rfull = [nested_R(pb, kind, 2), nested_R(pb, kind, 4)]
            lv = build_levels(A, keep, Rfull)
            f2 = 0.0
            for l in range(len(lv) - 1):
                R = lv[l]["R"]
                AR = lv[l]["A"] @ R
                f2 += flops_mm(lv[l]["A"], R) + flops_mm(R.T, AR)
            row = {"fista_it": it, "kind": kind, "n_fine": pb.rl * pb.n,
                   "front_free_pct": round(100 * float(pb.front_free(a0).mean()), 1),
                   "rear_free_pct": round(100 * float(F.mean()), 1),
                   "nnz_Pr": pb.pr.nnz, "fine_apply_madds": fine,
                   "nnz_Q": Q.nnz, "Q_assembly_madds_rel": round(q_fl / fine, 2),
                   "nnz_A1": A.nnz, "m1": A.shape[0],
                   "A1_matvec_rel": round(A.nnz / fine, 3),
                   "A1_assembly_madds_rel": round(f1 / fine, 2),
                   "A1_via_h0_and_SPrPF_madds_rel": round(f_alt / fine, 2), "nnz_SPrPF": SP.nnz,
                   "levels": [(L["A"].shape[0], L["A"].nnz) for L in lv],
                   "A2A3_assembly_madds_rel": round(f2 / fine, 2)}
            print(json.dumps(row), flush=True)
            out.append(row)
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("problem")
    ap.add_argument("mode", choices=["run", "assembly"])
    ap.add_argument("--kinds", default="linear,bspline")
    ap.add_argument("--nus", default="5,3")
    ap.add_argument("--solvers", default="fista,fistabox,cg")
    ap.add_argument("--ks", default="5,10,20,40")
    ap.add_argument("--boxmodes", default="mean")
    ap.add_argument("--exact", action="store_true")
    ap.add_argument("--vcycle", default="", help="e.g. 3:5:1,4:5:1 = levels(total):k:vcycles")
    ap.add_argument("--max-cycles", type=int, default=120)
    ap.add_argument("--cost-limit", type=float, default=400)
    ap.add_argument("--ls", default="backtrack", choices=["golden", "backtrack"])
    ap.add_argument("--out")
    args = ap.parse_args()
    pb = Problem(args.problem)
    xs, js, gbs = reference(pb, args.problem, 4000)
    print(json.dumps({"size": f"{pb.w}x{pb.h}", "J*": js}), flush=True)
    res = []
    if args.mode == "assembly":
        res = assembly(pb, args, js)
    else:
        x0 = np.zeros(pb.rl * pb.n)
        for kind in args.kinds.split(","):
            P = coarse_space(pb, kind, 2)
            Rfull = [nested_R(pb, kind, 2), nested_R(pb, kind, 4), nested_R(pb, kind, 8)]
            for nu in [int(v) for v in args.nus.split(",")]:
                jobs = []
                if args.exact:
                    jobs.append(("exact", 0, "-", 1, None))
                for solver in [s for s in args.solvers.split(",") if s]:
                    for k in [int(v) for v in args.ks.split(",")]:
                        if solver == "fistabox":
                            for bm in args.boxmodes.split(","):
                                jobs.append((solver, k, bm, 1, None))
                        else:
                            jobs.append((solver, k, "-", 1, None))
                for spec in [s for s in args.vcycle.split(",") if s]:
                    L, k, vc = (int(v) for v in spec.split(":"))
                    jobs.append(("vcycle", k, f"L{L}", vc, Rfull[:L - 2]))
                for solver, k, bm, vc, Rf in jobs:
                    r = run_one(pb, x0, P, solver, k, nu, js, args, Rfull=Rf,
                                boxmode=bm, vcycles=vc)
                    row = {"size": f"{pb.w}x{pb.h}", "kind": kind, "nu": nu,
                           "ls": args.ls, "solver": solver, "k": k, "opt": bm, "vcycles": vc, **r}
                    print(json.dumps(row), flush=True)
                    res.append(row)
    if args.out:
        json.dump(res, open(args.out, "w"), indent=1)


if __name__ == "__main__":
    main()
