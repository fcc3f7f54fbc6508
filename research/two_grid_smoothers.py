#!/usr/bin/env python3
"""Level smoothers and momentum for a truncated Galerkin V-cycle (the
fine level, the Galerkin levels and their products from two_grid.py):
  * V-cycle level smoothers: fista, cg (k steps Jacobi PCG from the
    current iterate), sgs (k symmetric point Gauss-Seidel sweeps), bsgs (k
    symmetric 2x2-block GS sweeps, block = the two rear layers of a node)
  * fine FISTA momentum across corrections (--mom restart|keep|shift|keepdown)
      restart : t=1, y=x after each correction
      keep    : t kept, x_{k-1} kept: y = x' + beta (x' - x_{k-1})  (correction
                enters the momentum)
      shift   : t kept, history translated by the correction:
                y = x' + beta (x_k - x_{k-1})
      keepdown: keep, but restart if the correction raised J (before the line search)
      shiftdown: shift, same rule
  * pcgv: flexible PCG on the level-1 coarse system, preconditioner = one V-cycle
Cost: pb.applies (every fine evaluation: smoothing, the gradient before
each correction, the J check after it, the line search) + sum of level-l
matvecs x 4^-l; a GS half sweep (forward or backward) = 1 matvec; CG from
a nonzero start pays its initial residual. `cost_asm` adds the assembly
of the coarse matrices per correction at the figures ASM measured (in
fine evaluations) for the 128x64 and 256x128 dumps, and `speedup`
divides FISTA's iterations to the proof on those dumps by it; other
sizes report neither. galerkin_cost.py re-prices these runs in the
solver's sweeps. The fine FISTA here keeps its momentum state across
corrections (the `mom` variants), so it is written out in `run` rather
than taken from common.box_fista.

usage: two_grid_smoothers.py PROBLEM.json SPEC [SPEC ...]
  SPEC = solver:k:levels:vcycles:mom  e.g. exact:0:0:1:restart,
         vc-cg:3:3:1:restart, vc-bsgs:2:3:1:keep, pcgv-sgs:2:3:10:restart
         (pcgv: vcycles field = outer PCG steps), cg:20:0:1:shift
"""
import json
import math
import os
import sys
import time

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from two_grid import (Problem, coarse_space, free_mask, proves, reference,  # noqa
                      galerkin_system, Counter, q_fista, nested_R, exact_solve, TOL)

ASM = {('128x64', 'linear'): (1.0, 0.17), ('256x128', 'linear'): (1.03, 0.16)}
FISTA = {'128x64': 151, '256x128': 228}


# ------------------------------------------------------------- level smoothers

def s_cg(L, b, k, cnt, lev, c0=None):
    A, dg = L["A"], L["dg"]
    if c0 is None:
        x = np.zeros(len(b))
        r = b.copy()
    else:
        x = c0.copy()
        r = b - A @ x
        cnt.w += 4.0 ** -lev
        cnt.n[lev] += 1
    z = r / dg
    p = z.copy()
    rz = r @ z
    for _ in range(k):
        Ap = A @ p
        cnt.w += 4.0 ** -lev
        cnt.n[lev] += 1
        pAp = p @ Ap
        if pAp <= 0 or rz <= 0:
            break
        a = rz / pAp
        x += a * p
        r -= a * Ap
        z = r / dg
        rzn = r @ z
        p = z + (rzn / rz) * p
        rz = rzn
    return x


def s_gs(L, b, k, cnt, lev, c0=None, order="sym"):
    """k symmetric sweeps (forward then backward); order='fwd'/'bwd': k
    half sweeps of one direction (for the symmetric V-cycle preconditioner)."""
    A = L["A"]
    x = np.zeros(len(b)) if c0 is None else c0.copy()
    seq = {"sym": ("f", "b"), "fwd": ("f",), "bwd": ("b",)}[order]
    for _ in range(k):
        for dirn in seq:
            lu = L["lo_lu"] if dirn == "f" else L["up_lu"]
            x = x + lu.solve(b - A @ x)
            cnt.w += 4.0 ** -lev
            cnt.n[lev] += 1
    return x


def prep_level(L, smoother):
    A = L["A"].tocsr()
    dg = A.diagonal().copy()
    dg[dg <= 0] = 1.0
    L["dg"] = dg
    if smoother in ("sgs", "bsgs"):
        m = A.shape[0]
        if smoother == "sgs":
            grp = np.arange(m)
        else:
            grp = L["node"]          # per-layer node index: same for both layers
        C = A.tocoo()
        lo = grp[C.row] > grp[C.col]
        up = grp[C.row] < grp[C.col]
        same = grp[C.row] == grp[C.col]
        # tiny diagonal ridge guards truncated/gauge-singular pixels
        rid = sp.diags(1e-13 * dg.max() * np.ones(m))
        Ml = sp.csc_matrix((C.data[lo | same], (C.row[lo | same], C.col[lo | same])), shape=(m, m)) + rid
        Mu = sp.csc_matrix((C.data[up | same], (C.row[up | same], C.col[up | same])), shape=(m, m)) + rid
        if smoother == "sgs":
            L["lo_lu"] = _Tri(Ml.tocsr(), True)
            L["up_lu"] = _Tri(Mu.tocsr(), False)
        else:
            # order by node so the block-triangular factor is triangular up to 2x2 blocks
            perm = np.lexsort((np.arange(m), grp))
            L["lo_lu"] = _Perm(Ml, perm)
            L["up_lu"] = _Perm(Mu, perm)


