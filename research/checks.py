#!/usr/bin/env python3
"""The research findings that research/README.md states, checked on one
small dump: the bundled interior sample at 64x32 with the default 3-layer
preset (`decompose samples/interior.exr --downsample 16
--peak-percentile 99 --dump-problem PROBLEM.json`). research/run makes
the dump and runs this; it is not part of the product's test suite.

usage: checks.py PROBLEM.json
"""
import json
import os
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))


def run(script, *args):
    out = subprocess.run([sys.executable, os.path.join(HERE, script), *map(str, args)],
                         capture_output=True, text=True)
    assert out.returncode == 0, f"{script} failed:\n{out.stdout}\n{out.stderr}"
    return out.stdout


def json_lines(text):
    rows = []
    for line in text.splitlines():
        try:
            rows.append(json.loads(line))
        except ValueError:
            pass
    return rows


def close(a, b, rel):
    return abs(a / b - 1.0) < rel


def early_error_is_the_parallax_cancelling_rear_combination(prob):
    """slow_modes.py: the error left early is the rear combination
    `e1 = -(d2/d1) e2`, and in the free-front Hessian's interior symbol
    that combination's eigenvalue grows 16x per octave where the other
    grows 4x."""
    text = run("slow_modes.py", prob, "--iterations", 20, "--long", 1500)
    r = json.loads(text)
    depth_ratio = r["depth_ratio_d2_d1"]
    assert abs(depth_ratio - 2.0) < 1e-9, depth_ratio
    assert r["excess"] > 0 and r["gap_bound"] > 10 * r["excess"], text
    assert r["corr_e1_e2"] < -0.98, text
    assert close(r["norm_ratio_e1_e2"] / depth_ratio, 1.0, 0.1), text
    sym = r["symbol_along_x"]
    weak = sym[1]["eigenvalues"][0] / sym[0]["eigenvalues"][0]
    strong = sym[1]["eigenvalues"][1] / sym[0]["eigenvalues"][1]
    assert close(weak, 16.0, 0.1), f"weak eigenvalue per octave {weak}"
    assert close(strong, 4.0, 0.1), f"strong eigenvalue per octave {strong}"
    v = sym[0]["weak_ratio_e1_e2"]
    assert close(v, -depth_ratio, 0.01), f"weak eigenvector ratio {v}"
    return {"corr_e1_e2": r["corr_e1_e2"], "weak_per_octave": weak, "strong_per_octave": strong}


def an_exact_two_grid_cycle_proves_with_fewer_fine_evaluations_than_fista(prob):
    """two_grid.py and two_grid_smoothers.py: 5 FISTA steps alternated with
    an exact truncated Galerkin correction (bilinear, factor 2) prove
    0.1 % with fewer fine evaluations than FISTA alone, every evaluation
    counted (which says nothing of its cost in the solver's sweeps: see
    a_galerkin_level_costs_several_sweeps_to_assemble)."""
    plain = json_lines(run("two_grid.py", prob, "cycle", "--long", 1500, "--kinds", "linear",
                           "--factors", 2, "--nus", 5, "--smoothers", "fista"))
    fista = next(r["iterations_to_proof"] for r in plain if r.get("method") == "fista")
    cycles = json_lines(run("two_grid_smoothers.py", prob, "exact:0:0:1:restart"))
    exact = next(r for r in cycles if r.get("spec") == "exact:0:0:1:restart")
    assert exact["cycles"] is not None, f"not proved: {exact}"
    cost = exact["cost"]
    assert fista > 20, f"FISTA proves at {fista}"
    assert cost < 0.75 * fista, f"two-grid {cost} against FISTA {fista}"
    return {"fista": fista, "two_grid_exact": cost}


def combined_linearisations_bound_the_optimum_and_prove_no_later_than_the_gap(prob):
    """aggregated_bound.py: every bound it combines from the iterates'
    linearisations stays below `J*`, and the bundle of the last 20 proves
    no later than the gap."""
    text = run("aggregated_bound.py", prob, "--long", 1500, "--bundle-every", 1,
               "--max-iterations", 300)
    r = json.loads(text)
    largest = r["largest bound over J*"]
    assert len(largest) >= 5, text
    for name, v in largest.items():
        assert 0.5 < v <= 1.0 + 1e-9, f"{name}: {v}"
    gap, bundle = r["proved at"]["gap"], r["proved at"]["bundle"]
    assert bundle <= gap, text
    assert r["true excess below tol after"] < gap, text
    return {"gap": gap, "bundle": bundle, "true": r["true excess below tol after"]}


def a_galerkin_level_costs_several_sweeps_to_assemble(prob):
    """galerkin_cost.py: the level-1 matrix it forms without the reduced
    Hessian is the one formed through it; a level-1 row couples a node
    with dozens of others, so that assembling the level costs more
    multiply-adds per fine pixel than three of the solver's sweeps; and a
    cycle is re-priced from the level's own printed figures."""
    with tempfile.TemporaryDirectory() as d:
        log = os.path.join(d, "cycles.log")
        with open(log, "w") as f:
            f.write('{"size": "64x32", "spec": "vc-bsgs:1:4:1:restart", "cycles": 3, '
                    '"fine_evals": 10, "corr": 2, "coarse_mv_per_level": [0, 5, 5, 0], '
                    '"cost_asm": 0}\n')
        text = run("galerkin_cost.py", prob, "--iterate", 20, "--repeat", 3, "--check",
                   "--cycles", log)
    lines = json_lines(text)
    assert len(lines) == 2, text
    cost, cycle = lines
    assert cost["level1_routes_max_rel_diff"] < 1e-9, cost["level1_routes_max_rel_diff"]
    sweep = cost["sweep_madds_per_px"]
    levels = cost["levels"]
    assert levels[0]["nnz_per_row"] > 50, text
    assert levels[0]["assembly_madds_per_px"] > 3 * sweep, text
    for a, b in zip(levels, levels[1:]):
        assert b["unknowns"] < a["unknowns"], text
    assembly = sum(lv["assembly_madds_per_px"] for lv in levels)
    want = 10 + (5 * levels[0]["product_madds_per_px"] + 5 * levels[1]["product_madds_per_px"]
                 + 2 * assembly) / sweep
    got = cycle["cost_in_sweeps_by_madds"]
    assert abs(got - want) < 0.1, f"{got} against {want}"
    return {"nnz_per_row": levels[0]["nnz_per_row"],
            "assembly_in_sweeps": round(levels[0]["assembly_madds_per_px"] / sweep, 2)}


CHECKS = [
    early_error_is_the_parallax_cancelling_rear_combination,
    an_exact_two_grid_cycle_proves_with_fewer_fine_evaluations_than_fista,
    combined_linearisations_bound_the_optimum_and_prove_no_later_than_the_gap,
    a_galerkin_level_costs_several_sweeps_to_assemble,
]


def main():
    prob = sys.argv[1]
    failed = 0
    for check in CHECKS:
        try:
            figures = check(prob)
            print(f"ok      {check.__name__}: {json.dumps(figures)}", flush=True)
        except AssertionError as e:
            failed += 1
            print(f"FAILED  {check.__name__}: {e}", flush=True)
    print(f"{len(CHECKS) - failed} passed, {failed} failed")
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
