"""Texel -> address layouts: bijective, known addresses, 2-D locality, separate buffers."""

import numpy as np
import pytest

from ibao_cl.profiler import (
    TRACE_DTYPE,
    AddressMap,
    BlockLinearLayout,
    LinearLayout,
    MicroTileLayout,
    MortonLayout,
    make_layout,
    trace_addresses,
)

LAYOUTS = [LinearLayout(), LinearLayout(256), BlockLinearLayout(1), BlockLinearLayout(16), MicroTileLayout(8),
           MicroTileLayout(4), MortonLayout()]
SIZES = [(1, 1), (37, 23), (64, 64), (100, 9), (9, 100), (1280, 16)]


def all_offsets(layout, width, height, texel_bytes):
    y, x = np.mgrid[0:height, 0:width]
    return layout.offsets(x.ravel(), y.ravel(), width=width, height=height, texel_bytes=texel_bytes)


@pytest.mark.parametrize("layout", LAYOUTS, ids=repr)
@pytest.mark.parametrize("width,height", SIZES)
@pytest.mark.parametrize("texel_bytes", [4, 8])
def test_bijective_and_inside(layout, width, height, texel_bytes):
    offsets = all_offsets(layout, width, height, texel_bytes)
    assert np.unique(offsets).size == width * height
    assert (offsets % texel_bytes == 0).all()
    assert offsets.min() >= 0
    assert offsets.max() + texel_bytes <= layout.size_bytes(width=width, height=height, texel_bytes=texel_bytes)


def at(layout, x, y, width=64, height=64, texel_bytes=4):
    return int(layout.offsets([x], [y], width=width, height=height, texel_bytes=texel_bytes)[0])


def test_known_linear_addresses():
    assert at(LinearLayout(), 3, 2, width=10) == (2 * 10 + 3) * 4
    assert at(LinearLayout(64), 3, 2, width=10) == 2 * 64 + 3 * 4  # pitch 40 B -> 64 B
    assert LinearLayout(64).size_bytes(width=10, height=5, texel_bytes=4) == 5 * 64


def test_known_block_linear_addresses():
    bl = BlockLinearLayout(2)  # blocks of 2 GOBs: 64 B x 16 rows = 1 KiB
    # inside a GOB (4-byte texels: 16 x 8): 16 B x 2-row sectors, Tegra X1 TRM order
    assert at(bl, 0, 0) == 0
    assert at(bl, 3, 0) == 12
    assert at(bl, 0, 1) == 16
    assert at(bl, 4, 0) == 32
    assert at(bl, 0, 2) == 64
    assert at(bl, 8, 0) == 256
    assert at(bl, 0, 7) == 3 * 64 + 16
    assert at(bl, 15, 7) == 508  # the last texel of the GOB: bytes 508..511
    # next GOB down is in the same block; next GOB right is the next block
    assert at(bl, 0, 8) == 512
    assert at(bl, 16, 0) == 1024
    # next block row: width 64 texels = 4 GOBs per row of blocks
    assert at(bl, 0, 16) == 4 * 1024


def test_known_micro_tile_and_morton_addresses():
    mt = MicroTileLayout(8)
    assert at(mt, 1, 0) == 4 and at(mt, 0, 1) == 32 and at(mt, 7, 7) == 252
    assert at(mt, 8, 0) == 256
    assert at(mt, 0, 8, width=20) == 3 * 256  # ceil(20 / 8) = 3 tiles per row
    mo = MortonLayout()
    assert [at(mo, x, y, 8, 8, 1) for x, y in [(1, 0), (0, 1), (1, 1), (2, 0), (0, 2), (3, 3)]] == [1, 2, 3, 4, 8, 15]
    # a 16 x 4 image: 2 bits interleaved, x's extra high bits on top
    assert at(mo, 4, 0, 16, 4, 1) == 16 and at(mo, 8, 3, 16, 4, 1) == 32 + 10