class _Tri:
    def __init__(self, M, lower):
        self.M, self.lower = M, lower

    def solve(self, r):
        return spla.spsolve_triangular(self.M, r, lower=self.lower)


class _Perm:
    def __init__(self, M, perm):
        self.perm = perm
        Mp = M[perm][:, perm].tocsc()
        self.lu = spla.splu(Mp, permc_spec="NATURAL", diag_pivot_thresh=0.0,
                            options={"SymmetricMode": True})

    def solve(self, r):
        out = np.empty_like(r)
        out[self.perm] = self.lu.solve(r[self.perm])
        return out


def smooth(L, b, k, cnt, lev, smoother, c0, phase):
    if smoother == "fista":
        return q_fista(L["A"], b, k, cnt, lev, c0=c0, metric=L["metric"])
    if smoother == "cg":
        return s_cg(L, b, k, cnt, lev, c0=c0)
    if smoother in ("sgs", "bsgs"):
        return s_gs(L, b, k, cnt, lev, c0=c0, order=phase)
    raise ValueError(smoother)


def vsolve(levels, b, lev, k, cnt, smoother, c0=None, sym=False):
    """levels[lev] has matrix at coarse level lev+1 (level 1 = P_F^T Q P_F)."""
    L = levels[lev]
    if lev == len(levels) - 1:
        return exact_solve(L["A"], b)
    pre, post = ("fwd", "bwd") if sym else ("sym", "sym")
    c = smooth(L, b, k, cnt, lev + 1, smoother, c0, pre)
    r = b - L["A"] @ c
    cnt.w += 4.0 ** -(lev + 1)
    cnt.n[lev + 1] += 1
    R = L["R"]
    c = c + R @ vsolve(levels, R.T @ r, lev + 1, k, cnt, smoother, sym=sym)
    return smooth(L, b, k, cnt, lev + 1, smoother, c, post)


def fpcg(levels, b, outer, k, cnt, smoother):
    """Flexible PCG (Polak-Ribiere beta) on levels[0], M^-1 = one V-cycle."""
    L = levels[0]
    A = L["A"]
    x = np.zeros(len(b))
    r = b.copy()
    sym = smoother in ("sgs", "bsgs")
    z = vsolve(levels, r, 0, k, cnt, smoother, sym=sym)
    p = z.copy()
    rz = r @ z
    for it in range(outer):
        Ap = A @ p
        cnt.w += 0.25
        cnt.n[1] += 1
        pAp = p @ Ap
        if pAp <= 0:
            break
        a = rz / pAp
        x += a * p
        rn = r - a * Ap
        if it == outer - 1:
            break
        zn = vsolve(levels, rn, 0, k, cnt, smoother, sym=sym)
        beta = zn @ (rn - r) / rz
        rz = rn @ zn
        p = zn + beta * p
        r, z = rn, zn
    return x


def build_levels(A1, keep1, Rfull, m_per_layer, smoother):
    levels = [{"A": A1, "node": keep1 % m_per_layer[0]}]
    keep = keep1
    for li, Rf in enumerate(Rfull):
        R = Rf[keep, :]
        kn = np.flatnonzero(np.asarray(abs(R).sum(0)).ravel() > 1e-12)
        R = R[:, kn].tocsr()
        A = levels[-1]["A"]
        levels[-1]["R"] = R
        An = (R.T @ (A @ R)).tocsr()
        levels.append({"A": 0.5 * (An + An.T), "node": kn % m_per_layer[li + 1]})
        keep = kn
    for L in levels:
        m = np.asarray(abs(L["A"]).sum(1)).ravel() * 1.01
        m[m == 0] = 1
        L["metric"] = m
    for L in levels[:-1]:
        prep_level(L, smoother)
    return levels


# ------------------------------------------------------------- outer loop

