"""Scenes: the tank's mesh quality and the user-mesh loader's checks."""

import numpy as np
import pytest
import trimesh

from ipp.scenes import MAX_FACETS, SceneError, airliner, cylinder_tank, from_file


def aspect_ratios(scene):
    """Longest edge over the shortest altitude, divided by that of an equilateral triangle (=1 best)."""
    tri = scene.vertices[scene.faces]
    edges = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2)
    altitude = 2 * scene.areas / edges.max(axis=1)
    return edges.max(axis=1) / altitude / (2 / np.sqrt(3))


@pytest.mark.parametrize("target", [400, 1000, 2190, 4000, 200_000])
def test_tank_facet_count_within_ten_percent(target):
    assert abs(cylinder_tank(facets=target).n_facets - target) <= 0.1 * target


def test_tank_is_closed_outward_and_sits_on_the_ground(tank):
    mesh = tank.mesh
    assert mesh.is_watertight and mesh.is_winding_consistent and tank.watertight
    dome_volume = np.pi * 1.2 / 6 * (3 * 36 + 1.2**2)
    assert mesh.volume == pytest.approx(np.pi * 36 * 20 + dome_volume, rel=0.02)  # positive: outward
    assert tank.vertices[:, 2].min() == 0.0
    assert tank.vertices[:, 2].max() == pytest.approx(21.2, abs=1e-9)
    # Every normal points away from the axis on the side, down on the bottom, up on the dome.
    radial = np.einsum("ij,ij->i", tank.normals[:, :2], tank.centers[:, :2])
    side = (tank.centers[:, 2] > 1e-6) & (tank.centers[:, 2] < 20 - 1e-6) & (np.abs(tank.normals[:, 2]) < 0.1)
    assert (radial[side] > 0).all()
    assert (tank.normals[tank.centers[:, 2] > 20, 2] > 0).all()
    np.testing.assert_allclose(np.linalg.norm(tank.normals, axis=1), 1.0, atol=1e-12)


def test_tank_triangles_are_near_equilateral(tank):
    ratios = aspect_ratios(tank)
    angles = np.degrees(trimesh.triangles.angles(tank.vertices[tank.faces]))
    print(f"tank: {tank.n_facets} facets, worst aspect ratio {ratios.max():.3f}, "
          f"angles {angles.min():.1f}..{angles.max():.1f} deg, area max/min {tank.areas.max() / tank.areas.min():.2f}")
    assert ratios.max() < 2.0  # 1 is equilateral; a long cap fan would be > 5
    assert angles.min() > 35


def test_tank_bottom_is_unmapped_and_box_is_the_papers(tank):
    bottom = tank.centers[:, 2] < 1e-9
    assert bottom.any()
    np.testing.assert_array_equal(tank.mapped, ~bottom)
    np.testing.assert_allclose(tank.box, [[-14, -14, 2], [14, 14, 30]], atol=1e-12)
    assert tank.areas.sum() == pytest.approx(2 * np.pi * 6 * 20 + np.pi * 36 + np.pi * (36 + 1.44), rel=0.01)


def test_scene_key_is_content_hash():
    assert cylinder_tank(facets=400).key == cylinder_tank(facets=400).key
    assert cylinder_tank(facets=400).key != cylinder_tank(facets=500).key


def test_geometry_key_ignores_the_mapped_mask_and_the_box():
    from dataclasses import replace

    from ipp.cache import content_hash

    tank = cylinder_tank(facets=400)
    other = replace(tank, mapped=~tank.mapped, box=tank.box + 1.0)
    assert other.geometry_key == tank.geometry_key == content_hash(tank.vertices, tank.faces)
    assert other.key != tank.key  # what also depends on the mapped facets (library, yaw table) sees the change
    assert cylinder_tank(facets=500).geometry_key != tank.geometry_key


def test_flight_box_margin_is_the_cameras_range():
    """The box grows by ``margin`` (the sweep passes ``sensor.max_range``): the tank's walls sit ``margin``
    inside the box, its top ``margin`` + 0.8 m above the dome (the paper's 30 m at 8 m)."""
    tank = cylinder_tank(facets=400, margin=5.0)
    np.testing.assert_allclose(tank.box, [[-11, -11, 2], [11, 11, 21.2 + 5.8]], atol=1e-12)
    np.testing.assert_allclose(cylinder_tank(facets=400).box, [[-14, -14, 2], [14, 14, 30]], atol=1e-12)


