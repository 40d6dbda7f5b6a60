"""Cache-behaviour profiler: replay fetch traces through models of GPU (and CPU) caches.

``Cache`` / ``simulate`` are the exact LRU core; ``layout`` maps texels to
addresses; ``issue`` turns a trace into the streams each cache level sees;
``reuse`` gives exact stack distances; ``build_report`` summarises one
launch by view depth; ``trace`` runs the kernels traced; ``profile`` and
``profile_path`` put it together, and ``method_traffic`` sums a whole method's passes (``ibao_cl.profile`` is the entry point).  The model is described in
docs/CONVENTIONS.md, section 4.
"""

from .cache import Cache, CacheResult, simulate, simulate_detailed
from .issue import Geometry, Replay, issue_order, make_geometry, replay
from .layout import (
    LAYOUTS,
    AddressMap,
    BlockLinearLayout,
    LinearLayout,
    MicroTileLayout,
    MortonLayout,
    make_layout,
    trace_addresses,
)
from .presets import PRESETS, Preset, preset
from .profile import PathProfile, Profile, method_traffic, profile, profile_path
from .report import build_report
from .reuse import COLD, miss_ratio_curve, reuse_distances, reuse_histogram
from .trace import TRACE_DTYPE, trace_kernel

__all__ = [
    "AddressMap", "BlockLinearLayout", "COLD", "Cache", "CacheResult", "Geometry", "LAYOUTS", "LinearLayout",
    "MicroTileLayout", "MortonLayout", "PRESETS", "PathProfile", "Preset", "Profile", "Replay", "TRACE_DTYPE",
    "build_report", "issue_order", "make_geometry", "make_layout", "method_traffic", "miss_ratio_curve", "preset", "profile",
    "profile_path", "replay", "reuse_distances", "reuse_histogram", "simulate", "simulate_detailed",
    "trace_addresses", "trace_kernel",
]
