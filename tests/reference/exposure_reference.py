#!/usr/bin/env python3
"""Check the automatic exposure rule of l3d-hdr against a brute force.

usage: exposure_reference.py CASES.json
CASES.json (written by tests/exposure_reference.rs) lists, per image, a
file of little-endian float64 luminances, the display's log range, and the
log scale and clipping error (nepers^2 per pixel with Y > 0) the tool
chose. The clipping error E(s) = mean over Y > 0 of the squared distance
of ln Y + s from [ln_black, ln_peak] is scanned on a grid of 20001 scales
spanning every placement of the image's log range against the display's,
then refined by a bounded scalar minimisation around the best grid point.
Fails, naming the case, if the tool's error exceeds the brute-force
minimum by more than 1e-9 relative, if its error is not E at its own
scale, or (where the minimum is unique) if its scale is not the
minimiser; where E is 0 on a plateau, the tool must map the maximum to
the peak.
"""
import json
import sys

import numpy as np
from scipy.optimize import minimize_scalar


def clip_error(ln_y, s, lb, lp):
    v = ln_y + s
    d = np.where(v > lp, v - lp, np.where(v < lb, lb - v, 0.0))
    return float(np.mean(d * d))


def grid_errors(ln_y, grid, lb, lp):
    """E at every grid scale from prefix sums over the sorted values: the
    values above the range at scale s are those > lp - s, below it those
    < lb - s (checked against the direct sum at a few scales)."""
    v = np.sort(ln_y)
    n = len(v)
    c1 = np.concatenate([[0.0], np.cumsum(v)])
    c2 = np.concatenate([[0.0], np.cumsum(v * v)])
    hi = np.searchsorted(v, lp - grid, side="right")  # v[hi:] above
    lo = np.searchsorted(v, lb - grid, side="left")   # v[:lo] below
    a = grid - lp  # above: sum (v + a)^2
    above = (c2[n] - c2[hi]) + 2 * a * (c1[n] - c1[hi]) + (n - hi) * a * a
    b = lb - grid  # below: sum (b - v)^2
    below = lo * b * b - 2 * b * c1[lo] + c2[lo]
    e = (above + below) / n
    for k in np.linspace(0, len(grid) - 1, 7).astype(int):
        direct = clip_error(ln_y, grid[k], lb, lp)
        assert abs(e[k] - direct) <= 1e-9 * max(direct, 1.0), (e[k], direct)
    return np.maximum(e, 0.0)


def main():
    with open(sys.argv[1]) as f:
        cases = json.load(f)
    for c in cases:
        y = np.fromfile(c["luminance"], dtype="<f8")
        good = np.isfinite(y) & (y > 0)
        zero_fraction = 1.0 - good.mean()
        ln_y = np.log(y[good])
        lb, lp = c["ln_black"], c["ln_peak"]
        s_lo, s_hi = lb - ln_y.max(), lp - ln_y.min()
        grid = np.linspace(s_lo, s_hi, 20001)
        e = grid_errors(ln_y, grid, lb, lp)
        k = int(np.argmin(e))
        step = grid[1] - grid[0]
        r = minimize_scalar(lambda s: clip_error(ln_y, s, lb, lp),
                            bounds=(grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]),
                            method="bounded", options={"xatol": 1e-12})
        best_s, best_e = (r.x, r.fun) if r.fun < e[k] else (grid[k], e[k])
        s_tool, e_tool = c["log_scale"], c["clipping_error"]
        e_at_tool = clip_error(ln_y, s_tool, lb, lp)
        name = c["name"]
        if abs(e_at_tool - e_tool) > 1e-9 * max(e_tool, 1e-12) + 1e-15:
            sys.exit(f"{name}: reported error {e_tool} is not E at its scale ({e_at_tool})")
        if e_tool > best_e * (1 + 1e-9) + 1e-15:
            sys.exit(f"{name}: tool error {e_tool} > brute force {best_e} (s {s_tool} vs {best_s})")
        if abs(zero_fraction - c["zero_fraction"]) > 1e-12:
            sys.exit(f"{name}: zero fraction {c['zero_fraction']} vs {zero_fraction}")
        known = c.get("known_clipping_error")
        if known is not None and abs(e_tool - known) > 1e-9 * known:
            sys.exit(f"{name}: error {e_tool}, known optimum {known}")
        if best_e > 0:
            # Strictly convex near a positive minimum: the scales agree.
            if abs(s_tool - best_s) > max(10 * step, 1e-6):
                sys.exit(f"{name}: scale {s_tool} vs brute force {best_s}")
        else:
            # A plateau of zero error: the brightest placement of it.
            if abs(s_tool - (lp - ln_y.max())) > 1e-9:
                sys.exit(f"{name}: plateau scale {s_tool}, want {lp - ln_y.max()}")
        print(f"{name}: s {s_tool:.6f} (brute force {best_s:.6f}), "
              f"E {e_tool:.6e} (brute force {best_e:.6e}) Np^2/px")
    print(f"exposure reference: {len(cases)} images agree with the brute force")


if __name__ == "__main__":
    main()
