"""The hand as spheres (how cuRobo and VAMP model robots): fitting to the collision hulls, the sphere
file, batched posing and sphere distances.

Two flavours, both fitted by this project to the same convex hulls the exact ground truth measures
(:class:`~ompl_handnet.geometry.HandGeometry`):

- ``coarse``: the peers' density, about 40 spheres (2-3 per finger link), the palm as one sphere
  around all of it; the finger spheres reach the median distance of their cell's hull surface
  (corners and edges stick out, as in cuRobo's Allegro model: 10-16 mm). Not sound: it can call a colliding
  configuration free (its false-free rate is measured, docs/results.md).
- ``covering``: every hull is inside the union of its body's spheres (12 per body), certified on
  dense samples with the sampling gap added to the radii (:func:`hull_samples`). Then every sphere
  distance is at most the exact one (hand-point and group-group, also in penetration), so
  "sphere-valid" implies "exactly valid".

A sphere belongs to a collision body (``palm_link#2``) or to a link (``palm_link``: all its bodies).
Two spheres are checked against each other iff some pair of their bodies is a checked self pair of
the geometry (different groups, not excluded), so the excluded pairs carry over. Distances follow the
ground truth's conventions: signed, metres; ``|c_i - c_j| - r_i - r_j`` between spheres and
``|x - c| - r - r_x`` to an obstacle sphere ``(x, r_x)``.

The spheres are stored in ``robots/<hand>/spheres_<flavour>.toml`` (``ompl-handnet spheres fit``)
and posed by :class:`~ompl_handnet.bounds.BodySpheres`' batched forward kinematics (numpy,
vectorised over states and spheres).
"""
from __future__ import annotations

import hashlib
import logging
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from .geometry import HandGeometry
from .hand import Hand
from .validation import as_configurations, as_float_array, as_points, as_radii

__all__ = ["FLAVOURS", "SphereModel", "fit_spheres", "hull_samples", "hulls_hash", "sphere_file", "write_spheres",
           "load_spheres"]

log = logging.getLogger("ompl_handnet")

FLAVOURS = ("coarse", "covering")

#: sampling of the covering's certificate (m): shell spacing ``w`` and count ``layers`` below the
#: surface, the largest gap ``h`` between surface samples; the interior grid's spacing follows.
CERTIFICATE = {"w": 0.0005, "layers": 4, "h": 0.00025}


# ---------------------------------------------------------------------------------------------- samples
def _face_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)


