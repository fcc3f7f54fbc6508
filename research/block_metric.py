#!/usr/bin/env python3
"""Block-Jacobi (per-pixel 2x2, coupling the two rear layers) metric for
common.py's FISTA on the reduced rear-layer problem.

H = rear Hessian majorised by common.py's row-sum metric: H_rr = 2/R Pr^T Pr
(all front pixels clamped: the largest reduced Hessian, so any B >= H_rr is a
valid majoriser for every front clamp pattern).

Metrics (each used as prox metric B/gain, x+ = argmin_box (z-v)^T B (z-v),
v = y - gain B^-1 g):
  diag      : common.py's  rowsum|H| * 1.01                         (baseline)
  diag_s    : diag(H) * s,  s = lam_max(D^-1/2 H D^-1/2) * 1.01      (control: tight diag Jacobi)
  rowsum_s  : rowsum|H| * s (rowsum tightened by its own lam_max)    (control)
  block_s   : blockdiag(M_p) * s, s = lam_max(B0^-1/2 H B0^-1/2)*1.01
  gersh     : blockdiag(M_p + diag(r_p - |M_p| row sums)) * 1.01     (Gershgorin block
              majoriser: the pixel's own 2x2 block plus the diagonal of the
              rest of its absolute row sum)
  gersh_s   : gersh tightened by its own lam_max * 1.01
usage: block_metric.py DUMP.json [--gains 1.3,1.0] [--metrics ...]
"""
import argparse
import json
import os
import sys
import time

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from two_grid import Problem, fista, reference  # noqa: E402  (3-layer dumps)


def blocks_of(H, n):
    a = H.diagonal(0)
    return a[:n].copy(), H.diagonal(n)[:n].copy(), a[n:].copy()  # b11, b12, b22


def inv_sqrt_block(b11, b12, b22):
    """blockdiag of B^-1/2 as sparse (2n x 2n)."""
    n = len(b11)
    M = np.empty((n, 2, 2))
    M[:, 0, 0], M[:, 0, 1], M[:, 1, 0], M[:, 1, 1] = b11, b12, b12, b22
    w, U = np.linalg.eigh(M)
    assert w.min() > 0, w.min()
    S = np.einsum("pij,pj,pkj->pik", U, w ** -0.5, U)
    idx = np.arange(n)
    rows = np.concatenate([idx, idx, idx + n, idx + n])
    cols = np.concatenate([idx, idx + n, idx, idx + n])
    vals = np.concatenate([S[:, 0, 0], S[:, 0, 1], S[:, 1, 0], S[:, 1, 1]])
    return sp.csr_matrix((vals, (rows, cols)), shape=(2 * n, 2 * n))


def lam_max(H, blk):
    C = inv_sqrt_block(*blk)
    A = (C @ H @ C).tocsr()
    A = (A + A.T) * 0.5
    return float(spla.eigsh(A, k=1, which="LA", tol=1e-6, return_eigenvectors=False)[0])


def lam_min(H, blk):
    C = inv_sqrt_block(*blk)
    A = (C @ H @ C).tocsr()
    A = (A + A.T) * 0.5
    return float(spla.eigsh(A, k=1, sigma=0, which="LM", tol=1e-6, return_eigenvectors=False)[0]) \
        if A.shape[0] <= 20000 else float("nan")


def box_qp2(v1, v2, b11, b12, b22, lo1, hi1, lo2, hi2):
    """exact argmin over [lo1,hi1]x[lo2,hi2] of (z-v)^T B (z-v), vectorised."""
    inside = (v1 >= lo1) & (v1 <= hi1) & (v2 >= lo2) & (v2 <= hi2)
    best1, best2 = v1.copy(), v2.copy()
    bestq = np.where(inside, 0.0, np.inf)

    def q(z1, z2):
        d1, d2 = z1 - v1, z2 - v2
        return b11 * d1 * d1 + 2 * b12 * d1 * d2 + b22 * d2 * d2

    for a in (lo1, hi1):  # z1 fixed
        z1 = np.broadcast_to(a, v1.shape)
        z2 = np.clip(v2 - b12 / b22 * (z1 - v1), lo2, hi2)
        qq = q(z1, z2)
        m = qq < bestq
        best1, best2, bestq = np.where(m, z1, best1), np.where(m, z2, best2), np.where(m, qq, bestq)
    for a in (lo2, hi2):  # z2 fixed
        z2 = np.broadcast_to(a, v2.shape)
        z1 = np.clip(v1 - b12 / b11 * (z2 - v2), lo1, hi1)
        qq = q(z1, z2)
        m = qq < bestq
        best1, best2, bestq = np.where(m, z1, best1), np.where(m, z2, best2), np.where(m, qq, bestq)
    return best1, best2


