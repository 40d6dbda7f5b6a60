"""Datasets (ibao_cl.dataset, apply --out-dir): sequences bit for bit as per-frame calls, in order, on one or two
runtimes; frame sources; bad frames; the double-buffered submission order; resumability after a kill."""

import glob
import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

import ibao_cl
from ibao_cl import cli, dataset, methods
from ibao_cl.errors import InputError, InputTypeError
from ibao_cl.io import read_depth, write_image

H, W = 24, 40
CAMERA = ibao_cl.Camera.from_fov(W, H, 60.0)
PARAMS = {"radius": 0.6, "samples": 8}


def make_frames(count: int, height: int = H, width: int = W) -> list:
    """Distinct small depth maps: a wavy wall, a box that moves, a hole with no surface."""
    yy, xx = np.mgrid[0:height, 0:width]
    frames = []
    for t in range(count):
        d = 3.0 + 0.4 * np.sin(xx / 4.0 + 0.7 * t) + 0.2 * np.cos(yy / 3.0)
        d[4:10, 3 + t % 20: 12 + t % 20] = 1.8 + 0.01 * t
        d[-3:, -4:] = np.inf
        frames.append(d.astype(np.float32))
    return frames


@pytest.fixture(scope="module")
def frames():
    return make_frames(24)


def per_frame(name, frames, rt, camera=CAMERA, **params):
    return [methods.method(name).run(f, camera, None, device=rt, **params) for f in frames]


def assert_bits(got, expected):
    assert len(got) == len(expected)
    for k, (a, b) in enumerate(zip(got, expected)):
        assert a.dtype == np.float32 and a.shape == b.shape, k
        assert np.array_equal(a.view(np.uint32), b.view(np.uint32)), f"frame {k} differs"


# ---- the library call ---------------------------------------------------------------------------

@pytest.mark.parametrize("name", list(methods.METHODS))
def test_every_method_is_bit_identical_to_per_frame_calls(name, frames, rt):
    assert_bits(list(ibao_cl.map_frames(np.stack(frames), CAMERA, method=name, devices=rt, **PARAMS)),
                per_frame(name, frames, rt, **PARAMS))


def test_two_runtimes_share_the_frames_in_order(frames, rt):
    """Two runtimes of the one CPU device stand in for two devices: both take frames, order is kept."""
    second = ibao_cl.Runtime("pocl")
    plan = dataset._plan("ibao", PARAMS)
    results = list(dataset._Engine(dataset._frame_items(frames, CAMERA), plan, [rt, second]).results())
    assert [r.index for r in results] == list(range(len(frames)))
    assert {r.worker for r in results} == {0, 1}
    assert_bits([r.ao for r in results], per_frame("ibao", frames, rt, **PARAMS))
    assert_bits(list(ibao_cl.map_frames(frames, CAMERA, method="ssao", devices=[rt, second], **PARAMS)),
                per_frame("ssao", frames, rt, **PARAMS))


class SlowFrame:
    """A frame that takes a while to become an array (in the device thread that loads it)."""

    def __init__(self, depth, delay):
        self.depth, self.delay = depth, delay

    def __array__(self, dtype=None, copy=None):
        time.sleep(self.delay)
        return self.depth if dtype is None else self.depth.astype(dtype)


def test_order_is_kept_when_frames_finish_out_of_order(frames, rt):
    second = ibao_cl.Runtime("pocl")
    slow = [SlowFrame(f, 0.03 if k % 3 == 0 else 0.0) for k, f in enumerate(frames)]
    assert_bits(list(ibao_cl.map_frames(slow, CAMERA, devices=[rt, second], **PARAMS)),
                per_frame("ibao", frames, rt, **PARAMS))