def test_file_scene_box_grows_by_the_margin(tmp_path):
    path = tmp_path / "box.stl"
    trimesh.creation.box(extents=[2.0, 4.0, 6.0]).apply_translation([0, 0, 3.0]).export(path)
    for margin in (8.0, 3.5):
        scene = from_file(path, margin=margin)
        np.testing.assert_allclose(scene.box, [[-1 - margin, -2 - margin, 2.0], [1 + margin, 2 + margin, 6 + margin]],
                                   atol=1e-12)


@pytest.mark.parametrize("margin", [0.0, -1.0, float("nan"), float("inf"), "far", True])
def test_bad_margin_is_named(margin, tmp_path):
    with pytest.raises(SceneError, match=r"cylinder_tank: margin=.*expected the camera's maximal range"):
        cylinder_tank(facets=400, margin=margin)


def test_the_sweep_builds_the_scene_with_the_cameras_range(tmp_path, monkeypatch):
    """``sensor.max_range=6`` gives a flight box 6 m beyond the tank, in a real trial of the sweep."""
    from hydra import compose, initialize_config_module

    import ipp.scenes as scenes
    from ipp import sweep

    built = []
    real = scenes.cylinder_tank

    def spy(**kwargs):
        built.append(real(**kwargs))
        raise RuntimeError("stop after the scene: this test is about its box")

    monkeypatch.setattr(scenes, "cylinder_tank", spy)
    with initialize_config_module(config_module="ipp.conf", version_base="1.3"):
        cfg = compose(config_name="config", overrides=["scene.facets=400", "sensor.max_range=6.0",
                                                       f"results_dir={tmp_path}", f"cache_dir={tmp_path / 'cache'}"])
    outcome = sweep.run_trial(cfg)
    assert getattr(outcome, "status", outcome) == "failed"  # the spy stopped it, as intended
    assert len(built) == 1
    np.testing.assert_allclose(built[0].box[1, :2], [6.0 + 6.0, 6.0 + 6.0], atol=1e-12)


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"radius": 0}, "radius=0, expected a positive length"),
    ({"dome_height": 7}, "dome_height=7, expected less than radius"),
    ({"facets": 50}, "facets=50, expected an integer in 100"),
])
def test_tank_bad_arguments(kwargs, message):
    with pytest.raises(SceneError, match=message):
        cylinder_tank(**kwargs)


def test_airliner_scene_is_closed_with_its_underside_unmapped():
    scene = airliner()
    assert abs(scene.n_facets - 3616) <= 0.1 * 3616 and scene.watertight
    extent = np.ptp(scene.vertices, axis=0)
    np.testing.assert_allclose(extent, [70.7, 64.0, 16.0], rtol=0.05)
    assert (scene.normals[~scene.mapped, 2] < -0.5).all() and (scene.normals[scene.mapped, 2] > -0.9).all()
    assert 0.5 < scene.mapped.mean() < 0.9
    np.testing.assert_allclose(scene.box[0, 2], 2.0)
    assert (scene.box[0] < scene.vertices.min(axis=0) - [7.9, 7.9, -1]).all()
    assert (scene.box[1] > scene.vertices.max(axis=0) + 7.9).all()


# -- from_file ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("suffix", ["stl", "obj", "ply"])
def test_from_file_round_trip_merges_vertices_and_fixes_winding(tmp_path, suffix):
    box = trimesh.creation.box((2.0, 3.0, 4.0))
    box.invert()  # inward winding: the loader must turn it outward
    soup = trimesh.Trimesh(box.vertices[box.faces].reshape(-1, 3), np.arange(36).reshape(12, 3), process=False)
    path = tmp_path / f"part.{suffix}"
    soup.export(path)
    scene = from_file(path, scale=1000.0, unmapped_below=-1999.0)
    assert scene.n_facets == 12 and len(scene.vertices) == 8  # duplicates merged
    assert scene.watertight and scene.mesh.volume == pytest.approx(24e9, rel=1e-9)  # outward, scaled
    assert scene.mapped.sum() == 10  # the two bottom triangles lie below z = -1999
    np.testing.assert_allclose(scene.box, [[-1008, -1508, -1998], [1008, 1508, 2008]])
    assert scene.name == "part"


