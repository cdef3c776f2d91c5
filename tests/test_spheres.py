"""Sphere models (issue 18): the covering's soundness, pruned = brute force, batched = one by one,
the checker inside OMPL, the benchmark config option, the sphere file and the fitting command."""
from pathlib import Path

import numpy as np
import pytest
from ompl import geometric as og

from ompl_handnet import spheres as S
from ompl_handnet.spheres import SphereModel
from ompl_handnet.planning import Scene, SphereValidityChecker, make_setup, make_space, verify_path
from ompl_handnet.planning.scenefile import load_scene

from conftest import points_near_hand

D_SAFE = 0.005


@pytest.fixture(scope="module")
def models(gt):
    return {f: SphereModel(gt.hand, f, geometry=gt.geometry) for f in S.FLAVOURS}


def _inside_hull(b, n, rng):
    """``n`` uniform points inside body ``b``'s hull (link frame), by rejection from its box."""
    lo, hi = b.vertices.min(0), b.vertices.max(0)
    X = rng.uniform(lo, hi, size=(20 * n, 3))
    X = X[(X @ b.planes[:, :3].T <= b.planes[:, 3]).all(1)]
    return X[:n]


def _surface(b, n, rng):
    """``n`` random points on body ``b``'s hull surface, plus its vertices (link frame)."""
    V, F = b.vertices, b.faces
    area = np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    t = rng.choice(len(F), n, p=area / area.sum())
    u, v = rng.random((2, n, 1))
    flip = (u + v) > 1
    u, v = np.where(flip, 1 - u, u), np.where(flip, 1 - v, v)
    P = V[F[t, 0]] + u * (V[F[t, 1]] - V[F[t, 0]]) + v * (V[F[t, 2]] - V[F[t, 0]])
    return np.concatenate([P, V])


def test_covering_contains_every_hull(gt, models, rng):
    """Every point of every hull (random interior and surface points, vertices) is inside one of its spheres."""
    m = models["covering"]
    assert m.covering and not models["coarse"].covering
    for b in gt.geometry.bodies:
        own = [i for i, x in enumerate(m.body) if x in (b.name, b.link)]
        assert 4 <= len(own) <= 12, b.name
        X = np.concatenate([_inside_hull(b, 3000, rng), _surface(b, 3000, rng)])
        d = np.linalg.norm(X[:, None] - m.local_center[own][None], axis=2) - m.radius[own]
        assert (d.min(1) <= 0).all(), f"{b.name}: {int((d.min(1) > 0).sum())} hull points outside the covering"


def test_certificate_samples_cover_a_body(gt, rng):
    """hull_samples' margins: balls that contain every sample's margin ball contain the hull (one small
    body, a coarse certificate so that it is quick)."""
    b = next(x for x in gt.geometry.bodies if x.name == "link_3.0_tip")
    P, m, layer = S.hull_samples(b.vertices, b.faces, b.planes, w=0.001, layers=2, h=0.001)
    assert (layer == -1).any() and (m > 0).all()
    C, r = S._fit_covering(P, m, S._volume_points(b.vertices, b.planes, 0.002), b.planes, 5, rng, outer=5, inner=5)
    assert ((np.linalg.norm(P[:, None] - C[None], axis=2) + m[:, None]) <= r[None] + 1e-12).any(1).all()
    X = np.concatenate([_inside_hull(b, 5000, rng), _surface(b, 5000, rng)])
    assert (np.linalg.norm(X[:, None] - C[None], axis=2) <= r[None]).any(1).all()


def _boundary_configurations(hand, gt, n, rng, level=D_SAFE, steps=12):
    """Configurations within ~1e-4 rad of the exact self-distance level set ``d = level``, on both
    sides (bisection between exactly free and exactly colliding ones): the adversarial samples."""
    Q = hand.sample(6 * n, rng)
    d = gt.self_distances(Q).min(1)
    free, coll = Q[d > level][:n], Q[d <= level][:n]
    k = min(len(free), len(coll))
    a, b = free[:k].copy(), coll[:k].copy()
    out = []
    for _ in range(steps):
        mid = 0.5 * (a + b)
        dm = gt.self_distances(mid).min(1)
        out.append(mid)
        f = dm > level
        a[f], b[~f] = mid[f], mid[~f]
    return np.concatenate([*out, a, b])


