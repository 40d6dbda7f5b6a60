"""Image-Based Ambient Occlusion (Sajko & Mihajlovic, section V) -- host side of ``kernels/ibao.cl``."""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from ._docs import shared_parameters
from . import _checks
from .camera import Camera
from .errors import InputError, ResourceError
from .frame import DeviceFrame
from .pipeline import run
from .runtime import LaunchShape

MAX_SAMPLES = 256
#: Form factors and sampling patterns of kernels/ibao.cl: the build passes the form factor by name
#: (IBAO_FORM=IBAO_FORM_DISK, ...) and the pattern as IBAO_INTERLEAVED.
FORM_FACTORS = ("bunnell", "disk")
PATTERNS = ("fixed", "interleaved")
#: Surfel texels of kernels/ibao.cl (IBAO_SURFEL), as the surfel passes write them: "float", (depth, world
#: area per pixel) as two float32; "packed", one 32-bit word (depth to 15 mantissa bits, a tilt code).
SURFEL_DTYPES = {"float": np.dtype([("depth", "<f4"), ("area", "<f4")]), "packed": np.dtype(np.uint32)}
SURFEL_FORMATS = tuple(SURFEL_DTYPES)
#: Bunnell's saturated receiver gain, with his form factor (the paper's variant).
BUNNELL_RECEIVER_GAIN = 2.0
#: The final exponent is a whole number of eighths (computed with square roots, bit for bit):
#: _checks.eighths, shared with SSAO and HBAO.
POWER_STEPS = _checks.POWER_STEPS
MAX_POWER = _checks.POWER_RANGE[1]
#: The de-interleaving filter's relative depth step of zero weight (bilateral.cl's Tukey window).
FILTER_DEPTH_TOLERANCE = 0.1
GOLDEN_ANGLE = np.pi * (3.0 - np.sqrt(5.0))
#: The defaults of :func:`ibao` (tuned on the quality suite's tuning scenes: README, "Defaults";
#: docs/TUNING.md, "IBAO estimator study" and "The surfel mip chain").  The paper's variant is
#: :data:`PAPER_VARIANT`.
MAX_RADIUS_PX = 4.0
BIAS = 0.05
STRENGTH = 0.6
FORM_FACTOR = "disk"
PATTERN = "interleaved"
POWER = 1.5
MIP_LEVELS = 7
SURFEL_FORMAT = "packed"
MIN_VIEW_COSINE_RANGE = (0.0, 1.0)
#: The smallest |n . view| a surfel's area counts (kernels/ibao.cl, IBAO_MIN_VIEW_COSINE): a grazing surfel
#: stands for at most 16 pixel footprints (the packed texel's tilt code stops at 15.75).  0.2 (5 footprints)
#: left grazing table tops and a desk's underside seen from a low eye too small (docs/TUNING.md, "IBAO at
#: contacts"); the paper's variant keeps it.
MIN_VIEW_COSINE = 0.0625
#: The interleaved patterns' rings lie at radius t^RING_EXPONENT of the region (t the ring's stratum in
#: [0, 1]; 0.5 is area-uniform), denser near the pixel, each sample's share weighted by its ring's area
#: (:func:`share_weights`): 0.625 to 0.875 tied on the tuning scenes (docs/TUNING.md, "IBAO at contacts").
RING_EXPONENT = 0.75
#: Levels the surfel mip chain may have (kernels/common.h, MAX_MIP_LEVELS: what a trace word can name).
MAX_MIP_LEVELS = 7
#: The paper's variant as this library had it before the tuned defaults: one fixed pattern, Bunnell's form
#: factor, the paper's 32-pixel cap, no filter pass, 8-byte surfels.
PAPER_VARIANT = {"pattern": "fixed", "form_factor": "bunnell", "max_radius_px": 32.0, "bias": 0.05,
                 "strength": 1.0, "power": 1.0, "mip_levels": 0, "surfel_format": "float", "min_view_cosine": 0.2}


@functools.lru_cache(maxsize=None)
def disk_pattern(samples: int) -> np.ndarray:
    """IBAO's fixed sampling pattern: ``samples`` points in the unit disk, ``(N, 2)`` float32.

    Antipodal pairs ``p, -p`` of a Vogel (sunflower) spiral of ``N // 2``
    points -- radius ``sqrt((k + 0.5) / (N // 2))``, angle ``k`` times the
    golden angle -- so that every point stands for an equal area of the disk,
    no lattice direction is preferred, and the pattern is symmetric under
    ``p -> -p``.  With that symmetry the AO about any straight crease (a
    feature invariant along its line) is mirror-symmetric about the crease.
    No per-pixel randomness: IBAO has no noise to blur (section V).  An odd
    ``samples`` adds one more spiral point.

    References
    ----------
    H. Vogel, "A better way to construct the sunflower head", Mathematical
    Biosciences 44, 1979.
    """
    half = samples // 2
    k = np.arange(half, dtype=np.float64)
    radius = np.sqrt((k + 0.5) / max(half, 1))
    spiral = np.stack([radius * np.cos(k * GOLDEN_ANGLE), radius * np.sin(k * GOLDEN_ANGLE)], axis=-1)
    extra = np.array([[np.sqrt(0.5 / samples), 0.0]])[: samples - 2 * half]
    pattern = np.concatenate([spiral, -spiral, extra]).astype(np.float32)
    pattern.setflags(write=False)
    return pattern