def test_frame_sources(tmp_path, frames, rt):
    expected = per_frame("ibao", frames[:6], rt, **PARAMS)
    stack = np.stack(frames[:6])
    memmap = np.lib.format.open_memmap(tmp_path / "stack.npy", mode="w+", dtype=np.float32, shape=stack.shape)
    memmap[:] = stack
    memmap.flush()
    np.savez(tmp_path / "stack.npz", depth=stack)
    paths = []
    for k, f in enumerate(frames[:6]):
        paths.append(tmp_path / f"f{k}.{'exr' if k % 2 else 'npy'}")
        write_image(paths[-1], f)
    sources = {
        "array": stack, "memmap": np.load(tmp_path / "stack.npy", mmap_mode="r"), "list": list(stack),
        "generator": (f for f in stack), "paths": paths, "npy path": str(tmp_path / "stack.npy"),
        "npz path": tmp_path / "stack.npz",
    }
    for label, source in sources.items():
        assert_bits(list(ibao_cl.map_frames(source, CAMERA, devices=rt, **PARAMS)), expected), label


def test_keywords_as_the_public_functions_take_them(frames, rt):
    few = frames[:4]
    assert_bits(list(ibao_cl.map_frames(few, CAMERA, method="ssao", devices=rt, blur_radius=3, depth_tolerance=0.2,
                                        **PARAMS)),
                per_frame("ssao", few, rt, blur_radius=3, depth_tolerance=0.2, **PARAMS))
    assert_bits(list(ibao_cl.map_frames(few, CAMERA, method="ssao", blur=False, devices=rt, **PARAMS)),
                per_frame("ssao-raw", few, rt, **PARAMS))
    assert_bits(list(ibao_cl.map_frames(few, CAMERA, devices=rt, pattern="fixed", form_factor="bunnell", **PARAMS)),
                per_frame("ibao", few, rt, pattern="fixed", form_factor="bunnell", **PARAMS))
    with pytest.raises(InputTypeError, match=r"unexpected parameters \['sigma'\]"):
        ibao_cl.map_frames(few, CAMERA, method="ssao", sigma=2.0)  # at the call, not at the first frame
    with pytest.raises(InputTypeError, match="devices="):
        ibao_cl.map_frames(few, CAMERA, device="pocl")
    with pytest.raises(InputError, match="unknown method"):
        ibao_cl.map_frames(few, CAMERA, method="nosuch")
    with pytest.raises(InputError, match="samples"):
        next(ibao_cl.map_frames(few, CAMERA, devices=rt, samples=100000))
    with pytest.raises(InputError, match=r"one \(H, W\) depth map"):
        ibao_cl.map_frames(few[0], CAMERA)


def test_a_bad_frame_raises_at_its_place_with_its_name(frames, rt):
    bad = list(frames[:8])
    bad[5] = np.full((H, W), 1e9, np.float32)  # out of the supported depth range
    got = []
    with pytest.raises(InputError, match=r"^frame 5: depth has"):
        for ao in ibao_cl.map_frames(bad, CAMERA, devices=rt, **PARAMS):
            got.append(ao)
    assert_bits(got, per_frame("ibao", frames[:5], rt, **PARAMS))
    with pytest.raises(InputError, match="frame 2: camera is 40x24"):
        list(ibao_cl.map_frames([frames[0], frames[1], make_frames(1, 20, 30)[0]], CAMERA, devices=rt))


def test_double_buffering_submits_the_next_frame_before_waiting_for_one(frames, rt):
    """Each device keeps two frames in flight: frame k + 1 is enqueued before frame k's result is waited for."""
    trace = []
    plan = dataset._plan("ibao", PARAMS)
    results = list(dataset._Engine(dataset._frame_items(frames, CAMERA), plan, [rt], trace=trace).results())
    order = [(what, index) for _, _, what, index in trace]
    for k in range(len(frames) - 1):
        finish = order.index(("finish", k))
        # ... unless the consumer was a whole window behind (it never is by much: it only collects here)
        assert order.index(("submit", k + 1)) < finish or order[finish - 1] == ("full", -1), k
    assert order.count(("full", -1)) < len(frames) // 2
    # The events the engine kept: uploads, kernels and downloads go to three queues of the device thread (so
    # that a GPU's copy engines overlap the kernels), ordered by events within a frame ...
    for r in results:
        queues = [r.events[what].command_queue for what in ("upload", "download")]
        kernels = r.events["passes"][0].command_queue
        assert len({q.int_ptr for q in queues + [kernels]}) == 3
        assert all(e.command_queue == kernels for e in r.events["normals"] + r.events["passes"])
    # ... and a slot's buffers are refilled only once the frame that used them last has run.
    for a, b in zip(results, results[dataset.SLOTS:]):
        assert a.events["download"].profile.end <= b.events["upload"].profile.start
    for r in results:
        assert r.events["upload"].profile.end <= r.events["normals"][0].profile.start
        assert r.events["normals"][0].profile.end <= r.events["passes"][0].profile.start
        assert r.events["passes"][-1].profile.end <= r.events["download"].profile.start


