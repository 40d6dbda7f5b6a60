"""Texel -> byte address: the memory layouts of 2-D textures and buffers.

Every layout maps texel ``(x, y)`` (column, row) of a ``width x height``
image of ``texel_bytes``-byte texels to a byte offset inside the image's
allocation, bijectively.  What is modelled, precisely:

* :class:`LinearLayout` — row-major, ``offset = y * pitch + x * texel_bytes``
  with ``pitch = width * texel_bytes`` rounded up to ``row_align_bytes``.
  PoCL (and any OpenCL buffer) is linear with ``row_align_bytes = 1``.
* :class:`BlockLinearLayout` — NVIDIA block-linear: GOBs of 64 B x 8 rows
  (512 B); inside a GOB the Tegra X1 TRM swizzle (16 B x 2 rows per 32 B
  sector; sector pairs side by side, then pairs of rows); GOBs stacked
  vertically into blocks of ``block_height_gobs`` GOBs; blocks row-major.
  A 128 B line is then 32 B x 4 rows (8 x 4 texels of 4 B), a 32 B sector
  16 B x 2 rows (4 x 2 texels), a GOB 16 x 8 texels of 4 B.
* :class:`MicroTileLayout` — AMD-style micro-tiling: square tiles of
  ``tile_texels x tile_texels`` texels (8 x 8: 256 B for 4-byte texels, the
  micro tile of R6xx "1D tiled thin" and the 256 B block of later parts),
  texels row-major inside a tile, tiles row-major over the image.  Real AMD
  parts also swizzle texels inside the tile and add pipe/bank (macro-tile)
  swizzles across tiles; neither is modelled.
* :class:`MortonLayout` — Z order: bits of x and y interleaved (x in the
  lower bit of each pair) over the image padded to powers of two; when one
  side is longer, its extra high bits go on top (square Z-ordered tiles
  placed one after another).

Sources: NVIDIA Tegra X1 Technical Reference Manual (block-linear surfaces);
Mesa ``src/nouveau/nil`` tiling notes (blocks of GOBs, row-major blocks);
Mesa ``src/amd/addrlib`` (``ADDR_TM_1D_TILED_THIN1``, micro tile 8 x 8).
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass

import numpy as np

from .._checks import power_of_two

GOB_WIDTH_BYTES = 64
GOB_ROWS = 8
GOB_BYTES = GOB_WIDTH_BYTES * GOB_ROWS

#: Buffers a trace names (kernels/common.h, BUF_*): 0 depth (IBAO: its surfels), 1 normals, 2 AO, then
#: levels 1..7 of IBAO's surfel mip chain, level m a texture of ceil(W / 2^m) x ceil(H / 2^m) texels.
BUFFER_NAMES = ("depth", "normals", "ao", *(f"mip{m}" for m in range(1, 8)))
FIRST_MIP_BUFFER = 3
DEFAULT_TEXEL_BYTES = (4, 4, 4)


def buffer_level(buffer):
    """The mip level of trace buffer ``buffer`` (an int or an integer array): 0 for depth, normals and AO,
    m for ``mip<m>``."""
    return np.maximum(np.asarray(buffer, dtype=np.int64) - (FIRST_MIP_BUFFER - 1), 0)
DEFAULT_BASE_ALIGN = 65536


def _positive_int(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def _ceil_div(a: int, b: int) -> int:
    return -(-a // b)


def _offset_dtype(size_bytes: int):
    """int32 arithmetic when every offset fits (half the memory traffic), else int64."""
    return np.int32 if size_bytes < 2**31 else np.int64


def _coords(x, y, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    x = np.asarray(x)
    y = np.asarray(y)
    for name, v in (("x", x), ("y", y)):
        if v.size and (v.dtype == bool or v.dtype.kind not in "iu"):
            raise TypeError(f"{name} must hold integer texel coordinates, got dtype {v.dtype}")
    x, y = x.astype(np.int64, copy=False), y.astype(np.int64, copy=False)
    if x.shape != y.shape:
        raise ValueError(f"x and y must have the same shape, got {x.shape} and {y.shape}")
    if x.size and (x.min() < 0 or x.max() >= width):
        raise ValueError(f"x must lie in [0, {width}), got range [{int(x.min())}, {int(x.max())}]")
    if y.size and (y.min() < 0 or y.max() >= height):
        raise ValueError(f"y must lie in [0, {height}), got range [{int(y.min())}, {int(y.max())}]")
    return x, y


@dataclass(frozen=True)
class LinearLayout:
    """Row-major layout with an optional row pitch alignment (bytes)."""

    row_align_bytes: int = 1
    name = "linear"

    def __post_init__(self) -> None:
        object.__setattr__(self, "row_align_bytes", _positive_int("row_align_bytes", self.row_align_bytes))

    def pitch(self, *, width: int, texel_bytes: int) -> int:
        """Bytes from one row to the next."""
        return _ceil_div(width * texel_bytes, self.row_align_bytes) * self.row_align_bytes

    def size_bytes(self, *, width: int, height: int, texel_bytes: int) -> int:
        return self.pitch(width=width, texel_bytes=texel_bytes) * height

    def offsets(self, x, y, *, width: int, height: int, texel_bytes: int) -> np.ndarray:
        """Byte offsets of texels ``(x, y)`` (integer array, same shape)."""
        return self._offsets(*_coords(x, y, width, height), width, height, texel_bytes)

    def _offsets(self, x, y, width: int, height: int, texel_bytes: int) -> np.ndarray:
        dtype = _offset_dtype(self.size_bytes(width=width, height=height, texel_bytes=texel_bytes))
        out = y.astype(dtype) * self.pitch(width=width, texel_bytes=texel_bytes)
        out += x.astype(dtype, copy=False) << (texel_bytes.bit_length() - 1)
        return out

    def describe(self) -> dict:
        return {"name": self.name, "row_align_bytes": self.row_align_bytes}


@dataclass(frozen=True)
class BlockLinearLayout:
    """NVIDIA block-linear layout: 64 B x 8-row GOBs in blocks ``block_height_gobs`` GOBs tall."""

    block_height_gobs: int = 16
    name = "block-linear"

    def __post_init__(self) -> None:
        value = power_of_two("block_height_gobs", self.block_height_gobs)
        if value > 32:
            raise ValueError(f"block_height_gobs must be at most 32, got {value}")
        object.__setattr__(self, "block_height_gobs", value)

    def _check_texel(self, texel_bytes: int) -> None:
        if texel_bytes > GOB_WIDTH_BYTES or GOB_WIDTH_BYTES % texel_bytes:
            raise ValueError(f"block-linear needs texel_bytes dividing {GOB_WIDTH_BYTES}, got {texel_bytes}")

    def size_bytes(self, *, width: int, height: int, texel_bytes: int) -> int:
        self._check_texel(texel_bytes)
        gobs_x = _ceil_div(width * texel_bytes, GOB_WIDTH_BYTES)
        block_rows = _ceil_div(height, GOB_ROWS * self.block_height_gobs)
        return block_rows * gobs_x * self.block_height_gobs * GOB_BYTES

    def offsets(self, x, y, *, width: int, height: int, texel_bytes: int) -> np.ndarray:
        """Byte offsets of texels ``(x, y)`` (integer array, same shape)."""
        self._check_texel(texel_bytes)
        return self._offsets(*_coords(x, y, width, height), width, height, texel_bytes)

    def _offsets(self, x, y, width: int, height: int, texel_bytes: int) -> np.ndarray:
        dtype = _offset_dtype(self.size_bytes(width=width, height=height, texel_bytes=texel_bytes))
        x, y = x.astype(dtype, copy=False), y.astype(dtype, copy=False)
        bh_bits = self.block_height_gobs.bit_length() - 1
        gobs_x = _ceil_div(width * texel_bytes, GOB_WIDTH_BYTES)
        xb = x << (texel_bytes.bit_length() - 1)  # byte column
        # block (row-major) and GOB in block, then the Tegra X1 TRM swizzle inside
        # the GOB (byte column 0..63, row 0..7): bits of the 512 B offset are
        # xb5 | y2 y1 | xb4 | y0 | xb3..xb0  (from high to low)
        out = (y >> (3 + bh_bits)) * gobs_x + (xb >> 6)
        out <<= bh_bits
        out += (y >> 3) & (self.block_height_gobs - 1)
        out <<= 9
        out += ((xb & 32) << 3) | ((y & 6) << 5) | ((xb & 16) << 1) | ((y & 1) << 4) | (xb & 15)
        return out

    def describe(self) -> dict:
        return {"name": self.name, "gob": "64 B x 8 rows", "block_height_gobs": self.block_height_gobs}


@dataclass(frozen=True)
class MicroTileLayout:
    """AMD-style micro tiles of ``tile_texels`` x ``tile_texels`` texels, row-major inside and across."""

    tile_texels: int = 8
    name = "micro-tiled"

    def __post_init__(self) -> None:
        object.__setattr__(self, "tile_texels", power_of_two("tile_texels", self.tile_texels))

    def size_bytes(self, *, width: int, height: int, texel_bytes: int) -> int:
        t = self.tile_texels
        return _ceil_div(width, t) * _ceil_div(height, t) * t * t * texel_bytes

    def offsets(self, x, y, *, width: int, height: int, texel_bytes: int) -> np.ndarray:
        """Byte offsets of texels ``(x, y)`` (integer array, same shape)."""
        return self._offsets(*_coords(x, y, width, height), width, height, texel_bytes)

    def _offsets(self, x, y, width: int, height: int, texel_bytes: int) -> np.ndarray:
        dtype = _offset_dtype(self.size_bytes(width=width, height=height, texel_bytes=texel_bytes))
        x, y = x.astype(dtype, copy=False), y.astype(dtype, copy=False)
        t = self.tile_texels
        bits = t.bit_length() - 1
        out = (y >> bits) * _ceil_div(width, t) + (x >> bits)  # tile, row-major
        out <<= 2 * bits
        out += ((y & (t - 1)) << bits) | (x & (t - 1))  # texel in tile, row-major
        out <<= texel_bytes.bit_length() - 1
        return out

    def describe(self) -> dict:
        return {"name": self.name, "tile_texels": self.tile_texels, "inside_tile": "row-major", "tiles": "row-major"}


@dataclass(frozen=True)
class MortonLayout:
    """Z-order (Morton) layout over the image padded to powers of two."""

    name = "morton"

    @staticmethod
    def _bits(width: int, height: int) -> tuple[int, int]:
        return max(width - 1, 0).bit_length(), max(height - 1, 0).bit_length()

    def size_bytes(self, *, width: int, height: int, texel_bytes: int) -> int:
        bx, by = self._bits(width, height)
        return (1 << (bx + by)) * texel_bytes

    def offsets(self, x, y, *, width: int, height: int, texel_bytes: int) -> np.ndarray:
        """Byte offsets of texels ``(x, y)`` (integer array, same shape)."""
        return self._offsets(*_coords(x, y, width, height), width, height, texel_bytes)

    def _offsets(self, x, y, width: int, height: int, texel_bytes: int) -> np.ndarray:
        dtype = _offset_dtype(self.size_bytes(width=width, height=height, texel_bytes=texel_bytes))
        x, y = x.astype(dtype, copy=False), y.astype(dtype, copy=False)
        bx, by = self._bits(width, height)
        common = min(bx, by)
        index = np.zeros_like(x)
        for b in range(common):
            index |= ((x >> b) & 1) << (2 * b)
            index |= ((y >> b) & 1) << (2 * b + 1)
        rest = (x >> common) if bx > by else (y >> common)
        return (index | (rest << (2 * common))) * texel_bytes

    def describe(self) -> dict:
        return {"name": self.name, "order": "x bit below y bit, padded to powers of two"}


Layout = LinearLayout | BlockLinearLayout | MicroTileLayout | MortonLayout

LAYOUTS = {
    "linear": LinearLayout,
    "block-linear": BlockLinearLayout,
    "micro-tiled": MicroTileLayout,
    "morton": MortonLayout,
}


def make_layout(name: str, **params) -> Layout:
    """Layout by name (``"linear"``, ``"block-linear"``, ``"micro-tiled"``, ``"morton"``)."""
    try:
        cls = LAYOUTS[name]
    except (KeyError, TypeError):
        raise ValueError(f"layout must be one of {sorted(LAYOUTS)}, got {name!r}") from None
    return cls(**params)


@dataclass(frozen=True)
class AddressMap:
    """Non-overlapping address ranges for the buffers of one image size and layout.

    Buffer ``b`` (0 depth, 1 normals, 2 AO, 3.. IBAO's mip levels 1..)
    occupies ``[bases[b], bases[b] + sizes[b])``; each base is aligned to
    ``base_align_bytes`` (64 KiB by default, a GPU page) and the buffers
    follow each other in buffer order.  Mip level m (:func:`buffer_level`)
    is its own texture of ``ceil(width / 2^m) x ceil(height / 2^m)`` texels
    in the same layout.

    Parameters
    ----------
    width, height : int
        Image size in texels.
    layout : Layout
        Memory layout of every buffer.
    texel_bytes : tuple of int
        Bytes per texel of each buffer (default 4, 4, 4).
    base_align_bytes : int
        Alignment of each buffer's base address (power of two).
    """

    width: int
    height: int
    layout: Layout
    texel_bytes: tuple[int, ...] = DEFAULT_TEXEL_BYTES
    base_align_bytes: int = DEFAULT_BASE_ALIGN

    def __post_init__(self) -> None:
        object.__setattr__(self, "width", _positive_int("width", self.width))
        object.__setattr__(self, "height", _positive_int("height", self.height))
        if not isinstance(self.layout, tuple(LAYOUTS.values())):
            raise TypeError(f"layout must be one of the layout classes, got {type(self.layout).__name__}")
        sizes = tuple(power_of_two(f"texel_bytes[{i}]", t) for i, t in enumerate(self.texel_bytes))
        if not sizes:
            raise ValueError("texel_bytes must name at least one buffer")
        if len(sizes) > len(BUFFER_NAMES):
            raise ValueError(f"texel_bytes names {len(sizes)} buffers; a trace names at most {len(BUFFER_NAMES)}")
        object.__setattr__(self, "texel_bytes", sizes)
        object.__setattr__(self, "base_align_bytes", power_of_two("base_align_bytes", self.base_align_bytes))

    def shape(self, buffer: int) -> tuple[int, int]:
        """``(width, height)`` in texels of buffer ``buffer`` (its mip level's)."""
        scale = 2 ** int(buffer_level(buffer))
        return _ceil_div(self.width, scale), _ceil_div(self.height, scale)

    @property
    def sizes(self) -> tuple[int, ...]:
        """Bytes of each buffer's allocation."""
        return tuple(self.layout.size_bytes(width=w, height=h, texel_bytes=t)
                     for t, (w, h) in zip(self.texel_bytes, map(self.shape, range(len(self.texel_bytes)))))

    @property
    def bases(self) -> tuple[int, ...]:
        """Base byte address of each buffer."""
        bases, at = [], 0
        for size in self.sizes:
            bases.append(at)
            at += _ceil_div(size, self.base_align_bytes) * self.base_align_bytes
        return tuple(bases)

    @property
    def end(self) -> int:
        """One past the highest address any buffer uses."""
        return self.bases[-1] + self.sizes[-1]

    def addresses(self, x, y, buffer, *, check: bool = True) -> np.ndarray:
        """Byte addresses (int64) of texels ``(x, y)`` of buffers ``buffer``.

        ``check=False`` skips the range checks (for inputs already validated).
        """
        buffer = np.asarray(buffer)
        if check:
            x, y = _coords(x, y, self.width, self.height)
            if buffer.size and (buffer.min() < 0 or buffer.max() >= len(self.texel_bytes)):
                raise ValueError(f"buffer must lie in [0, {len(self.texel_bytes)}), got range "
                                 f"[{int(buffer.min())}, {int(buffer.max())}]")
        x, y = np.asarray(x), np.asarray(y)
        out = np.empty(x.shape, dtype=np.int64)
        # Buffers of one texel size and one shape share an offset map.
        kinds = {(t, self.shape(b)) for b, t in enumerate(self.texel_bytes)}
        for t, (w, h) in kinds:
            alike = [b for b, tb in enumerate(self.texel_bytes) if tb == t and self.shape(b) == (w, h)]
            sel = slice(None) if len(kinds) == 1 else np.isin(buffer, alike)
            out[sel] = self.layout._offsets(x[sel], y[sel], w, h, t)
        out += np.asarray(self.bases, dtype=np.int64)[buffer]
        return out

    def describe(self) -> dict:
        return {
            "layout": self.layout.describe(),
            "texel_bytes": dict(zip(BUFFER_NAMES, self.texel_bytes)),
            "base_align_bytes": self.base_align_bytes,
            "bases": dict(zip(BUFFER_NAMES, self.bases)),
        }


def trace_addresses(trace, *, width: int, height: int, layout: Layout, texel_bytes=DEFAULT_TEXEL_BYTES,
                    base_align_bytes: int = DEFAULT_BASE_ALIGN) -> np.ndarray:
    """Byte address of every fetch of a trace (fields ``x``, ``y``, ``buffer``)."""
    amap = AddressMap(width, height, layout, tuple(texel_bytes), base_align_bytes)
    return amap.addresses(trace["x"], trace["y"], trace["buffer"])
