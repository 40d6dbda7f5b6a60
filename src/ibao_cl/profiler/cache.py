"""One set-associative LRU cache, simulated exactly and without a per-access loop.

Model
-----
* A byte address belongs to line ``addr // line_bytes``, which lives in set
  ``line % sets`` (``sets = capacity / (line_bytes * ways)``; a plain modulo,
  so non-power-of-two set counts, as in 5 MB or 50 MB L2s, work too).
* LRU per set; every access makes its line most recently used; a miss
  allocates the line (evicting the set's LRU line when the set is full).
* Sectors (``sector_bytes``): a line is allocated on a miss with only the
  requested sector(s) valid; a later access to a present line whose sector is
  not valid fills that sector.  That access is a *line* (tag) hit and a
  *sector* miss.  Sectors never change LRU order beyond the access itself.

Exactness: in an LRU set of ``ways`` ways an access hits iff fewer than
``ways`` distinct other lines of its set were touched since the previous
access to its line, i.e. iff its per-set stack distance is ``< ways``
(Mattson et al., 1970).  The distances come from ``reuse.stack_distances``,
the sector state from segmented prefix-ORs over each line's allocation epochs.
Where numba is installed the same answers come from a compiled replay of the
sets themselves (:func:`_lru_loop`, below; the tests compare the two engines):
each set holds ``ways`` (line, last use, valid sectors) slots; an access hits
iff its line is in its set; a miss fills the slot used longest ago (an empty
one first).  That is the definition of LRU: the same hits, the same sectors.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass

import numpy as np

from .._checks import nonnegative_integers, power_of_two

from . import _jit
from ._jit import jit
from .reuse import stable_order, stack_distances

MAX_SECTORS = 64  # sector masks are uint64
#: Caches of more ways than this replay in the NumPy engine (the compiled one scans a set's ways).
MAX_WAYS = 64


@dataclass(frozen=True)
class Cache:
    """Geometry of one LRU cache.

    Parameters
    ----------
    line_bytes : int
        Line (tag) size in bytes, a power of two.
    capacity_bytes : int
        Total data capacity in bytes, a multiple of ``line_bytes * ways``.
    ways : int
        Associativity, 1 (direct mapped) up to the number of lines (fully
        associative).
    sector_bytes : int, optional
        Sector size in bytes (a power of two dividing ``line_bytes``), or None
        for an unsectored cache (equivalent to ``sector_bytes = line_bytes``).
    """

    line_bytes: int
    capacity_bytes: int
    ways: int
    sector_bytes: int | None = None

    def __post_init__(self) -> None:
        line = power_of_two("line_bytes", self.line_bytes)
        if isinstance(self.capacity_bytes, bool) or not isinstance(self.capacity_bytes, numbers.Integral):
            raise TypeError(f"capacity_bytes must be an integer, got {self.capacity_bytes!r}")
        if isinstance(self.ways, bool) or not isinstance(self.ways, numbers.Integral) or self.ways < 1:
            raise ValueError(f"ways must be a positive integer, got {self.ways!r}")
        capacity, ways = int(self.capacity_bytes), int(self.ways)
        if capacity < line or capacity % line:
            raise ValueError(f"capacity_bytes must be a positive multiple of line_bytes={line}, got {capacity}")
        lines = capacity // line
        if ways > lines:
            raise ValueError(f"ways must be at most the number of lines ({lines}), got {ways}")
        if lines % ways:
            raise ValueError(f"capacity_bytes/line_bytes = {lines} lines must be a multiple of ways={ways}")
        sector = self.sector_bytes
        if sector is not None:
            sector = power_of_two("sector_bytes", sector)
            if sector > line:
                raise ValueError(f"sector_bytes must divide line_bytes={line}, got {sector}")
            if line // sector > MAX_SECTORS:
                raise ValueError(f"at most {MAX_SECTORS} sectors per line, got {line // sector}")
            if sector == line:
                sector = None
        object.__setattr__(self, "line_bytes", line)
        object.__setattr__(self, "capacity_bytes", capacity)
        object.__setattr__(self, "ways", ways)
        object.__setattr__(self, "sector_bytes", sector)

    @property
    def lines(self) -> int:
        """Number of lines the cache holds."""
        return self.capacity_bytes // self.line_bytes

    @property
    def sets(self) -> int:
        """Number of sets (1: fully associative)."""
        return self.lines // self.ways

    @property
    def fill_bytes(self) -> int:
        """Bytes moved in on a miss: the sector size, or the line size if unsectored."""
        return self.sector_bytes or self.line_bytes

    @property
    def sectors_per_line(self) -> int:
        return self.line_bytes // self.fill_bytes

    def describe(self) -> dict:
        """Plain-dict description for reports."""
        return {
            "line_bytes": self.line_bytes,
            "sector_bytes": self.sector_bytes,
            "capacity_bytes": self.capacity_bytes,
            "ways": self.ways,
            "sets": self.sets,
            "replacement": "LRU",
        }


@dataclass(frozen=True)
class CacheResult:
    """Per-access outcome of :func:`simulate_detailed` (arrays in access order).

    Attributes
    ----------
    line_hit : bool ndarray
        The line (tag) was present.
    sector_hit : bool ndarray
        The requested bytes were present: line present and its sector valid.
        Equal to ``line_hit`` for an unsectored cache.
    """

    line_hit: np.ndarray
    sector_hit: np.ndarray


def simulate(byte_addresses, cache: Cache) -> np.ndarray:
    """Replay byte addresses, in the given order, through one LRU cache.

    Parameters
    ----------
    byte_addresses : array_like of int
        One access per element (non-negative byte addresses).
    cache : Cache
        Geometry.

    Returns
    -------
    bool ndarray
        True where the access hits: its *sector* was present (for an
        unsectored cache: its line).  :func:`simulate_detailed` also gives
        line (tag) hits.
    """
    return simulate_detailed(byte_addresses, cache).sector_hit


def simulate_detailed(byte_addresses, cache: Cache) -> CacheResult:
    """Like :func:`simulate`, returning both line hits and sector hits."""
    if not isinstance(cache, Cache):
        raise TypeError(f"cache must be an ibao_cl.profiler.Cache, got {type(cache).__name__}")
    addr = _as_addresses(byte_addresses)
    if compiled_lru(cache) and addr.size:
        return CacheResult(*_simulate_addresses_compiled(addr, cache))
    line = addr // cache.line_bytes
    sector = (addr % cache.line_bytes) // cache.fill_bytes
    mask = np.left_shift(np.uint64(1), sector.astype(np.uint64))
    line_hit, missed = simulate_lines(line % cache.sets, line, mask, cache)
    return CacheResult(line_hit=line_hit, sector_hit=line_hit & (missed == 0))


def simulate_lines(set_index: np.ndarray, line: np.ndarray, sector_mask: np.ndarray, cache: Cache):
    """Core replay on line accesses that each request a set of sectors.

    One access = one tag lookup of ``line`` in set ``set_index`` asking for
    the sectors in ``sector_mask`` (bit s = sector s of the line, in units of
    ``cache.fill_bytes``).  Set indices may exceed ``cache.sets`` to put
    several independent caches of this geometry in one call (e.g. one L1 per
    compute unit: ``cu * sets + line % sets``); lines of different caches
    must then have different set indices.

    Parameters
    ----------
    set_index, line : int ndarray
        Set and line number of each access, in access order.
    sector_mask : uint64 ndarray
        Requested sectors of each access (non-zero).
    cache : Cache
        Geometry (its ``ways`` and sector size are used).

    Returns
    -------
    line_hit : bool ndarray
    missed_mask : uint64 ndarray
        Requested sectors that were not valid (all requested ones on a line miss).
    """
    n = line.size
    if n == 0:
        return np.zeros(0, dtype=bool), np.zeros(0, dtype=np.uint64)
    if compiled_lru(cache):  # the same answers, set by set
        return _simulate_lines_compiled(set_index, line, sector_mask, cache)
    set_index = np.asarray(set_index, dtype=np.int64)
    line = np.asarray(line, dtype=np.int64)
    dist = stack_distances(set_index, line, cap=cache.ways)
    line_hit = (dist >= 0) & (dist < cache.ways)
    mask = np.asarray(sector_mask, dtype=np.uint64)
    if cache.sectors_per_line == 1:
        return line_hit, np.where(line_hit, np.uint64(0), mask)
    return line_hit, _missed_sectors(set_index, line, mask, line_hit, cache.sectors_per_line)


def _missed_sectors(set_index: np.ndarray, line: np.ndarray, mask: np.ndarray, line_hit: np.ndarray,
                    sectors: int) -> np.ndarray:
    """Requested sectors not filled since the line's latest allocation.

    In each (set, line)'s time-ordered accesses, an *epoch* starts at every
    line miss (the allocation); a sector is valid at an access iff some
    earlier access of the same epoch requested it.
    """
    order = stable_order(line)
    order = order[stable_order(set_index[order])]  # by (set, line), time order kept
    m = mask[order]
    index = np.arange(line.size, dtype=np.int64)
    epoch_start = np.maximum.accumulate(np.where(line_hit[order], 0, index))  # first access of a line misses
    missed = np.zeros(line.size, dtype=np.uint64)
    for s in range(sectors):
        bit = np.uint64(1) << np.uint64(s)
        wants = (m & bit) != 0
        if not wants.any():
            continue
        # latest earlier request of sector s (any line), valid iff inside this epoch
        last = np.maximum.accumulate(np.where(wants, index, -1))
        earlier = np.empty_like(last)
        earlier[0] = -1
        earlier[1:] = last[:-1]
        missed |= np.where(wants & (earlier < epoch_start), bit, np.uint64(0))
    out = np.empty_like(missed)
    out[order] = missed
    return out


def _as_addresses(byte_addresses) -> np.ndarray:
    return nonnegative_integers(byte_addresses, "byte_addresses", scalar_ok=True)


# ---- the compiled engine: the sets themselves, replayed (numba) --------------------------------------------------


def compiled_lru(cache: Cache) -> bool:
    """Whether ``cache`` replays in the compiled engine (numba on, at most :data:`MAX_WAYS` ways)."""
    return _jit.enabled() and cache.ways <= MAX_WAYS


#: Slots past a set's ``ways`` (up to its width, :func:`_width`) are disabled: never matched, never filled.
DISABLED_TAG = -2
NEVER = np.iinfo(np.int64).max


@jit
def _width(ways):
    """Slots per set: ways rounded up to 4, 8, 16 or MAX_WAYS (a literal width that the compiler unrolls)."""
    return 4 if ways <= 4 else 8 if ways <= 8 else 16 if ways <= 16 else MAX_WAYS


@jit
def _new_sets(n_sets, ways, width):
    """Tags (-1: empty, -2: disabled), last-use times and valid sectors of ``n_sets`` sets of ``width`` slots."""
    tags = np.full(n_sets * width, -1, np.int64)
    stamps = np.full(n_sets * width, -1, np.int64)
    for s in range(n_sets):
        for w in range(ways, width):
            tags[s * width + w] = DISABLED_TAG
            stamps[s * width + w] = NEVER
    return tags, stamps, np.zeros(n_sets * width, np.uint64)


@jit(inline=True)
def _lookup(tags, stamps, valid, base, width, tag, want, sectored, now):
    """One access at time ``now`` to the set in slots [base, base + width): (hit, missed sectors).

    A hit refreshes its slot's last use; a miss fills the slot used longest ago (an empty one first: last use -1;
    disabled slots never: last use NEVER).  Lines are >= 0, so empty and disabled slots never match.
    """
    found = -1
    for w in range(width):
        found = w if tags[base + w] == tag else found
    if found >= 0:
        slot = base + found
        hit = True
        missed = (want & ~valid[slot]) if sectored else np.uint64(0)
        valid[slot] |= want
    else:
        victim = 0
        oldest = stamps[base]
        for w in range(1, width):
            last = stamps[base + w]
            older = last < oldest
            victim = w if older else victim
            oldest = last if older else oldest
        slot = base + victim
        hit = False
        missed = want
        tags[slot] = tag
        valid[slot] = want
    stamps[slot] = now
    return hit, missed


@jit(inline=True)
def _access(tags, stamps, valid, set_number, width, tag, want, sectored, now):
    """:func:`_lookup` on set ``set_number`` of sets of ``width`` slots, with the width a literal."""
    if width == 4:
        return _lookup(tags, stamps, valid, set_number * 4, 4, tag, want, sectored, now)
    if width == 8:
        return _lookup(tags, stamps, valid, set_number * 8, 8, tag, want, sectored, now)
    if width == 16:
        return _lookup(tags, stamps, valid, set_number * 16, 16, tag, want, sectored, now)
    return _lookup(tags, stamps, valid, set_number * MAX_WAYS, MAX_WAYS, tag, want, sectored, now)


@jit
def _lru_loop(set_index, line, mask, ways, n_sets, sectored):
    """:func:`simulate_lines`'s (line_hit, missed_mask), one access after another."""
    n = line.size
    hit = np.empty(n, np.bool_)
    missed = np.empty(n, np.uint64)
    width = _width(ways)
    tags, stamps, valid = _new_sets(n_sets, ways, width)
    for i in range(n):
        hit[i], missed[i] = _access(tags, stamps, valid, set_index[i], width, line[i], mask[i], sectored, i)
    return hit, missed