def _idle_threads(*runtimes) -> set:
    """The pool's idle device threads of ``runtimes`` (the ones their next run takes)."""
    with dataset._POOL.lock:
        return {t for r in runtimes for t in dataset._POOL.idle.get(r, [])}


def test_stopping_early_frees_the_device_threads_which_the_next_run_reuses(frames, rt):
    second = ibao_cl.Runtime("pocl")
    iterator = ibao_cl.map_frames(frames * 4, CAMERA, devices=[rt, second], **PARAMS)
    next(iterator)
    iterator.close()
    assert dataset._POOL.busy == 0
    # Only these runtimes' idle threads: a thread beyond a runtime's IDLE_THREADS, or one of an earlier
    # test's collected runtime, may still be ending while this test runs.
    threads, started = _idle_threads(rt, second), dataset._POOL.started
    second_threads = {t for t in threads if t.runtime_ref() is second}
    assert second_threads
    for _ in range(3):  # one call after another: the same device threads (their queues and buffers) serve them
        assert len(list(ibao_cl.map_frames(frames[:3], CAMERA, devices=[rt, second], **PARAMS))) == 3
        deadline = time.monotonic() + 30  # a run's threads go back to the pool just after its last frame
        while dataset._POOL.busy and time.monotonic() < deadline:
            time.sleep(0.01)
    assert dataset._POOL.started == started  # no thread was started for them
    assert _idle_threads(rt, second) == threads
    del iterator, second
    import gc

    gc.collect()
    deadline = time.monotonic() + 10
    while any(t.is_alive() for t in second_threads):
        assert time.monotonic() < deadline, "the collected runtime's idle thread did not end"
        time.sleep(0.01)


def test_keyword_values_are_checked_before_any_frame_is_read(frames):
    """map_frames runs the method's own checks up front: a bad value is the method's error, no frame is read."""
    read = []

    def source():
        for depth in frames[:3]:
            read.append(1)
            yield depth

    with pytest.raises(InputError, match="strength"):
        next(ibao_cl.map_frames(source(), CAMERA, strength=-1.0, **PARAMS))
    with pytest.raises(InputError, match="blur_radius"):
        next(ibao_cl.map_frames(source(), CAMERA, method="gtao", blur=False, blur_radius=99))
    assert read == []


# ---- the file job (apply --out-dir) ----------------------------------------------------------------

@pytest.fixture
def tree(tmp_path, frames):
    """shots/a: 8 EXR frames (fov 60 sidecar); shots/b: 4 .npy frames (fov 45); seq.npz: 6 frames (fov 50)."""
    (tmp_path / "shots" / "a").mkdir(parents=True)
    for k in range(8):
        write_image(tmp_path / "shots" / "a" / f"frame_{k}.exr", frames[k])
    (tmp_path / "shots" / "b").mkdir()
    for k in range(4):
        np.save(tmp_path / "shots" / "b" / f"{k:03d}.npy", frames[8 + k])
    np.savez(tmp_path / "seq.npz", depth=np.stack(frames[12:18]))
    (tmp_path / "shots" / "a" / "camera.json").write_text(json.dumps({"fov": 60}))
    (tmp_path / "shots" / "b" / "camera.json").write_text(json.dumps({"fov_y_deg": 45}))
    (tmp_path / "seq.json").write_text(json.dumps({"fov": 50, "width": W, "height": H}))
    return tmp_path


