"""Analytic view-space scenes ray cast in NumPy: exact depth and normals for the tests.

Every scene is built in a *scene frame*, seen by a camera at the origin that
looks down -z and is pitched down by ``tilt`` degrees (so that orthographic
views see floors too).  Primary rays through the pixel centres are cast in
float64; each scene returns linear view depth (+inf where nothing is hit) and
view-space unit normals facing the camera.  Primitives are combined by
keeping the nearest hit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ibao_cl.camera import Camera


@dataclass
class Hit:
    depth: np.ndarray  # (H, W) float64, +inf where no hit
    normals: np.ndarray  # (H, W, 3) float64

    def union(self, other: Hit) -> Hit:
        nearer = other.depth < self.depth
        return Hit(np.where(nearer, other.depth, self.depth), np.where(nearer[..., None], other.normals, self.normals))

    def facing(self, camera: Camera) -> Hit:
        _, directions = camera.rays()
        flip = np.sum(self.normals * directions, axis=-1) > 0
        return Hit(self.depth, np.where(flip[..., None], -self.normals, self.normals))

    def float32(self):
        return self.depth.astype(np.float32), self.normals.astype(np.float32)


def _miss(camera: Camera) -> Hit:
    return Hit(np.full(camera.shape, np.inf), np.zeros(camera.shape + (3,)))


def _pitch(tilt_deg: float) -> np.ndarray:
    """View-to-scene rotation of a camera pitched down by ``tilt_deg``."""
    a = np.radians(-tilt_deg)
    return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])


def _rays(camera: Camera, tilt: float):
    """Scene-frame rays (the parameter t of a hit is still its view depth)."""
    o, dirs = camera.rays()
    rot = _pitch(tilt)
    return o @ rot.T, dirs @ rot.T


def _to_view(normals: np.ndarray, tilt: float) -> np.ndarray:
    return normals @ _pitch(tilt)


def plane(camera: Camera, point, normal, *, bounds=None, tilt=0.0) -> Hit:
    """The plane through ``point`` with ``normal``; ``bounds`` = ((lo), (hi)) clips its hits."""
    o, dirs = _rays(camera, tilt)
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    denom = dirs @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        t = ((np.asarray(point, float) - o) @ n) / denom
    hit = np.isfinite(t) & (t > 0)
    if bounds is not None:
        x = o + dirs * np.where(hit, t, 0)[..., None]
        lo, hi = (np.asarray(b, float) for b in bounds)
        hit &= np.all((x >= lo - 1e-9) & (x <= hi + 1e-9), axis=-1)
    depth = np.where(hit, t, np.inf)
    return Hit(depth, _to_view(np.broadcast_to(n, camera.shape + (3,)), tilt)).facing(camera)


def sphere(camera: Camera, centre, radius, *, tilt=0.0) -> Hit:
    o, dirs = _rays(camera, tilt)
    c = np.asarray(centre, float)
    oc = o - c
    a = np.sum(dirs * dirs, -1)
    b = 2 * np.sum(dirs * oc, -1)
    cc = np.sum(oc * oc, -1) - radius**2
    disc = b * b - 4 * a * cc
    with np.errstate(invalid="ignore"):
        t = (-b - np.sqrt(disc)) / (2 * a)
    hit = (disc >= 0) & (t > 0)
    depth = np.where(hit, t, np.inf)
    x = o + dirs * np.where(hit, t, 0)[..., None]
    return Hit(depth, _to_view((x - c) / radius, tilt)).facing(camera)


def box(camera: Camera, lo, hi, *, tilt=0.0) -> Hit:
    """An axis-aligned box: the union of its six clipped faces."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    result = _miss(camera)
    for axis in range(3):
        for value, sign in ((lo[axis], -1.0), (hi[axis], 1.0)):
            n = np.zeros(3)
            n[axis] = sign
            point = np.where(np.arange(3) == axis, value, lo)
            result = result.union(plane(camera, point, n, bounds=(lo, hi), tilt=tilt))
    return result


# ---- the scenes of the tests (fov 60 or orthographic, looking down -z) -------------

def facing_plane(camera: Camera, distance=5.0, tilt=0.0) -> Hit:
    return plane(camera, (0, 0, -distance), (0, 0, 1), tilt=tilt)


