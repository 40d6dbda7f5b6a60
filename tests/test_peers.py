"""bench/peers.py: the NumPy and numba IBAO peers compute what ibao_cl.ibao computes (small views, PoCL).

Both variants that ``python bench/peers.py`` measures: the interleaved estimator of the library's defaults
without the surfel mip chain (interleaved patterns, the disk form factor, power 1.5, the de-interleaving filter)
and the paper's (``peers.PEER_PARAMS``).
"""

import numpy as np
import pytest

import analytic
import ibao_cl
import twins
from ibao_cl.bench import peers
from ibao_cl.ibao import IBAOParams
from twin_scenes import frame_and_normals

needs_numba = pytest.mark.skipif(peers.numba is None, reason="the numba peer needs numba (the bench extra)")

CAMERA = ibao_cl.Camera.from_fov(61, 37, 60.0)
#: Radius, samples and cap: the last caps the region (6 px), and 9 samples give an odd pattern.
CASES = [{"radius": 0.8, "samples": 16}, {"radius": 1.5, "samples": 9}, {"radius": 3.0, "samples": 12,
                                                                         "max_radius_px": 6.0}]
#: The fastmath peer's largest difference from the kernel allowed (observed: under 5e-7, a few float32 ulps).
NUMBA_ATOL = 1e-5

variants = pytest.mark.parametrize("variant", list(peers.VARIANTS))
scenes = pytest.mark.parametrize("scene", ["sphere", "crease"])
cases = pytest.mark.parametrize("case", CASES, ids=lambda case: "-".join(f"{k}{v:g}" for k, v in case.items()))


def _view(scene):
    """Depth with holes, and the normals the kernels see (the device's octahedral packing, decoded)."""
    hit = {"sphere": analytic.sphere_on_plane(CAMERA, tilt=10.0), "crease": analytic.crease(CAMERA, tilt=20.0)}[scene]
    depth, normals = hit.float32()
    depth = depth.copy()
    depth[5, 7], depth[9, 3], depth[20, 40] = np.inf, np.nan, -1.0
    _, packed = frame_and_normals(depth, CAMERA, normals)
    return depth, normals, np.stack(twins.oct_decode(packed), -1).astype(np.float32)


def _peer_and_library(peer, scene, variant, case, **options):
    """(depth, the peer's IBAO, ibao_cl.ibao's) of one view, variant and case."""
    depth, normals, decoded = _view(scene)
    keywords = {**peers.VARIANTS[variant], **case}
    want = ibao_cl.ibao(depth, CAMERA, normals=normals, **keywords)
    got = peer(depth, CAMERA, decoded, **keywords, **options)
    assert got.dtype == np.float32 and got.shape == want.shape
    return depth, got, want


@scenes
@variants
@cases
def test_numpy_peer_gives_the_library_bits(scene, variant, case):
    _, got, want = _peer_and_library(peers.ibao_numpy, scene, variant, case, threads=2)
    np.testing.assert_array_equal(got, want)  # the kernel's float32 operations in its order: its bits on PoCL


@needs_numba
@scenes
@variants
@cases
def test_numba_peer_matches_library(scene, variant, case):
    depth, got, want = _peer_and_library(peers.ibao_numba, scene, variant, case)
    np.testing.assert_allclose(got, want, rtol=0, atol=NUMBA_ATOL)  # fastmath reorders float32 arithmetic
    assert np.all(got[~np.isfinite(depth) | (depth <= 0)] == 1.0)


def test_peers_take_the_library_defaults_but_the_mip_chain():
    from dataclasses import replace

    assert peers.peer_params(mip_levels=0, surfel_format="float") == replace(IBAOParams.check(), mip_levels=0,
                                                                             surfel_format="float")
    assert peers.peer_params(**peers.PEER_PARAMS).pattern == "fixed"


def _peers():
    return [peers.ibao_numpy] + ([peers.ibao_numba] if peers.numba is not None else [])


@pytest.mark.parametrize("peer", _peers(), ids=lambda peer: peer.__name__)
def test_peers_refuse_orthographic_cameras(peer):
    camera = ibao_cl.Camera.orthographic(8, 8, 2.0)
    with pytest.raises(ValueError, match="pinhole"):
        peer(np.ones((8, 8), np.float32), camera, np.zeros((8, 8, 3), np.float32))


@pytest.mark.parametrize("peer", _peers(), ids=lambda peer: peer.__name__)
@pytest.mark.parametrize("keywords", [{"mip_levels": 3, "surfel_format": "float"}, {"mip_levels": 0}, {}])
def test_peers_refuse_what_they_do_not_implement(peer, keywords):
    with pytest.raises(ValueError, match="the peers implement"):
        peer(np.ones((8, 8), np.float32), CAMERA, np.zeros((8, 8, 3), np.float32), **keywords)