def expected_outputs(tree, frames, rt, radius=1.0):
    cams = {fov: ibao_cl.Camera.from_fov(W, H, fov) for fov in (60, 45, 50)}
    out = {}
    for k in range(8):
        out[f"shots/a/frame_{k}.exr"] = ibao_cl.ibao(frames[k], cams[60], radius=radius, samples=16, device=rt)
    for k in range(4):
        out[f"shots/b/{k:03d}.npy"] = ibao_cl.ibao(frames[8 + k], cams[45], radius=radius, samples=16, device=rt)
    for t in range(6):
        out[f"seq/{t:06d}.npy"] = ibao_cl.ibao(frames[12 + t], cams[50], radius=radius, samples=16, device=rt)
    return out


def outputs(out_dir) -> dict:
    found = {}
    for path in glob.glob(os.path.join(out_dir, "**", "*"), recursive=True):
        if os.path.isfile(path):
            found[os.path.relpath(path, out_dir)] = read_depth(path)
    return found


def test_apply_out_dir_mirrors_the_inputs_with_a_camera_per_sequence(tree, frames, rt, capsys):
    out = tree / "ao"
    argv = ["apply", str(tree / "shots" / "a"), str(tree / "shots" / "b" / "*.npy"), str(tree / "seq.npz"),
            "--out-dir", str(out)]
    assert cli.main(argv) == 0
    expected = expected_outputs(tree, frames, rt)
    got = outputs(out)
    assert sorted(got) == sorted(expected)
    assert_bits([got[k] for k in sorted(got)], [expected[k] for k in sorted(got)])
    printed = capsys.readouterr().out
    assert "18 frames: 18 written, 0 already complete (skipped), 0 failed" in printed
    assert "frames/s" in printed
    assert cli.main(argv) == 0  # a rerun does nothing
    assert "18 frames: 0 written, 18 already complete (skipped), 0 failed" in capsys.readouterr().out
    # A changed parameter is another job: every output is redone.
    assert cli.main(argv + ["--radius", "0.5"]) == 0
    assert "18 written, 0 already complete" in capsys.readouterr().out
    got = outputs(out)
    expected = expected_outputs(tree, frames, rt, radius=0.5)
    assert_bits([got[k] for k in sorted(got)], [expected[k] for k in sorted(got)])


def test_resume_trusts_only_recorded_untouched_outputs(tree, capsys):
    out = tree / "ao"
    argv = ["apply", str(tree / "shots" / "a"), "--out-dir", str(out)]
    assert cli.main(argv) == 0
    capsys.readouterr()
    before = {name: read_depth(out / name) for name in os.listdir(out) if name.endswith(".exr")}
    (out / "frame_2.exr").write_bytes((out / "frame_2.exr").read_bytes()[:100])  # truncated after the fact
    os.remove(out / "frame_5.exr")
    with open(out / dataset.COMPLETE_LOG, "a") as log:
        log.write('{"output": "frame_7.exr", "job": "')  # a torn last line
    assert cli.main(argv) == 0
    assert "8 frames: 2 written, 6 already complete (skipped), 0 failed" in capsys.readouterr().out
    for name, ao in before.items():
        np.testing.assert_array_equal(read_depth(out / name), ao)
    # The input changed (re-rendered): its output is stale.
    write_image(tree / "shots" / "a" / "frame_0.exr", make_frames(1)[0] + 0.5)
    assert cli.main(argv) == 0
    assert "1 written, 7 already complete" in capsys.readouterr().out


def test_a_tree_moved_as_a_whole_stays_complete(tree, capsys):
    assert cli.main(["apply", str(tree / "shots"), str(tree / "seq.npz"), "--fov", "50", "--out-dir",
                     str(tree / "ao")]) == 2  # shots/ holds only folders: no depth file in it
    assert "holds no depth files" in capsys.readouterr().err
    argv = ["apply", "shots/a", "shots/b", "seq.npz", "--out-dir", "ao"]
    moved = tree.parent / (tree.name + "-moved")
    cwd = os.getcwd()
    try:
        os.chdir(tree)
        assert cli.main(argv) == 0
        os.chdir(tree.parent)
        os.rename(tree, moved)
        os.chdir(moved)
        capsys.readouterr()
        assert cli.main(argv) == 0
    finally:
        os.chdir(cwd)
    assert "18 frames: 0 written, 18 already complete (skipped)" in capsys.readouterr().out


