"""Every user error of the command line ends in one `error:` line and exit status 2; our own failures in exit 1."""

import os
import subprocess
import sys
import time

import numpy as np
import pytest

from ibao_cl import Camera, cli, memory, scenes
from ibao_cl.errors import InputError, KernelBuildError, ResourceError
from ibao_cl.gbuffer import gbuffer_bytes, render_gbuffer
from ibao_cl.memory import format_bytes

GIB = 2**30


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("IBAO_CL_CACHE", str(tmp_path / "cache"))
    monkeypatch.chdir(tmp_path)


def run(argv, capsys) -> tuple[int, str]:
    """Exit status and stderr of ``python -m ibao_cl argv``, in-process (argparse's errors included)."""
    try:
        code = cli.main(argv)
    except SystemExit as exit_info:
        code = exit_info.code
    return code, capsys.readouterr().err.strip()


def assert_one_line(code: int, err: str, message: str, status: int = 2) -> None:
    """Exit ``status``; stderr ends in one ``error:`` line holding ``message`` (progress lines may precede it)."""
    assert code == status, err
    lines = err.splitlines()
    assert lines and lines[-1].startswith("error: ") and "Traceback" not in err, err
    assert sum(line.startswith("error:") for line in lines) == 1, err
    assert message in lines[-1], err


@pytest.fixture
def no_allocation(monkeypatch):
    """Fail the test if anything starts to ray-cast a view (the first big allocation of a render)."""
    def refuse(self):
        raise AssertionError(f"Camera.rays() was called for {self.width}x{self.height}")

    monkeypatch.setattr(Camera, "rays", refuse)


@pytest.fixture
def box_file(tmp_path):
    import trimesh

    path = tmp_path / "box.ply"
    trimesh.creation.box(extents=(2, 2, 2)).export(path)
    return str(path)


ISSUE_COMMANDS = {  # user errors that once gave tracebacks or exit 1, as typed
    "eye equals target": (["render", "--eye", "0,0,0", "--target", "0,0,0", "--out", "x.png"], "must differ"),
    "missing output folder": (["render", "--size", "8x8", "--out", "nodir/ao.png"], "'nodir' does not exist"),
    "no such device": (["render", "--size", "8x8", "--device", "nvidia", "--out", "x.png"], "No OpenCL device"),
    "profile --repeats 0": (["profile", "--repeats", "0", "--out", "p"], "--repeats: expected a positive integer"),
    "bench --repeats 0": (["bench", "--repeats", "0"], "--repeats: expected a positive integer"),
    "profile --path-frames -1": (["profile", "--path-frames", "-1", "--out", "p"], "--path-frames"),
    "compare --out c.txt": (["compare", "--out", "c.txt"], "unsupported extension '.txt'"),
    "malformed size": (["render", "--size", "10x", "--out", "x.png"], "size must look like 1280x720"),
    "no output": (["render", "--size", "8x8"], "needs --out"),
    "depth as PNG": (["render", "--size", "8x8", "--depth-out", "d.png"], "--depth-out"),
    "looking along +y": (["render", "--eye", "0,5,0", "--target", "0,0,0", "--out", "x.png"], "give another with --up"),
    "zero up": (["render", "--eye", "0,5,0", "--target", "0,0,0", "--up", "0,0,0", "--out", "x.png"], "--up"),
    "unknown profile kernel": (["profile", "--methods", "nosuch", "--out", "p"], "unknown kernel 'nosuch'"),
    "unknown preset": (["profile", "--preset", "nope", "--out", "p"], "nope"),
    "unknown compare method": (["compare", "--methods", "nosuch"], "unknown method 'nosuch'"),
    "negative radius": (["render", "--radius", "-1", "--out", "x.png"], "--radius"),
    "fov out of range": (["render", "--fov", "180", "--out", "x.png"], "--fov"),
    "zero samples": (["render", "--samples", "0", "--out", "x.png"], "--samples"),
}