def test_from_file_open_mesh_warns(tmp_path):
    box = trimesh.creation.box()
    box.update_faces(np.arange(10))
    box.export(tmp_path / "open.stl")
    with pytest.warns(UserWarning, match="is not watertight"):
        scene = from_file(tmp_path / "open.stl")
    assert not scene.watertight


def test_from_file_drops_a_minority_of_degenerate_faces(tmp_path):
    box = trimesh.creation.box()
    faces = np.vstack([box.faces, [[0, 0, 1]]])
    (tmp_path / "d.obj").write_text("".join(f"v {x} {y} {z}\n" for x, y, z in box.vertices)
                                    + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in faces))
    assert from_file(tmp_path / "d.obj").n_facets == 12


def write_bytes(path, data):
    path.write_bytes(data)
    return path


def write_obj(path, vertices, faces):
    path.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in vertices)
                    + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in faces))
    return path


@pytest.mark.parametrize(("make", "message"), [
    (lambda d: d / "missing.stl", "does not exist"),
    (lambda d: write_bytes(d / "empty.stl", b""), "could not be read|has no faces"),
    (lambda d: write_bytes(d / "junk.stl", bytes(range(256)) * 7), "could not be read|has no faces"),
    (lambda d: write_bytes(d / "text.obj", b"hello world\n"), "has no faces"),
    (lambda d: write_obj(d / "nan.obj", [[0, 0, 0], [1, 0, 0], [np.nan, 1, 0]], [[0, 1, 2]]),
     "1 vertices with NaN/inf"),
    (lambda d: write_obj(d / "flat.obj", [[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]], [[0, 1, 2], [1, 2, 3]]),
     "2 of 2 faces are degenerate"),
])
def test_from_file_bad_input(tmp_path, make, message):
    with pytest.raises(SceneError, match=message):
        from_file(make(tmp_path))


def test_from_file_takes_more_than_the_dense_limit_and_rejects_beyond_the_sanity_cap(tmp_path, monkeypatch):
    """Scenes accept far more than the dense map's ~20k facets (``map=lowrank`` takes them); only the scenes'
    sanity cap (2M) refuses, in one line naming the count (checked with the cap lowered: no 2M-facet file)."""
    import ipp.scenes as scenes

    assert MAX_FACETS >= 2_000_000
    sphere = trimesh.creation.icosphere(subdivisions=6)  # 81920 faces: 4x the old dense-only limit
    sphere.export(tmp_path / "big.stl")
    assert from_file(tmp_path / "big.stl").n_facets == 81920
    monkeypatch.setattr(scenes, "MAX_FACETS", 50_000)
    with pytest.raises(SceneError, match="81920 facets, expected at most 50000 .the scenes' sanity cap"):
        from_file(tmp_path / "big.stl")


@pytest.mark.parametrize("facets", [99, 2_000_001, 2190.5, True])
def test_tank_rejects_facet_counts_out_of_range(facets):
    with pytest.raises(SceneError, match=f"facets={facets!r}, expected an integer in 100..2000000"):
        cylinder_tank(facets=facets)


def test_tank_facet_count_without_building_equals_the_built_mesh():
    """cylinder_tank scans edge lengths by counting faces (ipp._tank.tank_face_count) instead of building 41
    meshes."""
    from ipp._tank import tank_face_count, tank_mesh

    for edge in np.geomspace(0.3, 4.0, 12):
        assert len(tank_mesh(6.0, 20.0, 1.2, edge).faces) == tank_face_count(6.0, 20.0, edge)


def test_from_file_rejects_bad_scale(tmp_path):
    trimesh.creation.box().export(tmp_path / "b.stl")
    with pytest.raises(SceneError, match="scale=-1.0, expected a positive factor"):
        from_file(tmp_path / "b.stl", scale=-1.0)


# -- start pose and ring lattices (issue 13: the authors' protocol on any mesh) ------------------------------

def test_tank_keeps_the_authors_two_rings_and_start(tank):
    lattice, coverage = tank.info["lattice"], tank.info["coverage_lattice"]
    assert lattice == {"center": (0.0, 0.0), "radius": 10.0, "n_azimuths": 8,
                       "heights": pytest.approx((4.0, 8.0, 12.0, 16.0, 20.0, 24.0), abs=1e-12)}
    assert coverage == {"center": (0.0, 0.0), "radius": 10.0, "n_azimuths": 8,
                        "heights": pytest.approx((6.0, 12.0, 18.0, 24.0), abs=1e-12)}
    np.testing.assert_allclose(tank.start, [-10 * np.sqrt(0.5), -10 * np.sqrt(0.5), 4.0, np.pi / 4])


