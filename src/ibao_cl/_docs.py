"""Parameter descriptions that the methods' public functions share, written once (numpydoc).

A public function's docstring names a shared parameter as ``{{name}}`` on a line of its own in its
Parameters section; :func:`shared_parameters` puts the description in its place when the module loads.
"""

from __future__ import annotations

import re
from typing import Callable, TypeVar

#: Each shared parameter's numpydoc entry, indented as in a module-level function's docstring.
PARAMETERS = {
    "depth": """\
    depth : (H, W) array_like
        Linear view depth ``-z_view`` in world units, float; depths of
        surfaces within [1e-4, 1e6] (README, "Numeric range"); ``inf``,
        ``NaN`` or ``<= 0`` mark pixels without a surface (their AO is 1;
        they never occlude).  Integer maps are refused: convert them with
        ``depth.astype(np.float32) * metres_per_unit``.""",
    "camera": """\
    camera : Camera
        Intrinsics matching ``depth`` (perspective or orthographic).""",
    "normals": """\
    normals : (H, W, 3) array_like, optional
        View-space normals, normalised and turned toward the camera on the
        device; reconstructed from depth when omitted.  A normal that is zero
        or not finite faces the camera (G-buffers hold zeros where nothing
        was hit): it is not an error.""",
    "blur": """\
    blur : bool
        Apply the bilateral filter (:func:`ibao_cl.bilateral`); ``False``
        returns the raw, noisy pass.""",
    "blur_radius": """\
    blur_radius : int
        Half-width of the filter window in pixels, 1 to 8 (2 = 5x5, covering
        the 4x4 noise tile).""",
    "depth_tolerance": """\
    depth_tolerance : float
        Relative depth step (unitless) at which the filter's weight reaches
        zero; 1e-6 to 1e6.""",
    "device": """\
    device : str, pyopencl.Device or Runtime, optional
        OpenCL device by name substring (``$IBAO_CL_DEVICE``; default: a GPU,
        else PoCL's CPU device).""",
    "guard": """\
    guard : (int, int)
        ``(gy, gx)``: the outer ``gy`` rows and ``gx`` columns of the input
        are sampled as occluders but not returned -- a guard band that gives
        the pixels near the edges the occluders just outside the view.  The
        result is ``(H - 2 gy, W - 2 gx)``, the inner crop of the full
        image bit for bit (:func:`ibao_cl.Camera.with_guard_band` makes the
        wider camera).""",
}

_PLACEHOLDER = re.compile(r"^    \{\{(\w+)\}\}$", re.M)
F = TypeVar("F", bound=Callable)


def shared_parameters(function: F) -> F:
    """Fill the ``{{name}}`` lines of ``function``'s docstring from :data:`PARAMETERS`."""
    def entry(match: re.Match) -> str:
        name = match.group(1)
        if name not in PARAMETERS:
            raise KeyError(f"{function.__qualname__}'s docstring names no shared parameter {name!r}")
        return PARAMETERS[name]

    function.__doc__ = _PLACEHOLDER.sub(entry, function.__doc__ or "")
    return function
