"""Pinhole and orthographic cameras in OpenGL view space (docs/CONVENTIONS.md §1).

View space: camera at the origin looking down -z, +x right, +y up.  Pixel
``(i, j)`` (row, column, row 0 at the top) has its centre at ``u = j + 0.5``,
``v = i + 0.5``.  Depth is linear view depth ``d = -z_view > 0``.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np

from ._checks import FOCAL_RANGE, IMAGE_SIDE_MAX, PRINCIPAL_POINT_MAX
from .errors import InputError, InputTypeError

KINDS = ("perspective", "orthographic")
_FOCAL_UNIT = {"perspective": "pixels", "orthographic": "pixels per world unit"}


def _image_side(name: str, value) -> int:
    """``width`` or ``height``: an integer in [1, IMAGE_SIDE_MAX] pixels."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise InputError(f"Camera {name} must be a positive integer, got {value!r}")
    if value > IMAGE_SIDE_MAX:
        raise InputError(f"Camera {name} must be at most {IMAGE_SIDE_MAX} pixels (float32 pixel centres), "
                         f"got {value!r}")
    return int(value)


def _intrinsic(name: str, value, kind: str) -> float:
    """``fx``, ``fy`` in FOCAL_RANGE; ``cx``, ``cy`` within +-PRINCIPAL_POINT_MAX (ibao_cl._checks says why)."""
    number = isinstance(value, numbers.Real) or (isinstance(value, np.ndarray) and value.ndim == 0
                                                 and value.dtype.kind in "iuf")
    if isinstance(value, (bool, np.bool_)) or not number:
        raise InputTypeError(f"Camera {name} must be a number, got {type(value).__name__} {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise InputError(f"Camera {name} must be finite, got {value!r}")
    if name in ("fx", "fy"):
        lo, hi = FOCAL_RANGE
        if value <= 0:
            raise InputError(f"Camera {name} must be > 0, got {value!r}")
        if not lo <= value <= hi:
            fix = ("rescale the scene's units: depth and radius times k, pixels_per_unit over k"
                   if kind == "orthographic" else
                   "no lens is that wide or narrow; a near-parallel view is Camera.orthographic")
            raise InputError(
                f"Camera {name} must be in [{lo:g}, {hi:g}] {_FOCAL_UNIT[kind]}, got {value!r} "
                f"(outside it float32 pixel footprints under- or overflow): {fix}"
            )
    elif abs(value) > PRINCIPAL_POINT_MAX:
        raise InputError(f"Camera {name} must be within +-{PRINCIPAL_POINT_MAX:g} pixels (float32 pixel "
                         f"coordinates relative to it keep sub-pixel precision), got {value!r}")
    return value


@dataclass(frozen=True)
class Camera:
    """Intrinsics of a perspective or orthographic camera.

    Parameters
    ----------
    width, height : int
        Image size in pixels, 1 to 65536.
    fx, fy : float
        Focal lengths in pixels (perspective) or pixels per world unit
        (orthographic), 1e-3 to 1e5.
    cx, cy : float
        Principal point in pixels, measured from the top-left image corner,
        within +-1e5.  The bounds keep the kernels' float32 arithmetic finite
        (``ibao_cl._checks``); values outside them raise ``InputError``.
    kind : {"perspective", "orthographic"}
        Projection model.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    kind: str = "perspective"

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise InputError(f"Camera kind must be one of {KINDS}, got {self.kind!r}")
        for name in ("width", "height"):
            object.__setattr__(self, name, _image_side(name, getattr(self, name)))
        for name in ("fx", "fy", "cx", "cy"):
            object.__setattr__(self, name, _intrinsic(name, getattr(self, name), self.kind))

    @classmethod
    def from_fov(cls, width: int, height: int, fov_y_deg: float) -> Camera:
        """Perspective camera with vertical field of view ``fov_y_deg`` (degrees).

        ``fy = (height / 2) / tan(fov_y / 2)``, ``fx = fy``, principal point at
        the image centre.
        """
        if not 0.0 < float(fov_y_deg) < 180.0:
            raise InputError(f"fov_y_deg must be in (0, 180) degrees, got {fov_y_deg!r}")
        fy = (height / 2.0) / math.tan(math.radians(float(fov_y_deg)) / 2.0)
        return cls(width, height, fy, fy, width / 2.0, height / 2.0)

    @classmethod
    def orthographic(
        cls,
        width: int,
        height: int,
        pixels_per_unit: float,
        *,
        cx: float | None = None,
        cy: float | None = None,
    ) -> Camera:
        """Orthographic camera with ``pixels_per_unit`` pixels per world unit.

        The principal point (where the view axis pierces the image) defaults to
        the image centre.
        """
        return cls(
            width,
            height,
            pixels_per_unit,
            pixels_per_unit,
            width / 2.0 if cx is None else cx,
            height / 2.0 if cy is None else cy,
            kind="orthographic",
        )

    def with_guard_band(self, fraction: float) -> tuple[Camera, tuple[int, int]]:
        """This view with a guard band: ``fraction`` of each side more pixels beyond every edge.

        Returns ``(wide, (gy, gx))`` with ``gy = round(fraction * height)``,
        ``gx = round(fraction * width)``: ``wide`` is ``(H + 2 gy, W + 2 gx)``
        pixels at the same focal length, its principal point moved by
        ``(gx, gy)``, so its pixel ``(i + gy, j + gx)`` is this camera's pixel
        ``(i, j)``.  Render the G-buffer with ``wide`` and pass
        ``guard=(gy, gx)`` to a method: the result is this view's size, its
        edge pixels sampled with the occluders just outside the view.
        ``fraction`` is in [0, 1] (:func:`guard_band_pixels`).
        """
        gy, gx = guard_band_pixels(self.width, self.height, fraction)
        wide = Camera(self.width + 2 * gx, self.height + 2 * gy, self.fx, self.fy, self.cx + gx, self.cy + gy,
                      kind=self.kind)
        return wide, (gy, gx)

    @property
    def shape(self) -> tuple[int, int]:
        """Image shape ``(height, width)`` as NumPy orders it."""
        return (self.height, self.width)

    @property
    def is_orthographic(self) -> bool:
        return self.kind == "orthographic"

    def pixel_centres(self) -> tuple[np.ndarray, np.ndarray]:
        """``(u, v)`` pixel-centre coordinates, each ``(H, W)`` float64."""
        u = np.arange(self.width, dtype=np.float64) + 0.5
        v = np.arange(self.height, dtype=np.float64) + 0.5
        return np.broadcast_to(u[None, :], self.shape), np.broadcast_to(v[:, None], self.shape)

    def rays(self) -> tuple[np.ndarray, np.ndarray]:
        """Primary rays through the pixel centres, in view space.

        Returns ``(origins, directions)``, each ``(H, W, 3)`` float64.  The
        directions have ``z = -1`` (not unit length), so the ray parameter ``t``
        of a hit *is* its linear depth.
        """
        u, v = self.pixel_centres()
        x, y = (u - self.cx) / self.fx, (self.cy - v) / self.fy
        ones = np.ones(self.shape)
        if self.is_orthographic:
            origins = np.stack([x, y, np.zeros(self.shape)], axis=-1)
            directions = np.stack([0 * ones, 0 * ones, -ones], axis=-1)
        else:
            origins = np.zeros(self.shape + (3,))
            directions = np.stack([x, y, -ones], axis=-1)
        return origins, directions

    def unproject(self, depth: np.ndarray) -> np.ndarray:
        """View-space positions ``(H, W, 3)`` of every pixel for a linear depth map.

        ``X = (u - cx) d / fx``, ``Y = (cy - v) d / fy``, ``Z = -d``
        (orthographic: ``X = (u - cx) / fx``, ``Y = (cy - v) / fy``).
        """
        depth = np.asarray(depth, dtype=np.float64)
        if depth.shape != self.shape:
            raise InputError(f"depth has shape {depth.shape}, the camera expects {self.shape}")
        origins, directions = self.rays()
        return origins + directions * depth[..., None]

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Image coordinates ``(u, v)`` and depth ``d`` of view-space points ``(..., 3)``."""
        points = np.asarray(points, dtype=np.float64)
        d = -points[..., 2]
        if self.is_orthographic:
            u = self.cx + self.fx * points[..., 0]
            v = self.cy - self.fy * points[..., 1]
        else:
            with np.errstate(divide="ignore", invalid="ignore"):
                u = self.cx + self.fx * points[..., 0] / d
                v = self.cy - self.fy * points[..., 1] / d
        return u, v, d


def guard_band_pixels(width: int, height: int, fraction: float) -> tuple[int, int]:
    """``(gy, gx)``: the rows and columns a guard band of ``fraction`` (of each side, in [0, 1]) adds beyond
    every edge of a ``width`` x ``height`` view, ``round(fraction * height)`` and ``round(fraction * width)``."""
    number = isinstance(fraction, numbers.Real) and not isinstance(fraction, (bool, np.bool_))
    if not number or not 0.0 <= float(fraction) <= 1.0:
        raise InputError(f"guard band fraction must be a number in [0, 1] (of each image side), got {fraction!r}")
    return round(float(fraction) * height), round(float(fraction) * width)


def crop_guard(image: np.ndarray, guard: tuple[int, int]) -> np.ndarray:
    """The inner ``(H - 2 gy, W - 2 gx)`` part of ``image`` for ``guard=(gy, gx)`` (a contiguous copy;
    ``image`` itself for no guard)."""
    gy, gx = guard
    if gy == 0 and gx == 0:
        return image
    height, width = image.shape[:2]
    return np.ascontiguousarray(image[gy:height - gy, gx:width - gx])


def look_at(eye, target, up=(0.0, 1.0, 0.0)) -> np.ndarray:
    """World-to-view matrix (4x4, float64) of a camera at ``eye`` looking at ``target``.

    The result maps world points to OpenGL view space (camera looking down -z,
    ``up`` projected to +y), as ``gluLookAt`` does.
    """
    eye, target, up = (np.asarray(a, dtype=np.float64).reshape(3) for a in (eye, target, up))
    forward = target - eye
    if not np.linalg.norm(forward) > 0:
        raise InputError("look_at: eye and target must differ")
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, up)
    if not np.linalg.norm(right) > 1e-12:
        raise InputError("look_at: up must not be parallel to the viewing direction")
    right /= np.linalg.norm(right)
    true_up = np.cross(right, forward)
    view = np.eye(4)
    view[0, :3], view[1, :3], view[2, :3] = right, true_up, -forward
    view[:3, 3] = -view[:3, :3] @ eye
    return view
