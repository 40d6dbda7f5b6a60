"""G-buffers by ray casting a triangle mesh with Intel Embree (docs/CONVENTIONS.md §1, §3).

One primary ray per pixel centre (``Camera.rays``) is traced with Embree
(Wald et al., "Embree: a kernel framework for efficient CPU ray tracing",
ACM TOG 2014) through ``embreex``.  Embree works in float32; the hit distance
is then recomputed in float64 by intersecting the ray with the plane of the
hit triangle, ``t = n·(v0 − o) / (n·d)``, so the depth is exact to float64
rounding rather than to float32 traversal precision.

Sizes are checked against the memory the machine has left before anything
is allocated (:func:`ibao_cl.memory.gbuffer_bytes`): a request that
cannot be served raises :class:`~ibao_cl.errors.ResourceError` at once.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np

try:
    import trimesh
    from embreex import mesh_construction, rtcore_scene
except ImportError as exc:  # pragma: no cover - depends on the installation
    raise ImportError('ibao_cl.gbuffer needs trimesh and embreex: pip install "ibao_cl[full]"') from exc

from .camera import Camera, crop_guard
from .errors import InputError, InputTypeError
from .memory import check_memory, gbuffer_bytes

__all__ = ["GBuffer", "render_gbuffer", "tracer", "gbuffer_bytes"]

# Embree's "no hit" distance for unbounded rays.
_FAR = np.float32(1e37)


@dataclass(frozen=True, eq=False)
class GBuffer:
    """Per-pixel geometry of one view.

    Attributes
    ----------
    depth : ndarray (H, W) float32
        Linear view depth ``-z_view`` (world units); ``+inf`` where no hit.
    normals : ndarray (H, W, 3) float32
        Unit view-space geometric normals, facing the camera; zeros where no hit.
    positions : ndarray (H, W, 3) float32
        View-space hit points; ``NaN`` where no hit.
    world_positions : ndarray (H, W, 3) float64
        World-space hit points; ``NaN`` where no hit.
    world_normals : ndarray (H, W, 3) float64
        Unit world-space normals facing the camera; zeros where no hit.
    mask : ndarray (H, W) bool
        True where the primary ray hit the mesh.
    triangle : ndarray (H, W) int64
        Index of the hit face in ``mesh.faces``; ``-1`` where no hit.
    camera : Camera
    pose : ndarray (4, 4) float64
        The world-to-view matrix used.
    """

    depth: np.ndarray
    normals: np.ndarray
    positions: np.ndarray
    world_positions: np.ndarray
    world_normals: np.ndarray
    mask: np.ndarray
    triangle: np.ndarray
    camera: Camera
    pose: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        return self.depth.shape

    def cropped(self, guard: tuple[int, int], camera: Camera) -> GBuffer:
        """The inner part of a guard-banded G-buffer: ``guard=(gy, gx)`` rows and columns off each edge.

        ``camera`` is the view without the band (``camera.with_guard_band``
        made this G-buffer's); every array keeps the same per-pixel values.
        """
        gy, gx = guard
        if (gy, gx) == (0, 0) and camera == self.camera:
            return self
        if camera.shape != (self.shape[0] - 2 * gy, self.shape[1] - 2 * gx):
            raise InputError(f"cropping a {self.shape} G-buffer by guard {guard} gives "
                             f"{(self.shape[0] - 2 * gy, self.shape[1] - 2 * gx)}, camera expects {camera.shape}")
        arrays = {name: crop_guard(getattr(self, name), guard) for name in ("depth", "normals", "positions", "world_positions", "world_normals", "mask",
                               "triangle")}
        return GBuffer(**arrays, camera=camera, pose=self.pose)


class Tracer:
    """An Embree scene of one mesh plus the float64 triangle data to refine hits.

    Build with :func:`tracer` (cached per mesh object) rather than directly.
    """

    def __init__(self, mesh: trimesh.Trimesh) -> None:
        vertices = np.asarray(mesh.vertices, dtype=np.float64)
        faces = np.asarray(mesh.faces, dtype=np.int64)
        self.v0 = vertices[faces[:, 0]]
        normals = np.cross(vertices[faces[:, 1]] - self.v0, vertices[faces[:, 2]] - self.v0)
        length = np.linalg.norm(normals, axis=1, keepdims=True)
        # Zero-area faces keep a zero normal; Embree never reports hits on them.
        self.normals = np.divide(normals, length, out=np.zeros_like(normals), where=length > 0)
        lo, hi = vertices[faces].reshape(-1, 3).min(axis=0), vertices[faces].reshape(-1, 3).max(axis=0)
        self.size = float(np.linalg.norm(hi - lo))  # bounding-box diagonal of the used vertices
        self.scene = rtcore_scene.EmbreeScene()
        mesh_construction.TriangleMesh(self.scene, vertices.astype(np.float32), faces.astype(np.int32))

    def intersect(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Closest hits of rays ``o + t d`` (``(N, 3)`` float64, ``d`` any length).

        Returns ``(face, t)``: face index (``-1`` for a miss) and the float64 ray
        parameter ``t`` refined on the face's plane (``+inf`` for a miss).
        """
        hits = self.scene.run(origins.astype(np.float32), directions.astype(np.float32), output=1)
        face = hits["primID"].astype(np.int64)
        t_embree = hits["tfar"].astype(np.float64)
        hit = (face >= 0) & (t_embree < _FAR)
        face = np.where(hit, face, -1)
        # Whole-array arithmetic (no boolean gathers: they cost more than the maths).
        safe = np.maximum(face, 0)
        n = np.take(self.normals, safe, axis=0)
        cos = _dot(n, directions)
        with np.errstate(divide="ignore", invalid="ignore"):
            t_plane = _dot(n, np.take(self.v0, safe, axis=0) - origins) / cos
        # Keep Embree's distance for grazing rays, where the plane solve is ill-conditioned.
        good = (
            np.isfinite(t_plane)
            & (np.abs(cos) > 1e-6 * np.sqrt(_dot(directions, directions)))
            & (np.abs(t_plane - t_embree) <= 1e-3 * (t_embree + 1e-3 * self.size))
        )
        t = np.where(hit, np.where(good, t_plane, t_embree), np.inf)
        return face, t

    def occluded(self, origins: np.ndarray, directions: np.ndarray, distance: float) -> np.ndarray:
        """True where the ray ``o + t d`` (float32 arrays, unit ``d``) hits anything with ``0 <= t <= distance``."""
        return self.scene.run(origins, directions, query="OCCLUDED", dists=float(distance)) != -1


# Tracers cached per mesh object, rebuilt when the mesh's vertices or faces change.
_TRACERS: dict[int, tuple[tuple[int, int], Tracer]] = {}


def tracer(mesh: trimesh.Trimesh) -> Tracer:
    """The Embree scene of ``mesh``, built once per mesh object and reused.

    The cache holds the mesh weakly (an entry dies with its mesh) and is
    invalidated when ``mesh.vertices`` or ``mesh.faces`` change.
    """
    _check_mesh(mesh)
    key = (hash(mesh.vertices), hash(mesh.faces))  # trimesh's cached content hashes
    entry = _TRACERS.get(id(mesh))
    if entry is not None and entry[0] == key:
        return entry[1]
    if entry is None:
        weakref.finalize(mesh, _TRACERS.pop, id(mesh), None)
    built = Tracer(mesh)
    _TRACERS[id(mesh)] = (key, built)
    return built


def render_gbuffer(mesh: trimesh.Trimesh, camera: Camera, pose: np.ndarray) -> GBuffer:
    """Ray-cast depth, normals and positions of ``mesh`` seen by ``camera`` at ``pose``.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Triangle mesh in world space (any winding: normals are flipped toward
        the camera).
    camera : Camera
        Intrinsics; perspective or orthographic.  One ray per pixel centre.
    pose : array_like (4, 4)
        World-to-view matrix (e.g. from :func:`ibao_cl.look_at`), an invertible
        affine map; depth is measured in view-space units.

    Returns
    -------
    GBuffer
        ``depth`` is the ray parameter of ``Camera.rays`` (whose directions have
        ``z = -1``), i.e. linear view depth, exact to float64 rounding before its
        cast to float32.
    """
    if not isinstance(camera, Camera):
        raise InputTypeError(f"camera must be an ibao_cl.Camera, got {type(camera).__name__}")
    pose = _check_pose(pose)
    check_memory(f"a G-buffer of {camera.width}x{camera.height}", gbuffer_bytes(camera.width, camera.height))
    shape = camera.shape
    view_to_world = np.linalg.inv(pose)
    rotation, translation = view_to_world[:3, :3], view_to_world[:3, 3]
    origins_view, directions_view = (a.reshape(-1, 3) for a in camera.rays())
    origins = origins_view @ rotation.T + translation
    directions = directions_view @ rotation.T

    scene = tracer(mesh)
    face, t = scene.intersect(origins, directions)
    hit = face >= 0
    column = hit[:, None]
    t_hit = np.where(hit, t, 0.0)[:, None]
    world_positions = np.where(column, origins + t_hit * directions, np.nan)
    positions = np.where(column, origins_view + t_hit * directions_view, np.nan)

    world_normals = np.where(column, np.take(scene.normals, np.maximum(face, 0), axis=0), 0.0)
    # Normals map with the inverse transpose of the world-to-view matrix: n_view = M^-T n_world.
    normals = world_normals @ rotation
    length = np.sqrt(_dot(normals, normals))[:, None]
    normals = np.divide(normals, length, out=np.zeros_like(normals), where=length > 0)
    facing = np.where(_dot(normals, directions_view) > 0, -1.0, 1.0)[:, None]  # toward the camera
    normals *= facing
    world_normals *= facing

    return GBuffer(
        depth=np.where(hit, t, np.inf).reshape(shape).astype(np.float32),
        normals=normals.reshape(shape + (3,)).astype(np.float32),
        positions=positions.reshape(shape + (3,)).astype(np.float32),
        world_positions=world_positions.reshape(shape + (3,)),
        world_normals=world_normals.reshape(shape + (3,)),
        mask=hit.reshape(shape),
        triangle=face.reshape(shape),
        camera=camera,
        pose=pose,
    )


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot products of two (N, 3) arrays."""
    return np.einsum("ij,ij->i", a, b)


def _check_mesh(mesh) -> None:
    if not isinstance(mesh, trimesh.Trimesh):
        raise InputTypeError(f"mesh must be a trimesh.Trimesh, got {type(mesh).__name__}")
    faces = np.asarray(mesh.faces)
    if len(faces) == 0:
        raise InputError("mesh has no triangles")
    if not np.isfinite(np.asarray(mesh.vertices)).all():
        raise InputError("mesh has non-finite vertex coordinates")
    vertices = len(mesh.vertices)
    if faces.min() < 0 or faces.max() >= vertices:
        bad = int(faces.min()) if faces.min() < 0 else int(faces.max())
        raise InputError(f"mesh.faces holds vertex index {bad}, but the mesh has {vertices} vertices "
                         f"(valid indices 0 to {vertices - 1})")


def _check_pose(pose) -> np.ndarray:
    try:
        pose = np.array(pose, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputTypeError(f"pose must be a 4x4 numeric matrix, got {type(pose).__name__}") from None
    if pose.shape != (4, 4) or not np.isfinite(pose).all():
        raise InputError(f"pose must be a finite 4x4 world-to-view matrix, got shape {pose.shape}")
    if not np.allclose(pose[3], (0.0, 0.0, 0.0, 1.0)) or abs(np.linalg.det(pose[:3, :3])) < 1e-12:
        raise InputError("pose must be an invertible affine matrix with last row (0, 0, 0, 1)")
    return pose