def test_covering_never_accepts_an_exactly_colliding_configuration(hand, gt, models, rng):
    """Random and adversarial (boundary, deep penetration) configurations: sphere distance <= exact
    distance per group pair where the exact one is positive, <= 0 where it is not, so no configuration
    with exact d_min <= d_safe is sphere-valid. The coarse model is not sound (it has false frees)."""
    Q = np.concatenate([hand.sample(1500, rng), _boundary_configurations(hand, gt, 60, rng),
                        _boundary_configurations(hand, gt, 30, rng, level=-0.004, steps=6)])
    de = gt.self_distances(Q)
    ds = models["covering"].self_distances(Q)
    pos = de > 0
    assert (ds[pos] <= de[pos] + 1e-12).all()
    assert (ds[~pos] <= 0).all() and (~pos).any()  # penetrating configurations are in the sample
    emin, smin = de.min(1), ds.min(1)
    assert ((emin <= D_SAFE) & (smin > D_SAFE)).sum() == 0
    assert (emin <= D_SAFE).sum() > 500


def test_covering_point_distances_never_exceed_exact(hand, gt, models, rng):
    """Obstacle points near, on and inside the posed hulls: sphere distance <= exact (also inside)."""
    m = models["covering"]
    Q = hand.sample(12, rng)
    poses = gt.geometry.body_poses(Q)  # (B, M, 4, 4)
    Xs = []
    for k in range(len(Q)):
        pts = [points_near_hand(rng, 100)]
        for j, b in enumerate(gt.geometry.bodies[::3]):
            T = poses[k, 3 * j]
            local = np.concatenate([_inside_hull(b, 10, rng), _surface(b, 10, rng)[:10]])
            pts.append(local @ T[:3, :3].T + T[:3, 3] + rng.normal(scale=0.004, size=(len(local), 3)))
        Xs.append(np.concatenate(pts)[:150])
    X = np.stack(Xs)  # (B, N, 3), one set per configuration
    radii = rng.uniform(0, 0.01, X.shape[1])
    de = gt.point_distances(Q, X) - radii[None, :, None]
    ds = m.point_distances(Q, X, radii)
    pos = de > 0
    assert (ds[pos] <= de[pos] + 1e-12).all()
    assert (ds[~pos] <= 0).all() and (~pos).any()


@pytest.mark.parametrize("flavour", S.FLAVOURS)
def test_pruned_self_distances_equal_brute_force(hand, models, rng, flavour):
    Q = hand.sample(600, rng)
    m = models[flavour]
    assert np.array_equal(m.self_distances(Q), m._self_brute(Q))


@pytest.mark.parametrize("flavour", S.FLAVOURS)
def test_checker_batched_equals_one_by_one(hand, rng, flavour):
    """distances(S) of a batch = isValid / clearance state by state, bit for bit (a scene with points)."""
    p = load_scene("16d_static")
    ss, space, chk = make_setup(hand, p.start, p.goal, p.scene, D_SAFE, checker=f"spheres:{flavour}")
    assert isinstance(chk, SphereValidityChecker)
    si = ss.getSpaceInformation()
    Sb = space.from_full(hand.sample(300, rng))
    d = chk.distances(Sb)
    st = si.allocState()
    one = []
    for s, dk in zip(Sb, d):
        space.write(st, s)
        one.append(chk.distances(s[None])[0])
        assert chk.isValid(st) == (dk > D_SAFE)
        assert chk.clearance(st) == pytest.approx(dk - D_SAFE, abs=1e-15)
    assert np.array_equal(np.array(one), d)
    g = chk.gradients(Sb[:3])
    assert g.shape == (3, space.dim) and np.isfinite(g).all()
    dd, gg = chk.distances_and_gradients(Sb[:3])
    assert np.array_equal(dd, d[:3]) and np.allclose(gg, g)


