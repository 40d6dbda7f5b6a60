"""Every command and code snippet of README.md runs as written (sizes shrunk), in README order.

The commands run through ``ibao_cl.cli.main`` in a temporary folder, with ``--size`` (and the
profiler's ``--path-size``) made small, the synopsis brackets of ``bench`` dropped, and device names
this machine lacks replaced by PoCL; the inputs the README assumes the reader has (a mesh, a
reversed-Z buffer, frame folders) are made first.  The snippets run with ``exec``.
"""

import importlib.util
import re
import shlex
from pathlib import Path

import numpy as np
import pytest

import ibao_cl
from ibao_cl import cli, scenes
from ibao_cl.gbuffer import render_gbuffer
from ibao_cl.io import read_depth, write_image

README = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
SIZE = "48x27"
ABSENT_DEVICES = ("NVIDIA",)


def _blocks(language: str) -> list[str]:
    return re.findall(rf"```{language}\n(.*?)```", README, flags=re.DOTALL)


def _commands() -> list[str]:
    lines = [line.split("  #")[0].strip() for block in _blocks("bash") for line in block.splitlines()]
    return [line for line in lines if line.startswith("python -m ibao_cl ")]


def _shrunk(command: str) -> list[str]:
    command = re.sub(r"--size \d+x\d+", f"--size {SIZE}", command)
    command = re.sub(r"\[[^\]]*\]", "", command)  # bench's synopsis: its options are optional
    for name in ABSENT_DEVICES:
        command = command.replace(name, "pocl")
    argv = shlex.split(command)[3:]
    if argv[0] == "profile":
        argv += ["--path-size", "32x18", "--path-frames", "2"]
    if argv[0] == "bench":
        argv += ["--quick", "--size", "40x24", "--samples", "4", "--repeats", "1"]
    return argv


@pytest.fixture
def readers_inputs(tmp_path, monkeypatch):
    """What the README assumes: a mesh file, a reversed-Z buffer, frames as files, folders and stacks."""
    import trimesh

    monkeypatch.chdir(tmp_path)
    trimesh.creation.box(extents=(2.0, 1.0, 1.5)).export("mesh.glb")
    nave = scenes.builtin("nave")
    width, height = (int(v) for v in SIZE.split("x"))
    depth = render_gbuffer(nave.mesh, nave.camera(width, height), nave.pose).depth
    near = 0.1
    write_image("zbuffer.exr", np.where(np.isfinite(depth), near / depth, 0.0).astype(np.float32))  # reversed, far = inf
    Path("frames").mkdir()
    Path("shots").mkdir()
    for t in range(2):
        write_image(f"frames/{t:03d}.exr", depth * (1.0 + 0.05 * t))
        np.save(f"shots/{t:03d}.npy", depth * (1.0 + 0.05 * t))
    np.savez("seq.npz", depth=np.stack([depth, depth * 1.1]))
    for sidecar in ("shots/camera.json", "frames/camera.json", "seq.json"):  # the cameras the README's sidecars give
        Path(sidecar).write_text('{"fov": 60}')
    np.save("depth.npy", depth)
    return tmp_path


def test_every_command_runs_as_written(readers_inputs, capsys):
    commands = _commands()
    assert len(commands) >= 12, commands  # the Command line and Datasets blocks
    for command in commands:
        argv = _shrunk(command)
        if "--dask" in argv and importlib.util.find_spec("distributed") is None:
            print(f"not run (needs the dask extra): {command}")
            continue
        assert cli.main(argv) == 0, f"{command}\n{capsys.readouterr().err}"
    assert read_depth("ao.exr").shape == (27, 48)
    assert sorted(p.name for p in Path("ao").iterdir() if p.suffix in (".exr", ".npy", ".tif"))


def test_every_python_snippet_runs_as_written(readers_inputs):
    snippets = _blocks("python")
    assert len(snippets) >= 2
    library, datasets = snippets[0], snippets[1]
    scope = {}
    exec(library, scope)
    assert scope["ao"].shape == scope["depth"].shape and 0 <= scope["ao"].min() <= scope["ao"].max() <= 1
    assert scope["limit"].shape == scope["depth"].shape
    # The datasets snippet, on a (T, H, W) stack in depth.npy, and with the device names this machine has.
    np.save("depth.npy", np.stack([scope["depth"], scope["depth"] * 1.1]))
    for name in ABSENT_DEVICES:
        datasets = datasets.replace(f'"{name}"', '"pocl"')
    paths = [str(p) for p in sorted(Path("shots").iterdir())]
    done = {"np": np, "ibao_cl": ibao_cl, "os": __import__("os"), "paths": paths}
    exec(datasets, done)
    assert sorted(p.name for p in Path("ao").iterdir()) == ["000000.npy", "000001.npy"]