@pytest.mark.parametrize("argv,message", ISSUE_COMMANDS.values(), ids=ISSUE_COMMANDS.keys())
def test_user_error_is_one_line_and_exit_2(argv, message, capsys, tmp_path, no_allocation):
    assert_one_line(*run(argv, capsys), message)
    assert sorted(os.listdir(tmp_path)) == []  # nothing written, no folder made


def test_eye_equals_target_on_a_mesh_file(box_file, capsys):
    code, err = run(["render", "--scene", box_file, "--eye", "1,2,3", "--target", "1,2,3", "--out", "x.png"], capsys)
    assert_one_line(code, err, "--eye and --target must differ, both are 1,2,3")


def test_three_channel_npy_is_refused_with_its_shape(capsys, tmp_path):
    np.save(tmp_path / "depth.npy", np.full((8, 9, 3), 2.0, np.float32))
    code, err = run(["apply", "depth.npy", "--fov", "60", "--out", "ao.exr"], capsys)
    assert_one_line(code, err, "shape (8, 9, 3)")
    assert "--channel" in err and not (tmp_path / "ao.exr").exists()
    assert run(["apply", "depth.npy", "--fov", "60", "--channel", "1", "--out", "ao.exr"], capsys)[0] == 0


def test_a_stack_of_depth_maps_is_named_a_stack(capsys, tmp_path):
    np.save(tmp_path / "depth.npy", np.full((3, 24, 32), 2.0, np.float32))
    code, err = run(["apply", "depth.npy", "--fov", "60", "--out", "ao.exr"], capsys)
    assert_one_line(code, err, "a stack of 3 depth maps of 24x32?")
    assert "--out-dir" in err and not (tmp_path / "ao.exr").exists()


def test_a_size_no_machine_has_is_refused_with_its_figure(capsys, no_allocation):
    code, err = run(["render", "--size", "100000x100000", "--out", "x.png"], capsys)
    assert_one_line(code, err, "render of 100000x100000 needs about ")
    assert " TiB of memory, but only " in err and " is available" in err


@pytest.mark.parametrize("argv", [
    ["render", "--size", "20000x20000", "--out", "x.png"],
    ["render", "--size", "20000x20000", "--method", "reference", "--out", "x.png"],
    ["compare", "--size", "20000x20000", "--out", "c.png"],
    ["profile", "--size", "20000x20000", "--out", "p"],
    ["bench", "--size", "20000x20000", "--out", "b"],
])
def test_sizes_beyond_the_memory_left_are_refused_before_allocating(argv, monkeypatch, capsys, tmp_path,
                                                                    no_allocation):
    monkeypatch.setattr(memory, "available_memory", lambda: 8 * GIB)
    code, err = run(argv, capsys)
    assert_one_line(code, err, "of memory, but only 8 GiB is available")
    number, unit = err.split("needs about ")[1].split()[:2]
    figure = float(number) * {"MiB": 2**20, "GiB": GIB, "TiB": 2**40}[unit]
    assert figure >= gbuffer_bytes(20000, 20000) * 0.995  # at least the G-buffer's own peak (3 figures)
    assert os.listdir(tmp_path) == []


def test_the_library_refuses_the_same_size(monkeypatch, no_allocation):
    monkeypatch.setattr(memory, "available_memory", lambda: 8 * GIB)
    scene = scenes.builtin("nave")
    with pytest.raises(ResourceError, match=f"needs about {format_bytes(gbuffer_bytes(20000, 20000))}"):
        render_gbuffer(scene.mesh, scene.camera(20000, 20000), scene.pose)


def test_profile_local_sizes_are_checked():
    from ibao_cl.profiler import profile

    scene = scenes.builtin("spheres")
    gb = render_gbuffer(scene.mesh, scene.camera(16, 9), scene.pose)
    for local_size, message in [((0, 0), "positive"), ((-8, 8), "positive"), ((1000, 1000), "1000000 work-items"),
                                ((8.0, 8), "pair of integers"), (8, "pair of integers")]:
        with pytest.raises(InputError, match=message):
            profile("ibao", gb.depth, gb.camera, local_size=local_size)


