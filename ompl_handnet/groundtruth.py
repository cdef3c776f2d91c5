"""Exact signed distances of the hand: self-distances between groups and point-to-group distances.

Distances come from coal (GJK, EPA for penetration) between the convex hulls of
:class:`~ompl_handnet.geometry.HandGeometry`; negative values are penetration depths. Results are the
*exact* minimum over bodies: a cheap lower bound (between bodies the better of their bounding spheres'
and their bounding capsules' distance; the hull's half-spaces for points; compiled,
:mod:`~ompl_handnet.compiled_bounds`) prunes the body pairs that cannot be the minimum, and only the
others reach coal. GJK starts from its default guess on every call, so results do not depend on call order,
batch split or worker count.

Large batches run in worker processes (the bindings hold the GIL, threads would not help).
"""
from __future__ import annotations

import atexit
import os
import weakref
from concurrent.futures import ProcessPoolExecutor
import multiprocessing as mp

import numpy as np

from .geometry import HandGeometry
from .hand import Hand, HandSpec
from .validation import as_number, as_points, as_radii

__all__ = ["GroundTruth"]

# Work units (configuration x point) below which a batch stays in this process, and per task.
_PARALLEL_MIN_UNITS = 2048
_CHUNK_UNITS = 1024
_PROGRESS_MIN_UNITS = 50_000
# Hull faces used for the cheap point lower bound (the tip hulls have ~1,300 faces).
_BOUND_PLANES = 48


def _grouped_min(lb: np.ndarray, col: np.ndarray, table: np.ndarray, exact, at_least: np.ndarray | None = None) -> np.ndarray:
    """Exact per-group minimum of candidate distances, evaluating only candidates that can win.

    Parameters
    ----------
    lb : (K, C) lower bounds of each candidate's distance for each of K rows.
    col : (C,) output column of each candidate.
    table : (ncol, W) candidates of each column, padded with -1.
    exact : callable(rows, cands) -> exact distances, 1-D arrays of equal length.
    at_least : (K, ncol), optional: a column whose candidates' bounds are all at or above it is
        returned as its smallest bound (a lower bound, not measured).

    Returns
    -------
    (K, ncol) the minimum exact distance per row and column (or the bound, see ``at_least``).
    """
    K = lb.shape[0]
    ncol = table.shape[0]
    lbp = np.where(table >= 0, lb[:, table], np.inf)  # (K, ncol, W)
    first = np.take_along_axis(table[None], lbp.argmin(-1)[..., None], -1)[..., 0]  # (K, ncol)
    if at_least is None:
        best = exact(np.repeat(np.arange(K), ncol), first.ravel()).reshape(K, ncol)
        clear = np.zeros((K, ncol), dtype=bool)
    else:
        low = lbp.min(-1)
        clear = low >= at_least
        best = low.copy()
        r, c = np.nonzero(~clear)
        if len(r):
            best[r, c] = exact(r, first[r, c])
    # A candidate can only lower its column's minimum if its lower bound is below the current value.
    mask = (lb < best[:, col]) & ~clear[:, col]
    mask[np.arange(K)[:, None], first] = False
    if at_least is not None:  # one whose bound is at or above the need leaves its column exact below it:
        far = mask & (lb >= at_least[:, col])  # its bound stands in for it (the column stays a lower bound)
        mask &= ~far
        r, c = np.nonzero(far)
        np.minimum.at(best, (r, col[c]), lb[r, c])
    rows, cands = np.nonzero(mask)
    if len(rows):
        np.minimum.at(best, (rows, col[cands]), exact(rows, cands))
    return best


def _spread_rows(planes: np.ndarray, k: int) -> np.ndarray:
    """At most ``k`` planes with well-spread normals (greedy farthest-point on the normals)."""
    if len(planes) <= k:
        return planes
    n = planes[:, :3]
    chosen = [int(np.argmax(n[:, 2]))]
    gap = np.full(len(n), np.inf)
    for _ in range(k - 1):
        gap = np.minimum(gap, np.linalg.norm(n - n[chosen[-1]], axis=1))
        chosen.append(int(np.argmax(gap)))
    return np.ascontiguousarray(planes[np.sort(chosen)])


def _column_table(col: np.ndarray, ncol: int) -> np.ndarray:
    members = [np.flatnonzero(col == c) for c in range(ncol)]
    table = np.full((ncol, max(len(m) for m in members)), -1, dtype=np.int64)
    for c, m in enumerate(members):
        table[c, : len(m)] = m
    return table


