#!/usr/bin/env python3
"""How much a better coarse start could save: full-size FISTA iterations to a
proven 0.1 % from starts built on the solver's coarse grid (twice the pitch),
on an l3d-hdr `--dump-problem` dump of a 3-layer display.

The full-size solve is common.py's FISTA (row-sum metric, step gain 1.3,
gradient restart, the gap stop at 1e-3). Every start lives in the span of
the solver's coarse-start interpolation `P` (common.interpolation),
applied to each rear layer:

  rediscretised  the solver's coarse start: the same display at twice the
                 pitch (shifts halved), the 2x2 block mean of the target,
                 FISTA to the coarse gap 1e-2 (and longer runs)
  restricted b   the rediscretised operator with the rear layers' `b`
                 replaced by the restriction `P^T b / 4` of the full-size one
  galerkin joint all three layers in the span of `P`, the full-size
                 projection `M P` (the exact Galerkin problem), fitted to the
                 full-size target or to `P` of the block-mean target
  subspace       the rear layers `P z` minimising the full-size reduced
                 objective `f(P z)` (the front eliminated per full-size
                 pixel): the best start in the span, from zero or as a polish
                 of the rediscretised start. Each of its iterations costs a
                 full-size evaluation here; a solver would need the
                 mixed-resolution products of about 0.4 of one.

usage: coarse_start.py PROBLEM.json
"""
import os
import sys

import numpy as np
import scipy.sparse as sp

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import box_fista, build_matrix, coarse_dump, interpolation  # noqa: E402
from two_grid import Problem, fista  # noqa: E402


def main():
    path = sys.argv[1]
    p, coarse_path, t, tc = coarse_dump(path)
    w, h = p["width"], p["height"]
    wc, hc = w // 2, h // 2
    pb, pcb = Problem(path), Problem(coarse_path)
    n, nc, V = pb.n, wc * hc, pb.views
    P1 = sp.kron(interpolation(h, hc), interpolation(w, wc), format="csr")
    P = sp.block_diag([P1, P1], format="csr")
    Pt = P.T.tocsr()
    lo = np.repeat([b[0] for b in p["bounds"][1:]], nc)
    hi = np.repeat([b[1] for b in p["bounds"][1:]], nc)

    def proof_from(x0):
        return fista(pb, x0, 20000, tol=1e-3)[2]

    print(f"{w}x{h}, coarse {wc}x{hc}; full-size FISTA iterations to the proven 0.1 %")
    print("| start | full-size iterations |")
    print("|---|---|")
    print(f"| cold (zero) | {proof_from(np.zeros(2 * n))} |")
    cproof = fista(pcb, np.zeros(2 * nc), 20000, tol=1e-2)[2]
    redis = {}
    for its in (cproof, 1000):
        redis[its] = fista(pcb, np.zeros(2 * nc), its)[0]
        print(f"| rediscretised, {its} coarse iterations"
              f"{' (its proof of 1e-2)' if its == cproof else ''} | {proof_from(P @ redis[its])} |")

    # The rediscretised operator with the restricted full-size rear b.
    b_old = pcb.prt @ np.tile(tc, V)
    b_new = 0.25 * (Pt @ (pb.prt @ np.tile(t.ravel(), V)))
    lin = 2.0 / pcb.rows * (b_new - b_old)
    zr = box_fista(lambda r: pcb.evaluate(r)[1] - lin, np.zeros(2 * nc), lo, hi,
                   pcb.metric, cproof)
    print(f"| restricted b, {cproof} coarse iterations | {proof_from(P @ zr)} |")

    # The exact Galerkin joint problem, all layers in the span of P.
    M = build_matrix(p).tocsr()
    MP = (M @ sp.block_diag([P1, P1, P1], format="csr")).tocsr()
    MPt = MP.T.tocsr()
    metric3 = np.asarray(abs(MPt @ MP).sum(1)).ravel() * 1.01
    lo3 = np.repeat([b[0] for b in p["bounds"]], nc)
    hi3 = np.repeat([b[1] for b in p["bounds"]], nc)
    for name, T in (("full-size target", np.tile(t.ravel(), V)),
                    ("P of the block-mean target", np.tile(P1 @ tc, V))):
        z = box_fista(lambda y: MPt @ (MP @ y - T), np.zeros(3 * nc), lo3, hi3,
                      metric3, 1500)
        print(f"| galerkin joint, {name}, 1500 iterations | {proof_from(P @ z[nc:])} |")

    # The best start in the span: min f(P z).
    A = Pt @ (pb.h0 * (2.0 / pb.rows)) @ P
    metric = np.asarray(abs(A).sum(1)).ravel() * 1.01

    def sub_grad(z):
        return Pt @ pb.evaluate(P @ z)[1]

    for its in (50, 100, 200, 1500):
        z = box_fista(sub_grad, np.zeros(2 * nc), lo, hi, metric, its)
        print(f"| subspace optimum, {its} iterations from zero | {proof_from(P @ z)} |")
    for its in (25, 50, 100):
        z = box_fista(sub_grad, redis[cproof], lo, hi, metric, its)
        print(f"| subspace polish of the rediscretised start, {its} iterations | {proof_from(P @ z)} |")


if __name__ == "__main__":
    main()
