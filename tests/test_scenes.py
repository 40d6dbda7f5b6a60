"""Mesh loading (every format, archives, multi-object scenes, errors) and the built-in scenes."""

from __future__ import annotations

import zipfile

import numpy as np
import pytest
import trimesh

from ibao_cl import scenes
from ibao_cl.gbuffer import render_gbuffer


def two_parts() -> trimesh.Trimesh:
    """A box and a sphere, apart: 12 + 80 triangles."""
    box = trimesh.creation.box(extents=(1.0, 2.0, 3.0))
    sphere = trimesh.creation.icosphere(subdivisions=1, radius=0.5).apply_translation((3.0, 0.0, 0.0))
    return trimesh.util.concatenate([box, sphere])


def assert_same_surface(loaded: trimesh.Trimesh, expected: trimesh.Trimesh) -> None:
    assert isinstance(loaded, trimesh.Trimesh)
    assert len(loaded.faces) == len(expected.faces)
    np.testing.assert_allclose(loaded.bounds, expected.bounds, atol=1e-6)
    np.testing.assert_allclose(loaded.area, expected.area, rtol=1e-6)


# --------------------------------------------------------------------------- formats


@pytest.mark.parametrize("ext", ["obj", "ply", "stl", "off", "glb"])
def test_each_format_round_trips(tmp_path, ext):
    mesh = two_parts()
    path = tmp_path / f"mesh.{ext}"
    data = mesh.export(file_type=ext)
    path.write_bytes(data.encode() if isinstance(data, str) else data)
    assert_same_surface(scenes.load(path), mesh)


def test_ascii_stl_and_string_path(tmp_path):
    mesh = two_parts()
    path = tmp_path / "mesh.stl"
    path.write_text(mesh.export(file_type="stl_ascii"))
    assert_same_surface(scenes.load(str(path)), mesh)


def test_gltf_with_external_buffer(tmp_path):
    mesh = two_parts()
    for name, data in mesh.export(file_type="gltf").items():
        (tmp_path / name).write_bytes(data)
    assert_same_surface(scenes.load(tmp_path / "model.gltf"), mesh)


def test_obj_material_library_is_ignored(tmp_path):
    path = tmp_path / "quad.obj"
    path.write_text(
        "mtllib missing.mtl\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nusemtl stone\nf 1 2 3\nf 1 3 4\n"
    )
    mesh = scenes.load(path)
    assert len(mesh.faces) == 2
    assert mesh.area == pytest.approx(1.0)


@pytest.mark.parametrize("encoding", ["latin-1", "cp1252"])
def test_obj_that_is_not_utf8(tmp_path, encoding):
    path = tmp_path / "église.obj"
    text = (
        "# Façade de l'église, modélisée à Montréal\n"
        "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nusemtl pierre_été\nf 1 2 3\nf 1 3 4\n"
    )
    path.write_bytes(text.encode(encoding))
    assert b"\xe9" in path.read_bytes()  # 'é' as one byte: not valid UTF-8
    mesh = scenes.load(path)
    assert len(mesh.faces) == 2
    assert mesh.area == pytest.approx(1.0)


def test_multi_object_glb_is_flattened_in_world_space(tmp_path):
    box = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    column = trimesh.creation.cylinder(radius=0.25, height=2.0, sections=16)
    move = trimesh.transformations.translation_matrix((5.0, 0.0, 0.0))
    turn = trimesh.transformations.rotation_matrix(np.pi / 2, (1, 0, 0), point=(0, 0, 0))
    place = trimesh.transformations.translation_matrix((0.0, 0.0, -4.0)) @ turn
    scene = trimesh.Scene()
    scene.add_geometry(box, node_name="box", transform=move)
    scene.add_geometry(column, node_name="column", transform=place)
    scene.add_geometry(box, node_name="box_again", geom_name="box", transform=np.eye(4))  # instanced twice
    path = tmp_path / "scene.glb"
    path.write_bytes(scene.export(file_type="glb"))

    expected = trimesh.util.concatenate(
        [box.copy().apply_transform(move), column.copy().apply_transform(place), box.copy()]
    )
    assert_same_surface(scenes.load(path), expected)


