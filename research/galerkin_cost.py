#!/usr/bin/env python3
"""What a truncated Galerkin coarse level costs, priced in the solver's own
iterations rather than in applications of the explicit ray matrix.

The two-grid scripts (two_grid.py, two_grid_smoothers.py) count work in "fine evaluations": products with the
explicit ray matrix `P_r` and its transpose, `2 nnz(P_r)` multiply-adds,
about 770 a pixel for 3 layers and 7x7 views. The solver never forms that
matrix: its sweep applies the separable normal operator, about 160
multiply-adds and 66 bytes of memory traffic a pixel an iteration
(docs/performance.md, "Cost of one solver iteration"). A coarse level's
sparse matrix loses that separability (the front's clamp pattern and the
truncation make every row different), so its cost has to be re-priced
against the sweep before a V-cycle's count of fine evaluations says
anything about its speed.

On a `--dump-problem` dump this script:
  * forms, at a FISTA iterate (`--iterate`, from zero), the truncated
    Galerkin hierarchy of two_grid.py (bilinear, factor 2 a level)
    and prints, per fine pixel, each level's non-zeros (multiply-adds of
    one product), its CSR bytes (8-byte values, 4-byte indices, three
    8-byte vectors a row), and the multiply-adds of assembling it;
  * times (one thread, scipy's compiled CSR kernels) one product with
    each level, the explicit fine evaluation, and the sparse LU of the
    coarsest level, so that the multiply-add ratios can be checked
    against measured ones;
  * with `--frame WxH`, times the product of a matrix with the level-1
    row pattern (the dump's median row, replicated) at the level-1 size of
    a W x H frame, out of cache, in ns per fine pixel;
  * with `--cycles LOG`, re-prices each V-cycle run that
    two_grid_smoothers.py printed (its JSON lines) in sweeps, one per fine
    evaluation plus its coarse products and corrections' assemblies priced
    four ways: both by multiply-adds against the sweep's (the lower
    bound); the products by their CSR bytes against the sweep's (out of
    cache); both as timed against `--sweep-ns` (the solver's measured
    sweep at the dump's size, one thread); the products as timed and the
    assembly by its multiply-adds. The exact solve at a run's coarsest
    level, which that script does not count, is left out here too; the
    LU of this hierarchy's coarsest level (level 4) is timed apart.

`--check` compares the level-1 matrix formed without `Q` with the one
two_grid.galerkin_system forms through it.

usage: galerkin_cost.py PROBLEM.json [--iterate 60] [--repeat 15] [--check]
                        [--frame 1920x1080] [--cycles LOG] [--sweep-ns NS]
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
from two_grid import (Problem, coarse_space, fista, flops_mm, free_mask,  # noqa: E402
                      galerkin_system, nested_R)

# The solver's sweep, 3 layers, per pixel per iteration
# (docs/performance.md, "Cost of one solver iteration", roofline).
SWEEP_MADDS = 160.0
SWEEP_BYTES = 66.0


def median_time(f, repeat):
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts))


def hierarchy(pb, x, g, a0, nested):
    """Level matrices of the truncated Galerkin hierarchy at `x`, with the
    multiply-adds of assembling each: level 1 by the route that does not
    form `Q` (`P_F^T h0 P_F - V (S P_r P_F)^T D (S P_r P_F)`), deeper
    levels by `R^T A R`."""
    P = coarse_space(pb, "linear", 2)
    F = free_mask(pb, x, g, "inside")
    PF = sp.diags(F.astype(float)) @ P
    keep = np.flatnonzero(np.asarray(abs(PF).sum(0)).ravel() > 1e-12)
    PF = PF[:, keep].tocsc()
    D = sp.diags(pb.front_free(a0).astype(float))
    h0p = (pb.h0 @ PF).tocsr()
    spf = (pb.spr @ PF).tocsr()
    dsp = (D @ spf).tocsr()
    a1 = (PF.T @ h0p - pb.views * (spf.T @ dsp)) * (2.0 / pb.rows)
    a1 = (0.5 * (a1 + a1.T)).tocsr()
    madds = [flops_mm(pb.h0, PF) + flops_mm(PF.T, h0p) + flops_mm(pb.spr, PF) + flops_mm(spf.T, dsp)]
    levels = [a1]
    for Rc in nested:
        R = Rc[keep, :]
        kn = np.flatnonzero(np.asarray(abs(R).sum(0)).ravel() > 1e-12)
        R = R[:, kn].tocsr()
        ar = (levels[-1] @ R).tocsr()
        madds.append(flops_mm(levels[-1], R) + flops_mm(R.T, ar))
        levels.append((0.5 * (R.T @ ar + (R.T @ ar).T)).tocsr())
        keep = kn
    return F, levels, madds


def synthetic_level1(a1, w, h):
    """A CSR matrix with `a1`'s median row pattern, replicated over the
    level-1 nodes of a `w x h` frame (two rear layers): the product's cost
    out of cache."""
    m1 = a1.shape[0]
    lens = np.diff(a1.indptr)
    row = int(np.argsort(lens)[len(lens) // 2])
    offs = a1.indices[a1.indptr[row]:a1.indptr[row + 1]] - row
    vals = a1.data[a1.indptr[row]:a1.indptr[row + 1]]
    m = 2 * ((w + 1) // 2) * ((h + 1) // 2)
    k = len(offs)
    indptr = np.arange(m + 1, dtype=np.int64) * k
    indices = np.empty(m * k, dtype=np.int32)
    for s in range(0, m, 1 << 20):
        e = min(m, s + (1 << 20))
        r = np.arange(s, e, dtype=np.int64)[:, None]
        indices[s * k:e * k] = np.clip(r + offs[None, :], 0, m - 1).ravel()
    a = sp.csr_matrix((np.tile(vals, m), indices, indptr), shape=(m, m))
    return a, len(offs), m1


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("problem")
    ap.add_argument("--iterate", type=int, default=60)
    ap.add_argument("--repeat", type=int, default=15)
    ap.add_argument("--frame", help="WxH: time a level-1 product at this frame's size")
    ap.add_argument("--cycles", help="two_grid_smoothers.py output to re-price")
    ap.add_argument("--check", action="store_true",
                    help="compare the level-1 matrix with two_grid.galerkin_system's (formed through Q)")
    ap.add_argument("--sweep-ns", type=float,
                    help="the solver's measured sweep at this dump's size, ns per pixel, one thread")
    args = ap.parse_args()
    pb = Problem(args.problem)
    n = pb.n
    x, _, _ = fista(pb, np.zeros(pb.rl * n), args.iterate)
    j, g, a0 = pb.evaluate(x)
    nested = [nested_R(pb, "linear", c) for c in (2, 4, 8)]
    F, levels, madds = hierarchy(pb, x, g, a0, nested)
    t_asm = median_time(lambda: hierarchy(pb, x, g, a0, nested), 3)
    if args.check:
        _, _, a_q, _ = galerkin_system(pb, x, g, a0, coarse_space(pb, "linear", 2))
        diff = abs(a_q - levels[0]).max() / abs(a_q).max()
    fine = 2.0 * pb.pr.nnz
    out = {"size": f"{pb.w}x{pb.h}", "iterate": args.iterate,
           "rear_free_pct": round(100 * float(F.mean()), 1),
           "front_free_pct": round(100 * float(pb.front_free(a0).mean()), 1),
           "explicit_evaluation_madds_per_px": round(fine / n, 1),
           "sweep_madds_per_px": SWEEP_MADDS, "sweep_bytes_per_px": SWEEP_BYTES}
    r = np.random.default_rng(1).standard_normal(pb.rl * n)
    e = np.random.default_rng(2).standard_normal(pb.rows)
    t_fine = median_time(lambda: (pb.pr @ r, pb.prt @ e), args.repeat)
    out["explicit_evaluation_ms"] = round(1e3 * t_fine, 3)
    rows = []
    for lv, (a, ma) in enumerate(zip(levels, madds), start=1):
        v = np.random.default_rng(lv).standard_normal(a.shape[0])
        t = median_time(lambda: a @ v, args.repeat)
        nnz_px = a.nnz / n
        rows.append({
            "level": lv, "unknowns": a.shape[0], "nnz_per_row": round(a.nnz / a.shape[0], 1),
            "product_madds_per_px": round(nnz_px, 2),
            "product_bytes_per_px": round((12 * a.nnz + 24 * a.shape[0]) / n, 1),
            "product_in_explicit_evaluations": round(a.nnz / fine, 4),
            "product_in_sweeps_by_madds": round(nnz_px / SWEEP_MADDS, 3),
            "product_in_sweeps_by_bytes": round((12 * a.nnz + 24 * a.shape[0]) / n / SWEEP_BYTES, 2),
            "product_ms": round(1e3 * t, 4),
            "product_over_explicit_evaluation_timed": round(t / t_fine, 4),
            "assembly_madds_per_px": round(ma / n, 1),
            "assembly_in_sweeps_by_madds": round(ma / n / SWEEP_MADDS, 2)})
    out["levels"] = rows
    if args.check:
        out["level1_routes_max_rel_diff"] = float(diff)
    out["assembly_ms"] = round(1e3 * t_asm, 2)
    coarsest = levels[-1]
    t_lu = median_time(lambda: spla.splu(
        (coarsest + 1e-13 * coarsest.diagonal().max() * sp.eye(coarsest.shape[0])).tocsc()), 3)
    out["coarsest_lu_ms"] = round(1e3 * t_lu, 2)
    if args.sweep_ns:
        out["sweep_ms"] = round(args.sweep_ns * n * 1e-6, 4)
        for row in rows:
            row["product_in_sweeps_timed"] = round(row["product_ms"] / out["sweep_ms"], 3)
        out["coarsest_lu_in_sweeps_timed"] = round(out["coarsest_lu_ms"] / out["sweep_ms"], 1)
        out["assembly_in_sweeps_timed"] = round(out["assembly_ms"] / out["sweep_ms"], 1)
    print(json.dumps(out), flush=True)

    if args.frame:
        w, h = (int(v) for v in args.frame.split("x"))
        a, per_row, _ = synthetic_level1(levels[0], w, h)
        v = np.random.default_rng(7).standard_normal(a.shape[0])
        t = median_time(lambda: a @ v, max(3, args.repeat // 3))
        print(json.dumps({"frame": args.frame, "level1_unknowns": a.shape[0], "nnz_per_row": per_row,
                          "csr_mib": round((12 * a.nnz + 8 * a.shape[0]) / 2 ** 20, 1),
                          "product_ms": round(1e3 * t, 2),
                          "product_ns_per_fine_px": round(1e9 * t / (w * h), 2)}), flush=True)

    if args.cycles:
        asm_px = sum(madds) / n
        l1_px = levels[0].nnz / n
        bytes_px = [(12 * a.nnz + 24 * a.shape[0]) / n for a in levels]
        for line in open(args.cycles):
            run = json.loads(line)
            if "spec" not in run or not run.get("cycles"):
                continue
            mv = run["coarse_mv_per_level"]
            deeper = [levels[i].nnz / n for i in range(1, len(levels))]
            coarse = mv[1] * l1_px + sum(k * c for k, c in zip(mv[2:], deeper))
            sweeps = run["fine_evals"] + (coarse + run["corr"] * asm_px) / SWEEP_MADDS
            # Out of cache a product moves its CSR bytes; the assembly's
            # multiply-adds stay its lower bound.
            coarse_b = mv[1] * bytes_px[0] + sum(k * c for k, c in zip(mv[2:], bytes_px[1:]))
            sweeps_b = run["fine_evals"] + coarse_b / SWEEP_BYTES + run["corr"] * asm_px / SWEEP_MADDS
            timed = mixed = None
            if args.sweep_ns:
                products = sum(k * row["product_in_sweeps_timed"] for k, row in zip(mv[1:], rows))
                timed = round(run["fine_evals"] + run["corr"] * out["assembly_in_sweeps_timed"] + products, 1)
                # Products as timed, the assembly at its multiply-add count
                # (scipy's sparse-sparse product is far slower than that).
                mixed = round(run["fine_evals"] + products + run["corr"] * asm_px / SWEEP_MADDS, 1)
            print(json.dumps({"size": run["size"], "spec": run["spec"], "cycles": run["cycles"],
                              "fine_evals": run["fine_evals"], "corrections": run["corr"],
                              "cost_as_printed": run["cost_asm"],
                              "cost_in_sweeps_by_madds": round(sweeps, 1),
                              "cost_in_sweeps_products_by_bytes": round(sweeps_b, 1),
                              "cost_in_sweeps_timed": timed,
                              "cost_in_sweeps_products_timed": mixed}), flush=True)


if __name__ == "__main__":
    main()
