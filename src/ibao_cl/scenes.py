"""Triangle-mesh scenes: procedural test scenes, and scenes of a mesh file.

``builtin(name)`` builds a deterministic procedural :class:`Scene` with a
default camera pose and a fly-through path; ``from_mesh(mesh, eye=, target=)``
makes one of any mesh, and ``load(path)`` (:mod:`ibao_cl.meshfile`) reads a
mesh file within limits.  World units are metres, +y is up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

try:
    import trimesh
except ImportError as exc:  # pragma: no cover - depends on the installation
    raise ImportError('ibao_cl.scenes needs trimesh: pip install "ibao_cl[full]"') from exc

from .camera import Camera, look_at
from .errors import InputError
from .meshfile import MAX_ARCHIVE_BYTES, MAX_ARCHIVE_BYTES_VARIABLE, MESH_FORMATS, load  # noqa: F401 (the API)

__all__ = ["Scene", "SCENES", "builtin", "from_mesh", "load", "names"]


# --------------------------------------------------------------------------- scenes


@dataclass(frozen=True, eq=False)
class Scene:
    """A procedural scene: mesh, default view, fly-through path and AO radius.

    Attributes
    ----------
    name : str
        Name under which :func:`builtin` knows the scene.
    mesh : trimesh.Trimesh
        Triangle mesh in world space (metres, +y up).
    pose : ndarray (4, 4)
        Default world-to-view matrix (:func:`ibao_cl.look_at`).
    path : list of ndarray (4, 4)
        Fly-through: world-to-view matrices, one per frame.
    fov_y_deg : float
        Suggested vertical field of view in degrees.
    radius : float
        Suggested AO radius ``R`` in world units.
    size : float
        Diagonal of the mesh's axis-aligned bounding box, world units.
    """

    name: str
    mesh: trimesh.Trimesh
    pose: np.ndarray
    path: list
    fov_y_deg: float = 60.0
    radius: float = 1.0
    size: float = field(init=False)

    def __post_init__(self) -> None:
        lo, hi = self.mesh.bounds
        object.__setattr__(self, "size", float(np.linalg.norm(hi - lo)))

    def camera(self, width: int, height: int) -> Camera:
        """Perspective camera of ``width`` x ``height`` pixels with the scene's field of view."""
        return Camera.from_fov(width, height, self.fov_y_deg)


def names() -> list[str]:
    """Names of the procedural scenes :func:`builtin` builds."""
    return list(SCENES)


#: A mesh file's default AO radius, as a fraction of its bounding-box diagonal.
MESH_RADIUS_FRACTION = 0.02


def builtin(name: str) -> Scene:
    """Build the procedural scene ``name`` (deterministic; a new mesh on every call).

    Parameters
    ----------
    name : str
        One of :func:`names`: ``"nave"``, ``"spheres"``, ``"crease"``, ``"stairs"``.

    Raises
    ------
    InputError
        ``name`` is not a known scene.
    """
    try:
        build = SCENES[name]
    except (KeyError, TypeError):
        raise InputError(f"unknown scene {name!r}; the built-in scenes are {', '.join(SCENES)}") from None
    return build()


def from_mesh(mesh: trimesh.Trimesh, *, eye, target, up=(0.0, 1.0, 0.0), name: str = "mesh",
              fov_y_deg: float = 60.0, radius: float | None = None, frames: int = 24) -> Scene:
    """A :class:`Scene` of any mesh: a pose at ``eye`` looking at ``target`` and a path flying toward it.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        The scene in world space (e.g. from :func:`load`).
    eye, target : (3,) array_like
        Camera position and the point it looks at, world units.
    up : (3,) array_like
        The world's up direction, kept up in every pose (default +y; ``(0, 0, 1)``
        for a z-up mesh); not parallel to ``target - eye``.
    fov_y_deg : float
        Vertical field of view in degrees.
    radius : float, optional
        AO radius in world units; default :data:`MESH_RADIUS_FRACTION` (2 %) of the bounding-box diagonal.
    frames : int
        Poses of the fly-through, from ``eye`` to 2 % of the way short of
        ``target``, geometrically closer each frame.
    """
    eye, target = (np.asarray(v, dtype=np.float64).reshape(3) for v in (eye, target))
    lo, hi = mesh.bounds
    size = float(np.linalg.norm(hi - lo))
    distance = float(np.linalg.norm(target - eye))
    path = _approach_path(eye, target, target, frames=frames, nearest=max(0.02 * distance, 1e-6), up=up)
    return Scene(name, mesh, look_at(eye, target, up), path, fov_y_deg,
                 MESH_RADIUS_FRACTION * size if radius is None else radius)