def test_2d_locality():
    y, x = np.mgrid[0:8, 0:8]
    tile = MicroTileLayout(8).offsets(x.ravel() + 16, y.ravel() + 8, width=64, height=64, texel_bytes=4)
    assert np.unique(tile // 256).size == 1 and np.ptp(tile) == 252  # an 8 x 8 block = one 256 B tile
    y, x = np.mgrid[0:8, 0:16]
    gob = BlockLinearLayout(16).offsets(x.ravel() + 32, y.ravel() + 24, width=128, height=128, texel_bytes=4)
    assert np.unique(gob // 512).size == 1  # a 16 x 8 block of 4 B texels = one GOB
    y, x = np.mgrid[0:4, 0:8]
    line = BlockLinearLayout(16).offsets(x.ravel() + 8, y.ravel() + 4, width=128, height=128, texel_bytes=4)
    assert np.unique(line // 128).size == 1  # a 128 B line = 8 x 4 texels
    y, x = np.mgrid[0:4, 0:4]
    z = MortonLayout().offsets(x.ravel() + 4, y.ravel() + 8, width=64, height=64, texel_bytes=4)
    assert np.unique(z // 64).size == 1  # a 4 x 4 Morton block = 64 B


def test_address_map_separates_buffers():
    amap = AddressMap(37, 23, BlockLinearLayout(16), base_align_bytes=4096)
    bases, sizes = amap.bases, amap.sizes
    assert bases[0] == 0 and all(b % 4096 == 0 for b in bases)
    assert all(bases[i] + sizes[i] <= bases[i + 1] for i in range(2))
    y, x = np.mgrid[0:23, 0:37]
    x, y = x.ravel(), y.ravel()
    per_buffer = [amap.addresses(x, y, np.full(x.size, b)) for b in range(3)]
    assert np.unique(np.concatenate(per_buffer)).size == 3 * x.size
    for b, addr in enumerate(per_buffer):
        assert addr.min() >= bases[b] and addr.max() < bases[b] + sizes[b]
    mixed = AddressMap(8, 8, LinearLayout(), texel_bytes=(4, 8, 4))
    a = mixed.addresses([1, 1, 1], [0, 0, 0], [0, 1, 2])
    assert a.tolist() == [4, mixed.bases[1] + 8, mixed.bases[2] + 4]


@pytest.mark.parametrize("layout", [LinearLayout(), BlockLinearLayout(16), MicroTileLayout(8), MortonLayout()],
                         ids=lambda layout: layout.name)
def test_mip_levels_are_textures_of_their_own_size(layout):
    """Buffer 2 + m is mip level m: ceil(W / 2^m) x ceil(H / 2^m) texels, bijective inside its own range."""
    amap = AddressMap(37, 23, layout, texel_bytes=(8, 4, 4, 8, 8, 8))
    assert [amap.shape(b) for b in range(6)] == [(37, 23), (37, 23), (37, 23), (19, 12), (10, 6), (5, 3)]
    for b in range(3, 6):
        w, h = amap.shape(b)
        assert amap.sizes[b] == layout.size_bytes(width=w, height=h, texel_bytes=8)
        y, x = np.mgrid[0:h, 0:w]
        addr = amap.addresses(x.ravel(), y.ravel(), np.full(x.size, b), check=False)
        assert np.unique(addr).size == x.size
        assert addr.min() >= amap.bases[b] and addr.max() < amap.bases[b] + amap.sizes[b]
        assert amap.bases[b] >= amap.bases[b - 1] + amap.sizes[b - 1]
    with pytest.raises(ValueError, match="at most 10"):
        AddressMap(8, 8, LinearLayout(), texel_bytes=(4,) * 11)


def test_trace_addresses():
    t = np.zeros(3, dtype=TRACE_DTYPE)
    t["x"], t["y"], t["buffer"] = [0, 5, 5], [0, 1, 1], [0, 0, 1]
    a = trace_addresses(t, width=10, height=4, layout=LinearLayout())
    amap = AddressMap(10, 4, LinearLayout())
    assert a.tolist() == [0, 60, amap.bases[1] + 60]


def test_errors():
    with pytest.raises(ValueError, match="x must lie"):
        LinearLayout().offsets([10], [0], width=10, height=4, texel_bytes=4)
    with pytest.raises(ValueError, match="y must lie"):
        LinearLayout().offsets([0], [-1], width=10, height=4, texel_bytes=4)
    with pytest.raises(ValueError, match="block_height_gobs"):
        BlockLinearLayout(3)
    with pytest.raises(ValueError, match="texel_bytes"):
        BlockLinearLayout().offsets([0], [0], width=4, height=4, texel_bytes=128)
    with pytest.raises(ValueError, match="layout must be one of"):
        make_layout("swizzled")
    with pytest.raises(ValueError, match="buffer must lie"):
        AddressMap(4, 4, LinearLayout()).addresses([0], [0], [3])
    assert make_layout("micro-tiled", tile_texels=4) == MicroTileLayout(4)
