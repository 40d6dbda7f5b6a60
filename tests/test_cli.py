"""The command line: every sub-command runs at a tiny size, writes what it says, and fails in one line."""

import json
import subprocess
import sys

import numpy as np
import pytest

import ibao_cl
from ibao_cl import cli, methods, scenes
from ibao_cl.gbuffer import render_gbuffer
from ibao_cl.io import read_depth, write_image
from ibao_cl.reference import reference_ao

COMMANDS = ["devices", "render", "apply", "compare", "profile", "bench"]


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("IBAO_CL_CACHE", str(tmp_path / "cache"))


@pytest.mark.parametrize("command", COMMANDS)
def test_help(command, capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main([command, "--help"])
    assert exit_info.value.code == 0
    assert "usage: python -m ibao_cl " + command in capsys.readouterr().out


def test_module_entry_point():
    out = subprocess.run([sys.executable, "-m", "ibao_cl", "devices"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and "Portable Computing Language" in out.stdout
    assert "compiler builds" in out.stdout  # the device the tests run on


@pytest.mark.parametrize("method", [*methods.METHODS, "reference"])
def test_render_writes_what_the_library_computes(tmp_path, method, capsys):
    out = tmp_path / f"{method}.exr"
    assert cli.main(["render", "--scene", "spheres", "--method", method, "--size", "48x27", "--samples", "8",
                     "--rays", "16", "--out", str(out)]) == 0
    scene = scenes.builtin("spheres")
    camera = scene.camera(48, 27)
    gb = render_gbuffer(scene.mesh, camera, scene.pose)
    if method == "reference":
        expected = reference_ao(scene.mesh, camera, scene.pose, radius=scene.radius, rays=16, gbuffer=gb)
    else:
        expected = methods.method(method).run(gb.depth, camera, gb.normals, radius=scene.radius, samples=8)
    np.testing.assert_array_equal(read_depth(out), expected)
    assert f"radius {scene.radius:.4g}, fov {scene.fov_y_deg:.4g}" in capsys.readouterr().out


def test_render_says_where_a_mesh_files_default_radius_comes_from(tmp_path, capsys):
    import trimesh

    mesh_file = tmp_path / "box.ply"
    trimesh.creation.box(extents=(4, 2, 3)).export(mesh_file)
    out = tmp_path / "ao.exr"
    argv = ["render", "--scene", str(mesh_file), "--eye", "6,3,6", "--target", "0,0,0", "--size", "32x24",
            "--samples", "4", "--out", str(out)]
    assert cli.main(argv) == 0
    diagonal = float(np.linalg.norm([4, 2, 3]))
    printed = capsys.readouterr().out
    assert f"radius {0.02 * diagonal:.4g} (the default: 2% of the mesh's bounding-box diagonal" in printed
    assert cli.main(argv + ["--radius", "0.3"]) == 0
    assert "radius 0.3, fov" in capsys.readouterr().out  # given: nothing to explain


def test_render_depth_then_apply_end_to_end(tmp_path, capsys):
    """render's depth map goes straight into apply, with the --fov render prints."""
    depth_file, out = tmp_path / "depth.exr", tmp_path / "ao.exr"
    assert cli.main(["render", "--scene", "nave", "--size", "64x36", "--depth-out", str(depth_file)]) == 0
    printed = capsys.readouterr().out
    fov = printed.split("(for apply: --fov ")[1].split(")")[0]
    scene = scenes.builtin("nave")
    expected = render_gbuffer(scene.mesh, scene.camera(64, 36), scene.pose).depth
    np.testing.assert_array_equal(read_depth(depth_file), expected)
    assert cli.main(["apply", str(depth_file), "--fov", fov, "--out", str(out)]) == 0
    ao = read_depth(out)
    assert ao.shape == (36, 64) and np.isfinite(ao).all()
    assert ao.min() < 0.9  # the nave's creases are occluded


def test_render_looking_straight_down_with_up(tmp_path):
    import trimesh

    mesh_file = tmp_path / "slab.ply"
    trimesh.creation.box(extents=(20, 0.2, 20)).export(mesh_file)
    out, depth_file = tmp_path / "top.exr", tmp_path / "depth.npy"
    argv = ["render", "--scene", str(mesh_file), "--eye", "0,5,0", "--target", "0,0,0", "--size", "32x24",
            "--out", str(out), "--depth-out", str(depth_file)]
    assert cli.main(argv) == 2  # the default up, +y, is the viewing direction
    assert cli.main(argv + ["--up", "0,0,-1"]) == 0
    depth = np.load(depth_file)
    assert np.isfinite(depth).all()  # the slab fills the view
    np.testing.assert_allclose(depth, 4.9, rtol=1e-5)  # its top face, 0.1 above the origin


def test_render_a_mesh_file(tmp_path):
    import trimesh

    mesh_file = tmp_path / "box.ply"
    trimesh.creation.box(extents=(2, 2, 2)).export(mesh_file)
    out = tmp_path / "ao.png"
    assert cli.main(["render", "--scene", str(mesh_file), "--eye", "3,2,4", "--target", "0,0,0",
                     "--size", "32x24", "--out", str(out)]) == 0
    assert out.stat().st_size > 0


@pytest.mark.parametrize("kind,extra", [
    ("linear", []), ("range", []), ("gl", ["--near", "0.1", "--far", "50"]),
    ("reversed", ["--near", "0.1", "--far", "inf"]),
])
def test_apply(tmp_path, kind, extra):
    depth = np.full((20, 30), 0.5 if kind in ("gl", "reversed") else 3.0, np.float32)
    if kind == "range":  # the same plane as distances to the camera centre
        _, directions = ibao_cl.Camera.from_fov(30, 20, 60.0).rays()
        depth = (depth * np.linalg.norm(directions, axis=-1)).astype(np.float32)
    source = tmp_path / "depth.exr"
    write_image(source, depth)
    out = tmp_path / "ao.exr"
    assert cli.main(["apply", str(source), "--fov", "60", "--depth-kind", kind, *extra, "--out", str(out)]) == 0
    assert np.all(read_depth(out) == 1.0)  # a plane facing the camera is open


@pytest.mark.parametrize("link", [False, True])
def test_apply_never_writes_over_its_input(tmp_path, capsys, link):
    """apply IN --out IN (or --out a link to IN) is refused; the depth map is left as it was."""
    source = tmp_path / "victim.npy"
    depth = np.full((12, 16), 3.0, np.float32)
    np.save(source, depth)
    out = source
    if link:
        out = tmp_path / "alias.npy"
        out.symlink_to(source)
    assert cli.main(["apply", str(source), "--fov", "60", "--out", str(out)]) == 2
    assert "is the input file" in capsys.readouterr().err
    assert np.array_equal(np.load(source), depth)


def test_compare_writes_the_sheet_and_the_figures(tmp_path, capsys):
    sheet, figures = tmp_path / "sheet.png", tmp_path / "figures.json"
    assert cli.main(["compare", "--scene", "crease", "--size", "64x36", "--samples", "4,8", "--rays", "16",
                     "--out", str(sheet), "--json", str(figures)]) == 0
    assert sheet.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    data = json.loads(figures.read_text())
    assert data["size"] == [64, 36] and data["rays"] == 16 and data["radius"] == scenes.builtin("crease").radius
    assert {(f["method"], f["samples"]) for f in data["figures"]} == {
        (m, n) for m in methods.METHODS for n in (4, 8)}
    assert (tmp_path / "sheet-pareto.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (tmp_path / "sheet-8samples.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"  # a sheet per count
    printed = capsys.readouterr().out
    lines = printed.splitlines()
    assert next(line for line in lines if line.startswith("| method |")).endswith("| device ms |")
    for f in data["figures"]:  # the table shows the figures the JSON holds, its time included (its value unchecked)
        label = methods.method(f["method"]).label
        row = next(line for line in lines if line.startswith(f"| {label} | {f['samples']} |"))
        assert row.startswith(f"| {label} | {f['samples']} | {f['rmse']:.4f} | {f['bias']:+.4f} |")
        assert row.endswith(f" {f['device_ms']:.2f} |")


def test_profile_writes_report_and_plots(tmp_path, capsys):
    out = tmp_path / "profile"
    assert cli.main(["profile", "--scene", "spheres", "--size", "48x27", "--samples", "4", "--path-frames", "2",
                     "--path-size", "32x18", "--repeats", "1", "--out", str(out)]) == 0
    data = json.loads((out / "profile.json").read_text())
    main_kernels = {m.main for m in methods.METHODS.values() if not m.reference}  # the limit is left out
    assert set(data["reports"]) == main_kernels and set(data["paths"]) == main_kernels
    assert all(len(path["frames"]) == 2 for path in data["paths"].values())  # --path-frames 2
    for name in ("depth_bins.png", "reuse.png", "path.png"):
        assert (out / name).stat().st_size > 0
    printed = capsys.readouterr().out
    assert "L1 hit" in printed and f"wrote {out / 'profile.json'} and" in printed and "//" not in printed


def test_bench_quick_smoke(tmp_path, capsys):
    """Only the structure: timings are measured by the bench, never asserted."""
    out = tmp_path / "bench"
    assert cli.main(["bench", "--quick", "--size", "40x24", "--samples", "4,8", "--repeats", "2",
                     "--out", str(out)]) == 0
    report = json.loads((out / "bench.json").read_text())
    assert (out / "bench.png").read_bytes()[:4] == b"\x89PNG"
    machine = report["machine"]
    assert machine["device"] in " / ".join(d.label for d in ibao_cl.devices())
    assert machine["package_version"] == ibao_cl.__version__ and machine["compute_units"] >= 1
    assert report["parameters"]["repeats"] == 2 and report["parameters"]["size"] == [40, 24]
    timed = [m for m, spec in methods.METHODS.items() if not spec.reference]  # the limit is not timed
    assert {(r["method"], r["samples"]) for r in report["results"]} == {(m, n) for m in timed for n in (4, 8)}
    for r in report["results"]:
        times = r["device_ms_all"]
        assert (r["width"], r["height"]) == (40, 24) and len(times) == 2
        assert (r["device_ms_median"], r["device_ms_min"], r["device_ms_max"]) == (
            np.median(times), min(times), max(times))
        assert r["gsamples_per_s"] == pytest.approx(40 * 24 * r["samples"] / (r["device_ms_median"] * 1e-3) / 1e9)
        base = next(b for b in report["results"] if b["method"] == "ssao" and b["samples"] == r["samples"])
        assert r["baseline"] == "ssao"
        assert r["speedup_vs_baseline"] == pytest.approx(base["device_ms_median"] / r["device_ms_median"])
        assert 0 < r["rmse"] < 0.5 and -1 <= r["ssim"] <= 1
    assert set(report["path"]) == set(timed)
    points = [(r["device_ms_median"], r["rmse"]) for r in report["results"]]
    for r in report["results"]:  # on the front exactly when no other point beats it on both
        beaten = any(t <= r["device_ms_median"] and e <= r["rmse"] and (t, e) != (r["device_ms_median"], r["rmse"])
                     for t, e in points)
        assert r["pareto"] == (not beaten)
    assert set(report["ceilings"]) >= {"fma_gflops", "stream_gbps", "gather_nearby_gsps", "gather_scattered_gsps"}
    printed = capsys.readouterr().out
    header = next(line for line in printed.splitlines() if line.startswith("method "))
    legend = printed.split("columns:")[1]
    for column in ("N", "device ms", "wall ms", "Gsamples/s", "vs ssao", "%gather", "%div/sqrt", "RMSE", "SSIM", "gradRMSE",
                   "front"):
        assert column in header and f"  {column} " in legend  # every column is explained under the table
    assert "trace switch" in legend and "path " in legend
    assert f"wrote {out / 'bench.json'} and {out / 'bench.png'}" in printed


@pytest.mark.parametrize("argv,message", [
    (["render", "--scene", "nowhere.obj", "--out", "x.png"], "neither a built-in scene"),
    (["apply", "missing.exr", "--fov", "60", "--out", "x.exr"], "missing.exr"),
    (["apply", "DEPTH", "--out", "x.exr"], "needs --fov"),
    (["apply", "DEPTH", "--fov", "60", "--depth-kind", "gl", "--out", "x.exr"], "needs --near and --far"),
    (["render", "--scene", "nave", "--size", "8x8", "--out", "x.bmp"], "unsupported extension"),
    (["bench", "--methods", "nosuch", "--out", "o"], "unknown nosuch"),
    (["profile", "--methods", "ssao", "--out", "o"], "'ssao' is a method of kernels ssao-raw, bilateral"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, argv, message):
    depth = tmp_path / "depth.npy"
    np.save(depth, np.full((8, 8), 2.0, np.float32))
    names = {"DEPTH": str(depth), "x.png": str(tmp_path / "x.png"), "x.exr": str(tmp_path / "x.exr"),
             "x.bmp": str(tmp_path / "x.bmp"), "o": str(tmp_path / "o")}
    code = cli.main([names.get(a, a) for a in argv])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert err.startswith("error:") and "\n" not in err and message in err
    assert not (tmp_path / "x.png").exists() and not (tmp_path / "x.exr").exists()


def test_malformed_option_is_argparse_exit_2(capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["render", "--size", "10x", "--out", "x.png"])
    assert exit_info.value.code == 2 and "size must look like 1280x720" in capsys.readouterr().err


def test_profile_every_kernel(tmp_path):
    out = tmp_path / "every"
    kernels = ",".join(methods.KERNELS)
    assert cli.main(["profile", "--scene", "crease", "--size", "40x24", "--methods", kernels, "--samples", "4",
                     "--path-frames", "1", "--path-size", "24x16", "--repeats", "1", "--out", str(out)]) == 0
    data = json.loads((out / "profile.json").read_text())
    assert set(data["reports"]) == set(methods.KERNELS)
    for report in data["reports"].values():
        assert report["overall"]["fetches"] > 0


def test_pareto_front_by_hand():
    from ibao_cl.quality import pareto_front

    points = [{"method": "a", "samples": 4, "ms": 1.0, "rmse": 0.30},
              {"method": "a", "samples": 8, "ms": 2.0, "rmse": 0.20},
              {"method": "b", "samples": 4, "ms": 1.5, "rmse": 0.25},   # between the two a's: on the front
              {"method": "b", "samples": 8, "ms": 3.0, "rmse": 0.20},   # as good as a/8 but slower: beaten
              {"method": "c", "samples": 4, "ms": 0.5, "rmse": None}]   # no quality figure: left out
    assert pareto_front(points, "ms", "rmse") == {("a", 4), ("a", 8), ("b", 4)}


def test_profile_flies_a_z_up_mesh_with_up(tmp_path):
    """profile takes --up: a z-up mesh's fly-through keeps +z up (without it, +y is up and the view rolls)."""
    args = cli.build_parser().parse_args(["profile", "--scene", str(_z_up_slab(tmp_path)), "--eye", "0,-6,3",
                                          "--target", "0,0,0", "--up", "0,0,1", "--out", str(tmp_path / "p")])
    scene = cli._scene(args)
    assert all(np.asarray(pose)[1, 2] > 0.4 for pose in [scene.pose, *scene.path])  # world +z is up on screen
    bench_args = cli.build_parser().parse_args(["bench", "--scene", str(_z_up_slab(tmp_path)), "--eye", "0,-6,3",
                                                "--target", "0,0,0", "--up", "0,0,1"])
    assert np.asarray(cli._scene(bench_args).pose)[1, 2] > 0.4


def _z_up_slab(tmp_path):
    import trimesh

    mesh_file = tmp_path / "z-up.ply"
    trimesh.creation.box(extents=(20, 20, 0.2)).export(mesh_file)
    return mesh_file