def _triangle_gap(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Upper bound ``(T,)`` of the largest distance from a point of each triangle to its nearest vertex:
    the circumradius for a non-obtuse triangle; for an obtuse one, the points of the longest side
    equidistant from its ends and the apex (where the other sides' bisectors meet it)."""
    a = np.linalg.norm(B - C, axis=1)
    b = np.linalg.norm(C - A, axis=1)
    c = np.linalg.norm(A - B, axis=1)
    L = np.stack([a, b, c], 1)  # side opposite A, B, C
    area2 = np.linalg.norm(np.cross(B - A, C - A), axis=1)  # twice the area
    R = a * b * c / np.maximum(2.0 * area2, 1e-300)
    Ls = np.sort(L, axis=1)
    s1, s2, s3 = Ls[:, 0], Ls[:, 1], Ls[:, 2]
    obtuse = s1 ** 2 + s2 ** 2 < s3 ** 2
    # angle at the end of the longest side opposite s2 (between s3 and s1) and opposite s1
    cos_a = (s3 ** 2 + s1 ** 2 - s2 ** 2) / np.maximum(2 * s3 * s1, 1e-300)  # at the vertex joining s3 and s1
    cos_b = (s3 ** 2 + s2 ** 2 - s1 ** 2) / np.maximum(2 * s3 * s2, 1e-300)
    ob = np.maximum(s1 / np.maximum(2 * cos_a, 1e-300), s2 / np.maximum(2 * cos_b, 1e-300))
    gap = np.where(obtuse, np.minimum(ob, s3), R)
    return np.minimum(gap, s3)  # no point of a triangle is farther than its longest side from a vertex


def hull_samples(vertices: np.ndarray, faces: np.ndarray, planes: np.ndarray, w: float = CERTIFICATE["w"],
                 layers: int = CERTIFICATE["layers"], h: float = CERTIFICATE["h"], interior: bool = True):
    """Samples of a convex hull with a margin each, such that a union of balls containing every
    sample's ball of radius ``margin`` contains the whole hull.

    Parameters
    ----------
    vertices : (V, 3) hull vertices (m); faces : (F, 3) outward triangles; planes : (P, 4) the hull's
        half-spaces ``n . x <= o``
    w, layers, h : shell spacing (m), number of shells, largest surface gap (m)
    interior : False: the shells only (no certificate for the points deeper than ``layers w``)

    Returns
    -------
    points : (n, 3) m; margins : (n,) m; layer : (n,) int (0 ... layers-1 for the shells, -1 for the
        interior grid)

    Notes
    -----
    A hull point ``p`` at depth ``t`` (distance to the surface) lies at ``y - t n`` for ``y`` on a face
    with outward normal ``n``. Each face triangle is subdivided until every point of it is within
    ``h_T <= h`` of a node ``z`` (:func:`_triangle_gap`); the shells are the nodes moved inwards,
    ``z - (k + 1/2) w n`` for ``k < layers``. For ``t <= D = layers w`` some shell sample is within
    ``h_T + w/2`` of ``p`` (its margin). A deeper point is within ``s sqrt(3)/2 = D/2`` of a node of a
    cubic grid of spacing ``s = D / sqrt(3)``, and that node is at depth ``>= D/2``: the nodes at that
    depth are samples with margin ``D/2`` (their margin balls lie inside the hull).
    """
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    A, B, C = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    N = _face_normals(V, F)
    gap = _triangle_gap(A, B, C)
    n_sub = np.maximum(1, np.ceil(gap / h)).astype(np.int64)
    pts, marg = [], []
    for n in np.unique(n_sub):  # one barycentric grid per subdivision count (vectorised over its faces)
        i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
        keep = i + j <= n
        u, v = (i[keep] / n)[:, None], (j[keep] / n)[:, None]  # (K, 1)
        sel = n_sub == n
        P = A[sel][:, None] * (1 - u - v) + B[sel][:, None] * u + C[sel][:, None] * v  # (T, K, 3)
        pts.append((P, N[sel], gap[sel] / n))
    points, margins, layer = [], [], []
    for k in range(layers):
        depth = (k + 0.5) * w
        for P, Nn, g in pts:
            points.append((P - depth * Nn[:, None]).reshape(-1, 3))
            margins.append(np.repeat(g + 0.5 * w, P.shape[1]))
            layer.append(np.full(P.shape[0] * P.shape[1], k))
    D = layers * w
    if not interior:
        return np.concatenate(points), np.concatenate(margins), np.concatenate(layer)
    s = D / np.sqrt(3.0)  # a grid node within s sqrt(3)/2 = D/2 of every point
    lo, hi = V.min(0) - s, V.max(0) + s
    axes = [np.arange(lo[d], hi[d] + s, s) for d in range(3)]
    G = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    G = G[(planes[:, 3][None] - G @ planes[:, :3].T).min(1) >= D / 2]  # the nodes at depth >= D/2
    points.append(G)
    margins.append(np.full(len(G), D / 2))
    layer.append(np.full(len(G), -1))
    return np.concatenate(points), np.concatenate(margins), np.concatenate(layer)


def _volume_points(vertices, planes, spacing: float) -> np.ndarray:
    V = np.asarray(vertices)
    axes = [np.arange(V[:, d].min(), V[:, d].max() + spacing, spacing) for d in range(3)]
    G = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    G = G[(G @ planes[:, :3].T <= planes[:, 3] + 1e-12).all(1)]
    return G if len(G) >= 4 else np.asarray(vertices)


# ---------------------------------------------------------------------------------------------- fitting
def _kmeans(X: np.ndarray, k: int, rng: np.random.Generator, iters: int = 30) -> np.ndarray:
    """k-means++ then Lloyd (k <= 12 and a few thousand points: plain numpy)."""
    C = [X[rng.integers(len(X))]]
    for _ in range(1, k):
        d2 = np.min(((X[:, None] - np.array(C)[None]) ** 2).sum(-1), axis=1)
        C.append(X[rng.choice(len(X), p=d2 / d2.sum())] if d2.sum() > 0 else X[rng.integers(len(X))])
    C = np.array(C)
    for _ in range(iters):
        a = np.argmin(((X[:, None] - C[None]) ** 2).sum(-1), axis=1)
        for j in range(k):
            if np.any(a == j):
                C[j] = X[a == j].mean(0)
    return C


def _axis_init(V: np.ndarray, k: int) -> np.ndarray:
    """``k`` centres evenly along the volume's principal axis (slender links)."""
    mu = V.mean(0)
    ax = np.linalg.svd(V - mu, full_matrices=False)[2][0]
    t = (V - mu) @ ax
    return mu + np.linspace(t.min(), t.max(), 2 * k + 1)[1::2, None] * ax


def _cluster(X: np.ndarray, k: int) -> np.ndarray:
    """Labels ``(n,)`` of a deterministic k-means of a few points (seeded: the same units every load)."""
    C = _kmeans(X, k, np.random.default_rng(0))
    return np.argmin(((X[:, None] - C[None]) ** 2).sum(-1), axis=1)


def _dist(P: np.ndarray, C: np.ndarray) -> np.ndarray:
    return np.sqrt(np.maximum(((P[:, None, :] - C[None]) ** 2).sum(-1), 0.0))


def _fit_covering(P, m, V, planes, k, rng, axis: bool = False, outer: int = 25, inner: int = 25, n_opt: int = 20000):
    """Centres and radii ``(k, 3), (k,)`` whose balls contain every sample's ``margin`` ball.

    k-means centres of the volume ``V``; then alternately each sample goes to the ball that needs
    to grow least to contain it, and each centre moves down the subgradient of its ball's *bulge*,
    ``r(c) + max_f (n_f . c - o_f)`` with ``r(c)`` the largest ``|x - c| + margin`` over its samples
    (how far the ball reaches out of the hull's face planes: convex in ``c``). The radii are always
    the exact maxima over the assigned samples, so every iterate covers; the one with the smallest
    sum of squared bulges is kept. The iterations see a subset of ``n_opt`` samples (the outer
    shells); the final radii are taken over all of them.
    """
    C = _axis_init(V, k) if axis else _kmeans(V, k, rng)
    Nf, of = planes[:, :3], planes[:, 3]
    shallow = np.flatnonzero(m <= np.median(m))  # the outermost samples decide the radii
    opt = shallow if len(shallow) <= n_opt else rng.choice(shallow, n_opt, replace=False)
    Po, mo = P[opt], m[opt]
    r = np.zeros(k)
    best = None
    scale = float(np.ptp(V, axis=0).max())
    for it in range(outer):
        need = _dist(Po, C) + mo[:, None]
        a = np.argmin(need - r, axis=1)
        r = _radii(need, a, k)
        bulge = r + (C @ Nf.T - of).max(1)
        cost = float((bulge ** 2).sum())
        if best is None or cost < best[0]:
            best = (cost, C.copy())
        step0 = 0.05 * scale / (1 + it)
        for j in range(k):
            S, ms = Po[a == j], mo[a == j]
            if not len(S):
                continue
            c = C[j].copy()
            for t in range(inner):
                q = np.linalg.norm(S - c, axis=1) + ms
                far = int(np.argmax(q))
                g = (c - S[far]) / max(q[far] - ms[far], 1e-12) + Nf[int(np.argmax(Nf @ c - of))]
                c = c - step0 / (1 + t) * g
            C[j] = c
    C = best[1]
    need = _dist(P, C) + m[:, None]
    a = np.argmin(need - _radii(need, np.argmin(need, axis=1), k), axis=1)
    return C, _radii(need, a, k)


def _radii(need, a, k):
    return np.array([need[a == j, j].max() if np.any(a == j) else 0.0 for j in range(k)])


#: the coarse radii: the quantile of the cell's hull-surface distances each sphere reaches. Fingers:
#: the median (spheres of 11-16 mm, the thumb's base 19 mm; cuRobo's Allegro: 10-16 mm); the palm:
#: all of it (one 75 mm sphere; cuRobo's: 70 mm)
COARSE_QUANTILE = {"finger": 0.5, "palm": 1.0}


def _fit_coarse(S, V, k, rng, quantile: float = 0.5):
    """k-means centres of the volume, each radius the ``quantile`` of its Voronoi cell's surface samples."""
    C = _kmeans(V, k, rng)
    d = _dist(S, C)
    a = np.argmin(d, axis=1)
    r = np.array([np.quantile(d[a == j, j], quantile) if np.any(a == j) else 0.0 for j in range(k)])
    return C, r


#: spheres per collision body of the covering (the bulge out of the hulls falls slowly with the count:
#: on the 22 mm base links 6.0 mm with 6 spheres, 4.9 mm with 12)
COVERING_SPHERES = 12
#: fits per start (k-means, principal axis) and body; the one with the smallest largest bulge is kept
RESTARTS = 2


def _count(flavour: str, radius: float, palm: bool) -> int:
    """Spheres per body (covering) or per link (coarse), from the bounding radius."""
    if flavour == "coarse":
        return 1 if palm else max(1, int(round(radius / 0.013)))
    return COVERING_SPHERES


def hulls_hash(geometry: HandGeometry) -> str:
    """SHA-256 (16 hex digits) of the hull vertices (to 0.1 µm) and body names the spheres were fitted to."""
    h = hashlib.sha256()
    for b in geometry.bodies:
        h.update(b.name.encode())
        h.update(np.round(b.vertices, 7).tobytes())
    return h.hexdigest()[:16]


def fit_spheres(geometry: HandGeometry, flavour: str, seed: int = 0, progress=None) -> dict:
    """Fit a sphere model of ``flavour`` (``"coarse"`` | ``"covering"``) to the geometry's hulls.

    Returns the model as a dict (what :func:`write_spheres` stores): ``spheres`` a list of
    ``[body_or_link, x, y, z, r]`` (link frame, m), and the fit's parameters. For ``covering`` each
    radius is rounded up and the certificate (:func:`hull_samples`) rechecked on the stored values.
    """
    if flavour not in FLAVOURS:
        raise ValueError(f"flavour must be one of {', '.join(FLAVOURS)}, got {flavour!r}")
    rng = np.random.default_rng(seed)
    hand = geometry.hand
    palm_group = hand.groups[0]
    out = []
    if flavour == "coarse":
        units = []  # (label, vertices, faces, planes list, palm?) per link
        for link in hand.link_names:
            bodies = [b for b in geometry.bodies if b.link == link]
            units.append((link, bodies, hand.link_group[link] == palm_group))
        for label, bodies, palm in units:
            S = np.concatenate([hull_samples(b.vertices, b.faces, b.planes, w=0.001, layers=1, h=0.001, interior=False)[0] for b in bodies])
            V = np.concatenate([_volume_points(b.vertices, b.planes, 0.002) for b in bodies])
            allv = np.concatenate([b.vertices for b in bodies])
            radius = float(np.linalg.norm(allv - 0.5 * (allv.min(0) + allv.max(0)), axis=1).max())
            C, r = _fit_coarse(S, V, _count("coarse", radius, palm), rng, COARSE_QUANTILE["palm" if palm else "finger"])
            out += [[label, *map(float, c), float(x)] for c, x in zip(C, r)]
            if progress:
                progress(label, len(C))
    else:
        done: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}  # identical hulls (index/middle/ring) fitted once
        for b in geometry.bodies:
            key = np.round(b.vertices, 7).tobytes() + np.asarray(b.faces).tobytes()
            if key not in done:
                P, m, _ = hull_samples(b.vertices, b.faces, b.planes)
                V = _volume_points(b.vertices, b.planes, 0.0015)
                k = _count("covering", b.radius, False)
                fits = [_fit_covering(P, m, V, b.planes, k, rng, axis=ax) for ax in (False, True) for _ in range(RESTARTS)]
                bulge = [float((r + (C @ b.planes[:, :3].T - b.planes[:, 3]).max(1)).max()) for C, r in fits]
                C, r = fits[int(np.argmin(bulge))]  # k-means or principal-axis starts: the smallest largest bulge
                C = np.round(C[r > 0], 6)  # (a ball left without samples is dropped) as the file stores them
                need = _dist(P, C) + m[:, None]
                r = _radii(need, np.argmin(need - r[r > 0], axis=1), len(C))  # the radii on the rounded centres
                C, r = C[r > 0], np.ceil(r[r > 0] * 1e6 + 1.0) / 1e6  # up, to 1 µm
                if not ((_dist(P, C) + m[:, None]) <= r[None]).any(1).all():
                    raise RuntimeError(f"{b.name}: the covering's certificate failed")  # cannot happen: radii are maxima
                done[key] = (C, r)
            C, r = done[key]
            out += [[b.name, *map(float, c), float(x)] for c, x in zip(C, r)]
            if progress:
                progress(b.name, len(C))
    return {"hand": hand.name, "flavour": flavour, "hulls_hash": hulls_hash(geometry), "seed": int(seed),
            "covering": flavour == "covering", "certificate": dict(CERTIFICATE) if flavour == "covering" else {},
            "spheres": out}


# ---------------------------------------------------------------------------------------------- files
def sphere_file(hand: Hand, flavour: str) -> Path:
    """``robots/<hand>/spheres_<flavour>.toml`` beside the hand's description file."""
    if flavour not in FLAVOURS:
        raise ValueError(f"spheres must be one of {', '.join(FLAVOURS)} or a sphere file, got {flavour!r}")
    return Path(hand.spec.source).parent / f"spheres_{flavour}.toml"


def write_spheres(model: dict, path: str | Path) -> Path:
    """Write a fitted model (:func:`fit_spheres`) as a small TOML file."""
    path = Path(path)
    n = len(model["spheres"])
    lines = [f"# Sphere model of {model['hand']} ({model['flavour']}: {n} spheres), fitted to the collision hulls by",
             f"#   ompl-handnet spheres fit {model['hand']} --flavour {model['flavour']} --seed {model['seed']}",
             "# " + ("covering: every hull lies inside the union of its body's spheres (certified on samples, "
                     "docs/hand.md)" if model["covering"] else "coarse: the peers' density; not a covering"),
             f'hand = "{model["hand"]}"', f'flavour = "{model["flavour"]}"', f'hulls_hash = "{model["hulls_hash"]}"',
             f"seed = {model['seed']}", f"covering = {'true' if model['covering'] else 'false'}"]
    if model["certificate"]:
        c = model["certificate"]
        lines.append(f"certificate = {{ w = {c['w']!r}, layers = {c['layers']}, h = {c['h']!r} }}  # m (hull_samples)")
    lines.append("# [body or link (all its bodies), centre x, y, z in the link frame (m), radius (m)]")
    lines.append("spheres = [")
    for s in model["spheres"]:
        lines.append(f'  ["{s[0]}", {s[1]:.6f}, {s[2]:.6f}, {s[3]:.6f}, {s[4]:.6f}],')
    lines.append("]")
    path.write_text("\n".join(lines) + "\n")
    return path


_KEYS = {"hand", "flavour", "hulls_hash", "seed", "covering", "certificate", "spheres"}


def load_spheres(path: str | Path) -> dict:
    """Read and check a sphere file (unknown keys, malformed rows, bad numbers are errors naming it)."""
    from .resources import read_toml

    path = Path(path)
    d = read_toml(path, "sphere file")
    bad = set(d) - _KEYS
    if bad:
        raise ValueError(f"{path}: unknown keys {sorted(bad)}; known: {', '.join(sorted(_KEYS))}")
    for k in ("hand", "flavour", "hulls_hash", "spheres", "covering"):
        if k not in d:
            raise ValueError(f"{path}: missing key {k!r}")
    if not isinstance(d["covering"], bool):
        raise ValueError(f"{path}: covering must be true or false")
    rows = d["spheres"]
    if not isinstance(rows, list) or not rows:
        raise ValueError(f"{path}: spheres must be a non-empty list of [body, x, y, z, r]")
    for i, s in enumerate(rows):
        if not (isinstance(s, list) and len(s) == 5 and isinstance(s[0], str)
                and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in s[1:])):
            raise ValueError(f"{path}: sphere {i} must be [body, x, y, z, r], got {s!r}")
        if not all(np.isfinite(s[1:])) or s[4] <= 0:
            raise ValueError(f"{path}: sphere {i} needs a finite centre and a radius > 0, got {s!r}")
    return d


