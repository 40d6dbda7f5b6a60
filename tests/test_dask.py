"""ibao_cl.dask: the dask.array path (lazy, any chunking along T) and the file job on a 2-worker LocalCluster, bit for
bit as per-frame library calls; one runtime per worker; the clear error without the extra."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

import ibao_cl
from ibao_cl import cli, jobs, methods
from ibao_cl.io import read_depth, write_image

da = pytest.importorskip("dask.array", reason='the dask extra is not installed (pip install ".[dask]")')
distributed = pytest.importorskip("distributed", reason='the dask extra is not installed (pip install ".[dask]")')
import ibao_cl.dask as idask  # noqa: E402

from test_dataset import CAMERA, H, PARAMS, W, assert_bits, make_frames  # noqa: E402


@pytest.fixture(scope="module")
def frames():
    return make_frames(12)


@pytest.fixture(scope="module")
def client():
    """Two in-process workers of one thread each (starts in well under a second)."""
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None)
    with distributed.Client(cluster) as c:
        yield c
    cluster.close()


def per_frame(name, frames, rt, **params):
    return [methods.method(name).run(f, CAMERA, None, device=rt, **params) for f in frames]


def test_dask_array_is_lazy_and_bit_identical_for_any_chunking(frames, rt):
    stack = np.stack(frames)
    expected = per_frame("ibao", frames, rt, **PARAMS)
    for chunks in ((1, H, W), (5, H, W), (4, 12, 20)):
        lazy = idask.ibao(da.from_array(stack, chunks=chunks), CAMERA, **PARAMS)
        assert isinstance(lazy, da.Array) and lazy.dtype == np.float32 and lazy.shape == stack.shape
        assert lazy.chunks[0] == da.from_array(stack, chunks=chunks).chunks[0] and lazy.chunks[1:] == ((H,), (W,))
        assert_bits(list(lazy.compute(scheduler="threads")), expected)
    # a NumPy stack: one frame per chunk; composable with the user's own graph
    lazy = idask.map_frames(stack, CAMERA, method="ssao", **PARAMS)
    assert lazy.chunks[0] == (1,) * len(frames)
    means = (1.0 - lazy).mean(axis=(1, 2)).compute(scheduler="sync")
    np.testing.assert_array_equal(means, [(1.0 - a).mean() for a in per_frame("ssao", frames, rt, **PARAMS)])


def test_dask_array_arguments_are_checked_at_once():
    stack = np.stack(make_frames(2))
    with pytest.raises(ibao_cl.InputTypeError, match="unexpected parameters"):
        idask.ibao(stack, CAMERA, sigma=1.0)
    with pytest.raises(ibao_cl.InputError, match="camera is 40x24"):
        idask.ibao(stack[:, :20], CAMERA)
    with pytest.raises(ibao_cl.InputTypeError, match="device name"):
        idask.ibao(stack, CAMERA, device=ibao_cl.get_runtime("pocl"))


def test_two_worker_cluster_gives_the_same_bits_and_builds_one_runtime_per_worker(client, frames, rt):
    stack = da.from_array(np.stack(frames), chunks=(1, H, W))
    for name in ("ibao", "hbao"):
        got = idask.map_frames(stack, CAMERA, method=name, **PARAMS).compute()
        assert_bits(list(got), per_frame(name, frames, rt, **PARAMS))
    built = client.run(idask.runtimes_built)
    assert len(built) == 2 and set(built.values()) == {1}, built  # 24 tasks, one runtime on each worker


@pytest.fixture
def shots(tmp_path, frames):
    folder = tmp_path / "shots"
    folder.mkdir()
    for k, f in enumerate(frames):
        write_image(folder / f"{k:04d}.exr", f)
    (folder / "camera.json").write_text(json.dumps({"fov": 60}))
    return folder


def test_file_job_on_the_cluster_is_resumable_and_skips_a_corrupt_frame(client, shots, frames, rt, tmp_path):
    (shots / "0006.exr").write_bytes(b"corrupt")
    out = tmp_path / "ao"
    job = jobs.FileJob.plan([str(shots)], str(out), params={"radius": 1.0, "samples": 16})
    summary = idask.run_file_job(job, client, frames_per_task=3)
    assert (summary.total, summary.written, summary.complete) == (12, 11, 0)
    assert [name for name, _ in summary.failed] == ["0006.exr"] and "could not be read" in summary.failed[0][1]
    for k, f in enumerate(frames):
        if k != 6:
            np.testing.assert_array_equal(read_depth(out / f"{k:04d}.exr"),
                                          ibao_cl.ibao(f, CAMERA, radius=1.0, samples=16, device=rt))
    os.remove(out / "0002.exr")
    summary = idask.run_file_job(jobs.FileJob.plan([str(shots)], str(out), params={"radius": 1.0, "samples": 16}),
                                 client)
    assert (summary.written, summary.complete, len(summary.failed)) == (1, 10, 1)  # the removed one, then 6 again
    assert set(client.run(idask.runtimes_built).values()) == {1}


def test_apply_dask_local_cluster_of_processes(shots, frames, rt, tmp_path, capsys):
    out = tmp_path / "ao"
    assert cli.main(["apply", str(shots), "--out-dir", str(out), "--dask", "local:2"]) == 0
    assert "12 frames: 12 written, 0 already complete (skipped), 0 failed" in capsys.readouterr().out
    for k, f in enumerate(frames):
        np.testing.assert_array_equal(read_depth(out / f"{k:04d}.exr"),
                                      ibao_cl.ibao(f, CAMERA, radius=1.0, samples=16, device=rt))
    assert cli.main(["apply", str(shots), "--out-dir", str(out), "--dask", "local:0"]) == 2
    assert "local:N takes a number of workers" in capsys.readouterr().err


def test_without_the_extra_the_error_names_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "dask.array", None)
    with pytest.raises(ImportError, match=r'pip install "ibao_cl\[dask\]"'):
        idask.ibao(np.stack(make_frames(1)), CAMERA)


def test_the_core_install_does_not_need_dask():
    code = ("import sys; sys.modules['dask'] = None; sys.modules['distributed'] = None\n"
            "import ibao_cl, ibao_cl.dask, ibao_cl.dataset\n"
            "print(ibao_cl.map_frames is ibao_cl.dataset.map_frames)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "True", out.stderr
