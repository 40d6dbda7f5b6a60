"""Concurrent calls from many threads give the bits that single-threaded calls give.

Regression test of a defect where every thread shared the default runtime's
pooled buffers and kernel objects: results of one call leaked into another.
"""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

import ibao_cl
from ibao_cl import methods

THREADS = 8
CALLS_PER_THREAD = 100
NORMALS_DEFINES = {"LANES": 4, "IBAO_ORTHO": 0}


def _stripes(width: int, height: int, period: int) -> np.ndarray:
    """A depth map of vertical stripes at two depths: every pixel's AO depends on the period."""
    x = np.arange(width)
    return np.broadcast_to(np.where(x % period < period // 2, 2.0, 2.6), (height, width)).astype(np.float32)


def _cases():
    """One input per thread, each with its own shape, pattern and parameters."""
    cases = []
    for k in range(THREADS):
        width, height = 40 + 8 * k, 24 + 4 * (k % 3)
        depth = _stripes(width, height, 6 + 2 * k)
        camera = ibao_cl.Camera.from_fov(width, height, fov_y_deg=50.0 + 3 * k)
        cases.append((depth, camera, 0.3 + 0.05 * k, 4 + 4 * (k % 4)))
    return cases


def _registered(name: str):
    method = methods.method(name)
    return lambda d, cam, r, n, dev: method.run(d, cam, None, radius=r, samples=n, device=dev)


#: Every registered method (its public function at the defaults), and the filter on its own.
METHODS = {
    **{name: _registered(name) for name in methods.METHODS},
    "bilateral": lambda d, cam, r, n, dev: ibao_cl.bilateral(
        np.clip(d - 1.8, 0.0, 1.0), d, blur_radius=1 + n % 3, depth_tolerance=r, device=dev),
}


def _mismatches(run, cases, expected, device) -> int:
    def worker(k: int) -> int:
        depth, camera, radius, samples = cases[k]
        return sum(not np.array_equal(run(depth, camera, radius, samples, device), expected[k])
                   for _ in range(CALLS_PER_THREAD))

    with ThreadPoolExecutor(THREADS) as pool:
        return sum(pool.map(worker, range(THREADS)))


@pytest.mark.parametrize("name", sorted(METHODS))
def test_threads_match_single_threaded_calls(name):
    run, cases = METHODS[name], _cases()
    expected = [run(d, cam, r, n, "pocl") for d, cam, r, n in cases]
    assert _mismatches(run, cases, expected, "pocl") == 0


def test_one_runtime_shared_by_threads():
    """A Runtime the caller holds and hands to several threads is as safe as the default one."""
    rt = ibao_cl.Runtime("pocl")
    run, cases = METHODS["ibao"], _cases()
    expected = [run(d, cam, r, n, rt) for d, cam, r, n in cases]
    assert _mismatches(run, cases, expected, rt) == 0


def test_each_thread_has_its_own_queue_kernels_and_buffers():
    rt = ibao_cl.Runtime("pocl")
    seen = {}

    def grab(name: str) -> None:
        seen[name] = (rt.queue, rt.kernel("normals.cl", "reconstruct_normals", NORMALS_DEFINES), rt.buffer("t", 64))

    threads = [threading.Thread(target=grab, args=(n,)) for n in "ab"]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    (qa, ka, ba), (qb, kb, bb) = seen["a"], seen["b"]
    assert qa is not qb and ka is not kb and ba is not bb
    # Programs and constant tables are shared (built and uploaded once).
    table = np.arange(8, dtype=np.float32)
    assert rt.constant("t", table) is rt.constant("t", table.copy())
    assert rt.program("normals.cl", NORMALS_DEFINES) is rt.program("normals.cl", dict(NORMALS_DEFINES))
