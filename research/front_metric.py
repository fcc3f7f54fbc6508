"""The front-aware metric for two close layers, against the row sums.

usage: front_metric.py DUMP.json [--metrics rowsums,exact,bound,dilate]
       [--hysteresis 5] [--gain 1.3]

For one rear layer the reduced Hessian on a pattern Pi of free front
pixels is 2/V [sum_v S_v^T (I - Pi) S_v + sum_v (S_v - S)^T Pi (S_v - S)].
Each metric steps every rear pixel by a bound on its row of that matrix,
formed at every iteration from the front at the evaluated point y, with
hysteresis: a front pixel counts free only after `--hysteresis` free
evaluations in a row (the product doubles the wait each time a pixel
counted free is found clamped again; this script does not).

- rowsums: the row sums of the whole rear block (every pattern);
- exact:   the absolute row sums of the reduced Hessian on the pattern;
- bound:   the clamped part's row sums H_10 (1 - Pi) plus the absolute
           row sums of Q = sum_v (S_v - S)^T (S_v - S);
- dilate:  as bound, the clamped part replaced by the whole row sum
           wherever any front pixel within reach counts clamped (the
           product's form).

Prints the iterations to the RMS floor (gap <= 1e-6, views within 1e-3
nepers RMS of the optimum's) from a zero start, and J there.

Dumps: `l3d-hdr decompose samples/studio.exr --preset dual-lcd
--downsample 4 --dump-problem studio-dual-256x128.json -o /tmp/o`.
"""
import argparse
import math

import numpy as np
import scipy.sparse as sp
from scipy.ndimage import maximum_filter

from common import GAIN, Problem


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("dump")
    ap.add_argument("--metrics", default="rowsums,exact,bound,dilate")
    ap.add_argument("--hysteresis", type=int, default=5)
    ap.add_argument("--gain", type=float, default=GAIN)
    ap.add_argument("--max-iterations", type=int, default=5000)
    a = ap.parse_args()
    pb = Problem(a.dump)
    assert pb.rl == 1, "written for two-layer displays (one rear layer)"
    n, V = pb.n, pb.views
    scale = 2.0 / pb.rows
    h0 = pb.h0 * scale
    sbar = pb.spr
    views = [pb.pr[v * n:(v + 1) * n] for v in range(V)]
    q = sum((s - sbar).T @ (s - sbar) for s in views).tocsr()
    q_rows = np.asarray(abs(q).sum(1)).ravel()
    print(f"{pb.w}x{pb.h}: sum |Q| in [{q_rows.min():.3f}, {q_rows.max():.3f}], "
          f"row sums {pb.metric.max() / scale / 1.01:.3f}")

    def metric(kind, free):
        if kind == "exact":
            d = sp.diags(free.astype(float))
            hr = (h0 - V * scale * (sbar.T @ d @ sbar)).tocsr()
            return np.asarray(abs(hr).sum(1)).ravel() * 1.01
        clamped = 1.0 - free.astype(float)
        if kind == "dilate":
            near = maximum_filter(clamped.reshape(pb.h, pb.w), size=3, mode="nearest").ravel()
            return 1.01 * scale * (V * near + q_rows)
        return 1.01 * scale * (V * (sbar.T @ clamped) + q_rows)

    for kind in a.metrics.split(","):
        x = np.zeros(n)
        y, tk = x.copy(), 1.0
        run = np.zeros(n, int)
        its = None
        for k in range(1, a.max_iterations + 1):
            j, g, a0 = pb.evaluate(y)
            if pb.gap(y, g, j)[0] <= 1e-6:
                its = k - 1
                break
            if kind == "rowsums":
                m = pb.metric
            else:
                run = np.where((a0 > pb.lo0) & (a0 < pb.hi0), run + 1, 0)
                m = metric(kind, run >= a.hysteresis)
            xn = np.clip(y - a.gain * g / m, pb.lo, pb.hi)
            if g @ (xn - x) > 0:
                y, tk = x.copy(), 1.0
                continue
            tn = (1 + math.sqrt(1 + 4 * tk * tk)) / 2
            y = np.clip(xn + (tk - 1) / tn * (xn - x), pb.lo, pb.hi)
            x, tk = xn, tn
        print(f"{kind:8s} iterations {its if its is not None else '>' + str(a.max_iterations)}"
              f"  J {j:.6e}", flush=True)


if __name__ == "__main__":
    main()