def test_profile_failure_removes_only_the_folder_it_made(monkeypatch, capsys, tmp_path):
    import ibao_cl.profiler

    def fail(*args, **kwargs):
        raise InputError("the trace failed")

    monkeypatch.setattr(ibao_cl.profiler, "profile", fail)
    argv = ["profile", "--scene", "spheres", "--size", "16x9", "--path-frames", "0", "--out"]
    assert_one_line(*run(argv + ["new/nested"], capsys), "the trace failed")
    assert not (tmp_path / "new").exists()
    kept = tmp_path / "kept"
    kept.mkdir()
    (kept / "notes.txt").write_text("mine")
    assert_one_line(*run(argv + ["kept/sub"], capsys), "the trace failed")
    assert os.listdir(kept) == ["notes.txt"]
    assert_one_line(*run(argv + ["kept"], capsys), "the trace failed")
    assert os.listdir(kept) == ["notes.txt"]


def test_bench_failure_removes_the_folder_it_made(monkeypatch, capsys, tmp_path):
    import ibao_cl.bench

    def fail(*args, **kwargs):
        raise InputError("the sweep failed")

    monkeypatch.setattr(ibao_cl.bench, "run_suite", fail)
    assert_one_line(*run(["bench", "--quick", "--out", "b"], capsys), "the sweep failed")
    assert not (tmp_path / "b").exists()


@pytest.mark.parametrize("error,message", [
    (RuntimeError("a bug\nwith more lines"), "internal error, please report it"),
    (KernelBuildError("building ibao.cl failed\n<the compiler's log>"), "building ibao.cl failed"),
    (ZeroDivisionError("division by zero"), "ZeroDivisionError: division by zero"),
])
def test_our_own_failures_are_exit_1_in_one_line(error, message, monkeypatch, capsys):
    def fail(args):
        raise error

    monkeypatch.setattr(cli, "_cmd_devices", fail)
    code, err = run(["devices"], capsys)
    assert_one_line(code, err, message, status=1)
    assert "IBAO_CL_TRACEBACK=1" in err


def test_a_compiler_that_does_not_know_the_cpu_is_the_installations_error(monkeypatch, capsys):
    """PoCL 3.0's LLVM 14 on an AMD Zen 5: exit 2 and what to install, not a bug report."""
    def fail(args):
        raise KernelBuildError("building ssao.cl with -DLANES=16 failed on Portable Computing Language / pthread:\n"
                               "Build on <device>:\n\nerror: unknown target CPU 'generic'\n")

    monkeypatch.setattr(cli, "_cmd_devices", fail)
    code, err = run(["devices"], capsys)
    assert_one_line(code, err, "building ssao.cl with -DLANES=16 failed on Portable Computing Language / pthread",
                    status=2)
    assert "pocl-opencl-icd" in err and "internal error" not in err


def subprocess_run(*argv: str) -> tuple[subprocess.CompletedProcess, float]:
    start = time.perf_counter()
    out = subprocess.run([sys.executable, "-m", "ibao_cl", *argv], capture_output=True, text=True, timeout=120)
    return out, time.perf_counter() - start


@pytest.mark.parametrize("argv,message", [
    (["render", "--size", "100000x100000", "--out", "x.png"], "needs about"),
    (["render", "--size", "8x8", "--device", "nvidia", "--out", "x.png"], "No OpenCL device"),
    (["bench", "--repeats", "0"], "--repeats"),
])
def test_no_traceback_from_the_real_command(argv, message):
    """Through a real process: stderr is the one line, nothing else (timings are reported, never asserted)."""
    out, seconds = subprocess_run(*argv)
    assert out.returncode == 2 and out.stdout == ""
    assert_one_line(2, out.stderr.strip(), message)
    print(f"{' '.join(argv)}: exit 2 after {seconds:.2f} s")