def test_an_orthographic_sequence(frames, rt):
    camera = ibao_cl.Camera.orthographic(W, H, 8.0)
    for name in ("ibao", "gtao"):
        assert_bits(list(ibao_cl.map_frames(frames[:5], camera, method=name, devices=rt, **PARAMS)),
                    per_frame(name, frames[:5], rt, camera=camera, **PARAMS))


def test_a_corrupt_frame_is_reported_and_skipped(tree, frames, rt, capsys):
    (tree / "shots" / "a" / "frame_3.exr").write_bytes(b"not an EXR file")
    out = tree / "ao"
    assert cli.main(["apply", str(tree / "shots" / "a"), "--out-dir", str(out)]) == 2
    captured = capsys.readouterr()
    assert "8 frames: 7 written, 0 already complete (skipped), 1 failed" in captured.out
    assert "failed: frame_3.exr: depth file" in captured.out
    assert captured.err.strip().splitlines()[-1].startswith("error: frame_3.exr: depth file")
    assert "apply: skipped frame_3.exr" in captured.err
    expected = expected_outputs(tree, frames, rt)
    for k in (0, 1, 2, 4, 5, 6, 7):
        np.testing.assert_array_equal(read_depth(out / f"frame_{k}.exr"), expected[f"shots/a/frame_{k}.exr"])
    assert not (out / "frame_3.exr").exists()


def test_apply_out_dir_writes_nothing_through_links(tree, capsys):
    """A linked sub-folder or log inside the output folder is refused: nothing lands where the link points."""
    elsewhere = tree / "elsewhere"
    elsewhere.mkdir()
    out = tree / "ao"
    out.mkdir()
    (out / "seq").symlink_to(elsewhere, target_is_directory=True)
    assert cli.main(["apply", str(tree / "seq.npz"), "--out-dir", str(out)]) == 2
    assert "is a symbolic link inside the output folder" in capsys.readouterr().out
    assert os.listdir(elsewhere) == []
    (out / "seq").unlink()
    (out / dataset.COMPLETE_LOG).symlink_to(elsewhere / "log.jsonl")
    assert cli.main(["apply", str(tree / "seq.npz"), "--out-dir", str(out)]) == 2
    assert "is a symbolic link inside the output folder" in capsys.readouterr().err
    assert os.listdir(elsewhere) == [] and not (out / "seq").exists()


def test_strict_stops_at_the_first_bad_frame(tree, capsys):
    np.save(tree / "shots" / "b" / "001.npy", np.full((H, W), 1e9, np.float32))  # out of range
    out = tree / "ao"
    assert cli.main(["apply", str(tree / "shots" / "b"), "--out-dir", str(out), "--strict"]) == 2
    captured = capsys.readouterr()
    assert "stopped at the first failure (--strict)" in captured.out
    assert "--strict stopped the run there" in captured.err.strip().splitlines()[-1]
    assert sorted(os.listdir(out)) == sorted(["000.npy", dataset.COMPLETE_LOG])


def test_dataset_usage_errors_are_one_line(tree, capsys):
    cases = [
        (["apply", str(tree / "nothing*.exr"), "--fov", "60", "--out-dir", str(tree / "o")], "no file matches"),
        (["apply", str(tree / "shots" / "a"), str(tree / "shots" / "b"), "--out", str(tree / "x.exr")],
         "--out names one output file, but 2 inputs"),
        (["apply", str(tree / "seq.npz"), "--out", str(tree / "x.exr"), "--devices", "pocl"], "--devices goes with"),
        (["apply", str(tree / "shots" / "a"), "--out-dir", str(tree / "o"), "--fov", "60", "--camera-json",
          str(tree / "seq.json")], "not both"),
        (["apply", str(tree / "shots" / "a"), "--out-dir", str(tree / "o"), "--devices", "nosuchdevice"],
         "No OpenCL device matches 'nosuchdevice'"),
        (["apply", str(tree / "shots" / "a"), "--out-dir", str(tree / "o"), "--samples", "1000"], "samples"),
        (["apply", str(tree / "shots" / "a"), "--out-dir", str(tree / "shots" / "a")], "would overwrite the input"),
    ]
    os.remove(tree / "seq.json")
    cases.append((["apply", str(tree / "seq.npz"), "--out-dir", str(tree / "o")], "no camera for seq.npz"))
    for argv, message in cases:
        assert cli.main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert err[-1].startswith("error:") and message in err[-1], (argv, err)


