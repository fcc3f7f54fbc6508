#!/usr/bin/env python3
"""Independent reference optimum for an l3d-hdr problem dump.

Written from docs/model.md alone (it shares no code with the Rust crate):
builds the explicit sparse projection matrix P (rows: views x pixels,
columns: layers x pixels, bilinear sampling with clamp-to-edge, Snell
refraction in the spacer) and minimises

    J(a) = mean over rows of (P a - A*)^2,   lo_k <= a_k <= hi_k

with scipy.optimize.lsq_linear(method='trf') (the Coleman-Li style
trust-region reflective method the Layered 3D paper used via MATLAB's
lsqlin) and/or L-BFGS-B with the exact gradient.

A light-field problem (a dump with a "lightfield" object) has one target
per view and channel: the light field's linear samples, resampled onto the
front layer's rays (bilinear, clamp-to-edge, at the reference plane's
shift plus the shear), scaled, clipped to the display's range and taken to
absorbance; each channel is solved on its own and reported as
"<method>_objective_<c>".

usage: solver_reference.py PROBLEM.json [--methods trf,lbfgsb] [--out R.json]
Prints a JSON object with each method's objective and time.
"""
import argparse
import json
import math
import sys
import time

import numpy as np
import scipy.sparse as sp
from scipy.optimize import lsq_linear, minimize


def view_angles(n, fov):
    if n == 1:
        return [0.0]
    return [-fov / 2 + fov * i / (n - 1) for i in range(n)]


def shift(z, theta_deg, n_s, pitch):
    inside = math.asin(math.sin(math.radians(theta_deg)) / n_s)
    return z * math.tan(inside) / pitch


def axis_weights(n, s):
    """(n x n) sparse matrix: output i samples x = i - s, clamped."""
    x = np.arange(n) - s
    x0 = np.floor(x)
    f = x - x0
    i0 = np.clip(x0.astype(int), 0, n - 1)
    i1 = np.clip(x0.astype(int) + 1, 0, n - 1)
    rows = np.concatenate([np.arange(n), np.arange(n)])
    cols = np.concatenate([i0, i1])
    vals = np.concatenate([1 - f, f])
    return sp.csr_matrix((vals, (rows, cols)), shape=(n, n))


def build_matrix(p):
    w, h = p["width"], p["height"]
    angles = view_angles(p["views_per_axis"], p["fov_deg"])
    blocks = []
    for ty in angles:
        for tx in angles:
            row = []
            for z in p["depths_mm"]:
                sx = shift(z, tx, p["spacer_index"], p["pitch_mm"])
                sy = shift(z, ty, p["spacer_index"], p["pitch_mm"])
                # Row-major image: index j * w + i; sampling is Y (rows)
                # kron X (columns).
                row.append(sp.kron(axis_weights(h, sy), axis_weights(w, sx), format="csr"))
            blocks.append(row)
    return sp.bmat(blocks, format="csr")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("problem")
    ap.add_argument("--methods", default="trf,lbfgsb")
    ap.add_argument("--out")
    args = ap.parse_args()
    with open(args.problem) as f:
        p = json.load(f)
    n_views = p["views_per_axis"] ** 2
    n_pix = p["width"] * p["height"]
    n_layers = len(p["depths_mm"])
    P = build_matrix(p)
    if "lightfield" in p:
        problems = [(f"_{c}", b) for c, b in enumerate(lightfield_targets(p))]
    else:
        target = np.asarray(p["target_absorbance"], dtype=float)
        problems = [("", np.tile(target, n_views))]
    out = {"rows": P.shape[0], "columns": P.shape[1], "layers": n_layers,
           "tool_objective": p.get("objective")}
    for suffix, b in problems:
        solve(P, b, p, n_pix, n_layers, args.methods, suffix, out)
    text = json.dumps(out, indent=1)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text)
    print(text)


def lightfield_targets(p):
    """Per channel, the stacked per-view targets (view-major, row-major)."""
    lf = p["lightfield"]
    w, h, n = p["width"], p["height"], p["views_per_axis"]
    angles = view_angles(n, p["fov_deg"])
    c0 = (n - 1) / 2
    t = [shift(lf["reference_depth_mm"], a, p["spacer_index"], p["pitch_mm"])
         + lf["disparity_offset_px"] * (i - c0) for i, a in enumerate(angles)]
    views = np.asarray(lf["views"], dtype=float).reshape(n * n, h, w, 3)
    views = np.where(np.isfinite(views) & (views > 0), views, 0.0)
    black, peak, bl = lf["black_cd_m2"], lf["peak_cd_m2"], lf["backlight_cd_m2"]
    out = []
    for c in range(3):
        rows = []
        for v in range(n * n):
            ix, iy = v % n, v // n
            img = axis_weights(h, t[iy]) @ views[v, :, :, c] @ axis_weights(w, t[ix]).T
            lum = np.clip(lf["scale"] * img, black, peak)
            rows.append(-np.log(lum / bl).ravel())
        out.append(np.concatenate(rows))
    return out


def solve(P, b, p, n_pix, n_layers, methods, suffix, out):
    lo = np.repeat([bd[0] for bd in p["bounds"]], n_pix)
    hi = np.repeat([bd[1] for bd in p["bounds"]], n_pix)
    m = P.shape[0]

    def objective(a):
        r = P @ a - b
        return float(r @ r) / m

    mean_target = b.reshape(-1, n_pix).mean(axis=0)
    x0 = np.clip(np.tile(mean_target / n_layers, n_layers), lo, hi)
    for method in methods.split(","):
        t0 = time.time()
        if method == "trf":
            res = lsq_linear(P, b, bounds=(lo, hi), method="trf", tol=1e-13,
                             lsmr_tol=1e-12, max_iter=2000)
            a = res.x
            out[f"trf_status{suffix}"] = int(res.status)
            out[f"trf_iterations{suffix}"] = int(res.nit)
        elif method == "lbfgsb":
            def fg(a):
                r = P @ a - b
                return float(r @ r) / m, 2.0 * (P.T @ r) / m
            res = minimize(fg, x0, jac=True, method="L-BFGS-B",
                           bounds=list(zip(lo, hi)),
                           options={"maxiter": 100000, "maxfun": 200000,
                                    "ftol": 1e-15, "gtol": 1e-12, "maxcor": 30})
            a = res.x
            out[f"lbfgsb_iterations{suffix}"] = int(res.nit)
        else:
            sys.exit(f"unknown method {method}")
        out[f"{method}_time_s{suffix}"] = time.time() - t0
        out[f"{method}_objective{suffix}"] = objective(np.clip(a, lo, hi))
        assert np.all(a >= lo - 1e-9) and np.all(a <= hi + 1e-9)


if __name__ == "__main__":
    main()
