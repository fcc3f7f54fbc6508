#!/usr/bin/env python3
"""A Galerkin coarse problem that keeps the front eliminable per pixel, as a
coarse start: full-size FISTA iterations to a proven 0.1 % from its rear
layers, on an l3d-hdr `--dump-problem` dump of a 3-layer display (as
coarse_start.py, whose cold and rediscretised starts it repeats).

The exact Galerkin problem of coarse_start.py puts all three layers in the
span of the bilinear interpolation `P`; its front block `P^T P` is not
diagonal, so the solver could not eliminate the front per pixel. Here the
front takes the piecewise-constant prolongation `P0` (each coarse pixel its
2x2 block; `P0^T P0 = 4 I`) and the rear layers `P`: the coarse operator
`diag(P0, P, P)^T M^T M diag(P0, P, P)` is separable and banded like the
solver's (every block a product of banded x and y factors), the front is
eliminated per coarse pixel against the block-mean target, and the rear
layers' linear term is the restriction of the full-size one.

usage: galerkin_start.py PROBLEM.json [--iterations N]
"""
import argparse
import os
import sys

import numpy as np
import scipy.sparse as sp

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import box_fista, build_matrix, coarse_dump, interpolation  # noqa: E402
from two_grid import Problem, fista  # noqa: E402


def blocks(n, nc):
    """Piecewise-constant prolongation along one axis (n x nc)."""
    rows = np.arange(n)
    return sp.csr_matrix((np.ones(n), (rows, np.minimum(rows // 2, nc - 1))), shape=(n, nc))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("problem")
    ap.add_argument("--iterations", type=int, nargs="+", default=[100, 200, 400, 1500])
    args = ap.parse_args()
    p, coarse_path, t, tc = coarse_dump(args.problem)
    w, h = p["width"], p["height"]
    wc, hc = w // 2, h // 2
    nc = wc * hc
    pb, pcb = Problem(args.problem), Problem(coarse_path)
    V = pb.views

    def proof_from(x0):
        return fista(pb, x0, 20000, tol=1e-3)[2]

    P1 = sp.kron(interpolation(h, hc), interpolation(w, wc), format="csr")
    P0 = sp.kron(blocks(h, hc), blocks(w, wc), format="csr")
    P = sp.block_diag([P1, P1], format="csr")
    print(f"{w}x{h}, coarse {wc}x{hc}; full-size FISTA iterations to the proven 0.1 %")
    print("| start | full-size iterations |")
    print("|---|---|")
    print(f"| cold (zero) | {proof_from(np.zeros(2 * pb.n))} |")
    cproof = fista(pcb, np.zeros(2 * nc), 20000, tol=1e-2)[2]
    zr = fista(pcb, np.zeros(2 * nc), cproof)[0]
    print(f"| rediscretised, {cproof} coarse iterations (its proof of 1e-2) | {proof_from(P @ zr)} |")

    M = build_matrix(p).tocsr()
    rows = M.shape[0]
    MQ = (M @ sp.block_diag([P0, P1, P1], format="csr")).tocsr()
    # The rear part and the front's: front column block of MQ is V copies
    # of P0 (the front is unshifted), so its normal block is 4 V I.
    mr = MQ[:, nc:].tocsr()
    mrt = mr.T.tocsr()
    T = np.tile(t.ravel(), V)
    lo0, hi0 = p["bounds"][0]
    lo = np.repeat([b[0] for b in p["bounds"][1:]], nc)
    hi = np.repeat([b[1] for b in p["bounds"][1:]], nc)
    p0t = P0.T.tocsr()

    def evaluate(r):
        # Front eliminated per coarse pixel: z0 = clamp(P0^T (T - M_r r)
        # summed over views / 4V), the block mean of the views' residuals.
        s = (mr @ r).reshape(V, pb.n)
        z0 = np.clip(p0t @ (t.ravel() - s.mean(0)) / 4.0, lo0, hi0)
        e = (np.tile(P0 @ z0, V) + mr @ r - T)
        return e @ e / rows, 2.0 / rows * (mrt @ e)

    metric = np.asarray(abs((mrt @ mr) * (2.0 / rows)).sum(1)).ravel() * 1.01
    for its in args.iterations:
        z = box_fista(lambda r: evaluate(r)[1], np.zeros(2 * nc), lo, hi, metric, its)
        print(f"| galerkin, front piecewise constant, rear bilinear, {its} coarse iterations | {proof_from(P @ z)} |")


if __name__ == "__main__":
    main()