def _simulate_lines_compiled(set_index: np.ndarray, line: np.ndarray, sector_mask: np.ndarray, cache: Cache):
    """:func:`simulate_lines`, compiled (sparse set numbers are numbered densely first)."""
    set_index = np.ascontiguousarray(set_index, dtype=np.int64)
    n_sets = int(set_index.max()) + 1 if set_index.size else 1
    if n_sets > 4 * set_index.size + 1024:
        _, set_index = np.unique(set_index, return_inverse=True)
        set_index = set_index.astype(np.int64).ravel()
        n_sets = int(set_index.max()) + 1
    return _lru_loop(set_index, np.ascontiguousarray(line, dtype=np.int64),
                     np.ascontiguousarray(sector_mask, dtype=np.uint64), cache.ways, n_sets,
                     cache.sectors_per_line > 1)


@jit
def _addresses_loop(addr, line_shift, fill_shift, sets, ways, sectored):
    """:func:`simulate_detailed`'s (line_hit, sector_hit) of byte addresses, one after another."""
    n = addr.size
    line_hit = np.empty(n, np.bool_)
    sector_hit = np.empty(n, np.bool_)
    width = _width(ways)
    tags, stamps, valid = _new_sets(sets, ways, width)
    pow2 = (sets & (sets - 1)) == 0
    line_mask = (np.int64(1) << line_shift) - 1
    modulus = np.uint64(sets)
    for i in range(n):
        a = addr[i]
        line = a >> line_shift
        want = np.uint64(1) << np.uint64((a & line_mask) >> fill_shift)
        in_set = (line & (sets - 1)) if pow2 else np.int64(np.uint64(line) % modulus)
        hit, missed = _access(tags, stamps, valid, in_set, width, line, want, sectored, i)
        line_hit[i] = hit
        sector_hit[i] = hit and missed == 0
    return line_hit, sector_hit


def _simulate_addresses_compiled(addr: np.ndarray, cache: Cache) -> tuple[np.ndarray, np.ndarray]:
    """:func:`simulate_detailed`'s (line_hit, sector_hit) of non-negative byte addresses, compiled."""
    return _addresses_loop(np.ascontiguousarray(addr, dtype=np.int64), cache.line_bytes.bit_length() - 1,
                           cache.fill_bytes.bit_length() - 1, cache.sets, cache.ways, cache.sectors_per_line > 1)