class BlockMetric:
    def __init__(self, b11, b12, b22, pb):
        self.b11, self.b12, self.b22 = b11, b12, b22
        det = b11 * b22 - b12 * b12
        self.i11, self.i12, self.i22 = b22 / det, -b12 / det, b11 / det
        n = pb.n
        self.n = n
        self.lo1, self.hi1, self.lo2, self.hi2 = pb.lo[0], pb.hi[0], pb.lo[n], pb.hi[n]

    def step(self, y, g, gain):
        n = self.n
        g1, g2 = g[:n], g[n:]
        v1 = y[:n] - gain * (self.i11 * g1 + self.i12 * g2)
        v2 = y[n:] - gain * (self.i12 * g1 + self.i22 * g2)
        z1, z2 = box_qp2(v1, v2, self.b11, self.b12, self.b22,
                         self.lo1, self.hi1, self.lo2, self.hi2)
        return np.concatenate([z1, z2])


def fista_m(pb, x0, iterations, metric, gain=1.3, tol=1e-3):
    """common.fista with the step replaced by the metric's prox; the same
    restart and proof rule. Returns (the iteration that proves `tol` or
    None, the last `J`, the restarts)."""
    stats = {}
    _, _, proof = fista(pb, x0, iterations, gain=gain, tol=tol, step=metric.step, stats=stats)
    return proof, stats["objective"], stats["restarts"]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("problem")
    ap.add_argument("--gains", default="1.3,1.0")
    ap.add_argument("--metrics", default="diag,diag_s,rowsum_s,block_s,gersh,gersh_s")
    ap.add_argument("--maxit", type=int, default=3000)
    ap.add_argument("--tol", type=float, default=1e-3)
    args = ap.parse_args()
    t0 = time.time()
    pb = Problem(args.problem)
    n = pb.n
    xs, js, gbs = reference(pb, args.problem, 4000)
    H = (pb.h0 * (2.0 / pb.rows)).tocsr()
    _, _, a0s = pb.evaluate(xs)
    Hs = pb.hessian(a0s)  # exact reduced Hessian at the reference's clamp pattern
    Hmin = pb.hessian(np.full(n, 0.5 * (pb.lo0 + pb.hi0)))  # all front free
    print(json.dumps({"size": f"{pb.w}x{pb.h}", "J*": js, "ref_gap_bound": gbs,
                      "front_free_at_xstar": float(pb.front_free(a0s).mean()),
                      "setup_s": round(time.time() - t0, 1)}), flush=True)

    r = np.asarray(abs(H).sum(1)).ravel()
    b11, b12, b22 = blocks_of(H, n)
    z = np.zeros(n)
    blk = {}
    # the row-sum metric (identical to pb.metric)
    assert np.allclose(r * 1.01, pb.metric)
    blk["diag"] = (r[:n] * 1.01, z, r[n:] * 1.01)
    d0 = (b11, z, b22)
    s = lam_max(H, d0) * 1.01
    blk["diag_s"] = (b11 * s, z, b22 * s)
    rr = (r[:n], z, r[n:])
    s = lam_max(H, rr) * 1.01
    blk["rowsum_s"] = (r[:n] * s, z, r[n:] * s)
    B0 = (b11, b12, b22)
    s = lam_max(H, B0) * 1.01
    blk["block_s"] = (b11 * s, b12 * s, b22 * s)
    rem1 = r[:n] - abs(b11) - abs(b12)
    rem2 = r[n:] - abs(b22) - abs(b12)
    assert rem1.min() >= -1e-12 and rem2.min() >= -1e-12
    G = (b11 + rem1, b12, b22 + rem2)
    blk["gersh"] = tuple(c * 1.01 for c in G)
    s = lam_max(H, G) * 1.01
    blk["gersh_s"] = tuple(c * s for c in G)

    for name in args.metrics.split(","):
        b = blk[name]
        info = {"metric": name,
                "lam_max_Hrr": round(lam_max(H, b), 4),
                "lam_max_Hxstar": round(lam_max(Hs, b), 4),
                "lam_max_Hallfree": round(lam_max(Hmin, b), 4),
                "lam_min_Hxstar": (round(lam_min(Hs, b), 6) if n <= 10000 else None)}
        M = BlockMetric(*b, pb)
        for gain in [float(x) for x in args.gains.split(",")]:
            t1 = time.time()
            it, j, rs = fista_m(pb, np.zeros(2 * n), args.maxit, M, gain=gain, tol=args.tol)
            info[f"it_gain{gain}"] = it
            info[f"restarts_gain{gain}"] = rs
            info[f"secs_gain{gain}"] = round(time.time() - t1, 1)
        print(json.dumps(info), flush=True)
    # cross-check the diag rows against common.fista itself (gain 1.3)
    _, _, proof = fista(pb, np.zeros(2 * n), args.maxit, gain=1.3, tol=args.tol)
    print(json.dumps({"fista_gain1.3_proof_it": proof}), flush=True)


if __name__ == "__main__":
    main()