def test_zip_holding_one_mesh(tmp_path):
    mesh = two_parts()
    path = tmp_path / "mesh.zip"
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("folder/mesh.obj", mesh.export(file_type="obj"))
        archive.writestr("folder/mesh.mtl", "newmtl unused\n")
        archive.writestr("README.txt", "not a mesh")
    assert_same_surface(scenes.load(path), mesh)


def test_zip_holding_gltf_and_its_buffer(tmp_path):
    mesh = two_parts()
    path = tmp_path / "gltf.zip"
    with zipfile.ZipFile(path, "w") as archive:
        for name, data in mesh.export(file_type="gltf").items():
            archive.writestr(f"model/{name}", data)
    assert_same_surface(scenes.load(path), mesh)


# --------------------------------------------------------------------------- errors


def test_missing_file(tmp_path):
    path = tmp_path / "nowhere.obj"
    with pytest.raises(FileNotFoundError, match="nowhere.obj"):
        scenes.load(path)


@pytest.mark.parametrize("name", ["mesh.xyz3", "mesh", "mesh.png"])
def test_unknown_format(tmp_path, name):
    path = tmp_path / name
    path.write_bytes(b"whatever")
    with pytest.raises(ValueError, match="unknown format") as error:
        scenes.load(path)
    assert name in str(error.value)


def test_file_without_triangles(tmp_path):
    path = tmp_path / "points.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    with pytest.raises(ValueError, match="no triangles") as error:
        scenes.load(path)
    assert "points.obj" in str(error.value)


def test_point_cloud_ply_has_no_triangles(tmp_path):
    path = tmp_path / "cloud.ply"
    path.write_bytes(trimesh.PointCloud(np.random.default_rng(0).random((10, 3))).export(file_type="ply"))
    with pytest.raises(ValueError, match="no triangles"):
        scenes.load(path)


def test_corrupt_file(tmp_path):
    path = tmp_path / "broken.glb"
    path.write_bytes(b"glTF\x02\x00\x00\x00garbage")
    with pytest.raises(ValueError, match="broken.glb"):
        scenes.load(path)


def test_zip_errors(tmp_path):
    empty = tmp_path / "empty.zip"
    with zipfile.ZipFile(empty, "w") as archive:
        archive.writestr("notes.txt", "nothing here")
    with pytest.raises(ValueError, match="exactly one mesh.*none"):
        scenes.load(empty)

    two = tmp_path / "two.zip"
    with zipfile.ZipFile(two, "w") as archive:
        archive.writestr("a.stl", two_parts().export(file_type="stl"))
        archive.writestr("b.stl", two_parts().export(file_type="stl"))
    with pytest.raises(ValueError, match="a.stl, b.stl"):
        scenes.load(two)

    bad = tmp_path / "bad.zip"
    bad.write_bytes(b"PK not really")
    with pytest.raises(ValueError, match="bad.zip"):
        scenes.load(bad)


# --------------------------------------------------------------------------- built-in scenes


def test_names_and_unknown_scene():
    assert scenes.names() == ["nave", "spheres", "crease", "stairs"]  # the scenes the README documents
    with pytest.raises(ValueError, match="nave, spheres, crease, stairs"):
        scenes.builtin("sibenik")


@pytest.mark.parametrize("name", scenes.names())
def test_builtin_scene_is_well_formed(name):
    scene = scenes.builtin(name)
    assert scene.name == name
    assert isinstance(scene.mesh, trimesh.Trimesh) and len(scene.mesh.faces) > 0
    assert np.isfinite(scene.mesh.vertices).all()
    assert 0 < scene.radius < scene.size / 4
    assert 0 < scene.fov_y_deg < 180
    assert len(scene.path) >= 2
    for pose in [scene.pose, *scene.path]:
        assert pose.shape == (4, 4)
        np.testing.assert_allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-12)  # rigid
        np.testing.assert_array_equal(pose[3], (0, 0, 0, 1))
    camera = scene.camera(32, 18)
    assert camera.shape == (18, 32)
    # the default view and every pose of the path look at geometry, within a few radii
    from ibao_cl.gbuffer import render_gbuffer

    for pose in [scene.pose, scene.path[0], scene.path[-1]]:
        depth = render_gbuffer(scene.mesh, camera, pose).depth
        hit = np.isfinite(depth)
        assert hit.mean() > 0.5 and np.median(depth[hit]) < scene.size


