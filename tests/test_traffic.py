"""A whole method's modelled memory traffic (profiler.method_traffic) and the bench's chart of quality against it."""

import json

import numpy as np
import pytest

import twin_scenes
from ibao_cl import cli, methods
from ibao_cl.camera import Camera
from ibao_cl.profiler import method_traffic, profile

CAMERA = Camera.from_fov(48, 30, 60.0)


def _view():
    hit = twin_scenes.bumpy(CAMERA)
    return hit.depth.astype(np.float32), hit.normals.astype(np.float32)


@pytest.mark.parametrize("name", ["ssao", "ssao-raw", "ibao"])
def test_a_methods_traffic_is_the_sum_of_its_passes_each_replayed_alone(name):
    depth, normals = _view()
    traffic = method_traffic(name, depth, CAMERA, normals=normals, samples=8, preset="ga102")
    passes = methods.method(name).passes_of({"samples": 8})
    assert [(p["kernel"], {k: v for k, v in p.items() if k == "mip_level"}) for p in traffic["passes"]] == passes
    assert traffic["dram_bytes_per_pixel"] == pytest.approx(sum(p["dram_bytes_per_pixel"] for p in traffic["passes"]))
    for p in traffic["passes"]:
        extra = {"mip_level": p["mip_level"]} if "mip_level" in p else {}
        alone = profile(p["kernel"], depth, CAMERA, normals=normals, preset="ga102", samples=8, reuse=False,
                        depth_bins=1, **extra).report["overall"]
        assert p["dram_bytes_per_pixel"] == alone["dram_bytes_per_pixel"] > 0


def test_ibao_passes_cover_every_level_of_the_chain():
    from ibao_cl.ibao import IBAOParams

    levels = IBAOParams.check().mip_levels
    passes = methods.method("ibao").passes_of({})
    assert [extra["mip_level"] for k, extra in passes if k == "ibao-mip"] == list(range(1, levels + 1))
    assert [k for k, _ in methods.method("ibao").passes_of({"mip_levels": 0, "pattern": "fixed"})] == [
        "ibao-surfels", "ibao"]


def test_bench_profile_charts_quality_against_traffic(tmp_path):
    out = tmp_path / "bench"
    assert cli.main(["bench", "--quick", "--size", "40x24", "--samples", "4", "--methods", "ssao,ibao",
                     "--repeats", "1", "--profile", "--out", str(out)]) == 0
    report = json.loads((out / "bench.json").read_text())
    assert report["traffic"]["preset"] == "hd3870" and report["traffic"]["size"] == report["parameters"]["size"]
    for r in report["results"]:
        assert r["dram_bytes_per_pixel"] > 0 and isinstance(r["traffic_pareto"], bool)
        passes = report["traffic"]["passes"][f"{r['method']}/{r['samples']}"]
        assert r["dram_bytes_per_pixel"] == pytest.approx(sum(p["dram_bytes_per_pixel"] for p in passes))
    assert any(r["traffic_pareto"] for r in report["results"])
    assert (out / "bench.png").read_bytes()[:4] == b"\x89PNG"


def test_every_method_and_kernel_has_one_style_in_every_panel(tmp_path):
    """bench.png: a method's line has the registry's colour and marker in each panel; no two names share one."""
    from ibao_cl.plotting import pyplot, style

    names = list(methods.METHODS) + [k for k in methods.KERNELS if k not in methods.METHODS]
    styles = [(style(n)["color"], style(n)["marker"]) for n in names]
    assert len(set(c for c, _ in styles)) == len(names) and len(set(m for _, m in styles)) == len(names)
    out = tmp_path / "bench"
    assert cli.main(["bench", "--quick", "--size", "40x24", "--samples", "4,8", "--methods", "ssao,hbao-raw,ibao",
                     "--repeats", "1", "--out", str(out)]) == 0
    import matplotlib.image

    assert matplotlib.image.imread(out / "bench.png").shape[2] in (3, 4)
    from ibao_cl.bench import output

    report = json.loads((out / "bench.json").read_text())
    fig = output.figure(report)
    seen = set()
    try:
        for index, ax in enumerate(fig.axes):
            for line in ax.get_lines():
                name = line.get_label().split(" (")[0]
                if name in names:
                    assert line.get_color() == style(name)["color"] and line.get_marker() == style(name)["marker"]
                    seen.add((index, name))
    finally:
        pyplot().close(fig)
    assert {name for _, name in seen} == {"ssao", "hbao-raw", "ibao"} and len({i for i, _ in seen}) >= 2


def test_bench_progress_counts_every_step(monkeypatch):
    """The bench's progress reaches its total exactly, --profile's simulated path and traffic included."""
    from ibao_cl import bench

    counted = []
    suite = bench.Suite("tiny", size=(40, 24), samples=(4,), methods=("ssao", "ibao"), repeats=1, warmup=1,
                        wall_repeats=1, path_stride=14, path_repeats=1, quality_size=(40, 24), quality_rays=8,
                        ceiling_repeats=1)
    from ibao_cl.scenes import builtin

    frames = -(-len(builtin("nave").path) // suite.path_stride)
    bench.run_suite(suite, profile=True, progress=counted.append)
    assert sum(counted) == bench.steps(suite, frames, True)
