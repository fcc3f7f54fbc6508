"""Shared numpy code of the research scripts: the explicit ray matrix of a
`decompose --dump-problem` dump, the eliminated-front reduced problem of
its rear layers, and the one projected FISTA every script runs.

The matrix is built from docs/model.md (bilinear sampling with
clamp-to-edge, Snell refraction in the spacer), as the product's own
reference solver in tests/reference/ builds it; this module shares no
code with that one, so that the product's tests and the research can
change apart.

The FISTA here is the solver's (src/solver/tomographic.rs) in the row-sum
metric: each rear pixel's step from its row sum of the rear block of the
Hessian, times 1.01, step gain 1.3, momentum restarted when it points
uphill, and the duality-gap stop.
"""
import json
import math
import os

import numpy as np
import scipy.sparse as sp

GAIN = 1.3


# ------------------------------------------------------------ the operator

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
    """The ray matrix of dump `p`: rows views x pixels, columns layers x
    pixels, row-major images."""
    w, h = p["width"], p["height"]
    angles = view_angles(p["views_per_axis"], p["fov_deg"])
    blocks = []
    for ty in angles:
        for tx in angles:
            row = []
            for z in p["depths_mm"]:
                sx = shift(z, tx, p["spacer_index"], p["pitch_mm"])
                sy = shift(z, ty, p["spacer_index"], p["pitch_mm"])
                row.append(sp.kron(axis_weights(h, sy), axis_weights(w, sx), format="csr"))
            blocks.append(row)
    return sp.bmat(blocks, format="csr")


def interpolation(n, nc):
    """The solver's coarse-start upsampling along one axis
    (`src/solver/coarse.rs`: cell-centred bilinear, fine pixel `i` at
    coarse coordinate `i/2 - 1/4`, clamped at the edges), n x nc."""
    rows, cols, vals = [], [], []
    for i in range(n):
        x = min(max(i / 2 - 0.25, 0.0), nc - 1)
        x0 = int(math.floor(x))
        x1 = min(x0 + 1, nc - 1)
        f = x - x0
        rows += [i, i]
        cols += [x0, x1]
        vals += [1 - f, f]
    return sp.csr_matrix((vals, (rows, cols)), shape=(n, nc))


def coarse_dump(path):
    """The dump at `path` rediscretised as the solver's coarse start does
    (twice the pitch, the 2x2 block mean of the target), written beside it.
    Returns (the dump, the coarse dump's path, the target as h x w, the
    block-mean target, flat)."""
    p = json.load(open(path))
    w, h = p["width"], p["height"]
    assert w % 2 == 0 and h % 2 == 0, "even frame sides"
    wc, hc = w // 2, h // 2
    t = np.asarray(p["target_absorbance"], float).reshape(h, w)
    tc = t.reshape(hc, 2, wc, 2).mean((1, 3)).ravel()
    coarse = dict(p, width=wc, height=hc, pitch_mm=2 * p["pitch_mm"],
                  target_absorbance=tc.tolist())
    coarse_path = path + ".coarse.json"
    json.dump(coarse, open(coarse_path, "w"))
    return p, coarse_path, t, tc


# ------------------------------------------------------------ the problem