@pytest.mark.parametrize("name", scenes.names())
def test_builtin_scene_is_deterministic(name):
    a, b = scenes.builtin(name), scenes.builtin(name)
    assert a.mesh is not b.mesh
    np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)
    np.testing.assert_array_equal(a.mesh.faces, b.mesh.faces)
    np.testing.assert_array_equal(np.array(a.path), np.array(b.path))


def test_nave_size_and_path():
    nave = scenes.builtin("nave")
    assert len(nave.mesh.faces) < 150_000
    assert 24 <= len(nave.path) <= 32
    eyes = np.array([np.linalg.inv(pose)[:3, 3] for pose in nave.path])
    xc, zc = scenes.NAVE_TARGET_COLUMN
    gap = np.hypot(eyes[:, 0] - xc, eyes[:, 2] - zc) - scenes.NAVE_SHAFT_RADIUS
    assert gap[0] > 10.0  # starts at the far end ...
    assert np.all(np.diff(gap) < 0)  # ... flies toward the column ...
    assert 0 < gap[-1] <= 0.1  # ... until it nearly touches it


def test_nave_is_a_closed_interior_with_a_wide_depth_range():
    nave = scenes.builtin("nave")
    camera = nave.camera(64, 36)
    for pose in (nave.pose, nave.path[0], nave.path[-1]):
        gbuffer = render_gbuffer(nave.mesh, camera, pose)
        assert gbuffer.mask.all()  # every ray meets a wall, vault or floor
    far = render_gbuffer(nave.mesh, camera, nave.pose).depth
    assert far.max() > 20.0 and far.min() < 5.0
    near = render_gbuffer(nave.mesh, camera, nave.path[-1]).depth
    assert near.min() < 0.1


def test_spheres_rest_on_the_ground():
    scene = scenes.builtin("spheres")
    for x, y, z, r in scenes.SPHERES:
        assert y == pytest.approx(r)  # centre at its radius above y = 0
    assert scene.mesh.bounds[0][1] == pytest.approx(-0.2)


def test_crease_has_a_floor_and_a_wall_at_right_angles():
    mesh = scenes.builtin("crease").mesh
    normals = np.unique(np.round(mesh.face_normals, 12), axis=0)
    assert {(0.0, 1.0, 0.0), (1.0, 0.0, 0.0)} <= {tuple(n) for n in normals}


# --------------------------------------------------------------------------- scenes of mesh files


def _view_up(pose) -> np.ndarray:
    """The world direction a view matrix shows as +y on screen."""
    return np.asarray(pose)[1, :3]


def test_from_mesh_keeps_the_given_up_along_its_whole_path():
    """A z-up mesh: with up=(0, 0, 1) every pose shows world +z upward on screen (the default shows +y)."""
    mesh = trimesh.creation.box(extents=(4.0, 4.0, 1.0))
    eye, target = (6.0, -5.0, 2.0), (0.0, 0.0, 0.5)
    z_up = scenes.from_mesh(mesh, eye=eye, target=target, up=(0.0, 0.0, 1.0), frames=5)
    y_up = scenes.from_mesh(mesh, eye=eye, target=target, frames=5)
    assert len(z_up.path) == 5
    for pose in [z_up.pose, *z_up.path]:
        up = _view_up(pose)
        assert up[2] > 0.9  # world +z points up on screen
        right = np.asarray(pose)[0, :3]
        assert abs(right[2]) < 1e-12  # the horizon is level: screen right has no world-z component
    for pose in [y_up.pose, *y_up.path]:
        assert abs(np.asarray(pose)[0, 1]) < 1e-12  # the default keeps world +y's horizon level
    np.testing.assert_allclose(np.linalg.inv(z_up.pose)[:3, 3], eye)  # the first pose is at the eye
    with pytest.raises(ValueError, match="parallel"):
        scenes.from_mesh(mesh, eye=(0.0, 0.0, 5.0), target=(0.0, 0.0, 0.0), up=(0.0, 0.0, 1.0))