def inclined_plane(camera: Camera, distance=5.0, angle_deg=50.0, tilt=0.0) -> Hit:
    a = np.radians(angle_deg)
    return plane(camera, (0, 0, -distance), (0, np.sin(a), np.cos(a)), tilt=tilt)


def named_plane(scene: str, camera: Camera) -> Hit:
    """The plane tests' scene ``"facing"`` or ``"inclined-<degrees>"`` (tilted down 10 degrees)."""
    if scene == "facing":
        return facing_plane(camera)
    return inclined_plane(camera, angle_deg=float(scene.split("-")[1]), tilt=10.0)


def steep_off_axis_plane(camera: Camera, x=15.0, distance=5.0, angle_deg=70.0) -> Hit:
    """A plane turned ``angle_deg`` about the y axis through (x, 0, -distance), facing the camera.

    Far off the axis of a wide orthographic view its plane passes on the far
    side of the view origin (n . p > 0 everywhere on it) although it faces the
    camera (n_z > 0): the test of a pinhole's facing rule would flip it.
    """
    a = np.radians(angle_deg)
    return plane(camera, (x, 0.0, -distance), (np.sin(a), 0.0, np.cos(a)))


def crease(camera: Camera, floor_y=-1.0, wall_z=-4.0, tilt=0.0) -> Hit:
    """A floor meeting a wall at 90 degrees, seen face on (mirror-symmetric about x = 0)."""
    walls = ((-50, floor_y, wall_z), (50, 50, 0))
    floor = plane(camera, (0, floor_y, 0), (0, 1, 0), bounds=walls, tilt=tilt)
    wall = plane(camera, (0, 0, wall_z), (0, 0, 1), bounds=walls, tilt=tilt)
    return floor.union(wall)


def sphere_on_plane(camera: Camera, floor_y=-1.0, radius=0.6, z=-4.0, tilt=0.0) -> Hit:
    floor = plane(camera, (0, floor_y, 0), (0, 1, 0), tilt=tilt)
    return floor.union(sphere(camera, (0, floor_y + radius, z), radius, tilt=tilt))


def floor_and_contact(camera: Camera, hit: Hit):
    """Masks of :func:`sphere_on_plane`'s view (its defaults): the floor, and the points within 0.3 of the
    sphere's contact with it (0, -1, -4)."""
    points = camera.unproject(np.where(np.isfinite(hit.depth), hit.depth, 0.0))
    floor = np.isfinite(hit.depth) & (np.abs(points[..., 1] + 1.0) < 1e-6)
    contact = np.linalg.norm(points - np.array([0.0, -1.0, -4.0]), axis=-1) < 0.3
    return floor, contact


def convex_edge(camera: Camera, top_y=-0.8, front_z=-3.0, tilt=0.0) -> Hit:
    """A box whose top face meets its front face at a convex 90-degree edge, seen from above."""
    return box(camera, (-30.0, -10.0, front_z - 30.0), (30.0, top_y, front_z), tilt=tilt)


def bisected_crease(camera: Camera, distance=4.0) -> Hit:
    """A 90-degree concave crease along x, seen along its bisector.

    Floor (below the crease line y = 0, z = -distance) and wall (above it) are
    mirror images under y -> -y, so with ``cy = height / 2`` row i mirrors row
    ``height - 1 - i``.  Returns the hit and the view-space distance of every
    hit point from the crease line via :func:`crease_distance`.
    """
    s = np.sqrt(0.5)
    floor = plane(camera, (0, 0, -distance), (0, s, s), bounds=((-50, -50, -50), (50, 0, 0)))
    wall = plane(camera, (0, 0, -distance), (0, -s, s), bounds=((-50, 0, -50), (50, 50, 0)))
    return floor.union(wall)


def crease_distance(camera: Camera, hit: Hit, distance=4.0) -> np.ndarray:
    """Distance of each hit point of :func:`bisected_crease` from the crease line."""
    points = camera.unproject(np.where(np.isfinite(hit.depth), hit.depth, 0.0))
    return np.hypot(points[..., 1], points[..., 2] + distance)