# --------------------------------------------------------------------------- geometry helpers


def _mesh(parts: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    """Concatenate primitives into one unprocessed mesh (no vertex merging)."""
    vertices, faces, offset = [], [], 0
    for part in parts:
        vertices.append(np.asarray(part.vertices, dtype=np.float64))
        faces.append(np.asarray(part.faces, dtype=np.int64) + offset)
        offset += len(part.vertices)
    return trimesh.Trimesh(np.concatenate(vertices), np.concatenate(faces), process=False)


def _box(lo, hi) -> trimesh.Trimesh:
    """Axis-aligned box between corners ``lo`` and ``hi``."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    return trimesh.creation.box(extents=hi - lo, transform=trimesh.transformations.translation_matrix((lo + hi) / 2))


def _cylinder(x: float, z: float, y0: float, y1: float, radius: float, sections: int = 48) -> trimesh.Trimesh:
    """Vertical cylinder with its axis at ``(x, z)`` from height ``y0`` to ``y1``."""
    to_y_up = trimesh.transformations.rotation_matrix(-math.pi / 2, (1, 0, 0))  # +z axis -> +y axis
    move = trimesh.transformations.translation_matrix((x, (y0 + y1) / 2, z))
    return trimesh.creation.cylinder(radius=radius, height=y1 - y0, sections=sections, transform=move @ to_y_up)


def _quads(grid: np.ndarray) -> trimesh.Trimesh:
    """Triangulated surface through an (m, n, 3) grid of points (two triangles per cell)."""
    m, n = grid.shape[:2]
    index = np.arange(m * n).reshape(m, n)
    a, b = index[:-1, :-1].ravel(), index[1:, :-1].ravel()
    c, d = index[1:, 1:].ravel(), index[:-1, 1:].ravel()
    faces = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return trimesh.Trimesh(grid.reshape(-1, 3), faces, process=False)


def _ring_z(radius_in: float, radius_out: float, y: float, z0: float, z1: float, sections: int) -> list:
    """Half ring (semicircular shell) in the xy-plane centred on ``(0, y)``, extruded from z0 to z1.

    Inner, outer and end surfaces plus the two footings; used for the barrel vault
    and the transverse ribs.
    """
    theta = np.linspace(0.0, math.pi, sections + 1)
    zs = np.array([z0, z1])

    def shell(r):
        return np.stack(
            [np.broadcast_to(r * np.cos(theta)[:, None], (len(theta), 2)),
             np.broadcast_to(y + r * np.sin(theta)[:, None], (len(theta), 2)),
             np.broadcast_to(zs[None, :], (len(theta), 2))], axis=-1)

    inner, outer = shell(radius_in), shell(radius_out)
    parts = [_quads(inner), _quads(outer)]
    for k in (0, 1):  # end faces at z0 and z1: strip between inner and outer arcs
        parts.append(_quads(np.stack([inner[:, k], outer[:, k]], axis=1)))
    for i in (0, -1):  # footings on the springing line
        parts.append(_quads(np.stack([inner[i], outer[i]], axis=0)))
    return parts


def _arcade_bay(x: float, z_centre: float, *, half_span: float, opening: float, y0: float, height: float,
                thickness: float, sections: int = 32) -> list:
    """Wall section of one arcade bay: a slab in the yz-plane with a semicircular opening.

    The slab spans ``z_centre ± half_span``, heights ``y0 .. y0 + height`` and
    ``x ± thickness/2``; the opening of radius ``opening`` is centred on
    ``(y0, z_centre)``.  Faces are strips between the arch and the slab outline
    along rays from the arch centre (the region is star-shaped from there).
    """
    corner = math.atan2(height, half_span)
    theta = np.unique(np.concatenate([np.linspace(0.0, math.pi, sections + 1), [corner, math.pi - corner]]))
    c, s = np.cos(theta), np.sin(theta)
    with np.errstate(divide="ignore"):
        reach = np.minimum(np.where(np.abs(c) > 1e-12, half_span / np.abs(c), np.inf),
                           np.where(s > 1e-12, height / np.maximum(s, 1e-300), np.inf))
    inner = np.stack([opening * c, opening * s], axis=-1)  # (z, y) offsets
    outer = np.stack([reach * c, reach * s], axis=-1)

    def lift(points2d, xs):
        pts = np.empty(points2d.shape[:-1] + (3,))
        pts[..., 0], pts[..., 1], pts[..., 2] = xs, y0 + points2d[..., 1], z_centre + points2d[..., 0]
        return pts

    x_front, x_back = x - thickness / 2, x + thickness / 2
    parts = []
    for xs in (x_front, x_back):  # the two faces of the slab
        parts.append(_quads(lift(np.stack([inner, outer], axis=1), xs)))
    xs2 = np.array([x_front, x_back])[None, :]
    parts.append(_quads(lift(np.stack([inner, inner], axis=1), xs2)))  # intrados (soffit)
    parts.append(_quads(lift(np.stack([outer, outer], axis=1), xs2)))  # top and end faces
    for i in (0, -1):  # bottom faces resting on the capitals
        parts.append(_quads(lift(np.stack([np.stack([inner[i], outer[i]])] * 2, axis=1), xs2)))
    return parts


def _approach_path(start, surface_point, axis_point, *, frames: int, nearest: float, up=(0.0, 1.0, 0.0)) -> list:
    """Poses flying from ``start`` straight toward ``surface_point``, looking at ``axis_point``, ``up`` up.

    The distance to the surface shrinks geometrically to ``nearest`` (so the
    projected AO radius ``R·fy/d`` grows by a constant factor per frame).
    """
    start, surface_point, axis_point = (np.asarray(p, dtype=np.float64) for p in (start, surface_point, axis_point))
    offset = start - surface_point
    far = np.linalg.norm(offset)
    distances = np.geomspace(far, nearest, frames)
    away = offset / far
    return [look_at(surface_point + d * away, axis_point, up) for d in distances]


def _orbit_path(centre, *, radius: float, height: float, frames: int) -> list:
    centre = np.asarray(centre, dtype=np.float64)
    angles = np.linspace(0.0, 2 * math.pi, frames, endpoint=False)
    return [look_at(centre + (radius * math.sin(a), height, radius * math.cos(a)), centre) for a in angles]


# --------------------------------------------------------------------------- the scenes

NAVE_COLUMNS_Z = tuple(-1.0 - 4.0 * k for k in range(7))  # column axes along each colonnade
NAVE_COLUMN_X = 3.5  # colonnades at x = ±3.5
NAVE_SHAFT_RADIUS = 0.3
NAVE_TARGET_COLUMN = (NAVE_COLUMN_X, NAVE_COLUMNS_Z[3])  # the column the path flies to


def _nave() -> Scene:
    """A small basilica interior in the spirit of the Sibenik cathedral.

    Nave 7 m wide between two colonnades of seven round columns on square
    plinths, arcade walls with semicircular arches, a barrel vault with
    transverse ribs, side aisles with flat ceilings, a chancel with three steps,
    an altar and an altar rail of thin balusters, rows of pews, hanging lamps on
    thin chains; closed by end walls at z = +2 and z = -30.
    """
    parts = []
    z_near, z_far = 2.0, -30.0
    parts.append(_box((-7.4, -0.3, z_far - 0.4), (7.4, 0.0, z_near + 0.4)))  # floor
    parts.append(_box((-7.4, 0.0, z_near), (7.4, 12.3, z_near + 0.4)))  # end walls
    parts.append(_box((-7.4, 0.0, z_far - 0.4), (7.4, 12.3, z_far)))
    for side in (-1, 1):
        x_out = side * 7.2
        parts.append(_box((x_out - 0.2, 0.0, z_far), (x_out + 0.2, 7.3, z_near)))  # outer aisle walls
        parts.append(_box((min(side * 3.8, side * 7.0), 7.0, z_far), (max(side * 3.8, side * 7.0), 7.3, z_near)))
        xc = side * NAVE_COLUMN_X
        for z in NAVE_COLUMNS_Z:
            parts.append(_box((xc - 0.45, 0.0, z - 0.45), (xc + 0.45, 0.35, z + 0.45)))  # plinth
            parts.append(_cylinder(xc, z, 0.35, 0.45, 0.38))  # base moulding
            parts.append(_cylinder(xc, z, 0.45, 4.6, NAVE_SHAFT_RADIUS, sections=64))  # shaft
            parts.append(_cylinder(xc, z, 4.6, 4.68, 0.34))  # necking ring
            parts.append(_box((xc - 0.45, 4.68, z - 0.45), (xc + 0.45, 5.2, z + 0.45)))  # capital
        for z0, z1 in zip(NAVE_COLUMNS_Z[:-1], NAVE_COLUMNS_Z[1:]):
            parts += _arcade_bay(xc, (z0 + z1) / 2, half_span=2.0, opening=1.55, y0=5.2, height=3.4, thickness=0.6)
        # solid walls closing the arcades at both ends
        parts.append(_box((xc - 0.3, 0.0, NAVE_COLUMNS_Z[0]), (xc + 0.3, 8.6, z_near)))
        parts.append(_box((xc - 0.3, 0.0, z_far), (xc + 0.3, 8.6, NAVE_COLUMNS_Z[-1])))
    parts += _ring_z(3.2, 3.5, 8.6, z_far, z_near, sections=64)  # barrel vault
    for z in NAVE_COLUMNS_Z:
        parts += _ring_z(2.95, 3.2, 8.6, z - 0.15, z + 0.15, sections=48)  # transverse ribs
    for z in (-7.0, -15.0, -23.0):  # hanging lamps on thin chains
        parts.append(_cylinder(0.0, z, 6.3, 11.8, 0.012, sections=8))
        parts.append(_cylinder(0.0, z, 6.0, 6.3, 0.25, sections=24))
    for side in (-1, 1):  # pews on both sides of the central aisle
        x0, x1 = sorted((side * 0.7, side * 2.8))
        for z in np.arange(-4.0, -20.5, -1.1):
            parts.append(_box((x0, 0.42, z - 0.2), (x1, 0.47, z + 0.2)))  # seat
            parts.append(_box((x0, 0.47, z + 0.2), (x1, 1.0, z + 0.25)))  # backrest
            for xe in (x0, x1 - 0.05):
                parts.append(_box((xe, 0.0, z - 0.22), (xe + 0.05, 0.95, z + 0.25)))  # side panels
    for k in range(3):  # chancel steps
        parts.append(_box((-3.2, 0.0, z_far), (3.2, 0.17 * (k + 1), -25.5 - 0.35 * k)))
    top = 0.51
    parts.append(_box((-1.0, top, -28.6), (1.0, top + 1.0, -27.7)))  # altar
    parts.append(_box((-1.2, top + 1.0, -28.7), (1.2, top + 1.06, -27.6)))  # altar slab
    for xr in np.arange(-2.8, 2.81, 0.25):  # altar rail: thin balusters with a top rail
        if abs(xr) > 0.6:
            parts.append(_cylinder(float(xr), -26.4, top, top + 0.8, 0.035, sections=12))
    for x0, x1 in ((-2.9, -0.55), (0.55, 2.9)):
        parts.append(_box((x0, top + 0.8, -26.45), (x1, top + 0.86, -26.35)))
    mesh = _mesh(parts)

    xt, zt = NAVE_TARGET_COLUMN
    start = np.array([0.0, 1.6, 1.0])
    toward_start = np.array([start[0] - xt, 0.0, start[2] - zt])
    toward_start /= np.linalg.norm(toward_start)
    surface = np.array([xt, start[1], zt]) + NAVE_SHAFT_RADIUS * toward_start
    path = _approach_path(start, surface, (xt, start[1], zt), frames=28, nearest=0.05)
    pose = look_at((-1.2, 1.7, 1.2), (0.8, 3.4, -30.0))
    return Scene("nave", mesh, pose, path, fov_y_deg=60.0, radius=1.0)


SPHERES = ((0.0, 1.0, 0.0, 1.0), (1.8, 0.5, 0.6, 0.5), (-1.7, 0.7, 0.9, 0.7), (0.6, 0.25, 1.6, 0.25),
           (-0.4, 0.35, -1.6, 0.35))  # (x, y, z, radius): each resting on the ground y = 0


def _spheres() -> Scene:
    """Spheres of several sizes resting on a ground slab (contact regions)."""
    parts = [_box((-6.0, -0.2, -6.0), (6.0, 0.0, 6.0))]
    for x, y, z, r in SPHERES:
        sphere = trimesh.creation.icosphere(subdivisions=4, radius=r)
        parts.append(sphere.apply_translation((x, y, z)))
    path = _orbit_path((0.0, 0.5, 0.0), radius=6.0, height=2.0, frames=24)
    return Scene("spheres", _mesh(parts), look_at((0.0, 2.5, 6.0), (0.0, 0.5, 0.0)), path, radius=0.5)


def _crease() -> Scene:
    """A floor (top face y = 0, x in [-0.5, 10]) meeting a wall (face x = 0, up to y = 8) at 90°.

    Both are 12 m deep along z (|z| <= 6), large enough that the closed-form AO
    of a floor point near the wall holds for radii up to ~4 m when |z| <= 2.
    """
    floor = _box((-0.5, -0.5, -6.0), (10.0, 0.0, 6.0))
    wall = _box((-0.5, 0.0, -6.0), (0.0, 8.0, 6.0))
    path = _approach_path((6.0, 3.0, 4.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), frames=24, nearest=0.1)
    return Scene("crease", _mesh([floor, wall]), look_at((5.0, 3.0, 4.0), (0.0, 0.5, 0.0)), path, radius=1.0)


def _stairs() -> Scene:
    """Eight steps (rise 0.18 m, tread 0.28 m, 1.6 m wide) rising toward -z beside a wall."""
    parts = [_box((-3.0, -0.2, -4.0), (3.0, 0.0, 3.0))]  # ground
    rise, tread = 0.18, 0.28
    for k in range(8):
        parts.append(_box((-0.8, 0.0, -tread * (k + 1) - 0.2), (0.8, rise * (k + 1), -tread * k)))
    parts.append(_box((-1.0, 0.0, -4.0), (-0.8, 2.2, 1.0)))  # side wall
    riser = (0.4, rise * 3.5, -tread * 3)  # middle of the fourth riser
    path = _approach_path((2.0, 1.6, 2.5), riser, (0.4, rise * 3.5, -tread * 3 - 0.2), frames=24, nearest=0.1)
    return Scene("stairs", _mesh(parts), look_at((1.8, 1.4, 2.2), (0.0, 0.7, -1.0)), path, radius=0.3)


SCENES = {"nave": _nave, "spheres": _spheres, "crease": _crease, "stairs": _stairs}
