"""Cache-hierarchy presets of real parts, each with its sources.

A :class:`Preset` is what the replay (issue.py) needs: how work-groups and
wavefronts are issued, the L1 and L2 geometry, which compute units share a
cache instance, and the texture layout.  Figures a vendor does not publish
(associativity, mostly) are marked *assumed* in each docstring; change them
with ``dataclasses.replace``.  Replacement is LRU everywhere (real parts use
pseudo-LRU or undisclosed policies).
"""

from __future__ import annotations

import numbers
import os
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import InputError
from .cache import Cache
from .layout import BlockLinearLayout, Layout, LinearLayout, MicroTileLayout

KIB = 1024
MIB = 1024 * KIB
WAVE_ORDERS = ("interleaved", "sequential")


@dataclass(frozen=True)
class Preset:
    """A GPU (or CPU) as the cache model sees it.

    Parameters
    ----------
    name : str
        Short name (the key in :data:`PRESETS`).
    part : str
        The named product the figures are for.
    compute_units : int
        Compute units (SMs, CUs, SIMD arrays, CPU cores) work-groups are dealt to.
    resident_groups : int
        Work-groups resident per compute unit, their wavefronts interleaved.
    wavefront : int
        Lanes per wavefront / warp / SIMD vector.
    l1, l2 : Cache
        Geometry of one L1 instance and one L2 instance.
    layout : Layout
        Texture memory layout.
    l1_shared_by : int
        Compute units sharing one L1 instance (1: an L1 per compute unit).
    l2_shared_by : int or None
        Compute units sharing one L2 instance; None: one L2 for all.
    wave_order : {"interleaved", "sequential"}
        "interleaved" (GPU): each resident wavefront issues its k-th request
        before any issues its (k+1)-th.  "sequential" (PoCL on a CPU): a
        wavefront (SIMD vector of work-items) runs all its fetches before the
        next one starts.
    notes : str
        Assumptions and sources, short.

    The DRAM fill granularity is the L2's fill unit (:attr:`dram_fill_bytes`):
    DRAM bytes = L2 sector (or line) misses x that size.
    """

    name: str
    part: str
    compute_units: int
    resident_groups: int
    wavefront: int
    l1: Cache
    l2: Cache
    layout: Layout
    l1_shared_by: int = 1
    l2_shared_by: int | None = None
    wave_order: str = "interleaved"
    notes: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        for name in ("compute_units", "resident_groups", "wavefront", "l1_shared_by"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
                raise ValueError(f"Preset {name} must be a positive integer, got {value!r}")
        shared = self.l2_shared_by
        if shared is not None and (isinstance(shared, bool) or not isinstance(shared, numbers.Integral) or shared < 1):
            raise ValueError(f"Preset l2_shared_by must be a positive integer or None, got {self.l2_shared_by!r}")
        for name in ("l1", "l2"):
            if not isinstance(getattr(self, name), Cache):
                raise TypeError(f"Preset {name} must be a Cache, got {type(getattr(self, name)).__name__}")
        if self.l1.line_bytes != self.l2.line_bytes:
            raise ValueError(
                f"Preset l1 and l2 must have the same line size (the model maps an L1 line to one L2 line), "
                f"got {self.l1.line_bytes} and {self.l2.line_bytes}"
            )
        if self.wave_order not in WAVE_ORDERS:
            raise ValueError(f"Preset wave_order must be one of {WAVE_ORDERS}, got {self.wave_order!r}")

    @property
    def l1_instances(self) -> int:
        return -(-self.compute_units // self.l1_shared_by)

    @property
    def l2_group(self) -> int:
        """Compute units per L2 instance."""
        return self.l2_shared_by or self.compute_units

    @property
    def l2_instances(self) -> int:
        return -(-self.compute_units // self.l2_group)

    @property
    def dram_fill_bytes(self) -> int:
        """Bytes DRAM delivers per L2 miss unit (the L2 sector, or line if unsectored)."""
        return self.l2.fill_bytes

    def describe(self) -> dict:
        """Plain-dict description for reports."""
        return {
            "name": self.name,
            "part": self.part,
            "compute_units": self.compute_units,
            "resident_groups": self.resident_groups,
            "wavefront": self.wavefront,
            "wave_order": self.wave_order,
            "l1": {**self.l1.describe(), "instances": self.l1_instances, "shared_by_cus": self.l1_shared_by},
            "l2": {**self.l2.describe(), "instances": self.l2_instances, "shared_by_cus": self.l2_group},
            "dram_fill_bytes": self.dram_fill_bytes,
            "layout": self.layout.describe(),
            "notes": self.notes,
        }


def _amd(name: str, part: str, *, cus: int, resident_groups: int, wavefront: int, line: int, l1: tuple[int, int],
         l2_bytes: int, notes: str, l1_shared_by: int = 1) -> Preset:
    """An AMD part as the model takes it: unsectored ``line``-byte lines, an L1 of ``(bytes, ways)`` and a 16-way
    L2; 8 x 8 micro-tiled textures."""
    return Preset(
        name=name,
        part=part,
        compute_units=cus,
        resident_groups=resident_groups,
        wavefront=wavefront,
        l1=Cache(line, l1[0], l1[1]),
        l2=Cache(line, l2_bytes, 16),
        layout=MicroTileLayout(8),
        l1_shared_by=l1_shared_by,
        notes=notes,
    )


def hd3870() -> Preset:
    """ATI Radeon HD 3870 (RV670, TeraScale 1), the paper's GPU.

    * 4 SIMD arrays of 16 five-wide stream cores (320 ALUs), wavefront 64;
      RV670 keeps R600's shader core, four texture units, caches.
    * Texture L1 32 KB, *shared by all four texture units* (one instance for
      the four SIMDs); L2 256 KB.
    * Line size: not published.  Assumed 64 B for both levels: a quarter of an
      8 x 8 micro tile of 4-byte texels (256 B), and the line size AMD
      documents for the successor GCN's L1 and L2.  Associativity assumed
      16-way (L1: 32 sets; L2: 256 sets).
    * 8 x 8 micro-tiled textures; 8 resident wavefronts (8 x 8 groups) per
      SIMD assumed.

    Sources: AnandTech, "AMD's Radeon HD 2900 XT: R600", p. 8 "Finally: A
    Design House Talks Cache Size" (http://www.anandtech.com/show/2231/8):
    L1 texture cache 32 kB shared by all texture units, L2 256 kB; bit-tech,
    "RV670: AMD ATI Radeon HD 3870", p. 5
    (https://www.bit-tech.net/reviews/tech/graphics/rv670_amd_ati_radeon_hd_3870/5/):
    four texture unit clusters, shader core as R600; AMD R600 ISA
    ("R600-Family Instruction Set Architecture", 2008): 64-wide wavefronts;
    AMD "Graphics Cores Next (GCN) Architecture" white paper (2012): 64 B
    lines in GCN's L1 and L2.
    """
    return _amd("hd3870", "ATI Radeon HD 3870 (RV670)", cus=4, resident_groups=8, wavefront=64, line=64,
                l1=(32 * KIB, 16), l2_bytes=256 * KIB, l1_shared_by=4,
                notes=("line 64 B and 16-way assumed (unpublished); one 32 KB L1 shared by the 4 SIMDs; "
                       "8 resident groups/SIMD assumed"))


def _nvidia(name: str, part: str, *, sms: int, resident_groups: int, l1_bytes: int, l2_bytes: int,
            notes: str) -> Preset:
    """An NVIDIA part as the model takes it: warps of 32; 128 B lines of four 32 B sectors in L1 and L2, L1 4-way
    and L2 16-way (assumed); block-linear textures in blocks of 16 GOBs."""
    return Preset(
        name=name,
        part=part,
        compute_units=sms,
        resident_groups=resident_groups,
        wavefront=32,
        l1=Cache(128, l1_bytes, 4, 32),
        l2=Cache(128, l2_bytes, 16, 32),
        layout=BlockLinearLayout(16),
        notes=notes,
    )


def ga102() -> Preset:
    """NVIDIA GeForce RTX 3080 (GA102, Ampere GA10x).

    * 68 SMs, warp 32; 128 KB combined L1 / texture / shared memory per SM,
      modelled entirely as L1 (an upper bound: a shared-memory carve-out
      shrinks it); 5 MB L2 (the full GA102 has 6 MB; the 3080's 10 of 12
      memory controllers each pair with 512 KB).
    * 128 B lines of four 32 B sectors in L1 and L2; a miss fetches only the
      missing sectors.  Associativity assumed: L1 4-way (256 sets), L2 16-way
      (2560 sets, a plain modulo standing in for the slice hash).
    * Block-linear textures (block height 16 GOBs); 16 resident 8 x 8 groups
      (32 warps) per SM assumed (GA10x: at most 16 blocks, 48 warps per SM).

    Sources: NVIDIA, "NVIDIA Ampere GA102 GPU Architecture" white paper
    (2020): 128 KB L1/shared per SM, 6144 KB L2 for GA102, RTX 3080 with 68
    SMs and 5120 KB L2; NVIDIA developer forum, "Pascal L1 cache", reply by
    NVIDIA staff (https://forums.developer.nvidia.com/t/pascal-l1-cache/49571/14):
    128-byte L1 lines of 4 sectors, only missing 32-byte sectors fetched;
    CUDA C++ Programming Guide, compute capability 8.6 limits.
    """
    return _nvidia("ga102", "NVIDIA GeForce RTX 3080 (GA102)", sms=68, resident_groups=16, l1_bytes=128 * KIB,
                   l2_bytes=5 * MIB, notes=("L1 = whole 128 KB L1/shared (upper bound); L1 4-way, L2 16-way assumed; "
                                            "16 resident groups/SM assumed"))


def h100() -> Preset:
    """NVIDIA H100 SXM5 (GH100, Hopper).

    * 132 SMs, warp 32; 256 KB combined L1 / texture / shared memory per SM
      (modelled entirely as L1, an upper bound); 50 MB L2, modelled as one
      cache (the real one is two partitions with a near/far split).
    * 128 B lines of four 32 B sectors; associativity assumed L1 4-way, L2
      16-way (25600 sets, modulo indexing).
    * Block-linear textures (block height 16 GOBs); 32 resident 8 x 8 groups
      (64 warps) per SM assumed (Hopper: at most 32 blocks, 64 warps per SM).

    Sources: NVIDIA, "NVIDIA H100 Tensor Core GPU Architecture" white paper
    (2022): 132 SMs (SXM5), 256 KB L1/shared per SM, 50 MB L2; NVIDIA
    developer forum (https://forums.developer.nvidia.com/t/pascal-l1-cache/49571/14):
    sectored 128 B L1 lines; Chips and Cheese, "Nvidia's H100: Funny L2, and
    Tons of Bandwidth" (https://chipsandcheese.com/2023/07/02/nvidias-h100-funny-l2-and-tons-of-bandwidth/).
    """
    return _nvidia("h100", "NVIDIA H100 SXM5 (GH100)", sms=132, resident_groups=32, l1_bytes=256 * KIB,
                   l2_bytes=50 * MIB, notes=("L1 = whole 256 KB L1/shared (upper bound); L1 4-way, L2 16-way "
                                             "assumed; L2 partitions not modelled"))


def rdna2() -> Preset:
    """AMD Radeon RX 6800 XT (Navi 21, RDNA 2).

    * 72 CUs, wave32 (compute default); 16 KB vector L0 per CU with 128 B
      lines; 4 MB L2 with 128 B lines (16 channels of 256 KB), 16-way.
      Associativity of the L0 assumed 4-way (32 sets).
    * Not modelled: the 128 KB graphics L1 per shader array between L0 and
      L2, and the 128 MB Infinity Cache (an L3 behind the L2): "DRAM" bytes
      here are the bytes the L2 requests from Infinity Cache or memory.
    * 8 x 8 micro-tiled (256 B) textures; 16 resident 8 x 8 groups (32 waves)
      per CU assumed.

    Sources: AMD, "RDNA Architecture" white paper (2019,
    https://gpuopen.com/rdna): 16 KB L0 per CU with 128-byte lines, 128 KB
    graphics L1, L2 of 128-byte lines, wave32; AMD Radeon RX 6800 XT
    specifications (72 CUs, 128 MB Infinity Cache); TechPowerUp, "AMD Radeon
    RX 6900 XT review", architecture page
    (https://techpowerup.com/review/amd-radeon-rx-6900-xt/2.html): Navi 21,
    4 MB L2.
    """
    return _amd("rdna2", "AMD Radeon RX 6800 XT (Navi 21)", cus=72, resident_groups=16, wavefront=32, line=128,
                l1=(16 * KIB, 4), l2_bytes=4 * MIB,
                notes="L0 4-way assumed; graphics L1 and 128 MB Infinity Cache not modelled; 16 resident groups/CU assumed")


# this project's reference machine: a 2-core AMD EPYC (Zen 1) VM
ZEN1_L1D = (32 * KIB, 8)
ZEN1_L2 = (512 * KIB, 8)
SYSFS_CACHE = Path("/sys/devices/system/cpu/cpu0/cache")


def _cpu(name: str, part: str, cores: int, l1: tuple[int, int], l2: tuple[int, int], line: int, notes: str) -> Preset:
    return Preset(
        name=name,
        part=part,
        compute_units=cores,
        resident_groups=1,
        wavefront=8,
        l1=Cache(line, l1[0], l1[1]),
        l2=Cache(line, l2[0], l2[1]),
        layout=LinearLayout(),
        l2_shared_by=1,
        wave_order="sequential",
        notes=notes,
    )


def epyc_zen1() -> Preset:
    """AMD EPYC (Zen 1) core, this project's 2-core reference VM, run by PoCL.

    * 2 cores; per core a 32 KiB 8-way L1d and a private 512 KiB 8-way L2,
      64 B lines (as ``lscpu`` and ``/sys/devices/system/cpu`` report on the
      VM).  The 8 MiB L3 is not modelled: "DRAM" bytes are L2 misses.
    * PoCL: one work-group per core at a time; work-items vectorised 8 wide
      (AVX2 float) along the local x dimension; each vector runs all of its
      fetches before the next (``wave_order="sequential"``); buffers linear.

    Sources: TechPowerUp, "AMD EPYC Architecture & Technical Overview", p. 2
    (https://www.techpowerup.com/review/amd-epyc-server-architecture/2.html):
    8-way 32 KB D-cache, 8-way 512 KB L2; AMD, "Software Optimization Guide
    for AMD Family 17h Processors" (64-byte lines); and this package's own PoCL builds
    (8-lane vectors across work-items, docs/PERFORMANCE.md).
    """
    return _cpu("epyc-zen1", "AMD EPYC (Zen 1), 2 cores", 2, ZEN1_L1D, ZEN1_L2, 64,
                "L3 not modelled; PoCL 8-lane vectors along x, one group per core")


def golden_cove() -> Preset:
    """Intel Golden Cove server core (Sapphire Rapids): a current server core.

    2 cores; 48 KiB 12-way L1d and a private 2 MiB 16-way L2 per core, 64 B
    lines; PoCL model as in :func:`epyc_zen1` (8 lanes; on AVX-512 hosts
    PoCL may use 16).

    Sources: Intel, "Intel 64 and IA-32 Architectures Optimization Reference
    Manual" (Golden Cove: 48 KB 12-way L1D, 2 MB 16-way L2 on server parts);
    Chips and Cheese, "Going Armchair Quarterback on Golden Cove's Caches"
    (https://chipsandcheese.com/2022/02/11/going-armchair-quarterback-on-golden-coves-caches/).
    """
    return _cpu("golden-cove", "Intel Golden Cove server core (Sapphire Rapids), 2 cores", 2,
                (48 * KIB, 12), (2 * MIB, 16), 64, "L3 not modelled; the issue's figures")


def _read_sysfs_cache(root: Path) -> dict[tuple[int, str], tuple[int, int, int]]:
    """{(level, type): (size_bytes, ways, line_bytes)} from Linux sysfs."""
    found = {}
    for index in sorted(root.glob("index*")):
        try:
            level = int((index / "level").read_text())
            kind = (index / "type").read_text().strip()
            size_text = (index / "size").read_text().strip()
            ways = int((index / "ways_of_associativity").read_text())
            line = int((index / "coherency_line_size").read_text())
        except (OSError, ValueError):
            continue
        scale = {"K": KIB, "M": MIB}.get(size_text[-1:], 1)
        size = int(size_text.rstrip("KM")) * scale
        found[(level, kind)] = (size, ways, line)
    return found


def host_cpu(root: Path | None = None) -> Preset:
    """This machine's CPU, read from ``/sys/devices/system/cpu/cpu0/cache``.

    L1 = the level-1 Data cache, L2 = the level-2 Unified cache, private per
    core; cores = the CPUs this process may run on.  Falls back to the Zen 1
    reference VM's figures (32 KiB 8-way L1d, 512 KiB 8-way L2, 64 B lines)
    when sysfs is missing or its figures do not form a valid cache.  PoCL
    issue model as in :func:`epyc_zen1`.
    """
    info = _read_sysfs_cache(root or SYSFS_CACHE)
    l1, l2 = info.get((1, "Data")), info.get((2, "Unified"))
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    if l1 and l2 and l1[2] == l2[2]:
        try:
            return _cpu("host-cpu", "this machine's CPU (from sysfs)", cores, l1[:2], l2[:2], l1[2],
                        "read from /sys/devices/system/cpu/cpu0/cache; L3 not modelled")
        except ValueError:
            pass
    return _cpu("host-cpu", "this machine's CPU (sysfs unavailable: Zen 1 VM figures)", cores, ZEN1_L1D, ZEN1_L2, 64,
                "fallback figures of the Zen 1 reference VM; L3 not modelled")


PRESETS: dict[str, Preset] = {
    p.name: p for p in (hd3870(), ga102(), h100(), rdna2(), host_cpu(), epyc_zen1(), golden_cove())
}


def preset(name: str | Preset) -> Preset:
    """The preset called ``name`` (a :class:`Preset` passes through)."""
    if isinstance(name, Preset):
        return name
    try:
        return PRESETS[name]
    except (KeyError, TypeError):
        raise InputError(f"preset must be one of {sorted(PRESETS)} or a Preset, got {name!r}") from None