# ---------------------------------------------------------------------------------------------- model
@dataclass
class _Pairs:
    i: np.ndarray  # (P,) sphere indices, grouped by unit pair (see SphereModel._u)
    j: np.ndarray
    rsum: np.ndarray  # (P,) r_i + r_j


class SphereModel:
    """A hand as spheres: posed by a batched FK, distances between sphere unions.

    Parameters
    ----------
    hand : Hand or str
    spheres : "coarse" | "covering" | path to a sphere file
    geometry : HandGeometry, optional (built if not given)

    Attributes
    ----------
    flavour : str; covering : bool (every hull inside the union of its spheres)
    n_spheres : int; radius : (S,) m; group : (S,) group index of each sphere
    body : list[str], the body or link each sphere belongs to
    local_center : (S, 3) centres in their link frames (m)
    pairs : number of sphere pairs checked for self-collision
    """

    #: states per piece of a batched query (keeps the (pairs, 3, B) temporaries cache-sized)
    chunk_states = 256
    #: spheres per pruning unit
    unit_size = 3

    def __init__(self, hand: Hand | str = "allegro_left", spheres: str | Path = "coarse",
                 geometry: HandGeometry | None = None):
        hand = hand if isinstance(hand, Hand) else Hand.load(hand)
        geometry = geometry if geometry is not None else HandGeometry(hand)
        if geometry.hand.name != hand.name:
            raise ValueError(f"the geometry is for hand {geometry.hand.name!r}, not {hand.name!r}")
        path = sphere_file(hand, spheres) if str(spheres) in FLAVOURS else Path(spheres)
        d = self._read(hand, geometry, path, spheres)
        self.hand, self.geometry, self.path = hand, geometry, path
        self.flavour, self.covering = str(d["flavour"]), bool(d["covering"])
        members: dict[str, list[int]] = {}  # body or link name -> its bodies
        for i, b in enumerate(geometry.bodies):
            for key in {b.name, b.link}:
                members.setdefault(key, []).append(i)
        rows = d["spheres"]
        for s in rows:
            if s[0] not in members:
                raise ValueError(f"{path}: sphere of unknown body or link {s[0]!r}")
        group = np.array([geometry.body_group[members[s[0]][0]] for s in rows])
        order = np.argsort(group, kind="stable")  # BodySpheres wants group order
        rows = [rows[k] for k in order]
        self.body = [s[0] for s in rows]
        self.group = group[order]
        self.local_center = np.array([s[1:4] for s in rows], dtype=np.float64)
        self.radius = np.array([s[4] for s in rows], dtype=np.float64)
        self.n_spheres = len(rows)
        first = [members[s[0]][0] for s in rows]
        unit, labels = self._units()
        self._init_poser(unit, first)
        self._init_pairs(unit, labels, members)
        self.n_groups = len(hand.groups)
        self._group_start = np.flatnonzero(np.r_[True, np.diff(self.group) != 0])
        if len(self._group_start) != self.n_groups:
            raise ValueError(f"{path}: every group needs at least one sphere")

    @staticmethod
    def _read(hand: Hand, geometry: HandGeometry, path: Path, spheres) -> dict:
        """The sphere file, checked against the hand and its hulls."""
        if str(spheres) in FLAVOURS and not path.is_file():
            raise ValueError(f"no {spheres} sphere model for {hand.name}: {path} is missing "
                             f"(make it with `ompl-handnet spheres fit {hand.name} --flavour {spheres}`)")
        d = load_spheres(path)
        if d["hand"] != hand.name:
            raise ValueError(f"{path}: spheres for hand {d['hand']!r}, not {hand.name!r}")
        if d["hulls_hash"] != hulls_hash(geometry):
            msg = f"{path}: fitted to other hulls than {hand.name}'s (refit: ompl-handnet spheres fit {hand.name})"
            if d["covering"]:
                raise ValueError(msg + "; a covering of other hulls is not sound")
            log.warning(msg)
        return d

    def _units(self) -> tuple[np.ndarray, list[str]]:
        """Pruning units: the spheres of one label (a body, or a link's bodies) in clusters of about
        ``unit_size`` (small bounding spheres prune well) -> each sphere's unit and each unit's label."""
        names = list(dict.fromkeys(self.body))
        unit = np.zeros(self.n_spheres, int)
        labels = []
        for name in names:
            idx = np.flatnonzero(np.array(self.body) == name)
            k = max(1, int(np.ceil(len(idx) / self.unit_size)))
            lab = np.arange(len(idx)) * k // len(idx) if k == 1 else _cluster(self.local_center[idx], k)
            for j in range(k):
                if np.any(lab == j):
                    unit[idx[lab == j]] = len(labels)
                    labels.append(name)
        return unit, labels

    def _init_poser(self, unit: np.ndarray, first: list[int]) -> None:
        """Each unit's bounding sphere and representative, and one batched FK (BodySpheres) that
        poses the spheres and the unit centres together."""
        from .bounds import BodySpheres

        U = int(unit.max()) + 1
        cu = np.stack([self.local_center[unit == u].mean(0) for u in range(U)])
        Ru = np.array([(np.linalg.norm(self.local_center[unit == u] - cu[u], axis=1) + self.radius[unit == u]).max()
                       for u in range(U)])
        rep = np.array([np.flatnonzero(unit == u)[np.argmin(np.linalg.norm(self.local_center[unit == u] - cu[u], axis=1)
                                                             - self.radius[unit == u])] for u in range(U)])
        ufirst = np.array([first[np.flatnonzero(unit == u)[0]] for u in range(U)])
        ugroup = np.array([self.group[unit == u][0] for u in range(U)])
        # one FK for spheres and unit centres (BodySpheres wants its bodies in group order)
        grp = np.r_[self.group, ugroup]
        order = np.argsort(grp, kind="stable")
        centres = np.r_[self.local_center, cu][order]
        radii = np.r_[self.radius, Ru][order]
        bodies = np.r_[first, ufirst][order]
        geometry = self.geometry
        fake = SimpleNamespace(  # one "body" per sphere, carried by its link's joint: BodySpheres' FK
            hand=self.hand, bodies=[SimpleNamespace(center=c, radius=r) for c, r in zip(centres, radii)],
            body_placement=geometry.body_placement[bodies], body_group=grp[order], body_joint=geometry.body_joint[bodies])
        self._poser = BodySpheres(fake)
        where = np.empty(len(order), int)
        where[order] = np.arange(len(order))
        self._at_sphere, self._at_unit = where[: self.n_spheres], where[self.n_spheres :]
        self._unit_radius, self._rep = Ru, rep

    def _init_pairs(self, unit: np.ndarray, labels: list[str], members: dict[str, list[int]]) -> None:
        """The self-collision sphere pairs: spheres whose bodies form a checked body pair, grouped by
        unit pair, the unit pairs by distance column (set-up only)."""
        geometry, U = self.geometry, len(labels)
        checked = {(int(a), int(b)): int(c) for (a, b), c in zip(geometry.self_pairs, geometry.self_pair_column)}
        checked.update({(b, a): c for (a, b), c in list(checked.items())})
        upairs, si, sj, start, count = [], [], [], [], []
        for u in range(U):
            for v in range(u + 1, U):
                cs = {checked[(a, b)] for a in members[labels[u]] for b in members[labels[v]] if (a, b) in checked}
                if cs:
                    upairs.append((u, v, min(cs)))
        upairs.sort(key=lambda t: t[2])
        for u, v, _ in upairs:
            I, J = np.flatnonzero(unit == u), np.flatnonzero(unit == v)
            start.append(len(si))
            count.append(len(I) * len(J))
            si += list(np.repeat(I, len(J)))
            sj += list(np.tile(J, len(I)))
        si, sj = np.array(si), np.array(sj)
        ucol = np.array([c for _, _, c in upairs])
        self._u = (np.array([u for u, _, _ in upairs]), np.array([v for _, v, _ in upairs]), ucol,
                   np.flatnonzero(np.r_[True, np.diff(ucol) != 0]), np.array(start), np.array(count))
        cend = np.r_[self._u[3][1:], len(ucol)]
        width = int((cend - self._u[3]).max())
        self._column_pad = np.array([np.r_[np.arange(a, e), np.full(width - (e - a), len(ucol))]
                                     for a, e in zip(self._u[3], cend)])
        self._pairs = _Pairs(si, sj, self.radius[si] + self.radius[sj])
        self.pairs = len(si)

    def __repr__(self) -> str:
        return f"SphereModel({self.hand.name!r}, {self.flavour!r}, spheres={self.n_spheres}, pairs={self.pairs})"

    # ------------------------------------------------------------------ posing
    def centers(self, Q) -> np.ndarray:
        """World centres ``(B, S, 3)`` (m) of the spheres for configurations ``Q`` ``(B, dof)`` (rad)."""
        q, _ = as_configurations(Q, self.hand.dof, "Q")
        return self._poser.centers(q)[self._at_sphere].transpose(2, 0, 1)

    def _chunks(self, q, fn):
        n = self.chunk_states
        return np.concatenate([fn(q[s : s + n]) for s in range(0, len(q), n)]) if len(q) > n else fn(q)

    # ------------------------------------------------------------------ distances
    def self_distances(self, Q) -> np.ndarray:
        """Sphere distance between every pair of groups ``(B, G(G-1)/2)`` (m, ``hand.group_pairs``
        order; +inf for a pair without spheres to check).

        Exact minimum over the checked sphere pairs, pruned: a unit pair (the spheres of two bodies)
        is evaluated only where the lower bound from the units' bounding spheres does not exceed
        an upper bound of its column (the distance of the two units' core spheres). The same
        element-wise arithmetic for every pair, so the result does not depend on the batch."""
        q, single = as_configurations(Q, self.hand.dof, "Q")
        d = self._chunks(q, self._self_chunk) if len(q) else np.empty((0, len(self.hand.group_pairs)))
        return d[0] if single else d

    def _self_chunk(self, qc: np.ndarray) -> np.ndarray:
        return self._self_from(self._poser.centers(qc), len(qc))

    def _self_from(self, c: np.ndarray, B: int) -> np.ndarray:
        """``(B, group pairs)`` from posed centres ``c`` ``(T, 3, B)``."""
        ui, vi, ucol, cstart, start, count = self._u
        cs, cu = c[self._at_sphere], c[self._at_unit]
        Ru = self._unit_radius
        dif = cu[ui] - cu[vi]
        lb = np.sqrt((dif * dif).sum(1)) - (Ru[ui] + Ru[vi])[:, None] - 1e-9  # (K, B) unit-pair lower bounds
        ct = np.ascontiguousarray(cs.transpose(2, 0, 1))  # (B, S, 3): row gathers
        cend = np.r_[cstart[1:], len(ui)]
        # 1. per column and state, the unit pair with the smallest bound, exactly: an upper bound tau
        pad = self._column_pad  # (C, most unit pairs of a column), padded with a row of +inf
        k1 = np.take_along_axis(pad, np.argmin(np.concatenate([lb, np.full((1, B), np.inf)])[pad], axis=1), axis=1)  # (C, B)
        b1 = np.broadcast_to(np.arange(B), k1.shape)
        tau = self._unit_pair_min(k1.ravel(), b1.ravel(), ct).reshape(k1.shape)
        # 2. every unit pair whose bound does not exceed its column's tau
        kcol = np.repeat(np.arange(len(cstart)), cend - cstart)
        k, b = np.nonzero(lb <= tau[kcol])
        out = np.full((B, len(self.hand.group_pairs)), np.inf)
        np.minimum.at(out, (b, ucol[k]), self._unit_pair_min(k, b, ct))
        return out

    def _unit_pair_min(self, k: np.ndarray, b: np.ndarray, ct: np.ndarray) -> np.ndarray:
        """Exact minimum over the sphere pairs of unit pairs ``k`` at states ``b`` (``(n,)`` m)."""
        start, count = self._u[4], self._u[5]
        p = self._pairs
        n = count[k]
        ends = np.cumsum(n)
        owner = np.repeat(np.arange(len(k)), n)
        pair = start[k][owner] + (np.arange(ends[-1]) - np.repeat(ends - n, n))
        bb = b[owner]
        dif = ct[bb, p.i[pair]] - ct[bb, p.j[pair]]  # (candidates' pairs, 3)
        d = np.sqrt((dif * dif).sum(1)) - p.rsum[pair]
        return np.minimum.reduceat(d, ends - n)

    def _self_brute(self, Q) -> np.ndarray:
        """:meth:`self_distances` without pruning (tests)."""
        q, _ = as_configurations(Q, self.hand.dof, "Q")
        p, ucol, start, count = self._pairs, self._u[2], self._u[4], self._u[5]
        cs = self._poser.centers(q)[self._at_sphere]
        dif = cs[p.i] - cs[p.j]
        d = np.sqrt((dif * dif).sum(1)) - p.rsum[:, None]  # (P, B)
        col = np.repeat(ucol, count)
        out = np.full((len(q), len(self.hand.group_pairs)), np.inf)
        for c in np.unique(col):
            out[:, c] = d[col == c].min(0)
        return out

    def point_distances(self, Q, X, radii=None) -> np.ndarray:
        """Sphere distance from each obstacle point ``X`` ``(N, 3)`` or ``(B, N, 3)`` (minus ``radii``
        ``(N,)``) to each group: ``(B, N, G)`` (m)."""
        q, single = as_configurations(Q, self.hand.dof, "Q")
        P = as_points(X, len(q))
        r = as_radii(radii, P.shape[1])
        if P.shape[1] == 0 or not len(q):
            d = np.empty((len(q), P.shape[1], self.n_groups))
            return d[0] if single else d
        n = self.chunk_states
        parts = [self._points_from(self._poser.centers(q[s : s + n]), P[s : s + n], r) for s in range(0, len(q), n)]
        d = np.concatenate(parts) if len(parts) > 1 else parts[0]
        return d[0] if single else d

    def _points_from(self, c: np.ndarray, P: np.ndarray, r: np.ndarray) -> np.ndarray:
        """``(B, N, G)`` from posed centres ``c`` ``(T, 3, B)`` and points ``P`` ``(B, N, 3)``."""
        cs = c[self._at_sphere]  # (S, 3, B)
        # element-wise (not |x|^2 - 2 c.x + |c|^2 as a matrix product): BLAS rounds differently by
        # batch size, and a state's distance must not depend on the batch it is checked in
        sq = sum((P[None, :, :, k] - cs[:, k, :, None]) ** 2 for k in range(3))  # (S, B, N)
        d = np.sqrt(sq) - self.radius[:, None, None]
        return np.minimum.reduceat(d, self._group_start, axis=0).transpose(1, 2, 0) - r[None, :, None]

    def min_distance(self, Q, X=None, radii=None) -> np.ndarray:
        """d_min ``(B,)`` (m): the minimum over the self pairs and, if given, the obstacle spheres
        ``X`` ``(N, 3)`` or ``(B, N, 3)`` with ``radii`` ``(N,)`` (a float for one configuration)."""
        q, single = as_configurations(Q, self.hand.dof, "Q")
        P = None if X is None else as_points(X, len(q))
        r = None if P is None else as_radii(radii, P.shape[1])
        n = self.chunk_states
        parts = []
        for s in range(0, len(q), n):  # one FK per piece for the self pairs and the points
            qc = q[s : s + n]
            c = self._poser.centers(qc)
            d = self._self_from(c, len(qc)).min(axis=1, initial=np.inf)
            if P is not None and P.shape[1]:
                d = np.minimum(d, self._points_from(c, P[s : s + n], r).min(axis=(1, 2), initial=np.inf))
            parts.append(d)
        d = np.concatenate(parts) if len(parts) != 1 else parts[0]
        return float(d[0]) if single else d

    # ------------------------------------------------------------------ figures
    def world_spheres(self, q) -> tuple[np.ndarray, np.ndarray]:
        """Centres ``(S, 3)`` (m) and radii ``(S,)`` at one configuration."""
        q = as_float_array(q, "q")
        return self.centers(q[None])[0], self.radius.copy()