#: Which of the 8 interleaved patterns pixel (i, j) uses: ``TILE_SLOTS[i % 4, j % 4]``.  Every
#: pattern sits in two slots, (a, b) and (3 - a, 3 - b), so that the tile is point-symmetric (AO
#: about a straight crease stays mirror-symmetric) and no two 4-neighbours (the tile repeated)
#: share a pattern.
TILE_SLOTS = np.array([[0, 4, 1, 5], [6, 2, 7, 3], [3, 7, 2, 6], [5, 1, 4, 0]], dtype=np.int32)
TILE_SLOTS.setflags(write=False)
INTERLEAVED_PATTERNS = 8
#: The de-interleaving filter's taps along each axis (kernels/ibao.cl, ibao_deinterleave_*): over
#: 5 pixels every column (row) of the 4x4 tile weighs the same (offsets -2 and +2 are one column).
#: The kernel takes them as FILTER_TAPS and FILTER_END_WEIGHT: the ends' weight, ones between.
DEINTERLEAVE_END_WEIGHT = 0.5
DEINTERLEAVE_TAPS = (DEINTERLEAVE_END_WEIGHT, 1.0, 1.0, 1.0, DEINTERLEAVE_END_WEIGHT)


@functools.lru_cache(maxsize=None)
def interleaved_patterns(samples: int) -> np.ndarray:
    """The interleaved tile's 8 patterns, ``(8, N, 2)`` float32 offsets in the unit disk.

    Pattern m is a Vogel spiral of antipodal pairs like :func:`disk_pattern`,
    turned by its own angle ``pi ((3 m) mod 8) / 8`` and with its rings
    shifted by its own fraction ``(m + 0.5) / 8`` of a ring (radius
    ``((k + (m + 0.5) / 8) / (N / 2)) ** RING_EXPONENT``), so that the 8 patterns together
    place 8 N points, stratified in radius and angle, where one pattern places
    N.  The rings crowd toward the pixel (:data:`RING_EXPONENT` 0.75; 0.5 would be
    area-uniform), and each sample's share of the region is its ring's area,
    :func:`share_weights`.  Pixel (i, j)
    uses pattern ``TILE_SLOTS[i % 4, j % 4]``; the de-interleaving filter
    (5 taps along rows, then columns) averages the 8 (each twice).  Being antipodal, each pattern keeps the
    point symmetry of the paper's (an odd ``samples`` adds one point).
    """
    half = samples // 2
    k = np.arange(half, dtype=np.float64)
    out = np.empty((INTERLEAVED_PATTERNS, samples, 2))
    for m in range(INTERLEAVED_PATTERNS):
        shift = (m + 0.5) / INTERLEAVED_PATTERNS
        phase = np.pi * ((3 * m) % INTERLEAVED_PATTERNS) / INTERLEAVED_PATTERNS
        radius = ((k + shift) / max(half, 1)) ** RING_EXPONENT
        angle = k * GOLDEN_ANGLE + phase
        spiral = np.stack([radius * np.cos(angle), radius * np.sin(angle)], axis=-1)
        extra = (shift / samples) ** RING_EXPONENT * np.array([[np.cos(phase), np.sin(phase)]])[: samples - 2 * half]
        out[m] = np.concatenate([spiral, -spiral, extra])
    out = out.astype(np.float32)
    out.setflags(write=False)
    return out


@functools.lru_cache(maxsize=None)
def share_weights(samples: int) -> np.ndarray:
    """Each interleaved sample's share of the region, in units of ``pi r^2 / N``: ``(N,)`` float32, sum N.

    Ring k of :func:`interleaved_patterns` stands for the annulus between radii
    ``(k / h) ** RING_EXPONENT`` and ``((k + 1) / h) ** RING_EXPONENT`` (h = N // 2), whose
    area, halved between the ring's antipodal pair, is ``h (((k + 1) / h) ** (2 RING_EXPONENT) -
    (k / h) ** (2 RING_EXPONENT))`` shares; an odd N's extra point weighs 1 (and the pairs share N - 1).
    """
    half = samples // 2
    k = np.arange(half, dtype=np.float64)
    edges = 2.0 * RING_EXPONENT
    ring = half * (((k + 1) / max(half, 1)) ** edges - (k / max(half, 1)) ** edges)
    weights = np.concatenate([ring, ring, np.ones(samples - 2 * half)]).astype(np.float32)
    weights.setflags(write=False)
    return weights