def _winding_number(points: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """Generalised winding number of closed triangle meshes at points (1 inside, 0 outside).

    points (N, 3); tris (F, 3, 3). Van Oosterom & Strackee solid angles, vectorised.
    """
    a = tris[None, :, 0] - points[:, None]
    b = tris[None, :, 1] - points[:, None]
    c = tris[None, :, 2] - points[:, None]
    la, lb, lc = (np.linalg.norm(v, axis=-1) for v in (a, b, c))
    det = np.einsum("nfi,nfi->nf", a, np.cross(b, c))
    den = (
        la * lb * lc
        + np.einsum("nfi,nfi->nf", a, b) * lc
        + np.einsum("nfi,nfi->nf", b, c) * la
        + np.einsum("nfi,nfi->nf", c, a) * lb
    )
    return np.arctan2(det, den).sum(-1) / (2 * np.pi)


class _Kernel:
    """The single-process computation (one per process; holds the coal objects)."""

    def __init__(self, geometry: HandGeometry):
        import coal

        self.coal = coal
        self.g = geometry
        self.convex = []
        for b in geometry.bodies:
            pts = coal.StdVec_Vec3s()
            pts.extend(list(b.vertices))
            self.convex.append(coal.Convex.convexHull(pts, True, "Qt"))
        self.req = coal.DistanceRequest()
        self.req.gjk_initial_guess = coal.GJKInitialGuess.DefaultGuess  # no warm start: deterministic
        self.req.enable_signed_distance = True
        self.req.gjk_tolerance = 1e-9  # sub-micron agreement with the exact-mesh and MuJoCo paths
        self.res = coal.DistanceResult()
        self.eye = coal.Transform3s()
        self.tf = coal.Transform3s()
        self.point = coal.Sphere(0.0)
        from . import compiled_bounds

        self._compiled = compiled_bounds
        self.bound_planes = [_spread_rows(b.planes, _BOUND_PLANES) for b in geometry.bodies]
        self._bound_planes = compiled_bounds.pack_planes(self.bound_planes)  # (M, F, 4), counts (M,)
        self._all_planes = compiled_bounds.pack_planes([b.planes for b in geometry.bodies])
        self.centers = np.stack([b.center for b in geometry.bodies])
        self.radii = np.array([b.radius for b in geometry.bodies])
        # bounding capsules (body frames): a pair's segment distance bounds it tighter than the spheres
        from .bounds import bounding_capsule, tree_kinematics

        try:  # the bodies posed by the compiled FK (one call, 2 µs a state); other joint types: Pinocchio's
            self._fk = tree_kinematics(geometry.hand)
        except ValueError:
            self._fk = None
        self._body_joint = np.asarray(geometry.body_joint, dtype=np.int64)
        self._body_R = np.ascontiguousarray(geometry.body_placement[:, :3, :3])
        self._body_t = np.ascontiguousarray(geometry.body_placement[:, :3, 3])

        caps = [bounding_capsule(b.vertices, b.center, b.radius) for b in geometry.bodies]
        self.capsule_ends = np.stack([c[0] for c in caps])  # (M, 2, 3)
        self.capsule_radii = np.array([c[1] for c in caps])
        hand = geometry.hand
        self.npairs = len(hand.group_pairs)
        self.pair_table = _column_table(geometry.self_pair_column, self.npairs)
        self._pair_i = np.ascontiguousarray(geometry.self_pairs[:, 0])
        self._pair_j = np.ascontiguousarray(geometry.self_pairs[:, 1])
        self.body_table = _column_table(geometry.body_group, len(hand.groups))
        # links (for exact-mesh distances) and which bodies belong to each
        self.links = list(dict.fromkeys(b.link for b in geometry.bodies))
        self.body_link = np.array([self.links.index(b.link) for b in geometry.bodies])
        self.link_group = np.array([hand.groups.index(hand.link_group[l]) for l in self.links])
        self.link_table = _column_table(self.link_group, len(hand.groups))
        self._bvh = None

    def run(self, kind: str, q: np.ndarray, X: np.ndarray | None, at_least: np.ndarray | None = None) -> np.ndarray:
        """Dispatch a batch: ``"self"`` (``at_least``: see :meth:`GroundTruth.distance_columns`),
        ``"points"`` or ``"mesh"`` (exact-mesh points)."""
        if kind == "self":
            return self.self_distances(q, at_least)
        return self.point_distances(q, X, at_least) if kind == "points" else self.mesh_point_distances(q, X)

    def body_frames(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World rotation ``(B, M, 3, 3)`` and origin ``(B, M, 3)`` (m) of every body frame at ``q``
        ``(B, dof)``: :meth:`HandGeometry.body_poses <ompl_handnet.geometry.HandGeometry.body_poses>`
        to rounding (1e-15), compiled."""
        if self._fk is None:
            T = self.g.body_poses(q)
            return np.ascontiguousarray(T[..., :3, :3]), np.ascontiguousarray(T[..., :3, 3])
        return self._compiled.body_frames(np.ascontiguousarray(q, dtype=np.float64), *self._fk, self._body_joint,
                                          self._body_R, self._body_t)

    # ---------------------------------------------------------------- self-distances
    def self_distances(self, q: np.ndarray, at_least: np.ndarray | None = None) -> np.ndarray:
        g, coal = self.g, self.coal
        R, p = self.body_frames(q)
        i, j = self._pair_i, self._pair_j
        # the better of the spheres' and the capsules' bounds (both hold): on states near 16d_static's
        # path the exact pair distances computed fall from 59 to 37 per state (of 186 pairs)
        lb = self._compiled.pair_lower_bounds(R, p, self.centers, self.radii, self.capsule_ends, self.capsule_radii, i, j)

        def exact(rows, cands):
            bi, bj = i[cands], j[cands]
            Ri = R[rows, bi]
            R12 = np.ascontiguousarray(np.einsum("kji,kjl->kil", Ri, R[rows, bj]))
            p12 = np.ascontiguousarray(np.einsum("kji,kj->ki", Ri, p[rows, bj] - p[rows, bi]))
            out = np.empty(len(rows))
            conv, tf, eye, req, res = self.convex, self.tf, self.eye, self.req, self.res
            for k in range(len(rows)):
                tf.setRotation(R12[k])
                tf.setTranslation(p12[k])
                res.clear()  # coal keeps state in the result between calls
                out[k] = coal.distance(conv[bi[k]], eye, conv[bj[k]], tf, req, res)
            return out

        return _grouped_min(lb, g.self_pair_column, self.pair_table, exact, at_least)

    # ---------------------------------------------------------------- point distances
    def _local_points(self, q: np.ndarray, X: np.ndarray):
        # pruned queries repeat a state once per point, in runs (their rows come from np.nonzero): the
        # poses once per run (np.unique's row sort was a third of an exact decision near a point cloud)
        new = np.ones(len(q), dtype=bool)
        if len(q) > 1:
            np.any(q[1:] != q[:-1], axis=1, out=new[1:])
        R, p = self.body_frames(q[new])
        run = np.cumsum(new) - 1
        R, p = R[run], p[run]
        # x in each body frame: R^T (x - p), (B, N, M, 3)
        return np.einsum("bmji,bnmj->bnmi", R, X[:, :, None, :] - p[:, None, :, :])

    def _plane_bounds(self, xl: np.ndarray) -> np.ndarray:
        """Lower bound of each point's signed distance to each hull, ``(K, M)`` from ``xl`` ``(K, M, 3)``.

        ``max_f (n_f . x - o_f)`` over a subset of the hull's faces (any subset bounds the distance
        from below); with all faces it is the exact depth of a point inside (see :meth:`_inside_depth`).
        """
        return self._compiled.plane_maxima(np.ascontiguousarray(xl), *self._bound_planes)

    def _inside_depth(self, x: np.ndarray, bodies: np.ndarray) -> np.ndarray:
        """``max_f (n_f . x - o_f)`` over *all* faces: exact signed distance for points inside the hull."""
        return self._compiled.body_plane_maxima(np.ascontiguousarray(x), np.asarray(bodies, dtype=np.int64),
                                                *self._all_planes)

    def _exact_points(self, xl: np.ndarray, h: np.ndarray, rows: np.ndarray, cands: np.ndarray) -> np.ndarray:
        """Exact signed distance of points ``xl[rows, cands]`` (body frames) to bodies ``cands``."""
        coal = self.coal
        out = np.empty(len(rows))
        pts = np.ascontiguousarray(xl[rows, cands])
        maybe = np.flatnonzero(h[rows, cands] <= 0)  # possibly inside: the full face set decides
        out[maybe] = self._inside_depth(pts[maybe], cands[maybe])
        inside = np.zeros(len(rows), dtype=bool)
        inside[maybe] = out[maybe] <= 0
        conv, tf, eye, pt, req, res = self.convex, self.tf, self.eye, self.point, self.req, self.res
        for k in np.flatnonzero(~inside):  # outside: GJK
            tf.setTranslation(pts[k])
            res.clear()
            out[k] = coal.distance(conv[cands[k]], eye, pt, tf, req, res)
        return out

    def point_distances(self, q: np.ndarray, X: np.ndarray, at_least: np.ndarray | None = None) -> np.ndarray:
        B, N = X.shape[:2]
        M = len(self.g.bodies)
        xl = self._local_points(q, X).reshape(B * N, M, 3)
        h = self._plane_bounds(xl)
        exact = lambda rows, cands: self._exact_points(xl, h, rows, cands)
        need = None if at_least is None else at_least.reshape(B * N, -1)  # (B, N, G): per point and group
        d = _grouped_min(h, self.g.body_group, self.body_table, exact, need)
        return d.reshape(B, N, -1)

    def body_point_distances(self, q: np.ndarray, X: np.ndarray, bodies: np.ndarray) -> np.ndarray:
        """Signed distance of each point to each of the given bodies (no minimum), ``(B, N, len(bodies))``."""
        B, N = X.shape[:2]
        M = len(self.g.bodies)
        xl = self._local_points(q, X).reshape(B * N, M, 3)
        h = self._plane_bounds(xl)
        rows = np.repeat(np.arange(B * N), len(bodies))
        cands = np.tile(np.asarray(bodies), B * N)
        return self._exact_points(xl, h, rows, cands).reshape(B, N, len(bodies))

    # ---------------------------------------------------------------- exact-mesh point distances
    def _meshes(self):
        if self._bvh is None:
            coal = self.coal
            self._bvh, self._tris = [], []
            for l in self.links:
                b = next(b for b in self.g.bodies if b.link == l)
                v, f = b.mesh_vertices, b.mesh_faces
                bvh = coal.BVHModelOBBRSS()
                bvh.beginModel(len(f), len(v))
                bvh.addVertices(np.ascontiguousarray(v))
                bvh.addTriangles(np.ascontiguousarray(f, dtype=np.int64))
                bvh.endModel()
                self._bvh.append(bvh)
                self._tris.append(v[f])
        return self._bvh, self._tris

    def mesh_point_distances(self, q: np.ndarray, X: np.ndarray) -> np.ndarray:
        B, N = X.shape[:2]
        M = len(self.g.bodies)
        xl = self._local_points(q, X).reshape(B * N, M, 3)
        h = self._plane_bounds(xl)  # lower bound for the hull, hence for the mesh inside it
        L = len(self.links)
        hl = np.full((B * N, L), np.inf)
        np.minimum.at(hl, (slice(None), self.body_link), h)
        first_body = np.array([self.body_link.tolist().index(l) for l in range(L)])
        xlink = xl[:, first_body]  # same link frame for every piece of a link
        bvh, tris = self._meshes()
        coal = self.coal

        def exact(rows, cands):
            out = np.empty(len(rows))
            pts = np.ascontiguousarray(xlink[rows, cands])
            tf, eye, pt, req, res = self.tf, self.eye, self.point, self.req, self.res
            for k in range(len(rows)):
                tf.setTranslation(pts[k])
                res.clear()
                out[k] = abs(coal.distance(bvh[cands[k]], eye, pt, tf, req, res))
            # sign: inside iff the winding number is ~1; only points inside a hull piece can be inside
            maybe = hl[rows, cands] <= 0
            for l in np.unique(cands[maybe]):
                sel = np.flatnonzero(maybe & (cands == l))
                inside = _winding_number(pts[sel], tris[l]) > 0.5
                out[sel[inside]] *= -1.0
            return out

        d = _grouped_min(hl, self.link_group, self.link_table, exact)
        return d.reshape(B, N, -1)


# ------------------------------------------------------------------------------ worker processes
def process_kernel(spec_path: str) -> _Kernel:
    """This process's kernel for the hand described by ``spec_path`` (built once per process, in the
    executor's per-process cache)."""
    from .executor import worker_cache

    return worker_cache(("groundtruth-kernel", spec_path),
                        lambda: _Kernel(HandGeometry(Hand(HandSpec.from_file(spec_path)))))


def _worker_init(spec_path: str, die_with_parent: bool = True) -> None:
    from .interrupts import worker_init

    worker_init(die_with_parent)  # SIGINT ignored (the parent handles Ctrl-C); killed with the parent
    process_kernel(spec_path)  # built before the first task


def _worker_run(spec_path: str, kind: str, q: np.ndarray, X: np.ndarray | None,
                at_least: np.ndarray | None = None) -> np.ndarray:
    return process_kernel(spec_path).run(kind, q, X, at_least)


class GroundTruth:
    """Exact signed distances of a hand (coal on convex hulls).

    Parameters
    ----------
    hand : Hand or str
        A hand or its name/path (``"allegro_left"``).
    workers : int, optional
        Worker processes for large batches; default: all cores. 0 or 1 computes in this process.
    progress : bool, optional
        Show a progress bar; default: only for large batches on a terminal.
    start_method : str, optional
        multiprocessing start method of the workers; default ``"fork"`` where available (workers
        then start without re-importing the caller's script), else ``"spawn"``.

    Notes
    -----
    Units are metres and radians; ``q`` is in the hand's canonical joint order
    (:attr:`Hand.joint_names`); points are in the hand's base frame. Negative distances are
    penetration depths. Out-of-limit configurations are allowed (see :meth:`Hand.within_limits`).
    """

    def __init__(
        self,
        hand: Hand | str = "allegro_left",
        workers: int | None = None,
        progress: bool | None = None,
        start_method: str | None = None,
    ):
        self.hand = hand if isinstance(hand, Hand) else Hand.load(hand)
        self.geometry = HandGeometry(self.hand)
        self._kernel = _Kernel(self.geometry)
        self.workers = (os.cpu_count() or 1) if workers is None else max(0, int(workers))
        self.progress = progress
        methods = mp.get_all_start_methods()
        self.start_method = start_method or ("fork" if "fork" in methods else "spawn")
        if self.start_method not in methods:
            raise ValueError(f"start_method must be one of {methods}, got {start_method!r}")
        self._pool: ProcessPoolExecutor | None = None

    def __repr__(self) -> str:
        return f"GroundTruth({self.hand.name!r}, bodies={len(self.geometry.bodies)}, workers={self.workers})"

    # ---------------------------------------------------------------- public API
    @property
    def group_pairs(self) -> list[tuple[str, str]]:
        """Column order of :meth:`self_distances`."""
        return self.hand.group_pairs

    @property
    def groups(self) -> list[str]:
        """Column order of :meth:`point_distances`."""
        return self.hand.groups

    def self_distances(self, Q) -> np.ndarray:
        """Signed minimum distance between every pair of groups.

        Parameters
        ----------
        Q : array_like, shape (B, dof) or (dof,)
            Joint angles (rad), canonical order.

        Returns
        -------
        np.ndarray, shape (B, G(G-1)/2) or (G(G-1)/2,)
            Metres, columns in :attr:`group_pairs` order; negative = penetration depth.
        """
        q, single = self.hand.check_q(Q)
        d = self._run("self", q, None, len(q))
        return d[0] if single else d

    def point_distances(self, Q, X, exact_mesh: bool = False) -> np.ndarray:
        """Signed distance from each point to each group.

        Parameters
        ----------
        Q : array_like, shape (B, dof) or (dof,)
        X : array_like, shape (N, 3) or (B, N, 3)
            Points in the hand's base frame (m), shared by all configurations or one set each.
        exact_mesh : bool
            Measure to the original meshes (coal BVH distance, sign from the winding number) instead
            of their convex hulls: slower (about 10x), for certifying results. The hulls contain
            the meshes, so hull distances are never larger.

        Returns
        -------
        np.ndarray, shape (B, N, G) or (N, G)
            Metres, columns in :attr:`groups` order; negative = the point is inside, by that depth.
        """
        q, single = self.hand.check_q(Q)
        P = as_points(X, len(q))
        if P.shape[1] == 0 or len(q) == 0:
            d = np.empty((len(q), P.shape[1], len(self.groups)))
        else:
            d = self._run("mesh" if exact_mesh else "points", q, P, len(q) * P.shape[1])
        return d[0] if single else d

    def min_distance(self, Q, X=None, radii=None, below: float | None = None) -> np.ndarray:
        """The paper's d_min: minimum over the self pairs and, if given, all points to all groups.

        ``radii`` ``(N,)`` (m) makes the points spheres (their distances minus the radius).
        ``below`` (m, optional): only minima below it are needed; a state whose minimum is at or
        above it gets ``below`` (a lower bound), and pairs and points whose exact bounds are at or
        above it are not measured (the certificate's last step, :func:`~ompl_handnet.planning.verify.verify_path`).
        Returns ``(B,)`` (or a float for a single configuration), metres.

        Exact, with pruning that cannot change the answer: a point is measured only where its
        bounding-capsule lower bound (:class:`~ompl_handnet.bounds.BodySpheres`) is below the state's
        minimum found so far (the self distance, then the most promising point's). On a 113-point
        cloud: 3.2 -> 0.63 ms per state with sphere bounds, bit-identical to the unpruned minimum.
        """
        q, single = self.hand.check_q(Q)
        P = None if X is None else as_points(X, len(q))
        r = None if P is None or radii is None else as_radii(radii, P.shape[1])  # checked before any work
        if below is None:
            d = self.self_distances(q).min(axis=1, initial=np.inf)
        else:
            below = as_number(below, "below")
            cap = np.full((len(q), len(self.group_pairs)), below)  # pairs bounded at or above it: not measured
            d = np.full(len(q), below)
            if len(q):
                d = np.minimum(self._run("self", q, None, len(q), cap).min(axis=1, initial=np.inf), below)
        if P is not None and P.shape[1] and len(q):
            spheres = self._spheres
            if spheres is None:
                pd = self.point_distances(q, P)
                if r is not None:
                    pd = pd - r[None, :, None]
                return self._single(np.minimum(d, pd.min(axis=(1, 2), initial=np.inf)), single)
            # exact pruning: a point whose capsule bound is not below an upper bound of the state's
            # minimum cannot be it (bounds.BodySpheres: never above the exact distance). First each
            # state's most promising point, then those whose bound is below the minimum found so far.
            lb = self._capsule_bounds(q, P, r).min(axis=2)  # (B, N)
            b = np.arange(len(q))
            n = lb.argmin(axis=1)
            b, n = b[lb[b, n] < d], n[lb[b, n] < d]
            self._min_points(d, q, P, r, b, n)
            lb[b, n] = np.inf  # evaluated
            self._min_points(d, q, P, r, *np.nonzero(lb < d[:, None]))
        return self._single(d, single)

    def distance_columns(self, Q, X=None, radii=None, at_least=None) -> np.ndarray:
        """Each group pair's self distance, then each group's distance to the obstacles.

        Parameters
        ----------
        Q : (B, dof) configurations (rad); X : (N, 3) or (B, N, 3) points (m) or None; radii : (N,) (m)
        at_least : (B, P + G) m, optional
            Where the exact bounds (capsules, bounding spheres) already put a column at or above
            ``at_least``, the column is that bound instead of its measured value: a lower bound at
            least ``at_least``, not the distance (what a certificate needs, without the exact queries
            of columns far from the margin; :func:`~ompl_handnet.planning.verify.verify_path`).

        Returns
        -------
        np.ndarray, shape (B, P + G)
            Metres: columns :attr:`group_pairs` then :attr:`groups` (the smallest distance of the group
            to any point minus its radius; +inf without points). ``min`` over a row is :meth:`min_distance`.
        """
        q, _ = self.hand.check_q(Q)
        P = None if X is None else as_points(X, len(q))
        r = None if P is None or radii is None else as_radii(radii, P.shape[1])
        npairs, G = len(self.group_pairs), len(self.groups)
        if at_least is not None:
            at_least = np.asarray(at_least, dtype=np.float64)
            if at_least.shape != (len(q), npairs + G) or np.isnan(at_least).any():
                raise ValueError(f"at_least must be ({len(q)}, {npairs + G}) metres without NaN, got {at_least.shape}")
        d_self = self._run("self", q, None, len(q), None if at_least is None else at_least[:, :npairs]) if len(q) \
            else np.empty((0, npairs))
        return np.concatenate([d_self, self._point_columns(q, P, r, None if at_least is None else at_least[:, npairs:])],
                              axis=1)

    def _point_columns(self, q: np.ndarray, P, r, at_least) -> np.ndarray:
        """:meth:`distance_columns`' obstacle columns ``(B, G)`` (``at_least`` ``(B, G)`` or None)."""
        G = len(self.groups)
        d_obst = np.full((len(q), G), np.inf)
        if P is not None and P.shape[1] and len(q):
            spheres = self._spheres
            if spheres is None:
                pd = self.point_distances(q, P)
                d_obst = (pd - (0.0 if r is None else r[None, :, None])).min(axis=1)
            else:  # as min_distance, per group: a point whose sphere bound for a group is not below the
                lb = self._capsule_bounds(q, P, r)  # group's minimum so far cannot be its minimum
                clear = np.zeros((len(q), G), dtype=bool)
                if at_least is not None:  # groups the bounds already put at or above at_least
                    low = lb.min(axis=1)
                    clear = low >= at_least
                    d_obst[clear] = low[clear]
                seen = np.zeros(lb.shape[:2], dtype=bool)
                first = np.zeros_like(seen)
                b, g = np.nonzero(~clear)
                first[b, lb.argmin(axis=1)[b, g]] = True  # each group's most promising point
                for todo in (first, None):
                    todo = ((lb < d_obst[:, None, :]) & ~clear[:, None, :]).any(axis=2) & ~seen if todo is None else todo
                    b, n = np.nonzero(todo)
                    if len(b):  # a point's groups measured only where they can matter (the rest: bounds)
                        need = None
                        if at_least is not None:  # -inf for clear groups: their bounds stand
                            need = np.where(clear[b], -np.inf, at_least[b] + (0.0 if r is None else r[n][:, None]))
                            need = need[:, None, :]
                        pd = self._run("points", np.ascontiguousarray(q[b]), np.ascontiguousarray(P[b, n][:, None, :]), len(b),
                                       need)[:, 0, :] - (0.0 if r is None else r[n][:, None])
                        pd[clear[b]] = np.inf  # not measured (their plane bounds may be below the sphere bound)
                        np.minimum.at(d_obst, b, pd)
                        seen[b, n] = True
        return d_obst

    def is_free(self, Q, X=None, radii=None, d_safe: float = 0.0) -> np.ndarray:
        """Whether ``min_distance(Q, X, radii) > d_safe`` (m), exactly, bool ``(B,)`` (a bool for one
        configuration): only the rows whose exact bounds lie within ``d_safe`` are measured, and the
        obstacles only for the configurations their self pairs leave free (half the cost of
        :meth:`min_distance` near a 244-point cloud, cloud16 train problem 19)."""
        from .validation import as_margin

        q, single = self.hand.check_q(Q)
        P = None if X is None else as_points(X, len(q))
        r = None if P is None or radii is None else as_radii(radii, P.shape[1])
        stop = as_margin(d_safe, "d_safe")
        above = np.nextafter(stop, np.inf)  # a bound at or above this proves the row free
        free = np.ones(len(q), dtype=bool)
        if len(q):
            free = self._run("self", q, None, len(q), np.full((len(q), len(self.group_pairs)), above)).min(axis=1) > stop
        k = np.flatnonzero(free)
        if P is not None and P.shape[1] and len(k):
            free[k] = self._point_columns(q[k], P[k], r, np.full((len(k), len(self.groups)), above)).min(axis=1) > stop
        return bool(free[0]) if single else free

    @property
    def motion_bounds(self):
        """:class:`~ompl_handnet.motion_bounds.MotionBounds` of this hand's bodies (built on first use)."""
        if not hasattr(self, "_motion_bounds"):
            from .motion_bounds import MotionBounds

            self._motion_bounds = MotionBounds(self.geometry)
        return self._motion_bounds

    def _min_points(self, d, q, P, r, b, n) -> None:
        """``d[b] = min(d[b], exact distance of point P[b, n] (minus its radius))``, in place."""
        if len(b):
            pd = self._run("points", np.ascontiguousarray(q[b]), np.ascontiguousarray(P[b, n][:, None, :]), len(b))
            np.minimum.at(d, b, pd[:, 0, :].min(axis=1) - (0.0 if r is None else r[n]))

    @staticmethod
    def _single(d: np.ndarray, single: bool):
        return float(d[0]) if single else d

    @property
    def _spheres(self):
        """The bodies' bounding spheres (built on first use; None for a hand they cannot pose)."""
        if not hasattr(self, "_body_spheres"):
            from .bounds import BodySpheres

            try:
                self._body_spheres = BodySpheres(self.geometry)
            except ValueError:
                self._body_spheres = None
        return self._body_spheres

    def _capsule_bounds(self, q: np.ndarray, P: np.ndarray, r: np.ndarray | None) -> np.ndarray:
        """:meth:`BodySpheres.point_lower_bounds <ompl_handnet.bounds.BodySpheres.point_lower_bounds>`
        ``(B, N, G)`` (m) of points ``P`` ``(B, N, 3)`` (minus radii ``r``), in one compiled call
        (:func:`~ompl_handnet.compiled_bounds.capsule_point_bounds`, the learned model's small-batch
        bounds): the same bounds to rounding, without numpy's dozen temporaries per call (a
        certificate asks for a dozen states at a time)."""
        from .compiled_bounds import capsule_point_bounds

        k = self.__dict__.get("_capsule_kinematics")
        if k is None:
            kin = self._spheres.kinematics()
            k = self._capsule_kinematics = (kin.parent, kin.R0, kin.p0, kin.axis, kin.q_index,
                                            np.repeat(kin.body_joint, 2), np.ascontiguousarray(kin.segment.reshape(-1, 3)),
                                            kin.segment_radius, kin.body_group, len(self.groups))
        X = P[:1] if len(P) and P.strides[0] == 0 else P  # shared points: one set
        radii = np.zeros(P.shape[1]) if r is None else np.ascontiguousarray(r, dtype=np.float64)
        return capsule_point_bounds(np.ascontiguousarray(q, dtype=np.float64), np.ascontiguousarray(X), radii, *k,
                                    np.full(len(q), np.inf), np.ones(len(self.groups), dtype=np.int64))

    def close(self, kill: bool = False) -> None:
        """Shut the worker processes down (they are also shut down at exit); ``kill``: at once,
        without waiting for running tasks (on an interrupt)."""
        pool, self._pool = self._pool, None
        if pool is not None:
            if kill:
                from .interrupts import kill_pool

                kill_pool(pool)
            else:
                pool.shutdown(cancel_futures=True)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, *exc):
        self.close(kill=exc_type is not None and not issubclass(exc_type, Exception))

    # ---------------------------------------------------------------- batching
    def _get_pool(self) -> ProcessPoolExecutor:
        from .interrupts import die_with_parent

        if self._pool is None:
            # Workers rebuild the kernel from the hand's description file and only run coal,
            # Pinocchio and numpy, so forking a parent that holds torch threads is safe.
            self._pool = ProcessPoolExecutor(
                self.workers,
                mp_context=mp.get_context(self.start_method),
                initializer=_worker_init,
                initargs=(str(self.hand.spec.source), die_with_parent()),
            )
            weakref.finalize(self, self._pool.shutdown, cancel_futures=True)
            atexit.register(self._pool.shutdown, cancel_futures=True)
        return self._pool

    def _run(self, kind: str, q: np.ndarray, X: np.ndarray | None, units: int,
             at_least: np.ndarray | None = None) -> np.ndarray:
        cut = lambda a, s: None if a is None else np.ascontiguousarray(a[s : s + step])  # one chunk's rows
        B = len(q)
        per_cfg = max(1, units // max(B, 1))
        step = max(1, _CHUNK_UNITS // per_cfg)
        parallel = self.workers > 1 and units >= _PARALLEL_MIN_UNITS and B > step
        show = self.progress if self.progress is not None else units >= _PROGRESS_MIN_UNITS
        starts = range(0, B, step)
        if not parallel and not show:
            return self._kernel.run(kind, q, X, at_least)
        from tqdm.auto import tqdm

        bar = tqdm(total=B, desc=f"exact {kind} distances", unit="cfg", disable=not show, leave=False)
        out = []
        try:
            if parallel:
                pool = self._get_pool()
                spec = str(self.hand.spec.source)
                futs = [
                    pool.submit(_worker_run, spec, kind, q[s : s + step], cut(X, s), cut(at_least, s))
                    for s in starts
                ]
                try:
                    for s, f in zip(starts, futs):
                        out.append(f.result())
                        bar.update(min(step, B - s))
                except Exception:
                    for f in futs:
                        f.cancel()
                    raise
                except BaseException:  # Ctrl-C: do not wait for the running tasks
                    self.close(kill=True)
                    raise
            else:
                for s in starts:
                    out.append(self._kernel.run(kind, q[s : s + step], cut(X, s), cut(at_least, s)))
                    bar.update(min(step, B - s))
        finally:
            bar.close()
        return np.concatenate(out)