def test_start_overrides_the_tank_and_airliner_default():
    tank = cylinder_tank(facets=400, start=[10, 0, 5, np.pi])
    np.testing.assert_array_equal(tank.start, [10.0, 0.0, 5.0, np.pi])
    plane = airliner(facets=1200, start=[0.0, -40.0, 5.0, 0.5])
    np.testing.assert_array_equal(plane.start, [0.0, -40.0, 5.0, 0.5])
    assert not np.array_equal(airliner(facets=1200).start, plane.start)


def _stl(tmp_path):
    path = tmp_path / "block.stl"
    trimesh.creation.box(extents=[4.0, 4.0, 10.0]).apply_translation([0, 0, 5.0]).export(path)
    return path  # box: x, y in [-10, 10], z in [2, 18] at the default 8 m margin


RING = {"center": [0.5, -0.5], "radius": 5, "azimuths": 6, "heights": [3, 9.5]}


def test_file_scene_takes_a_start_and_a_ring_lattice(tmp_path):
    scene = from_file(_stl(tmp_path), start=[-6, -6, 3, 0.785], lattice=RING)
    np.testing.assert_array_equal(scene.start, [-6.0, -6.0, 3.0, 0.785])
    want = {"center": (0.5, -0.5), "radius": 5.0, "n_azimuths": 6, "heights": (3.0, 9.5)}
    assert scene.info["lattice"] == want and scene.info["coverage_lattice"] == want  # coverage defaults to it
    other = from_file(_stl(tmp_path), lattice=RING, coverage_lattice={**RING, "heights": [6]})
    assert other.info["lattice"] == want and other.info["coverage_lattice"]["heights"] == (6.0,)
    plain = from_file(_stl(tmp_path))
    assert plain.start is None and "lattice" not in plain.info and "coverage_lattice" not in plain.info


def test_file_scene_lattice_and_start_from_hydra_overrides(tmp_path):
    """As a user writes them: ``scene.start=[...] scene.lattice={center: [...], ...}``."""
    from hydra import compose, initialize_config_module

    from ipp.config import build_scene

    path = _stl(tmp_path)
    with initialize_config_module(config_module="ipp.conf", version_base="1.3"):
        cfg = compose(config_name="config", overrides=[
            "scene=file", f"scene.path={path}", "scene.start=[-6,-6,3,0.785]",
            "scene.lattice={center: [0.5, -0.5], radius: 5, azimuths: 6, heights: [3, 9.5]}"])
    scene = build_scene(cfg)
    np.testing.assert_array_equal(scene.start, [-6.0, -6.0, 3.0, 0.785])
    assert scene.info["lattice"] == {"center": (0.5, -0.5), "radius": 5.0, "n_azimuths": 6, "heights": (3.0, 9.5)}


@pytest.mark.parametrize(("start", "message"), [
    ([1, 2, 3], r"start=\[1, 2, 3\], expected \[x, y, z, yaw\]: 4 finite numbers"),
    ([1, 2, 3, float("nan")], r"start=\[1, 2, 3, nan\], expected \[x, y, z, yaw\]"),
    ("front", r"start='front', expected \[x, y, z, yaw\]"),
    ([0, 0, 1, 0], r"start=\[0.0, 0.0, 1.0, 0.0\], expected a position inside the flight box"),
    ([15, 0, 5, 0], r"start=\[15.0, 0.0, 5.0, 0.0\], expected a position inside the flight box"),
])
def test_bad_start_is_named(tmp_path, start, message):
    with pytest.raises(SceneError, match="^from_file: " + message):
        from_file(_stl(tmp_path), start=start)
    with pytest.raises(SceneError, match="^cylinder_tank: start="):
        cylinder_tank(facets=400, start=start)