@functools.lru_cache(maxsize=None)
def interleaved_table(samples: int) -> np.ndarray:
    """The kernel's table of the interleaved patterns: ``(4, N, 8)`` float32.

    Row ``[a, k]`` holds sample k's x offsets of the tile's columns b = 0..3
    (pattern ``TILE_SLOTS[a, b]``), then their y offsets: one float8 per tile
    row and sample, so that 4 adjacent pixels read theirs as one vector.
    """
    patterns = interleaved_patterns(samples)
    chosen = patterns[TILE_SLOTS]  # (4, 4, N, 2): [a, b, k, xy]
    table = np.ascontiguousarray(np.transpose(chosen, (0, 2, 3, 1)).reshape(4, samples, 8))
    table.setflags(write=False)
    return table


@dataclass(frozen=True)
class IBAOParams:
    """Checked parameters of one IBAO pass (see :func:`ibao`)."""

    radius: float
    samples: int
    max_radius_px: float
    bias: float
    strength: float
    form_factor: str
    pattern: str
    power: float
    mip_levels: int
    surfel_format: str
    min_view_cosine: float

    @classmethod
    def check(cls, *, radius=1.0, samples=16, max_radius_px=MAX_RADIUS_PX, bias=BIAS, strength=STRENGTH,
              form_factor=FORM_FACTOR, pattern=PATTERN,
              power=POWER, mip_levels=MIP_LEVELS, surfel_format=SURFEL_FORMAT,
              min_view_cosine=MIN_VIEW_COSINE) -> IBAOParams:
        """Checked parameters; the defaults are :func:`ibao`'s (tuned: README, "Defaults")."""
        if form_factor not in FORM_FACTORS:
            raise InputError(f"form_factor must be one of {FORM_FACTORS}, got {form_factor!r}")
        if pattern not in PATTERNS:
            raise InputError(f"pattern must be one of {PATTERNS}, got {pattern!r}")
        if surfel_format not in SURFEL_FORMATS:
            raise InputError(f"surfel_format must be one of {SURFEL_FORMATS}, got {surfel_format!r}")
        power = _checks.eighths("power", power)
        mip_levels = _checks.integer("mip_levels", mip_levels, 0, MAX_MIP_LEVELS)
        return cls(
            radius=_checks.ao_radius(radius),
            samples=_checks.integer("samples", samples, 1, MAX_SAMPLES),
            max_radius_px=_checks.bounded("max_radius_px", max_radius_px, (0.0, _checks.MAX_RADIUS_PX_MAX),
                                          unit="pixels", open_low=True),
            bias=_checks.bounded("bias", bias, _checks.IBAO_BIAS_RANGE, unit="(a cosine)"),
            strength=_checks.bounded("strength", strength, _checks.GAIN_RANGE),
            form_factor=form_factor,
            pattern=pattern,
            power=float(power),
            mip_levels=mip_levels,
            surfel_format=surfel_format,
            min_view_cosine=_checks.bounded("min_view_cosine", min_view_cosine, MIN_VIEW_COSINE_RANGE,
                                            unit="(a cosine)", open_low=True),
        )

    @property
    def gain(self) -> float:
        """The receiver gain g of ``sat(g (cos - bias))``: Bunnell's 2, or the disk's 1 / (1 - bias).

        (With the disk and ``bias >= 1`` no direction passes the receiver term whatever its gain:
        g = 1 keeps it non-negative.)
        """
        if self.form_factor == "bunnell":
            return BUNNELL_RECEIVER_GAIN
        return 1.0 / (1.0 - self.bias) if self.bias < 1.0 else 1.0

    @property
    def power_parts(self) -> tuple[int, int]:
        """The final exponent as (whole, eighths)."""
        return _checks.power_parts(self.power)

    def contrast_args(self) -> tuple:
        """The contrast map's kernel arguments: strength, the exponent's whole part and eighths."""
        whole, eighths = self.power_parts
        return np.float32(self.strength), np.int32(whole), np.int32(eighths)

    @property
    def surfel_dtype(self) -> np.dtype:
        """A surfel texel (every level of the chain)."""
        return SURFEL_DTYPES[self.surfel_format]

    @property
    def surfel_bytes(self) -> int:
        """Bytes per surfel texel."""
        return self.surfel_dtype.itemsize

    @property
    def filtered(self) -> bool:
        """Whether the de-interleaving filter follows the sampling pass."""
        return self.pattern == "interleaved"

    def pattern_table(self) -> np.ndarray:
        """The ``pattern`` argument of the kernel (see IBAO_INTERLEAVED in kernels/ibao.cl)."""
        return interleaved_table(self.samples) if self.filtered else disk_pattern(self.samples)

    def defines(self) -> dict:
        return {
            "NS": self.samples,
            "IBAO_FORM": f"IBAO_FORM_{self.form_factor.upper()}",
            "IBAO_SURFEL": f"IBAO_SURFEL_{self.surfel_format.upper()}",
            "IBAO_MIN_VIEW_COSINE": float(self.min_view_cosine),
            "IBAO_LOCAL_TILE": 0,  # the tile's apron where enqueue_ibao uses it
            "FILTER_TAPS": len(DEINTERLEAVE_TAPS),  # the de-interleaving filter's taps: ends, then ones
            "FILTER_END_WEIGHT": DEINTERLEAVE_END_WEIGHT,
            "IBAO_INTERLEAVED": int(self.filtered),
            "IBAO_MIP_LEVELS": self.mip_levels,
        }

    @property
    def region_cap_px(self) -> float:
        """The largest region radius (pixels): ``max_radius_px``, times ``2 ** mip_levels`` with the mip chain."""
        return self.max_radius_px * 2.0 ** self.mip_levels


