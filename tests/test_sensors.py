"""Tests of the camera model (paper §IV-C): visibility against a brute-force reference, a plane with
hand-computed visibility, noise statistics, settings validation and reproducibility."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from ipp import sensors
from ipp.scenes import _scene, cylinder_tank
from ipp.sensors import Camera, Measurement, Views

# ----------------------------------------------------------------------------------------------------
# Brute-force reference: plain loops over facets with math, and an independent segment-triangle test
# (Möller–Trumbore in numpy), never trimesh's ray engine.
# ----------------------------------------------------------------------------------------------------


def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _segment_blocked(origin, target_point, triangles, skip) -> bool:
    """Whether the open segment origin → target_point crosses any triangle but ``skip`` (Möller–Trumbore).

    The segment is ``origin + t (target_point − origin)`` for t in (0, 1 − 1e-9): a crossing at the target
    point itself (t = 1) is the target facet, not an occluder. Edges count as hits (u, v >= 0 inclusive).
    """
    o = np.asarray(origin, dtype=np.float64)
    direction = np.asarray(target_point, dtype=np.float64) - o
    v0, v1, v2 = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    e1, e2 = v1 - v0, v2 - v0
    p = np.cross(direction, e2)
    det = np.einsum("ij,ij->i", e1, p)
    parallel = np.abs(det) < 1e-14
    inv = 1.0 / np.where(parallel, 1.0, det)
    s = o - v0
    u = np.einsum("ij,ij->i", s, p) * inv
    q = np.cross(s, e1)
    v = (q @ direction) * inv
    t = np.einsum("ij,ij->i", e2, q) * inv
    hit = ~parallel & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0) & (t < 1 - 1e-9)
    hit[skip] = False
    return bool(hit.any())


def reference_visible(camera: Camera, scene, pose, occlusion: bool) -> np.ndarray:
    """Facets visible from ``pose`` by conditions i-iv of §IV-C, one facet at a time."""
    triangles = scene.vertices[scene.faces]
    x, y, z, yaw = (float(value) for value in pose)
    origin = (x, y, z)
    pitch = math.radians(camera.pitch_deg)
    forward = (math.cos(yaw) * math.cos(pitch), math.sin(yaw) * math.cos(pitch), -math.sin(pitch))
    left = (-math.sin(yaw), math.cos(yaw), 0.0)
    up = _cross(forward, left)
    visible = []
    for i, tri in enumerate(triangles):
        a, b, c = (tuple(float(value) for value in vertex) for vertex in tri)
        centre = tuple((a[k] + b[k] + c[k]) / 3 for k in range(3))
        ray = _sub(centre, origin)
        distance = math.sqrt(_dot(ray, ray))
        depth, lateral, vertical = _dot(ray, forward), _dot(ray, left), _dot(ray, up)
        # (i) rectangular pyramid, by angles about the camera axes.
        if depth <= 0:
            continue
        if abs(math.degrees(math.atan2(lateral, depth))) > camera.fov_h_deg / 2:
            continue
        if abs(math.degrees(math.atan2(vertical, depth))) > camera.fov_v_deg / 2:
            continue
        # (ii) range.
        if not camera.min_range <= distance <= camera.max_range:
            continue
        # (iii) incidence, with the normal from the vertices (counter-clockwise seen from outside).
        normal = _cross(_sub(b, a), _sub(c, a))
        normal_len = math.sqrt(_dot(normal, normal))
        cos_alpha = -_dot(normal, ray) / (normal_len * distance)
        if cos_alpha <= 0 or math.degrees(math.acos(min(1.0, cos_alpha))) > camera.max_incidence_deg:
            continue
        # (iv) occlusion.
        if occlusion and _segment_blocked(origin, centre, triangles, i):
            continue
        visible.append(i)
    return np.array(visible, dtype=np.int64)


# ----------------------------------------------------------------------------------------------------
# Scenes
# ----------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def tank():
    return cylinder_tank(facets=600)


@pytest.fixture(scope="module")
def two_boxes():
    """A non-convex scene: a small box in front of a large one, each subdivided into 768 triangles."""
    back = trimesh.creation.box(extents=(1.0, 4.0, 4.0))
    back.apply_translation((7.0, 0.0, 0.0))
    front = trimesh.creation.box(extents=(0.5, 1.0, 1.2))
    front.apply_translation((4.0, 0.3, -0.4))
    parts = []
    for part in (back, front):
        for _ in range(3):
            part = part.subdivide()
        parts.append(part)
    mesh = trimesh.util.concatenate(parts)
    return _scene("two_boxes", mesh, np.ones(len(mesh.faces), bool), [[-5, -5, -5], [12, 5, 5]])


def _plane(step: float, half: float = 6.0, x: float = 5.0):
    """Square plane at ``x`` spanning y, z in [−half, half], cells of ``step`` split in two, facing −x."""
    n = round(2 * half / step)
    coords = np.linspace(-half, half, n + 1)
    yy, zz = np.meshgrid(coords, coords, indexing="ij")
    vertices = np.column_stack([np.full(yy.size, x), yy.ravel(), zz.ravel()])
    index = np.arange(yy.size).reshape(n + 1, n + 1)
    p00, p10, p01, p11 = index[:-1, :-1], index[1:, :-1], index[:-1, 1:], index[1:, 1:]
    # (p00, p01, p10): (0, 0, dz) × (0, dy, 0) = (−dy dz, 0, 0), i.e. facing −x.
    faces = np.concatenate([np.column_stack([p00.ravel(), p01.ravel(), p10.ravel()]),
                            np.column_stack([p10.ravel(), p01.ravel(), p11.ravel()])])
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    scene = _scene("plane", mesh, np.ones(len(faces), bool), [[-10, -10, -10], [10, 10, 10]])
    assert np.allclose(scene.normals, [-1.0, 0.0, 0.0])
    return scene


@pytest.fixture(scope="module")
def plane():
    return _plane(0.25)


def _tank_poses():
    """Poses 3-7 m off the tank wall, roughly facing it, at several heights, plus one above the dome."""
    rng = np.random.default_rng(7)
    angle = rng.uniform(0, 2 * np.pi, 6)
    radius = rng.uniform(9.0, 13.0, 6)
    z = rng.uniform(2.0, 24.0, 6)
    yaw = angle + np.pi + rng.uniform(-0.4, 0.4, 6)
    poses = np.column_stack([radius * np.cos(angle), radius * np.sin(angle), z, yaw])
    return np.vstack([poses, [[-6.0, 0.7, 25.0, 0.1]]])


# ----------------------------------------------------------------------------------------------------
# Visibility against the reference
# ----------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("occlusion", [False, True])
def test_tank_visibility_matches_reference(tank, occlusion):
    camera = Camera(occlusion=occlusion)
    poses = _tank_poses()
    many = camera.visible_many(tank, poses)
    assert len(many) == len(poses)
    for pose, got in zip(poses, many, strict=True):
        expected = reference_visible(camera, tank, pose, occlusion)
        assert len(expected) > 5, "pose sees too little to be a meaningful check"
        single = camera.visible(tank, pose)
        assert single.dtype == np.int64 and np.all(np.diff(single) > 0)
        np.testing.assert_array_equal(single, expected)
        np.testing.assert_array_equal(got, expected)


def test_tank_visibility_other_settings(tank):
    """Narrow horizontal FoV, small incidence limit, other range and pitch: still the reference."""
    camera = Camera(pitch_deg=-10, fov_h_deg=40, fov_v_deg=75, min_range=3.5, max_range=7.0,
                    max_incidence_deg=45, occlusion=True)
    for pose in _tank_poses():
        np.testing.assert_array_equal(camera.visible(tank, pose),
                                      reference_visible(camera, tank, pose, occlusion=True))


def test_occlusion_on_non_convex_scene(two_boxes):
    camera = Camera()
    poses = np.array([[0.0, 0.0, 1.0, 0.0], [0.5, -1.0, 0.6, 0.15], [1.0, 1.5, 1.4, -0.2],
                      [0.2, 0.8, -0.5, 0.05]])
    with_occlusion = camera.visible_many(two_boxes, poses)
    without = Camera(occlusion=False).visible_many(two_boxes, poses)
    for pose, occ, free in zip(poses, with_occlusion, without, strict=True):
        np.testing.assert_array_equal(occ, reference_visible(camera, two_boxes, pose, occlusion=True))
        np.testing.assert_array_equal(free, reference_visible(camera, two_boxes, pose, occlusion=False))
        assert set(occ) <= set(free)
    # The first pose looks at the large box over the small one: part of it is hidden.
    assert len(with_occlusion[0]) < len(without[0])
    hidden = np.setdiff1d(without[0], with_occlusion[0])
    assert np.all(hidden < 768), "only facets of the back box can be hidden"
    assert np.isin(np.arange(768, 1536), with_occlusion[0]).any(), "the front box is seen"


def test_visible_many_chunks_and_views(tank, monkeypatch):
    camera = Camera()
    poses = _tank_poses()
    whole = camera.views(tank, poses)
    monkeypatch.setattr(sensors, "CHUNK_PAIRS", 1)  # one pose per block
    chunked = camera.views(tank, poses)
    assert isinstance(whole, Views) and len(whole) == len(poses)
    np.testing.assert_array_equal(whole.indptr, chunked.indptr)
    np.testing.assert_array_equal(whole.facets, chunked.facets)
    np.testing.assert_allclose(whole.distances, chunked.distances)
    for p, pose in enumerate(poses):
        facets, distances = whole[p]
        np.testing.assert_array_equal(facets, camera.visible(tank, pose))
        np.testing.assert_allclose(distances, np.linalg.norm(tank.centers[facets] - pose[:3], axis=1))
    csr = whole.to_csr()
    assert csr.shape == (len(poses), tank.n_facets) and csr.nnz == len(whole.facets)
    np.testing.assert_array_equal(whole.counts, [len(v) for v in whole.split()])
    assert camera.visible_many(tank, np.zeros((0, 4))) == []


def test_bad_poses(tank):
    camera = Camera()
    with pytest.raises(ValueError, match=r"expected \(4,\)"):
        camera.visible(tank, [0.0, 0.0, 5.0])
    with pytest.raises(ValueError, match=r"expected \(P, 4\)"):
        camera.visible_many(tank, [0.0, 0.0, 5.0, 0.0])
    with pytest.raises(ValueError, match=r"poses\[0\]=\[0\.0, nan, 5\.0, 0\.0\], expected finite poses"):
        camera.visible(tank, [0.0, np.nan, 5.0, 0.0])


# ----------------------------------------------------------------------------------------------------
# A plane seen head-on: visibility by hand
# ----------------------------------------------------------------------------------------------------

TAN30 = math.tan(math.radians(30))


@pytest.mark.parametrize("max_range, max_incidence", [(8.0, 70.0), (5.5, 70.0), (8.0, 25.0)])
def test_plane_head_on(plane, max_range, max_incidence):
    """Pitch 0, camera at the origin facing +x, plane at x = 5: a centre (5, y, z) is in the pyramid iff
    |y|, |z| <= 5 tan 30°; its distance is √(25 + y² + z²); its incidence satisfies cos α = 5 / d."""
    camera = Camera(pitch_deg=0, max_range=max_range, max_incidence_deg=max_incidence)
    y, z = plane.centers[:, 1], plane.centers[:, 2]
    d = np.sqrt(25 + y**2 + z**2)
    expected = np.flatnonzero((np.abs(y) <= 5 * TAN30) & (np.abs(z) <= 5 * TAN30) & (d <= max_range)
                              & (5 / d >= math.cos(math.radians(max_incidence))))
    got = camera.visible(plane, [0.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(got, expected)
    np.testing.assert_array_equal(Camera(pitch_deg=0, max_range=max_range, max_incidence_deg=max_incidence,
                                         occlusion=False).visible(plane, [0.0, 0.0, 0.0, 0.0]), expected)
    full_square = round(2 * 5 * TAN30 / 0.25) ** 2 * 2  # cells inside the ±2.89 m square, two triangles each
    if max_range == 8.0 and max_incidence == 70.0:
        assert abs(len(got) - full_square) < 0.1 * full_square  # range and incidence do not bind
    else:
        assert len(got) < 0.7 * full_square  # they do


def test_plane_pitched_down(plane):
    """Pitch 15° down: the vertical half-angle runs from −45° to +15° of elevation, so z ∈ [−5, 5 tan 15°];
    horizontally |y| <= depth · tan 30° with depth = 5 cos 15° − z sin 15° (a trapezoid on the plane)."""
    camera = Camera(max_range=7.0)
    y, z = plane.centers[:, 1], plane.centers[:, 2]
    p = math.radians(15)
    depth = 5 * math.cos(p) - z * math.sin(p)
    d = np.sqrt(25 + y**2 + z**2)
    expected = np.flatnonzero((z >= -5) & (z <= 5 * math.tan(p)) & (np.abs(y) <= depth * TAN30) & (d <= 7.0))
    got = camera.visible(plane, [0.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(got, expected)
    # Seen from behind (yaw π at x = 10) the plane faces away: nothing is visible.
    assert len(camera.visible(plane, [10.0, 0.0, 0.0, np.pi])) == 0
    # Yaw turns the camera about +z: the plane rotated 90° about z (now at y = 5, facing −y) seen with
    # yaw 90° gives the same facets.
    mesh = plane.mesh.copy()
    mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 0, 1]))
    rotated = _scene("plane_y", mesh, plane.mapped, plane.box)
    np.testing.assert_array_equal(camera.visible(rotated, [0.0, 0.0, 0.0, np.pi / 2]), expected)


# ----------------------------------------------------------------------------------------------------
# Noise model and measurements
# ----------------------------------------------------------------------------------------------------


def test_noise_values():
    camera = Camera()
    assert round(float(camera.noise_var(2.0)), 4) == 0.0165
    assert round(float(camera.noise_var(8.0)), 3) == 0.040
    d = np.array([[2.0, 3.0, 4.0], [5.0, 6.0, 8.0]])
    var = camera.noise_var(d)
    assert var.shape == (2, 3)
    np.testing.assert_allclose(var, 0.05 * (1 - np.exp(-0.2 * d)), rtol=1e-14)
    assert Camera(noise_a=0.1, noise_b=1.0).noise_var(0.0) == 0.0
    with pytest.raises(ValueError, match="non-negative"):
        camera.noise_var([-1.0])


def test_noise_statistics():
    """20000 draws at one pose: per facet, the empirical variance of (values − truth) about the known zero
    mean has relative sampling std √(2/n) = 1.0 %; accept within 5 of those (5.0 %). The mean error is
    within 5 σ/√n."""
    scene = _plane(0.5)
    camera = Camera(pitch_deg=0, occlusion=False)
    pose = np.array([2.5, 0.0, 0.0, 0.0])  # plane 2.5 m ahead: distances 2.5 to 3.2 m
    rng = np.random.default_rng(2021)
    truth = rng.normal(20.0, 3.0, scene.n_facets)
    n = 20_000
    first = camera.measure(scene, truth, pose, rng)
    assert len(first) > 20
    errors = np.empty((n, len(first)))
    errors[0] = first.values - truth[first.facets]
    for k in range(1, n):
        m = camera.measure(scene, truth, pose, rng)
        errors[k] = m.values - truth[m.facets]
    d = np.linalg.norm(scene.centers[first.facets] - pose[:3], axis=1)
    expected_var = 0.05 * (1 - np.exp(-0.2 * d))
    np.testing.assert_allclose(first.variances, expected_var, rtol=1e-12)
    empirical_var = np.mean(errors**2, axis=0)
    assert np.all(np.abs(empirical_var / expected_var - 1) < 5 * math.sqrt(2 / n))
    assert np.all(np.abs(errors.mean(axis=0)) < 5 * np.sqrt(expected_var / n))
    # Pooled over facets the standardised errors are unit normal (not std = var, the authors' slip).
    pooled = np.var(errors / np.sqrt(expected_var))
    assert abs(pooled - 1) < 5 * math.sqrt(2 / errors.size)


@pytest.mark.parametrize("noise_sim", ["paper", "authors"])
def test_noise_sim_draws_std_sqrt_var_or_var_and_keeps_r(noise_sim):
    """``noise_sim="paper"``: std = √var (0.13–0.20); ``"authors"``: std = var (their code, 0.017–0.04).

    2000 readings at one pose of ~100 facets at 2.5–3.2 m. Per facet the empirical variance of the error
    about its known zero mean has relative sampling std √(2/n) = 3.2 %: accepted within 5 of those (16 %);
    pooled over all facets the standardised errors' variance within 5·√(2/N) (≈ 2 %). The two std's differ
    by a factor √var ≈ 0.1, so each mode fails the other's check by far. R (``variances``) is var in both.
    """
    scene = _plane(0.5)
    camera = Camera(pitch_deg=0, occlusion=False, noise_sim=noise_sim)
    pose = np.array([2.5, 0.0, 0.0, 0.0])
    rng = np.random.default_rng(13)
    truth = rng.normal(20.0, 3.0, scene.n_facets)
    n = 2000
    readings = [camera.measure(scene, truth, pose, rng) for _ in range(n)]
    facets = readings[0].facets
    assert len(facets) > 50 and all(np.array_equal(m.facets, facets) for m in readings)
    errors = np.array([m.values - truth[facets] for m in readings])
    d = np.linalg.norm(scene.centers[facets] - pose[:3], axis=1)
    var = 0.05 * (1 - np.exp(-0.2 * d))
    for m in readings[:3]:
        np.testing.assert_allclose(m.variances, var, rtol=1e-12)  # R: the paper's variance, either way
    expected_std = np.sqrt(var) if noise_sim == "paper" else var
    empirical = np.mean(errors**2, axis=0)
    assert np.all(np.abs(empirical / expected_std**2 - 1) < 5 * math.sqrt(2 / n))
    assert abs(np.mean((errors / expected_std) ** 2) - 1) < 5 * math.sqrt(2 / errors.size)
    print(f"noise_sim={noise_sim}: mean empirical std {np.sqrt(empirical).mean():.4f}, "
          f"expected {expected_std.mean():.4f}")


def test_noise_sim_authors_scales_the_same_draws_and_keeps_r(tank):
    """Same generator state: the authors' error is the paper's error times √var (std var instead of √var),
    facets and R identical."""
    truth = np.linspace(15.0, 25.0, tank.n_facets)
    pose = _tank_poses()[0]
    paper = Camera().measure(tank, truth, pose, np.random.default_rng(7))
    authors = Camera(noise_sim="authors").measure(tank, truth, pose, np.random.default_rng(7))
    np.testing.assert_array_equal(paper.facets, authors.facets)
    np.testing.assert_array_equal(paper.variances, authors.variances)
    np.testing.assert_allclose(authors.values - truth[authors.facets],
                               (paper.values - truth[paper.facets]) * np.sqrt(paper.variances), rtol=1e-9, atol=1e-12)


def test_sight_is_every_setting_visibility_depends_on():
    """Libraries and yaw tables are keyed on ``Camera.sight``: it must hold every field except the noise and
    the rate (a new visibility setting left out would make stale cache hits)."""
    from dataclasses import fields

    camera = Camera()
    names = {f.name for f in fields(Camera)} - {"noise_a", "noise_b", "noise_sim", "frequency"}
    assert camera.sight == tuple(getattr(camera, f.name) for f in fields(Camera) if f.name in names)
    assert Camera(noise_sim="authors", noise_a=0.1, frequency=1.0).sight == camera.sight
    assert Camera(max_range=7.0).sight != camera.sight and Camera(occlusion=False).sight != camera.sight


def test_measurement_reproducible(tank):
    camera = Camera()
    truth = np.linspace(15.0, 25.0, tank.n_facets)
    pose = _tank_poses()[0]
    a = camera.measure(tank, truth, pose, np.random.default_rng(42))
    b = camera.measure(tank, truth, pose, np.random.default_rng(42))
    c = camera.measure(tank, truth, pose, np.random.default_rng(43))
    assert isinstance(a, Measurement) and len(a) > 0
    np.testing.assert_array_equal(a.facets, camera.visible(tank, pose))
    for field in ("facets", "values", "variances"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    np.testing.assert_array_equal(a.facets, c.facets)
    assert not np.array_equal(a.values, c.values)
    with pytest.raises(TypeError, match="Generator"):
        camera.measure(tank, truth, pose, 42)
    with pytest.raises(ValueError, match="truth has shape"):
        camera.measure(tank, truth[:-1], pose, np.random.default_rng(0))


# ----------------------------------------------------------------------------------------------------
# Settings
# ----------------------------------------------------------------------------------------------------


def test_defaults():
    camera = Camera()
    assert (camera.pitch_deg, camera.fov_h_deg, camera.fov_v_deg) == (15.0, 60.0, 60.0)
    assert (camera.min_range, camera.max_range, camera.max_incidence_deg) == (2.0, 8.0, 70.0)
    assert (camera.frequency, camera.noise_a, camera.noise_b, camera.occlusion) == (0.2, 0.05, 0.2, True)
    assert camera.period == 5.0
    assert Camera(fov_h_deg=60) == camera  # ints are coerced, settings compare by value
    with pytest.raises(AttributeError):
        camera.max_range = 9.0  # frozen
    frame = camera.axes(np.array([0.0, 1.0]))
    assert frame.shape == (2, 3, 3)
    for f in frame:
        np.testing.assert_allclose(f @ f.T, np.eye(3), atol=1e-15)
        np.testing.assert_allclose(np.cross(f[0], f[1]), f[2], atol=1e-15)
    assert frame[0, 0, 2] < 0  # pitched down


@pytest.mark.parametrize("kwargs, message", [
    ({"fov_h_deg": 0}, r"fov_h_deg=0\.0, expected degrees in \(0, 180\)"),
    ({"fov_v_deg": 180}, r"fov_v_deg=180\.0, expected degrees in \(0, 180\)"),
    ({"fov_h_deg": -30}, r"fov_h_deg=-30\.0"),
    ({"min_range": 8.0}, r"min_range=8\.0 >= max_range=8\.0"),
    ({"min_range": 9.0, "max_range": 4.0}, r"min_range=9\.0 >= max_range=4\.0"),
    ({"min_range": -1.0}, r"min_range=-1\.0, expected a non-negative"),
    ({"max_incidence_deg": 0}, r"max_incidence_deg=0\.0, expected degrees in \(0, 90\]"),
    ({"max_incidence_deg": 95}, r"max_incidence_deg=95\.0"),
    ({"frequency": 0}, r"frequency=0\.0, expected a positive finite number in Hz"),
    ({"frequency": -0.2}, r"frequency=-0\.2"),
    ({"noise_a": -0.05}, r"noise_a=-0\.05, expected a positive"),
    ({"noise_b": -1}, r"noise_b=-1\.0, expected a positive"),
    ({"noise_a": 0}, r"noise_a=0\.0, expected a positive"),  # a zero noise variance: fusion rejects it
    ({"noise_b": 0}, r"noise_b=0\.0, expected a positive"),
    ({"pitch_deg": 120}, r"pitch_deg=120\.0, expected degrees in \[-90, 90\]"),
    ({"max_range": float("nan")}, r"max_range=nan, expected a finite"),
    ({"fov_h_deg": "60"}, r"fov_h_deg='60', expected a finite real number"),
    ({"occlusion": "yes"}, r"occlusion='yes', expected True or False"),
    ({"noise_sim": "code"}, r"^Camera: noise_sim='code', expected one of paper, authors$"),
    ({"noise_sim": None}, r"^Camera: noise_sim=None, expected one of paper, authors$"),
])
def test_bad_settings(kwargs, message):
    with pytest.raises(ValueError, match=message):
        Camera(**kwargs)