def run(pb, P, Rfull_all, m_per_layer, spec, js, nu=5, max_cycles=120, cost_limit=400):
    solver, k, nlev, vc, mom = spec.split(":")
    k, nlev, vc = int(k), int(nlev), int(vc)
    smoother = solver.split("-")[1] if "-" in solver else None
    x = np.clip(np.zeros(pb.rl * pb.n), pb.lo, pb.hi)
    pb.applies = 0
    cnt = Counter()
    smooth_n = corr = ls = restarts_J = 0
    proved = None
    hist = []
    t0 = time.time()
    y, tk, xprev = x.copy(), 1.0, x.copy()
    xold = x.copy()   # x_{k-1}
    lbeta = 0.0
    for cyc in range(max_cycles):
        for s in range(nu):
            j, g, a0 = pb.evaluate(y)
            smooth_n += 1
            gs, _ = pb.gap(y, g, j)
            if gs <= TOL * max(j - gs, 1e-10):
                proved = ("smooth", cyc)
                break
            xn = np.clip(y - 1.3 * g / pb.metric, pb.lo, pb.hi)
            if g @ (xn - xprev) > 0:
                y, tk = xprev.copy(), 1.0
                xold = xprev.copy()
                lbeta = 0.0
                continue
            tn = (1 + math.sqrt(1 + 4 * tk * tk)) / 2
            lbeta = (tk - 1) / tn
            y = np.clip(xn + lbeta * (xn - xprev), pb.lo, pb.hi)
            xold = xprev
            xprev, tk = xn, tn
        if proved:
            break
        x = xprev
        j, g, a0, done = proves(pb, x, TOL)
        if done:
            proved = ("pre-correction", cyc)
            break
        if pb.applies + cnt.w > cost_limit:
            break
        PF, keep, A, b = galerkin_system(pb, x, g, a0, P)
        if solver == "exact":
            cc = exact_solve(A, b)
        elif solver == "cg":
            L = {"A": A}
            prep_level(L, "cg")
            cc = s_cg(L, b, k, cnt, 1)
        elif solver.startswith("vc-"):
            levels = build_levels(A, keep, Rfull_all[:nlev - 2], m_per_layer, smoother)
            cc = None
            for _ in range(vc):
                cc = vsolve(levels, b, 0, k, cnt, smoother, c0=cc)
        elif solver.startswith("pcgv-"):
            levels = build_levels(A, keep, Rfull_all[:nlev - 2], m_per_layer, smoother)
            cc = fpcg(levels, b, vc, k, cnt, smoother)
        else:
            raise ValueError(solver)
        d = PF @ cc
        xc = np.clip(x + d, pb.lo, pb.hi)
        corr += 1
        jn = pb.J(xc)
        rose = jn > j
        if rose:
            a0c = pb.applies
            alpha, jl = 0.0, j
            for a in (0.5, 0.25, 0.125):
                ja = pb.J(np.clip(x + a * d, pb.lo, pb.hi))
                if ja < j:
                    alpha, jl = a, ja
                    break
            ls += pb.applies - a0c
            if jl < j:
                xc = np.clip(x + alpha * d, pb.lo, pb.hi)
                jn = jl
            else:
                xc, jn = x, j
        hist.append((j - js) / js)
        # ---- fine momentum after the correction
        restart = (mom == "restart") or (mom.endswith("down") and rose)
        if restart:
            restarts_J += (mom != "restart")
            y, tk, xprev, xold = xc.copy(), 1.0, xc.copy(), xc.copy()
            lbeta = 0.0
        else:
            # y the smoother would evaluate next was x_k + lbeta (x_k - x_{k-1});
            # keep: x' + lbeta (x' - x_{k-1});  shift: x' + lbeta (x_k - x_{k-1})
            v = (xc - xold) if mom.startswith("keep") else (x - xold)
            y = np.clip(xc + lbeta * v, pb.lo, pb.hi)
            xprev = xc
    cost = pb.applies + cnt.w
    size = f"{pb.w}x{pb.h}"
    known = (size, "linear") in ASM
    a1, adeep = ASM.get((size, "linear"), (0.0, 0.0))
    asm = corr * (a1 + (adeep if ("vc-" in solver or "pcgv-" in solver) else 0.0))
    tot = cost + asm
    return {"size": size, "spec": spec, "cycles": cyc + 1 if proved else None,
            "proved_at": proved, "smooth": smooth_n, "corr": corr, "ls_evals": ls,
            "J_restarts": restarts_J, "fine_evals": pb.applies,
            "coarse_weighted": round(cnt.w, 2), "coarse_mv_per_level": cnt.n[:4],
            "cost": round(cost, 2) if proved else f">{cost:.0f}",
            "cost_asm": round(tot, 1) if proved and known else None,
            "speedup": round(FISTA[size] / tot, 2) if proved and known else None,
            "excess_hist": [f"{v:.1e}" for v in hist[:12]],
            "secs": round(time.time() - t0, 1)}


def main():
    path = sys.argv[1]
    specs = sys.argv[2:]
    pb = Problem(path)
    xs, js, gbs = reference(pb, path, 4000)
    print(json.dumps({"size": f"{pb.w}x{pb.h}", "J*": js}), flush=True)
    P = coarse_space(pb, "linear", 2)
    Rfull = [nested_R(pb, "linear", 2), nested_R(pb, "linear", 4), nested_R(pb, "linear", 8)]
    mpl = [P.shape[1] // 2] + [R.shape[1] // 2 for R in Rfull]
    for spec in specs:
        r = run(pb, P, Rfull, mpl, spec, js)
        print(json.dumps(r), flush=True)


if __name__ == "__main__":
    main()