def mip_shapes(shape: LaunchShape, levels: int) -> list[LaunchShape]:
    """Launch shapes of the surfel mip chain's levels 0..``levels``: level m is ``ceil(W / 2^m) x
    ceil(H / 2^m)`` texels, padded like the frame (level 0 is the frame's own shape)."""
    return [LaunchShape(-(-shape.width // 2 ** m), -(-shape.height // 2 ** m), shape.quantum, shape.group_rows,
                        shape.lanes) for m in range(levels + 1)]


@dataclass(frozen=True)
class ChainLayout:
    """Where the surfel chain's levels lie in one buffer (kernels/ibao.cl, "The surfel mip chain").

    Level 0 is the frame's image (its pitch, ``base_pitch``); levels 1..L follow from texel ``coarse_base``
    as a stack of rows ``coarse_pitch`` texels long, level m from stack row ``coarse_rows - (coarse_rows >>
    (m - 1))``: ``coarse_rows = 2 R1`` with ``R1`` level 1's rows rounded up to a multiple of 2^(L-1), so
    that level m has ``R1 / 2^(m-1)`` rows -- what a sample's level needs to find its texel without a
    table.  ``spare_rows`` more rows take the padding rows the last level's work-groups store.
    """

    base_pitch: int
    coarse_base: int
    coarse_pitch: int
    coarse_rows: int
    spare_rows: int

    def level(self, m: int) -> tuple[int, int]:
        """(first texel, row pitch) of level ``m``."""
        if m == 0:
            return 0, self.base_pitch
        return self.coarse_base + (self.coarse_rows - (self.coarse_rows >> (m - 1))) * self.coarse_pitch, self.coarse_pitch

    @property
    def texels(self) -> int:
        """Texels of the whole buffer."""
        return self.coarse_base + (self.coarse_rows + self.spare_rows) * self.coarse_pitch

    def kernel_args(self) -> tuple:
        """The sampling kernel's arguments that locate levels 1..L."""
        return np.int32(self.coarse_base), np.int32(self.coarse_pitch), np.int32(self.coarse_rows)


def chain_layout(shape: LaunchShape, levels: int) -> ChainLayout:
    """The layout of the surfel chain with levels 1..``levels`` of a ``shape`` frame (none: the surfels alone)."""
    if levels == 0:
        return ChainLayout(shape.pitch, shape.padded_pixels, shape.pitch, 0, 0)
    level_1 = mip_shapes(shape, 1)[1]
    step = 2 ** (levels - 1)
    rows_1 = -(-level_1.height // step) * step
    return ChainLayout(shape.pitch, shape.padded_pixels, level_1.pitch, 2 * rows_1, shape.group_rows)


def chain_texels(shape: LaunchShape, levels: int) -> int:
    """Texels of the surfel buffer with its mip levels 1..``levels``."""
    return chain_layout(shape, levels).texels


#: Trace slots per work-item of ``ibao_surfels`` (its depth and normal) and of each
#: de-interleaving pass (its depth, then depth and AO per tap): kernels/ibao.cl.
SURFELS_TRACE_STRIDE = 2
#: Trace slots per work-item of ``ibao_surfel_mip``: its four children.
MIP_TRACE_STRIDE = 4
DEINTERLEAVE_TRACE_STRIDE = 1 + 2 * len(DEINTERLEAVE_TAPS)
#: The de-interleaving passes in order (kernels ``ibao_deinterleave_rows`` / ``_columns``).
DEINTERLEAVE_AXES = ("rows", "columns")


def surfel_buffer(frame: DeviceFrame, params: IBAOParams, tag: str = "ibao:surfels"):
    """A device buffer for the surfels of ``frame`` and, with ``params.mip_levels``, their mip chain."""
    return frame.runtime.buffer(f"{tag}:{params.mip_levels}:{params.surfel_format}",
                                chain_texels(frame.shape, params.mip_levels) * params.surfel_bytes)


def enqueue_surfels(frame: DeviceFrame, params: IBAOParams, surfels, *, trace=None, wait_for=None,
                    events: list | None = None, up_to: int | None = None):
    """Enqueue ``ibao_surfels`` -- each texel's (depth, world area per pixel) into ``surfels`` -- then the
    levels of the mip chain (:func:`enqueue_surfel_mip`); returns the last event.

    ``surfels`` holds the chain (:func:`surfel_buffer`); ``trace`` records ``ibao_surfels`` only.  It is
    built in the same program as the ``ibao`` kernel of ``params``.  ``events``: as :func:`enqueue_ibao`'s.
    ``up_to``: build levels 1..``up_to`` only (default all of ``params.mip_levels``; each where the whole
    chain places it).
    """
    needed = chain_texels(frame.shape, params.mip_levels) * params.surfel_bytes
    if surfels.size < needed:
        raise ValueError(f"surfels holds {surfels.size} bytes; the surfels of a {frame.shape.width}x"
                         f"{frame.shape.height} frame with {params.mip_levels} mip levels need {needed} "
                         f"(allocate it with surfel_buffer)")
    last = frame.launch("ibao", "ibao.cl", "ibao_surfels", frame.depth, frame.normals, surfels, *frame.camera_args(),
                        defines=params.defines(), trace=trace, trace_stride=SURFELS_TRACE_STRIDE, wait_for=wait_for)
    if events is not None:
        events.append(last)
    for level in range(1, (params.mip_levels if up_to is None else up_to) + 1):
        last = enqueue_surfel_mip(frame, params, surfels, level, wait_for=[last])
        if events is not None:
            events.append(last)
    return last


def enqueue_surfel_mip(frame: DeviceFrame, params: IBAOParams, chain, level: int, *, trace=None, wait_for=None):
    """Enqueue ``ibao_surfel_mip``: level ``level`` of the surfel mip chain in ``chain`` from level ``level - 1``."""
    if not 1 <= level <= params.mip_levels:
        raise ValueError(f"level must lie in [1, {params.mip_levels}], got {level!r}")
    shapes = mip_shapes(frame.shape, level)
    layout = chain_layout(frame.shape, params.mip_levels)
    src, dst = shapes[level - 1], shapes[level]
    (src_base, src_pitch), (dst_base, dst_pitch) = layout.level(level - 1), layout.level(level)
    # Traced, over the frame's grid: the trace's items are then pixels of one geometry, as the replay models them.
    ndrange = frame.ndrange("ibao") if trace is not None else dst.ndrange(frame.lanes("ibao"))
    return frame.launch(
        "ibao", "ibao.cl", "ibao_surfel_mip", chain,
        np.int32(src_base), np.int32(src.width), np.int32(src.height), np.int32(src_pitch),
        np.int32(level - 1), np.int32(dst_base), np.int32(dst.width), np.int32(dst.height),
        np.int32(dst_pitch), defines=params.defines(), trace=trace, trace_stride=MIP_TRACE_STRIDE, ndrange=ndrange,
        wait_for=wait_for,
    )


#: The local-memory tile is used where it costs fewer global reads than the
#: samples it serves (tile texels per sample fetch below this) and fits in
#: this share of the device's local memory.
TILE_MAX_LOADS_PER_FETCH = 1.0
TILE_MAX_LOCAL_SHARE = 0.75


def tile_apron(frame: DeviceFrame, params: IBAOParams, tile: bool | None = None) -> int:
    """The apron (texels) of IBAO's local-memory tile on ``frame``, or 0 for the plain kernel.

    ``tile``: True forces the tile (one pixel per work-item only; a tile the
    device's local memory cannot hold is a :class:`ResourceError`), False the
    plain kernel; None lets the device decide: GPUs take the tile when it
    fits and saves global reads (see the constants above), CPUs never (local
    memory is ordinary cached memory there, and the barrier costs).

    The apron is the region's bound ``ceil(max_radius_px) + 1``, but never
    more than the image's larger side: an apron that wide already puts the
    whole image in every group's tile, so a wider one would only copy texels
    outside the image (the same samples, the same bits).
    """
    if tile is False:
        return 0
    apron = min(int(np.ceil(params.max_radius_px)) + 1, max(frame.shape.width, frame.shape.height))
    lanes = frame.lanes("ibao")
    if tile is True and lanes != 1:
        raise ValueError("the local-memory tile runs one pixel per work-item: use a frame with lanes=1")
    if tile is None and (frame.runtime.is_cpu or lanes != 1):
        return 0
    (group_w, group_h) = frame.ndrange("ibao")[1]
    texels = (group_w + 2 * apron) * (group_h + 2 * apron)
    texel_bytes = tile_texel_bytes(params)
    tile_bytes = texels * texel_bytes
    local_bytes = frame.runtime.info.local_mem_bytes
    if tile is True:
        if tile_bytes > local_bytes:
            raise ResourceError(
                f"IBAO's local-memory tile for max_radius_px={params.max_radius_px:g} and {group_w}x{group_h} "
                f"work-groups is {group_w + 2 * apron}x{group_h + 2 * apron} texels of "
                f"{texel_bytes} bytes ({tile_bytes} bytes); the device has {local_bytes} bytes of "
                f"local memory: lower max_radius_px or the work-group size, or use the plain kernel")
        return apron
    fits = tile_bytes <= TILE_MAX_LOCAL_SHARE * local_bytes
    saves = texels <= TILE_MAX_LOADS_PER_FETCH * group_w * group_h * params.samples
    return apron if fits and saves else 0


def tile_texel_bytes(params: IBAOParams) -> int:
    """Local-memory bytes per texel of IBAO's tile: the surfel (depth and area)."""
    return params.surfel_bytes


def ibao_trace_stride(frame: DeviceFrame, params: IBAOParams, tile: bool | None = None) -> int:
    """Trace slots per work-item of the ``ibao`` kernel: its surfel and normal, then one per sample (or per
    tile texel it copies); with the tile and the mip chain then one per sample, its texel where it is not on
    level 0 (kernels/ibao.cl)."""
    apron = tile_apron(frame, params, tile)
    if not apron:
        return 2 + params.samples
    group_w, group_h = frame.ndrange("ibao")[1]
    texels = (group_w + 2 * apron) * (group_h + 2 * apron)
    coarse = params.samples if params.mip_levels else 0  # the tile holds level 0; coarser samples read global
    return 2 + -(-texels // (group_w * group_h)) + coarse


def enqueue_ibao(frame: DeviceFrame, params: IBAOParams, out, *, surfels=None, tile: bool | None = None, trace=None,
                 deinterleave: bool = True, wait_for=None, events: list | None = None):
    """Enqueue the IBAO pass on ``frame`` into device buffer ``out``; returns the last event.

    The pass is two kernels: ``ibao_surfels`` (skipped when ``surfels``, a
    buffer it already filled for this frame, is given) and ``ibao``, plain
    or with its local-memory tile (:func:`tile_apron`); with the interleaved
    pattern a third, the de-interleaving filter (:func:`enqueue_deinterleave`),
    reads ``ibao``'s output and writes ``out`` (``deinterleave=False``: ``ibao``
    writes ``out`` itself).  ``trace`` records the ``ibao`` kernel's fetches only.
    ``events``, a list, receives the event of every kernel enqueued, in order.
    """
    rt = frame.runtime
    wait = list(wait_for or [])
    if surfels is None:
        surfels = surfel_buffer(frame, params)
        wait.append(enqueue_surfels(frame, params, surfels, events=events))
    defines = params.defines()
    apron = tile_apron(frame, params, tile)
    if apron:
        group_w, group_h = frame.ndrange("ibao")[1]
        defines.update(IBAO_LOCAL_TILE=apron, GROUP_W=group_w, GROUP_H=group_h)
    pattern = rt.constant(f"ibao:pattern:{params.pattern}", params.pattern_table())
    weights = (rt.constant("ibao:share-weights", share_weights(params.samples)),) if params.filtered else ()
    levels = chain_layout(frame.shape, params.mip_levels).kernel_args() if params.mip_levels else ()
    filtered = params.filtered and deinterleave
    raw = rt.buffer("ibao:raw", frame.shape.padded_pixels * 4) if filtered else out
    # The fixed pattern maps in the sampling pass, the interleaved one after its filter.
    contrast = () if params.filtered else params.contrast_args()
    sampled = frame.launch(
        "ibao", "ibao.cl", "ibao",
        surfels, frame.normals, raw, pattern, *weights, *levels, *frame.camera_args(),
        np.float32(params.radius), np.float32(params.max_radius_px),
        np.float32(params.bias), np.float32(params.gain), *contrast,
        defines=defines, trace=trace, trace_stride=ibao_trace_stride(frame, params, tile), wait_for=wait,
    )
    if events is not None:
        events.append(sampled)
    if not filtered:
        return sampled
    return enqueue_deinterleave(frame, params, raw, out, wait_for=[sampled], events=events)


def enqueue_deinterleave(frame: DeviceFrame, params: IBAOParams, raw, out, *, wait_for=None,
                         events: list | None = None):
    """Enqueue the de-interleaving filter of the interleaved pattern: ``raw`` -> ``out``; the last event.

    Two 5-tap passes of kernels/ibao.cl, rows then columns, each with the
    taps :data:`DEINTERLEAVE_TAPS` (every slot of the 4x4 tile weighs the
    same) times Tukey's biweight of the relative depth step, zero beyond
    :data:`FILTER_DEPTH_TOLERANCE`: on a surface they average the 8 patterns,
    and they never blur across a depth edge.  ``events``: as :func:`enqueue_ibao`'s.
    """
    middle = frame.runtime.buffer("ibao:filter", frame.shape.padded_pixels * 4)
    rows = enqueue_deinterleave_pass(frame, params, "rows", raw, middle, wait_for=wait_for)
    columns = enqueue_deinterleave_pass(frame, params, "columns", middle, out, wait_for=[rows])
    if events is not None:
        events += [rows, columns]
    return columns


def enqueue_deinterleave_pass(frame: DeviceFrame, params: IBAOParams, axis: str, ao_in, out, *, trace=None,
                              wait_for=None):
    """Enqueue one pass of the de-interleaving filter, ``axis`` "rows" or "columns": ``ao_in`` -> ``out``."""
    if axis not in DEINTERLEAVE_AXES:
        raise ValueError(f"axis must be one of {DEINTERLEAVE_AXES}, got {axis!r}")
    contrast = params.contrast_args() if axis == "columns" else ()  # the map follows the last pass
    return frame.launch("ibao", "ibao.cl", f"ibao_deinterleave_{axis}", ao_in, frame.depth, out, *frame.image_args(),
                        np.float32(FILTER_DEPTH_TOLERANCE), *contrast, defines=params.defines(), trace=trace,
                        trace_stride=DEINTERLEAVE_TRACE_STRIDE, wait_for=wait_for)


def enqueue_ibao_method(frame: DeviceFrame, params: IBAOParams, out) -> list:
    """The passes of :func:`ibao` on a resident frame, their events in order: the surfels, the sampling
    pass and, with the interleaved pattern, the two de-interleaving passes."""
    events: list = []
    enqueue_ibao(frame, params, out, events=events)
    return events


@shared_parameters
def ibao(
    depth: np.ndarray,
    camera: Camera,
    *,
    normals: np.ndarray | None = None,
    radius: float = 1.0,
    samples: int = 16,
    max_radius_px: float = MAX_RADIUS_PX,
    bias: float = BIAS,
    strength: float = STRENGTH,
    form_factor: str = FORM_FACTOR,
    pattern: str = PATTERN,
    power: float = POWER,
    mip_levels: int = MIP_LEVELS,
    surfel_format: str = SURFEL_FORMAT,
    min_view_cosine: float = MIN_VIEW_COSINE,
    device=None,
    guard: tuple[int, int] = (0, 0),
) -> np.ndarray:
    """Image-based ambient occlusion of a depth map (Sajko & Mihajlovic, section V).

    Samples a bounded 2-D region around each pixel and combines the form
    factors of the reconstructed surfels, with a sampling footprint that never
    exceeds ``max_radius_px`` texels -- the paper's cache argument.  Samples
    farther out read a surfel mip chain (``mip_levels``), whose coarser texels
    keep each level's footprint within that bound while the region covers the
    whole radius.  By default each pixel of a 4x4 tile uses one of 8
    interleaved patterns and a depth-aware pass (5 taps along rows, then
    columns) averages them: no ghost copies of edges.  :data:`PAPER_VARIANT`
    (``pattern="fixed", form_factor="bunnell", max_radius_px=32, bias=0.05,
    strength=1, power=1, mip_levels=0, surfel_format="float",
    min_view_cosine=0.2``) is the paper's variant as this library had it
    before (one fixed pattern, Bunnell's form factor, no filter pass, no mip
    chain).

    Parameters
    ----------
    {{depth}}
    {{camera}}
    {{normals}}
    radius : float
        AO radius R in world units: the region is ``R * fy / d`` pixels and
        occluders fade out at distance R (section V; docs/CONVENTIONS.md, section 2);
        1e-6 to 1e8.
    samples : int
        Samples per pixel N, 1 to 256 (section VI, Fig. 5).
    max_radius_px : float
        Upper bound of the sampling footprint's radius, in texels of the
        level each sample reads (section V: "depth-dependent but with an
        easily set upper bound"); at most 1e4.  With ``mip_levels=0`` it
        bounds the region itself (the paper's 32 pixels); with the mip
        chain the region reaches ``max_radius_px * 2**mip_levels`` pixels.
        The defaults, 4 with 7 levels (regions up to 512 pixels), were the
        best of caps 2 to 32 and 3 to 7 levels on the quality suite's tuning
        scenes (docs/TUNING.md, "The surfel mip chain").
    bias : float
        Cosine (unitless) subtracted in the receiver term
        ``sat(g (n_p . v - bias))`` (g = 1 / (1 - bias) with the disk form
        factor, 2 with Bunnell's): occluders within ``asin(bias)`` of the
        tangent plane are ignored, which removes self-occlusion on flat
        surfaces (Bunnell, GPU Gems 2, ch. 14); -10 to 10 (with the disk, a
        bias of 1 or more lets nothing occlude).
    strength : float
        Multiplier of the combined occlusion, ``A = sat(1 - strength *
        (1 - prod(1 - occ_q))) ** power`` (the product does not count
        overlapping occluders twice); 0 to 1e6.
        The defaults' ``bias`` 0.05, strength 0.6 and ``power`` 1.5 were
        re-tuned with the estimator of docs/TUNING.md, "IBAO at contacts"
        (0.1, 0.6 and 1.75 with the mip chain before it).
    form_factor : {"disk", "bunnell"}
        The occlusion of a surfel of area ``A`` at distance ``|v|``:
        ``"disk"``, ``A / (pi |v|^2 + A)`` (a disk facing the pixel on its
        axis, exact there) with the receiver cosine
        ``sat((n_p . v - bias) / (1 - bias))``; ``"bunnell"``, the paper's
        ``1 - 1 / sqrt(1 + A / (pi |v|^2))`` -- half the form factor of a
        small surfel -- with Bunnell's saturated receiver
        ``sat(2 (n_p . v - bias))`` (docs/TUNING.md, "IBAO estimator study").
    pattern : {"interleaved", "fixed"}
        ``"fixed"``: the paper's one pattern for every pixel, which repeats
        every depth edge once per pattern point (ghost copies), no filter pass.
        ``"interleaved"``: pixel (i, j) uses pattern ``TILE_SLOTS[i % 4,
        j % 4]`` of :func:`interleaved_patterns` (rings crowded toward the
        pixel, each sample weighted by its ring's area: :func:`share_weights`),
        then a separable 5-tap depth-aware filter averages the tile's
        ``prod(1 - occ_q) ** (1/8)`` and the contrast map follows, on the
        mean's 8th power (:func:`enqueue_deinterleave`, counted in this
        call's time).
    power : float
        Final contrast exponent, ``A' = A ** power``, a whole number of
        eighths in (0, 8] (computed with square roots, bit for bit with the
        tests' NumPy twin); with the interleaved pattern applied after the
        filter.
    mip_levels : int
        Levels of the surfel mip chain, 0 to 7 (0: the paper's hard cap).
        Level m holds the area-weighted mean depth and the mean area of
        2^m x 2^m surfels; a sample farther than ``max_radius_px`` from the
        pixel reads the level that keeps it within ``max_radius_px`` of that
        level's texels, so the region grows to ``max_radius_px * 2**mip_levels``
        pixels (the whole radius R nearer the camera) while each level's
        footprint keeps the cap (kernels/ibao.cl, "The surfel mip chain").
    surfel_format : {"float", "packed"}
        The surfel texel every level of the chain stores and the samples
        read: ``"float"``, depth and world area per pixel as two float32
        (8 bytes); ``"packed"``, one 32-bit word (4 bytes) -- the depth's
        float rounded to 15 mantissa bits (relative error at most 2^-16) and
        the area as a tilt, the area over the pixel footprint at that depth,
        with 5 mantissa bits (relative error at most 2^-6): half the bytes
        the surfel passes write and the samples read (kernels/ibao.cl, "The
        surfel texel"; its error against ``"float"``: docs/TUNING.md, "Packed surfels").
    min_view_cosine : float
        The smallest ``|n . view|`` a surfel's area counts, in (0, 1]: a
        grazing surfel stands for at most ``1 / min_view_cosine`` pixel
        footprints (the packed texel stops at 15.75).  0.0625 (the paper's
        variant here: 0.2) lets grazing table tops and undersides seen from a
        low eye occlude as much as they should (docs/TUNING.md, "IBAO at
        contacts").
    {{device}}
    {{guard}}

    Returns
    -------
    (H, W) float32 ndarray
        Ambient accessibility in [0, 1] (1 = open), docs/CONVENTIONS.md, section 1.

    References
    ----------
    R. Sajko, Z. Mihajlovic, "Fast Image-Based Ambient Occlusion IBAO",
    University of Zagreb, Faculty of Electrical Engineering and Computing.
    M. Bunnell, "Dynamic Ambient Occlusion and Indirect Lighting", GPU Gems 2,
    ch. 14, 2005.
    """
    params = IBAOParams.check(
        radius=radius, samples=samples, max_radius_px=max_radius_px, bias=bias,
        strength=strength, form_factor=form_factor, pattern=pattern,
        power=power, mip_levels=mip_levels, surfel_format=surfel_format, min_view_cosine=min_view_cosine,
    )
    return run(enqueue_ibao_method, params, depth, camera, normals, device=device, guard=guard, tag="ibao")
