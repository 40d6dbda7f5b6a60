"""ibao_cl: screen-space ambient occlusion as OpenCL kernels on NumPy depth maps.

Methods (each returns ambient accessibility, float32 (H, W) in [0, 1]):
:func:`ssao` (traditional, with :func:`bilateral` denoising), :func:`ibao`
(Sajko & Mihajlovic's image-based AO), and the horizon-based methods it is
compared with, :func:`hbao`, :func:`gtao` and :func:`vbao`; :func:`ssrt`, a
ray march of the depth buffer, is the limit of what one depth layer allows.
All of them are registered in :mod:`ibao_cl.methods`.  Conventions: docs/CONVENTIONS.md.
"""

from .bilateral import bilateral
from .camera import Camera, look_at
from .depth import linearize_depth, range_to_depth
from .gtao import gtao
from .hbao import hbao
from .ibao import ibao
from .profiler import profile, profile_path
from .errors import DeviceError, IbaoError, InputError, InputTypeError, KernelBuildError, NoDeviceError, ResourceError
from .runtime import Runtime, devices, get_runtime
from .dataset import map_frames
from .ssao import ssao
from .ssrt import ssrt
from .vbao import vbao

__version__ = "0.1.0"

# Parts that need the "full" extra (trimesh, embreex, OpenImageIO, scikit-image) load on first use,
# so that a core install (numpy + pyopencl) imports without them.
_LAZY_MODULES = ("scenes", "meshfile", "gbuffer", "reference", "io", "metrics", "quality", "methods", "bench", "dask")
_LAZY_NAMES = {"render_gbuffer": "gbuffer", "reference_ao": "reference", "GBuffer": "gbuffer"}


def __getattr__(name: str):
    import importlib

    if name in _LAZY_MODULES:
        return importlib.import_module(f".{name}", __name__)
    if name in _LAZY_NAMES:
        return getattr(importlib.import_module(f".{_LAZY_NAMES[name]}", __name__), name)
    raise AttributeError(f"module 'ibao_cl' has no attribute {name!r}")

__all__ = [
    "Camera", "look_at", "linearize_depth", "range_to_depth",
    "ssao", "bilateral", "ibao", "hbao", "gtao", "vbao", "ssrt", "profile", "profile_path", "render_gbuffer", "reference_ao",
    "devices", "Runtime", "get_runtime", "map_frames",
    "IbaoError", "InputError", "InputTypeError", "ResourceError", "DeviceError", "NoDeviceError", "KernelBuildError",
]