def test_devices_and_camera_json(tree, frames, rt, capsys):
    (tree / "cam.json").write_text(json.dumps({"fx": 30.0, "fy": 30.0, "cx": 19.5, "cy": 12.0}))
    out = tree / "ao"
    assert cli.main(["apply", str(tree / "shots" / "b"), "--out-dir", str(out), "--camera-json", str(tree / "cam.json"),
                     "--devices", "pocl,Portable Computing Language"]) == 0
    camera = ibao_cl.Camera(W, H, 30.0, 30.0, 19.5, 12.0)
    for k in range(4):
        np.testing.assert_array_equal(np.load(out / f"{k:03d}.npy"),
                                      ibao_cl.ibao(frames[8 + k], camera, radius=1.0, samples=16, device=rt))


KILLED_RUN = textwrap.dedent("""
    import os, sys, time
    import ibao_cl.io as io
    from ibao_cl import cli
    original, calls = io.write_image, [0]

    def slow_write(path, ao, **kw):  # the fifth write hangs half way through its temporary file: killed there
        calls[0] += 1
        if calls[0] == 5:
            with io.atomic_write(path) as temporary:
                with open(temporary, "wb") as handle:
                    handle.write(b"half a file")
                open(os.environ["HANG_FLAG"], "w").close()
                time.sleep(60)
        time.sleep(0.02)
        original(path, ao, **kw)

    io.write_image = slow_write
    sys.exit(cli.main(sys.argv[1:]))
""")


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM], ids=["SIGKILL", "SIGTERM"])
def test_a_kill_mid_run_leaves_no_partial_output_and_the_rerun_redoes_only_what_is_missing(tree, frames, rt, capsys,
                                                                                          sig):
    out = tree / "ao"
    argv = ["apply", str(tree / "shots" / "a"), str(tree / "seq.npz"), "--out-dir", str(out)]
    flag = tree / "hanging"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path), HANG_FLAG=str(flag))
    process = subprocess.Popen([sys.executable, "-c", KILLED_RUN, *argv], env=env, stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while not flag.exists():
            assert process.poll() is None and time.monotonic() < deadline, "the run ended before the kill"
            time.sleep(0.01)
        process.send_signal(sig)
        assert process.wait(30) in (-sig, 128 + sig)  # ended by the signal, a frame still being written
    finally:
        if process.poll() is None:
            process.kill()
    expected = expected_outputs(tree, frames, rt)
    present = outputs(out)  # visible outputs are whole: writes are atomic (the temporary file is hidden)
    assert 0 < len(present) < 14
    for name, ao in present.items():
        np.testing.assert_array_equal(ao, expected[name])
    recorded = len((out / dataset.COMPLETE_LOG).read_text().splitlines())
    assert recorded == 4 and len(present) == 4
    # SIGKILL leaves the half-written temporary (hidden, and removed by the rerun); SIGTERM's handler removes it.
    assert len(glob.glob(str(out / "**" / ".*.tmp*"), recursive=True)) == (1 if sig == signal.SIGKILL else 0)
    assert cli.main(argv) == 0
    assert f"14 frames: {14 - recorded} written, {recorded} already complete (skipped), 0 failed" in \
        capsys.readouterr().out
    assert not glob.glob(str(out / "**" / ".*.tmp*"), recursive=True)  # the dead writer's temporary file is gone
    got = outputs(out)
    assert len(got) == 14
    for name, ao in got.items():
        np.testing.assert_array_equal(ao, expected[name])
