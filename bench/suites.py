"""What ``python -m ibao_cl bench`` measures: the benchmark definitions.

``FIG5`` reproduces the paper's results section (section VI, Fig. 5: time
per frame against the sample count, 1280 x 720) and its swing experiment on
the built-in nave; ``QUICK`` is the same at a small size with few repeats.
Methods are the registry's (:data:`ibao_cl.methods.METHODS`), under its
names: ``ssao`` is the full traditional pipeline (SSAO then the 5x5
bilateral filter), ``ssao-raw`` its sampling pass alone, ``ibao`` the surfel
prepass and IBAO; each is timed as the sequence of passes its library call
enqueues.

Every method reads the same G-buffer (Embree depth and normals, uploaded once);
device time is from OpenCL profiling events, first kernel start to last
kernel end, after warm-up runs (program builds are never timed).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from ibao_cl import methods as registry
from ibao_cl.camera import guard_band_pixels
from ibao_cl.errors import InputError

METHODS = tuple(registry.METHODS)
#: The timed sweep's methods: every method but the reference ones (the ray-march limit is a yardstick for
#: quality, not a method for frames; ``--methods ssrt`` times it).
TIMED = tuple(name for name, m in registry.METHODS.items() if not m.reference)
#: The method every other is compared with: the paper's traditional pipeline.
BASELINE = "ssao"


@dataclass(frozen=True)
class Suite:
    """One bench configuration (the command-line flags override its fields)."""

    name: str
    scene: str = "nave"
    size: tuple = (1280, 720)
    samples: tuple = (4, 8, 16, 32, 64)
    methods: tuple = TIMED
    repeats: int = 10  #: timed runs per point, interleaved across points in rounds
    warmup: int = 2  #: untimed runs per point before the first round
    wall_repeats: int = 3  #: timed library calls per point (upload, kernels, download)
    path_samples: int = 16
    path_stride: int = 1  #: profile every k-th pose of the scene's path
    path_repeats: int = 5
    quality_size: tuple = (320, 180)
    quality_rays: int = 256
    #: fraction of each side rendered beyond the quality view's edges for the methods (0: none)
    guard_band: float = 0.0
    ceiling_repeats: int = 5

    def __post_init__(self) -> None:
        for name in ("repeats", "wall_repeats", "path_samples", "path_stride", "path_repeats", "quality_rays",
                     "ceiling_repeats"):
            _count(name, getattr(self, name), 1)
        _count("warmup", self.warmup, 0)
        _size("size", self.size)
        _size("quality_size", self.quality_size)
        guard_band_pixels(*self.quality_size, self.guard_band)  # InputError unless a fraction in [0, 1]
        if not self.samples or not self.methods:
            raise InputError("a Suite needs at least one sample count and one method")
        for value in self.samples:
            _count("samples", value, 1)
        unknown = [m for m in self.methods if m not in METHODS]
        if unknown:
            raise InputError(f"Suite methods: unknown {', '.join(unknown)}; choose from {', '.join(METHODS)}")

    def with_overrides(self, **overrides) -> Suite:
        return replace(self, **{k: v for k, v in overrides.items() if v is not None})


def _count(name: str, value, lowest: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < lowest:
        raise InputError(f"Suite {name} must be an integer >= {lowest}, got {value!r}")


def _size(name: str, value) -> None:
    if len(value) != 2:
        raise InputError(f"Suite {name} must be (width, height), got {value!r}")
    for side in value:
        _count(name, side, 1)


FIG5 = Suite("fig5")
QUICK = Suite("quick", size=(320, 180), samples=(4, 8, 16, 32), repeats=5, warmup=1, wall_repeats=2,
              path_stride=4, path_repeats=3, quality_size=(160, 90), quality_rays=64, ceiling_repeats=3)
SUITES = {"fig5": FIG5, "quick": QUICK}