@pytest.mark.parametrize(("change", "message"), [
    ({"center": None}, r"lattice has missing center, expected \{center: \[x, y\], radius"),
    ({"pitch": 3}, r"lattice has unknown pitch, expected \{center"),
    ({"radius": 0}, r"lattice radius=0, expected a positive length in m"),
    ({"radius": -2.0}, r"lattice radius=-2.0, expected a positive length"),
    ({"radius": "far"}, r"lattice radius='far', expected a positive length"),
    ({"azimuths": 0}, r"lattice azimuths=0, expected a positive integer"),
    ({"azimuths": 2.5}, r"lattice azimuths=2.5, expected a positive integer"),
    ({"heights": []}, r"lattice heights=\[\], expected a non-empty list of finite heights"),
    ({"heights": [3, float("inf")]}, r"lattice heights=\[3, inf\], expected a non-empty list"),
    ({"center": [0, 0, 0]}, r"lattice center=\[0, 0, 0\], expected \[x, y\], 2 finite numbers"),
    ({"heights": [3, 20]}, r"lattice position \[5.5, -0.5, 20.0\] \(6 of 12\) is outside the flight box"),
    ({"radius": 12}, r"lattice position .* is outside the flight box"),
])
def test_bad_lattice_is_named(tmp_path, change, message):
    lattice = {key: value for key, value in {**RING, **change}.items() if value is not None}
    with pytest.raises(SceneError, match="^from_file: " + message):
        from_file(_stl(tmp_path), lattice=lattice)


def test_a_lattice_must_be_a_mapping(tmp_path):
    with pytest.raises(SceneError, match=r"^from_file: coverage_lattice=\[10, 8\], expected \{center"):
        from_file(_stl(tmp_path), coverage_lattice=[10, 8])


def test_large_airliners_are_read_back_from_the_cache(tmp_path, monkeypatch):
    """Above AIRLINER_CACHE_FACETS the recipe runs once per (arguments, recipe source): the second scene has the
    same arrays without rebuilding (checked with the threshold lowered to keep the build at ~1 s)."""
    import ipp._airliner
    import ipp.scenes as scenes

    monkeypatch.setenv("IPP_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(scenes, "AIRLINER_CACHE_FACETS", 1000)
    first = airliner(facets=1200)
    assert len(list((tmp_path / "airliner-mesh").glob("*.npz"))) == 1

    def fail(**_keywords):
        raise AssertionError("rebuilt although cached")

    monkeypatch.setattr(ipp._airliner, "airliner_mesh", fail)
    second = airliner(facets=1200)
    assert np.array_equal(first.vertices, second.vertices) and np.array_equal(first.faces, second.faces)
    assert np.array_equal(first.mapped, second.mapped) and second.watertight
    np.testing.assert_array_equal(first.box, second.box)
    with pytest.raises(AssertionError, match="rebuilt"):
        airliner(facets=1300)  # other arguments: another entry
    with pytest.raises(SceneError, match="airliner: facets=2000001, expected an integer of at most 2000000"):
        airliner(facets=2_000_001)


def test_the_airliner_mesh_cache_is_cache_dir(tmp_path, monkeypatch):
    """Issue 24 item 5: scene=airliner above the caching threshold (lowered here to 1000 facets, so a 2000-facet
    airliner is cached) stores its mesh in ``cache_dir``, not in ``$IPP_CACHE_DIR``; the cached mesh is the
    recipe's exactly, and ``cache_dir`` does not enter the config hash."""
    from hydra import compose, initialize_config_module

    import ipp.scenes as scenes
    from ipp import _airliner
    from ipp.cache import code_modules
    from ipp.config import build_scene
    from ipp.sweep import config_hash

    monkeypatch.setattr(scenes, "AIRLINER_CACHE_FACETS", 1000)
    monkeypatch.setenv("IPP_CACHE_DIR", str(tmp_path / "default"))

    def composed(cache):
        with initialize_config_module(config_module="ipp.conf", version_base="1.3"):
            return compose(config_name="config", overrides=["scene=airliner", "scene.facets=2000",
                                                            f"cache_dir={cache}"])

    cfg = composed(tmp_path / "chosen")
    for _ in range(2):  # built, then read back from the entry
        scene = build_scene(cfg)
        assert len(list((tmp_path / "chosen" / "airliner-mesh").glob("*.npz"))) == 1
        assert not (tmp_path / "default").exists()
        mesh, mapped = _airliner.airliner_mesh(facets=2000)
        np.testing.assert_array_equal(scene.vertices, mesh.vertices)
        np.testing.assert_array_equal(scene.faces, mesh.faces)
        np.testing.assert_array_equal(scene.mapped, mapped)
    assert config_hash(cfg) == config_hash(composed(tmp_path / "elsewhere"))
    # the entry's key holds the recipe's code: ipp._airliner and the clean-up it imports (ipp._cleanup)
    assert {"ipp._airliner", "ipp._cleanup"} <= set(code_modules("ipp._airliner"))
