#!/usr/bin/env python3
"""Which error is left while the solver is still proving its stop.

On a `decompose --dump-problem` dump (small: common.py builds the explicit
ray matrix), run the eliminated-front FISTA of src/solver/tomographic.rs
in numpy (common.fista, in the row-sum metric) for K iterations and for LONG iterations, and describe the error e = x_K - x_LONG
of the rear layers:

  - the true excess (J_K - J*)/J* against the duality gap's bound;
  - for two rear layers at depths d1 < d2: the correlation of e_1 and e_2
    and their norm ratio, against -1 and d2/d1 (the combination
    d1 e_1 + d2 e_2 = 0 cancels the first-order parallax of every view, and
    its mean is absorbed by a free front pixel, so only the views' second
    order sees it);
  - the share of e's energy below 1/32 and 1/8 cycles per pixel;
  - the share of the gap from rear pixels under a free front pixel;
  - the interior symbol of the Hessian where the front is free (the
    response to a centred impulse in each rear layer, Fourier transformed):
    its eigenvalues at 1, 2, 4, 8 and 16 cycles per frame along x, and the
    weak eigenvector's layer ratio.

usage: slow_modes.py PROBLEM.json [--iterations K] [--long LONG]
"""
import argparse
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import Problem, fista  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("problem")
    ap.add_argument("--iterations", type=int, default=150)
    ap.add_argument("--long", type=int, default=3000)
    args = ap.parse_args()
    pb = Problem(args.problem)
    p = pb.p
    w, h, n, views = pb.w, pb.h, pb.n, pb.views
    layers, rear_layers = pb.layers, pb.rl
    pr, prt, rows = pb.pr, pb.prt, pb.rows
    lo0, hi0 = pb.lo0, pb.hi0
    zero = np.zeros(rear_layers * n)

    x_star = fista(pb, zero, args.long)[0]
    j_star, _, _ = pb.evaluate(x_star)
    x = fista(pb, zero, args.iterations)[0]
    j, g, a0 = pb.evaluate(x)
    terms = pb.gap_terms(x, g)
    free_front = (a0 > lo0) & (a0 < hi0)
    e = (x - x_star).reshape(rear_layers, h, w)
    out = {
        "size": f"{w}x{h}",
        "layers": layers,
        "iterations": args.iterations,
        "long": args.long,
        "excess": (j - j_star) / j_star,
        "gap_bound": terms.sum() / (j - terms.sum()),
        "gap_share_under_free_front": float(terms[np.tile(free_front, rear_layers)].sum() / terms.sum()),
    }
    fy = np.fft.fftfreq(h)[:, None]
    fx = np.fft.fftfreq(w)[None, :]
    radius = np.hypot(fx, fy)
    power = sum(np.abs(np.fft.fft2(e[k])) ** 2 for k in range(rear_layers))
    out["energy_below_1/32"] = float(power[radius < 1 / 32].sum() / power.sum())
    out["energy_below_1/8"] = float(power[radius < 1 / 8].sum() / power.sum())
    # Free-front Hessian 2/rows P_R^T (I - mean over views) P_R, column
    # by column at the centre pixel of each rear layer.
    centre = (h // 2) * w + w // 2
    kernels = np.zeros((rear_layers, rear_layers, h, w))
    for col in range(rear_layers):
        d = np.zeros(rear_layers * n)
        d[col * n + centre] = 1.0
        s = (pr @ d).reshape(views, n)
        s = (s - s.mean(0)).ravel()
        hd = 2.0 / rows * (prt @ s)
        for row in range(rear_layers):
            plane = hd[row * n:(row + 1) * n].reshape(h, w)
            kernels[row, col] = np.roll(plane, (-(h // 2), -(w // 2)), (0, 1))
    symbol = np.transpose(np.real(np.fft.fft2(kernels)), (2, 3, 0, 1))
    out["symbol_along_x"] = []
    for cycles in [1, 2, 4, 8, 16]:
        lam, vec = np.linalg.eigh(0.5 * (symbol[0, cycles] + symbol[0, cycles].T))
        row = {"cycles_per_frame": cycles, "eigenvalues": [float(v) for v in lam]}
        if rear_layers == 2:
            row["weak_ratio_e1_e2"] = float(vec[0, 0] / vec[1, 0])
        out["symbol_along_x"].append(row)
    if rear_layers == 2:
        d1, d2 = p["depths_mm"][1], p["depths_mm"][2]
        out["corr_e1_e2"] = float(np.corrcoef(e[0].ravel(), e[1].ravel())[0, 1])
        out["norm_ratio_e1_e2"] = float(np.linalg.norm(e[0]) / np.linalg.norm(e[1]))
        out["depth_ratio_d2_d1"] = d2 / d1
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