class Problem:
    """The reduced problem of a dump's rear layers, the front eliminated
    per pixel: `f(r) = J(clamp_0(A* - mean over views of P_r r), r)`.

    `applies` counts evaluations (products with `P_r` and `P_r^T`)."""

    def __init__(self, path):
        p = json.load(open(path))
        self.p = p
        self.w, self.h = p["width"], p["height"]
        self.n = n = self.w * self.h
        self.views = p["views_per_axis"] ** 2
        self.layers = len(p["depths_mm"])
        self.rl = self.layers - 1
        if self.rl < 1:
            raise SystemExit("needs a display with two or more layers")
        self.depths = p["depths_mm"]
        mat = build_matrix(p).tocsc()
        self.rows = mat.shape[0]
        self.pr = mat[:, n:].tocsr()
        self.prt = self.pr.T.tocsr()
        self.t = np.asarray(p["target_absorbance"], float)
        self.lo0, self.hi0 = p["bounds"][0]
        self.lo = np.repeat([b[0] for b in p["bounds"][1:]], n)
        self.hi = np.repeat([b[1] for b in p["bounds"][1:]], n)
        # S P_r: the mean over views, n x (rl n)
        V = self.views
        self.spr = (sum(self.pr[v * n:(v + 1) * n] for v in range(V)) / V).tocsr()
        self.h0 = (self.prt @ self.pr).tocsr()
        self.metric = np.asarray(abs(self.h0 * (2.0 / self.rows)).sum(1)).ravel() * 1.01
        self.applies = 0

    def require_two_rear_layers(self):
        assert self.rl == 2, "written for 3-layer displays (2 rear layers)"
        return self

    def evaluate(self, r):
        """`J`, its gradient in the rear layers, and the eliminated front."""
        self.applies += 1
        V, n = self.views, self.n
        s = (self.pr @ r).reshape(V, n)
        a0 = np.clip(self.t - s.mean(0), self.lo0, self.hi0)
        e = (a0[None, :] + s - self.t[None, :]).ravel()
        return e @ e / self.rows, 2.0 / self.rows * (self.prt @ e), a0

    def J(self, r):
        return self.evaluate(r)[0]

    def gap_terms(self, r, g):
        return g * (r - np.where(g > 0, self.lo, self.hi))

    def gap(self, r, g, j):
        """The duality gap at `r` and its bound on `(J - J*) / J*`."""
        gs = self.gap_terms(r, g).sum()
        return gs, gs / max(j - gs, 1e-10)

    def proves(self, r, g, j, tol):
        gs, _ = self.gap(r, g, j)
        return gs <= tol * max(j - gs, 1e-10)

    def front_free(self, a0):
        return (a0 > self.lo0) & (a0 < self.hi0)

    def hessian(self, a0):
        """Exact Hessian of the reduced objective on the front clamp
        pattern of `a0` (free front pixels eliminated, clamped ones
        constant)."""
        D = sp.diags(self.front_free(a0).astype(float))
        return ((self.h0 - self.views * (self.spr.T @ D @ self.spr)) * (2.0 / self.rows)).tocsr()


# ------------------------------------------------------------ FISTA

def box_fista(grad, x0, lo, hi, metric, iterations, gain=GAIN, visit=None, step=None,
              momentum=True, stats=None):
    """Projected FISTA with gradient restart on `grad` over the box
    `[lo, hi]` (infinite bounds: unconstrained), stepping
    `clip(y - gain g / metric)`, or `step(y, g, gain)` when given (a prox
    in another metric). `momentum=False`: projected gradient steps.

    `visit(k, y, g, tk, x)`, if given, sees each evaluated point `y` (k
    from 1) and the iterate `x` before the step, and stops the run by
    returning True. `stats`, if given, receives `restarts` and
    `evaluations`. Returns the last iterate."""
    x = np.clip(x0, lo, hi)
    y, tk = x.copy(), 1.0
    restarts = k = 0
    for k in range(1, iterations + 1):
        g = grad(y)
        if visit is not None and visit(k, y, g, tk, x):
            break
        xn = step(y, g, gain) if step is not None else np.clip(y - gain * g / metric, lo, hi)
        if not momentum:
            x = y = xn
            continue
        if g @ (xn - x) > 0:
            y, tk = x.copy(), 1.0
            restarts += 1
            continue
        tn = (1 + math.sqrt(1 + 4 * tk * tk)) / 2
        y = np.clip(xn + (tk - 1) / tn * (xn - x), lo, hi)
        x, tk = xn, tn
    if stats is not None:
        stats["restarts"] = restarts
        stats["evaluations"] = k
    return x


def fista(pb, x0, iterations, gain=GAIN, snapshots=(), tol=None, step=None, stats=None):
    """The solver's FISTA on the reduced problem `pb`. Returns (the last
    iterate, {k: iterate at the start of iteration k} for k in
    `snapshots`, the first iteration (from 0) whose evaluated point
    proves `(J - J*) / J* <= tol`, or None)."""
    snaps = {}
    found = {"proof": None}

    def grad(y):
        found["j"], g, _ = pb.evaluate(y)
        return g

    def visit(k, y, g, tk, x):
        if k - 1 in snapshots:
            snaps[k - 1] = x.copy()
        if tol is not None and pb.proves(y, g, found["j"], tol):
            found["proof"] = k - 1
            return True
        return False

    x = box_fista(grad, x0, pb.lo, pb.hi, pb.metric, iterations, gain=gain, visit=visit,
                  step=step, stats=stats)
    if iterations in snapshots:
        snaps[iterations] = x.copy()
    if stats is not None:
        stats["objective"] = found.get("j")
    return x, snaps, found["proof"]


def reference(pb, path, long):
    """The optimum `x*` from a `long`-iteration run (cached beside the
    dump), `J*`, and the gap's bound at `x*` (its own certified accuracy)."""
    cache = f"{path}.xstar{long}.npy"
    if os.path.exists(cache):
        xs = np.load(cache)
    else:
        xs, _, _ = fista(pb, np.zeros(pb.rl * pb.n), long)
        np.save(cache, xs)
    j, g, _ = pb.evaluate(xs)
    _, gb = pb.gap(xs, g, j)
    return xs, j, gb