def test_sphere_checker_plans_with_ompl_and_paths_verify(hand, gt):
    """RRTConnect with the covering spheres on the 2-D scene: solved, and exactly valid (sound model)."""
    p = load_scene("2d_static")
    ss, space, chk = make_setup(hand, p.start, p.goal, p.scene, p.d_safe, p.joints, checker="spheres:covering")
    ss.setPlanner(og.RRTConnect(ss.getSpaceInformation()))
    assert ss.solve(5.0) and ss.haveExactSolutionPath()
    path = og.PathGeometric(ss.getSolutionPath())
    assert verify_path(path, gt, p.scene, resolution=0.01, space=space).valid
    assert chk.errors == 0 and chk.state_checks > 0


def test_sphere_checker_bad_input(hand):
    space = make_space(hand)
    ss = og.SimpleSetup(space.space)
    si = ss.getSpaceInformation()
    with pytest.raises(ValueError, match="spheres"):
        SphereValidityChecker(si, hand, space=space, spheres="fine")
    with pytest.raises(ValueError, match="d_safe"):
        SphereValidityChecker(si, hand, space=space, d_safe=-1.0)
    chk = SphereValidityChecker(si, hand, Scene(np.zeros((1, 3)), 0.01), space=space, spheres="coarse")
    with pytest.raises(ValueError):
        chk.distances(np.full((2, 16), np.nan))


def test_benchmark_config_checker_option(tmp_path):
    from ompl_handnet.benchmark import load_config

    cfg = tmp_path / "c.cfg"
    cfg.write_text("[problem]\nscene = 2d_static\n[benchmark]\ntime_limit = 1\nrun_count = 1\n[planner]\n"
                   "RRTConnect =\nRRTConnect.coarse = checker=spheres:coarse\nRRTConnect.cover = checker=spheres:covering\n")
    c = load_config(cfg)
    assert [e.checker for e in c.planners] == ["learned", "spheres:coarse", "spheres:covering"]
    cfg.write_text("[problem]\nscene = 2d_static\n[benchmark]\ntime_limit = 1\nrun_count = 1\n[planner]\n"
                   "RRTConnect = checker=spheres:fine\n")
    with pytest.raises(ValueError, match=r"c\.cfg:7: checker must be one of .*spheres:covering"):
        load_config(cfg)


def test_sphere_file_is_checked(hand, tmp_path):
    good = S.sphere_file(hand, "covering").read_text()
    bad = tmp_path / "s.toml"
    bad.write_text(good.replace("seed = 0", "seed = 0\ncolour = 1"))
    with pytest.raises(ValueError, match="unknown keys"):
        SphereModel(hand, bad)
    bad.write_text(good.replace('["link_2.0",', '["link_99",', 1))
    with pytest.raises(ValueError, match="unknown body or link 'link_99'"):
        SphereModel(hand, bad)
    bad.write_text(good.replace("hulls_hash = \"", "hulls_hash = \"0", 1))
    with pytest.raises(ValueError, match="not sound"):
        SphereModel(hand, bad)
    with pytest.raises(ValueError, match="spheres must be one of"):
        S.sphere_file(hand, "fine")


def test_fit_command_reproduces_the_shipped_coarse_model(tmp_path):
    from ompl_handnet.cli import main

    assert main(["spheres", "fit", "allegro_left", "--flavour", "coarse", "--out", str(tmp_path), "--quiet"]) == 0
    shipped = Path(__file__).resolve().parents[1] / "robots" / "allegro_left" / "spheres_coarse.toml"
    assert (tmp_path / "spheres_coarse.toml").read_text() == shipped.read_text()


def test_right_hand_covering_contains_every_hull(right_hand, rng):
    from ompl_handnet.geometry import HandGeometry

    geo = HandGeometry(right_hand)
    m = SphereModel(right_hand, "covering", geometry=geo)
    for b in geo.bodies:
        own = [i for i, x in enumerate(m.body) if x in (b.name, b.link)]
        X = np.concatenate([_inside_hull(b, 1000, rng), _surface(b, 1000, rng)])
        d = np.linalg.norm(X[:, None] - m.local_center[own][None], axis=2) - m.radius[own]
        assert (d.min(1) <= 0).all(), b.name
