#!/usr/bin/env python3
"""Lower bounds from several iterates' linearisations against the gap.

On a `decompose --dump-problem` dump of a 3-layer display (small: common.py
builds the explicit ray matrix), run the eliminated-front FISTA of
src/solver/tomographic.rs in numpy (common.box_fista: diagonal metric of
row sums, step gain 1.3, gradient restart) and report the iteration at
which each lower bound on J* proves (J - J*) / J* <= TOL, J the lowest J(y)
so far:

  - gap: the duality gap at the current y, J(y) - gap(y) (the solver's);
  - best gap: the largest J(y_k) - gap(y_k) so far;
  - aggregated, weights t_k: the estimate-sequence bound of the accelerated
    method, sum_k w_k (f_k + min over the box of g_k . (z - y_k)) with the
    minimum taken once, of the weighted sum (f convex: every linearisation
    lies below f, so does their weighted mean, and its minimum over the box
    below J*), over all iterations and over the last K;
  - bundle: the tightest bound the last K linearisations give,
    min over the box of max_k (f_k + g_k . (z - y_k)), which by duality is
    the best weighting on the simplex (solved as a linear programme);
  - and the iteration after which the true excess is below TOL (J* from a
    LONG-iteration run), and for each bound its largest value over J*, which
    a valid bound keeps at most 1 (to J*'s own accuracy).

usage: aggregated_bound.py PROBLEM.json [--tol 1e-3] [--window K] [--long LONG]
       [--max-iterations N] [--bundle-every M]
"""
import argparse
import json
import math
import os
import sys

import numpy as np
from scipy.optimize import linprog

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import box_fista  # noqa: E402
from two_grid import Problem  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("problem")
    ap.add_argument("--tol", type=float, default=1e-3)
    ap.add_argument("--window", type=int, default=20)
    ap.add_argument("--long", type=int, default=4000)
    ap.add_argument("--max-iterations", type=int, default=600)
    ap.add_argument("--bundle-every", type=int, default=5)
    args = ap.parse_args()
    pb = Problem(args.problem)
    lo, hi = pb.lo, pb.hi
    last = {}

    def grad(r):
        last["f"], g, _ = pb.evaluate(r)
        return g

    def box_min(g):
        """min over the box of g . z"""
        return float(np.minimum(g * lo, g * hi).sum())

    def fista(iterations, visit=None):
        wrapped = None if visit is None else (lambda k, y, g, tk, x: visit(k, y, last["f"], g, tk))
        return box_fista(grad, np.zeros(lo.size), lo, hi, pb.metric, iterations, visit=wrapped)

    j_star = pb.evaluate(fista(args.long))[0]
    tol = args.tol
    proved = {}
    largest = {}
    state = {"j": math.inf, "best_gap": -math.inf, "true": None}
    agg = {"s": 0.0, "a": 0.0, "g": None}
    window = []

    def note(name, k, bound):
        largest[name] = max(largest.get(name, -math.inf), bound)
        if name not in proved and state["j"] - bound <= tol * bound:
            proved[name] = k

    def bundle_bound(cuts):
        # max over w in the simplex of sum_k w_k c_k + sum_p u_p with
        # u_p <= lo_p G_p(w), u_p <= hi_p G_p(w), G(w) = sum_k w_k g_k.
        kk = len(cuts)
        m = cuts[0][1].size
        c = np.array([cc for cc, _ in cuts])
        gm = np.stack([g for _, g in cuts], 1)  # m x kk
        from scipy.sparse import bmat, csr_matrix, identity
        eye = identity(m, format="csr")
        a_lo = bmat([[csr_matrix(-(lo[:, None] * gm)), eye]])
        a_hi = bmat([[csr_matrix(-(hi[:, None] * gm)), eye]])
        a_ub = bmat([[a_lo], [a_hi]]).tocsr()
        b_ub = np.zeros(2 * m)
        a_eq = np.concatenate([np.ones(kk), np.zeros(m)])[None, :]
        cost = -np.concatenate([c, np.ones(m)])
        bounds = [(0, None)] * kk + [(None, None)] * m
        res = linprog(cost, A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=[1.0], bounds=bounds, method="highs")
        return -res.fun if res.status == 0 else -math.inf

    def visit(k, y, f, g, tk):
        state["j"] = min(state["j"], f)
        if state["true"] is None and (state["j"] - j_star) <= tol * j_star:
            state["true"] = k
        gap_bound = f + box_min(g) - g @ y
        state["best_gap"] = max(state["best_gap"], gap_bound)
        note("gap", k, gap_bound)
        note("best gap", k, state["best_gap"])
        c = f - g @ y
        agg["s"] += tk
        agg["a"] += tk * c
        agg["g"] = tk * g if agg["g"] is None else agg["g"] + tk * g
        note("aggregated t_k, all", k, (agg["a"] + box_min(agg["g"])) / agg["s"])
        window.append((c, g.copy(), tk))
        if len(window) > args.window:
            window.pop(0)
        ws = sum(wt for _, _, wt in window)
        a_w = sum(wt * cc for cc, _, wt in window)
        g_w = sum(wt * gg for _, gg, wt in window)
        note(f"aggregated t_k, last {args.window}", k, (a_w + box_min(g_w)) / ws)
        a_u = sum(cc for cc, _, _ in window) / len(window)
        g_u = sum(gg for _, gg, _ in window) / len(window)
        note(f"aggregated uniform, last {args.window}", k, a_u + box_min(g_u))
        if k % args.bundle_every == 0 and "bundle" not in proved:
            note("bundle", k, bundle_bound([(cc, gg) for cc, gg, _ in window]))
        return len(proved) >= 6 and state["true"] is not None

    fista(args.max_iterations, visit)
    out = {
        "size": f"{pb.w}x{pb.h}",
        "tol": tol,
        "window": args.window,
        "true excess below tol after": state["true"],
        "proved at": proved,
        "largest bound over J*": {k: v / j_star for k, v in largest.items()},
    }
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
