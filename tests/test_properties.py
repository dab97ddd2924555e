"""Property tests (hypothesis): Kalman fusion never increases a variance and does not depend on the order
of fusions; camera visibility is invariant under rotating (about z) and translating the scene and the pose
together; trajectories pass through their waypoints, whatever the waypoints."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from ipp.map import GaussianMap
from ipp.scenes import Scene, cylinder_tank
from ipp.sensors import Camera
from ipp.trajectory import Limits, Trajectory, wrap_angle

FAST = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


# -- fusion ---------------------------------------------------------------------------------------------------

@st.composite
def maps_and_readings(draw, batches=1):
    """A random prior (F ≤ 12, possibly near-singular: rank-deficient plus a small jitter) and ``batches``
    readings: facets (repeats allowed), values and noise variances."""
    n = draw(st.integers(2, 12))
    rank = draw(st.integers(1, n))
    jitter = draw(st.sampled_from([1e-6, 1e-3, 1.0]))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    factor = rng.standard_normal((n, rank))
    cov = factor @ factor.T / rank + jitter * np.eye(n)
    mean = rng.standard_normal(n)
    readings = []
    for _ in range(batches):
        m = draw(st.integers(1, 2 * n))
        facets = rng.integers(0, n, m)
        noise = np.array(draw(st.lists(st.floats(1e-3, 10.0), min_size=m, max_size=m)))
        readings.append((facets, rng.standard_normal(m), noise))
    return GaussianMap(mean, cov), readings


def _scale(gmap: GaussianMap) -> float:
    return float(np.max(np.diagonal(gmap.cov)))


@FAST
@given(maps_and_readings(batches=3))
def test_fusion_never_increases_any_variance(case):
    gmap, readings = case
    scale = _scale(gmap)
    for facets, values, noise in readings:
        before = gmap.variance
        gmap.fuse(facets, values, noise)
        after = gmap.variance
        assert np.all(after <= before + 1e-12 * scale)
        assert np.all(after >= -1e-9 * scale)  # and stays a covariance
        assert np.array_equal(gmap.cov, gmap.cov.T)
        assert np.linalg.eigvalsh(gmap.cov)[0] >= -1e-9 * np.trace(gmap.cov)


@FAST
@given(maps_and_readings(batches=2), st.booleans())
def test_the_order_of_fusions_does_not_matter(case, covariance_only):
    gmap, ((f1, y1, r1), (f2, y2, r2)) = case
    first, second, together = gmap.copy(), gmap.copy(), gmap.copy()
    if covariance_only:  # what planning uses
        first.fuse_covariance(f1, r1), first.fuse_covariance(f2, r2)
        second.fuse_covariance(f2, r2), second.fuse_covariance(f1, r1)
        together.fuse_covariance(np.concatenate([f1, f2]), np.concatenate([r1, r2]))
    else:
        first.fuse(f1, y1, r1), first.fuse(f2, y2, r2)
        second.fuse(f2, y2, r2), second.fuse(f1, y1, r1)
        together.fuse(np.concatenate([f1, f2]), np.concatenate([y1, y2]), np.concatenate([r1, r2]))
    scale = _scale(gmap)
    mean_scale = max(1.0, float(np.abs(gmap.mean).max()), float(np.abs(np.concatenate([y1, y2])).max()))
    for other in (second, together):
        np.testing.assert_allclose(first.cov, other.cov, rtol=0, atol=1e-7 * scale)
        np.testing.assert_allclose(first.mean, other.mean, rtol=0, atol=1e-6 * mean_scale)


# -- visibility -----------------------------------------------------------------------------------------------

CAMERA = Camera()
MARGIN = 1e-6  # facets this close to a visibility bound (relative) may flip under round-off


@pytest.fixture(scope="module")
def tank():
    return cylinder_tank(facets=300)


def _moved(scene: Scene, angle: float, shift: np.ndarray) -> Scene:
    c, s = math.cos(angle), math.sin(angle)
    rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return Scene(name="moved", vertices=scene.vertices @ rotation.T + shift, faces=scene.faces, mapped=scene.mapped,
                 box=scene.box + shift, watertight=scene.watertight)


def _marginal(scene: Scene, pose: np.ndarray) -> np.ndarray:
    """Facets within MARGIN of a bound of conditions i-iii seen from ``pose`` (where round-off decides)."""
    axes = CAMERA.axes(pose[3])  # forward, left, up
    ray = scene.centers - pose[:3]
    distance = np.linalg.norm(ray, axis=1)
    depth, lateral, vertical = ray @ axes[0], ray @ axes[1], ray @ axes[2]
    horizontal = np.degrees(np.abs(np.arctan2(lateral, depth)))
    elevation = np.degrees(np.abs(np.arctan2(vertical, depth)))
    cos_incidence = np.clip(-np.einsum("ij,ij->i", scene.normals, ray) / np.maximum(distance, 1e-300), -1, 1)
    incidence = np.degrees(np.arccos(cos_incidence))
    near = lambda value, bound: np.abs(value - bound) <= MARGIN * max(abs(bound), 1.0)  # noqa: E731
    return (near(horizontal, CAMERA.fov_h_deg / 2) | near(elevation, CAMERA.fov_v_deg / 2)
            | near(distance, CAMERA.min_range) | near(distance, CAMERA.max_range)
            | near(incidence, CAMERA.max_incidence_deg) | near(depth, 0.0))


@FAST
@given(angle=st.floats(-math.pi, math.pi), shift=st.tuples(*[st.floats(-50.0, 50.0)] * 3),
       radius=st.floats(7.0, 13.0), azimuth=st.floats(-math.pi, math.pi), height=st.floats(1.0, 24.0),
       yaw_offset=st.floats(-1.0, 1.0), occlusion=st.booleans())
def test_visibility_is_invariant_under_moving_the_scene_and_the_pose_together(tank, angle, shift, radius, azimuth,
                                                                             height, yaw_offset, occlusion):
    camera = Camera(occlusion=occlusion)
    # a pose around the tank, looking roughly at it (so that it sees something)
    pose = np.array([radius * math.cos(azimuth), radius * math.sin(azimuth), height, azimuth + math.pi + yaw_offset])
    seen = camera.visible(tank, pose)
    moved = _moved(tank, angle, np.array(shift))
    c, s = math.cos(angle), math.sin(angle)
    moved_pose = np.array([c * pose[0] - s * pose[1] + shift[0], s * pose[0] + c * pose[1] + shift[1],
                           pose[2] + shift[2], pose[3] + angle])
    seen_moved = camera.visible(moved, moved_pose)
    differ = np.setxor1d(seen, seen_moved)
    marginal = _marginal(tank, pose)
    assert np.all(marginal[differ]), f"facets {differ[~marginal[differ]]} flipped"
    assume(len(seen) > 0)  # count only the examples that see something


# -- trajectories ---------------------------------------------------------------------------------------------

@st.composite
def waypoint_sets(draw):
    n = draw(st.integers(2, 6))
    position = st.tuples(st.floats(-30.0, 30.0), st.floats(-30.0, 30.0), st.floats(0.0, 30.0))
    points = np.array(draw(st.lists(position, min_size=n, max_size=n)))
    gaps = np.linalg.norm(np.diff(points, axis=0), axis=1)
    assume(np.all(gaps > 0.05))  # distinct consecutive waypoints
    yaws = np.array(draw(st.lists(st.floats(-math.pi, math.pi), min_size=n, max_size=n)))
    return np.column_stack([points, yaws])


@FAST
@given(waypoint_sets(), st.sampled_from([4, 2]), st.sampled_from(["authors", "ramp"]), st.booleans())
def test_trajectories_pass_through_their_waypoints(waypoints, derivative, rule, enforce_limits):
    trajectory = Trajectory.through(waypoints, Limits(), derivative=derivative, rule=rule,
                                    enforce_limits=enforce_limits)
    assert len(trajectory.times) == len(waypoints) and trajectory.times[0] == 0.0
    at = trajectory.sample(trajectory.times)
    span = max(1.0, float(np.abs(waypoints[:, :3]).max()))
    np.testing.assert_allclose(at.position, waypoints[:, :3], rtol=0, atol=1e-6 * span)
    np.testing.assert_allclose(wrap_angle(at.yaw - waypoints[:, 3]), 0.0, atol=1e-6)
    np.testing.assert_allclose(at.velocity[[0, -1]], 0.0, atol=1e-6 * span)  # at rest at both ends
    assert np.all(np.diff(trajectory.times) > 0)
