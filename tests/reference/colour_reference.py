#!/usr/bin/env python3
"""Check l3d-hdr's OpenColorIO conversions and luminance weights against
colour-science (an independent implementation of the same standards).

usage: colour_reference.py CASES.json
CASES.json (written by tests/colour_reference.rs) holds, for each case,
the source and destination colourspace names (or, for a source tagged only
with chromaticities, "primaries" and the eight numbers), the input pixels
and what the tool produced; plus the luminance weights the tool derived per working
space. Exits non-zero, naming the worst case, if anything differs by more
than the stated tolerance.
"""
import json
import sys
import warnings

warnings.filterwarnings("ignore")
import numpy as np  # noqa: E402
import colour  # noqa: E402

# OCIO name -> (colour-science colourspace, encoded?)
SPACES = {
    "Linear Rec.709 (sRGB)": ("sRGB", False),
    "sRGB - Texture": ("sRGB", True),
    "ACEScg": ("ACEScg", False),
    "ACES2065-1": ("ACES2065-1", False),
    "Linear Rec.2020": ("ITU-R BT.2020", False),
    "Linear P3-D65": ("Display P3", False),
}
# OCIO applies its matrices in float32: 1e-4 of the pixel's largest
# component plus 1e-6 absolute.
REL_TOL = 1e-4
ABS_TOL = 1e-6
D65 = colour.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"]
# D65 as OpenColorIO's built-in transforms write it (four decimals), the
# white the tool adapts tagged inputs to.
D65_OCIO = np.array([0.3127, 0.3290])
# The matrices are built in float64 on both sides.
MATRIX_TOL = 1e-9


def space(name):
    """The colour-science colourspace with its matrices derived from the
    primaries and white point (the sRGB entry otherwise carries the
    IEC 61966-2-1 matrix rounded to 4 decimals)."""
    cs = colour.RGB_COLOURSPACES[name].copy()
    cs.use_derived_transformation_matrices(True)
    return cs


def primaries_space(p):
    """An RGB colourspace from eight chromaticity numbers (r, g, b, white)."""
    p = np.asarray(p, float)
    return colour.RGB_Colourspace("primaries", p[:6].reshape(3, 2), p[6:8],
                                  use_derived_matrix_RGB_to_XYZ=True,
                                  use_derived_matrix_XYZ_to_RGB=True)


def convert_primaries(rgb, p, dst):
    """Input tagged with chromaticities: Bradford to the destination's white."""
    d, d_enc = SPACES[dst]
    out = colour.RGB_to_RGB(rgb, primaries_space(p), space(d),
                            chromatic_adaptation_transform="Bradford")
    if d_enc:
        out = colour.cctf_encoding(out, function="sRGB")
    return out


def convert(rgb, src, dst):
    s, s_enc = SPACES[src]
    d, d_enc = SPACES[dst]
    s, d = space(s), space(d)
    if s_enc:
        rgb = colour.cctf_decoding(rgb, function="sRGB")
    out = colour.RGB_to_RGB(rgb, s, d, chromatic_adaptation_transform="Bradford")
    if d_enc:
        out = colour.cctf_encoding(out, function="sRGB")
    return out


def weights(name):
    cs = space(SPACES[name][0])
    m = colour.RGB_to_XYZ(np.eye(3), cs, illuminant=D65,
                          chromatic_adaptation_transform="Bradford")
    return m[:, 1]  # Y of each primary


def main():
    with open(sys.argv[1]) as f:
        cases = json.load(f)
    worst = (0.0, "")
    n = 0
    for c in cases["conversions"]:
        src = np.asarray(c["input"], float).reshape(-1, 3)
        got = np.asarray(c["output"], float).reshape(-1, 3)
        if c["src"] == "primaries":
            want = convert_primaries(src, c["primaries"], c["dst"])
        else:
            want = convert(src, c["src"], c["dst"])
        # float32 matrix arithmetic errs relative to the pixel's largest
        # component, so that is what the tolerance scales with.
        mag = np.max(np.abs(want), axis=1, keepdims=True)
        err = np.max(np.abs(got - want) / (ABS_TOL + REL_TOL * mag))
        n += src.shape[0]
        if err > worst[0]:
            worst = (err, f"{c.get('label', c['src'])} -> {c['dst']}")
    for m in cases.get("matrices", []):
        cs = primaries_space(m["primaries"])
        want = cs.matrix_RGB_to_XYZ
        wp = colour.xy_to_XYZ(cs.whitepoint)
        cat = colour.adaptation.matrix_chromatic_adaptation_VonKries(
            wp, colour.xy_to_XYZ(D65_OCIO), transform="Bradford")
        for key, ref in (("rgb_to_xyz", want), ("rgb_to_xyz_d65", cat @ want)):
            got = np.asarray(m[key], float).reshape(3, 3)
            err = np.max(np.abs(got - ref)) / MATRIX_TOL
            n += 1
            if err > worst[0]:
                worst = (err, f"{key} of {m['label']}: got {got.tolist()}, want {ref.tolist()}")
    for name, got in cases["weights"].items():
        want = weights(name)
        err = np.max(np.abs(np.asarray(got) - want) / (ABS_TOL + REL_TOL * np.abs(want)))
        n += 1
        if err > worst[0]:
            worst = (err, f"luminance weights of {name}: got {got}, want {list(want)}")
    print(f"colour reference: {n} checks, worst error {worst[0]:.3f} x tolerance ({worst[1]})")
    if worst[0] > 1.0:
        sys.exit(f"colour reference check failed: {worst[1]}")


if __name__ == "__main__":
    main()
