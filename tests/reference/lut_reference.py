#!/usr/bin/env python3
"""Apply every LUT named in CASES.json with colour-science's readers
(colour.read_LUT for .spi1d/.cube, colour-clf-io for .clf) and compare with
what l3d-hdr computed through OpenColorIO. Tolerance 1e-5 absolute.

usage: lut_reference.py CASES.json
"""
import json
import sys
import warnings

warnings.filterwarnings("ignore")
import numpy as np  # noqa: E402
import colour  # noqa: E402
import colour_clf_io  # noqa: E402

TOL = 1e-5


def apply(path, x):
    if path.endswith(".clf"):
        with open(path, "rb") as f:
            pl = colour_clf_io.read_clf(f.read())
        nodes = pl.process_nodes
        assert len(nodes) == 1 and type(nodes[0]).__name__ == "LUT1D", nodes
        table = np.asarray(nodes[0].array.as_array(), float).reshape(-1)
        domain = np.linspace(0.0, 1.0, table.size)
        return np.interp(x, domain, table)
    lut = colour.read_LUT(path)
    rgb = np.stack([x, x, x], axis=-1)
    out = lut.apply(rgb) if hasattr(lut, "apply") else colour.LUT3x1D(lut.table).apply(rgb)
    out = np.asarray(out)
    return out[..., 0] if out.ndim > 1 else out


def main():
    with open(sys.argv[1]) as f:
        cases = json.load(f)
    worst = 0.0
    for c in cases:
        x = np.asarray(c["input"], float)
        got = np.asarray(c["output"], float)
        want = apply(c["lut"], x)
        err = float(np.max(np.abs(got - want)))
        print(f"{c['lut']}: {x.size} values, max |OCIO - colour-science| = {err:.2e}")
        worst = max(worst, err)
        if err > TOL:
            sys.exit(f"LUT reference check failed for {c['lut']}: {err:.3e} > {TOL}")
    print(f"lut reference: {len(cases)} LUTs, worst {worst:.2e}")


if __name__ == "__main__":
    main()
