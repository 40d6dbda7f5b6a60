"""The quality suite (bench/quality_suite.py) on procedural scenes at a tiny size; never reads the real meshes."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

import ibao_cl
from ibao_cl.bench import quality_suite as qs
from ibao_cl.bench import rooms

SIZE = (32, 18)
RAYS = 4


@pytest.fixture(scope="module")
def procedural_scenes():
    return qs.scenes(("spheres", "crease"))


@pytest.fixture(scope="module")
def cases(procedural_scenes, tmp_path_factory):
    return qs.build_cases(procedural_scenes, size=SIZE, radii=(0.5, 1.0), rays=RAYS,
                          cache=tmp_path_factory.mktemp("references"))


def test_the_split_puts_every_scene_in_exactly_one_set():
    tune, evaluate = set(qs.SPLIT["tune"]), set(qs.SPLIT["eval"])
    assert not tune & evaluate
    assert tune | evaluate == set(qs.PROCEDURAL) | set(qs.FURNISHED) | set(qs.REAL)
    assert evaluate  # something is held out
    for side in (tune, evaluate):  # a furnished room and a real mesh on each side
        assert side & set(qs.FURNISHED) and side & set(qs.REAL)
    for name in (*qs.PROCEDURAL, *qs.FURNISHED, *qs.REAL):
        assert qs.split_of(name) == ("tune" if name in tune else "eval")
    with pytest.raises(ValueError, match="neither"):
        qs.split_of("teapot")


def test_real_scenes_are_skipped_with_a_message_when_the_meshes_are_absent(tmp_path):
    messages = []
    found = qs.scenes((*qs.REAL, "crease"), shared=tmp_path, log=messages.append)
    assert [s.name for s in found] == ["crease"]
    assert len(messages) == len(qs.REAL)
    assert all("skipping" in m and str(tmp_path) in m for m in messages)


def test_the_shared_folder_comes_from_the_argument_then_the_environment(tmp_path, monkeypatch):
    monkeypatch.setenv(qs.ENV_SHARED, str(tmp_path / "env"))
    assert qs.shared_dir(tmp_path / "arg") == tmp_path / "arg"
    assert qs.shared_dir() == tmp_path / "env"
    monkeypatch.delenv(qs.ENV_SHARED)
    assert qs.shared_dir() is None  # no default: nothing outside the repository is looked for
    assert [s.name for s in qs.scenes(("sponza", "crease"), log=lambda m: None)] == ["crease"]


def test_real_views_are_near_mid_and_far():
    for views in (qs.ROOM_VIEWS, qs.SPONZA_VIEWS, qs.MONASTERY_VIEWS):
        assert [v.name for v in views] == ["near", "mid", "far"]
        for v in views:
            assert np.allclose(v.matrix()[3], (0, 0, 0, 1))


def test_the_room_closes_around_its_views():
    """Every ray from a room view's eye hits a wall, floor or ceiling within the room."""
    from ibao_cl.gbuffer import render_gbuffer

    room = rooms.concatenate(qs.room())
    scene = qs.SuiteScene("room", room, qs.ROOM_VIEWS, "procedural")
    for view in qs.ROOM_VIEWS:
        gbuffer = render_gbuffer(room, scene.camera(SIZE), view.matrix())
        assert gbuffer.mask.all()
        inside = np.abs(gbuffer.world_positions[..., [0, 2]]) <= qs.ROOM_HALF + 1e-9
        assert inside.all()


@pytest.mark.parametrize("name", qs.FURNISHED)
def test_a_furnished_room_closes_around_its_views_and_fills_them_with_furniture(name):
    """Every ray of every view hits something inside the room, and a good share of each view is furniture
    (anything that is not the floor, a wall or the ceiling): the rooms are about contacts, not empty boxes."""
    from ibao_cl.gbuffer import render_gbuffer

    scene = qs.build_scene(name, None)
    assert [v.name for v in scene.views] == ["across", "diagonal", "low", "close"]
    half_x, _, half_z = np.abs(scene.mesh.bounds).max(axis=0) - rooms.WALL
    for view in scene.views:
        gbuffer = render_gbuffer(scene.mesh, scene.camera(SIZE), view.matrix())
        assert gbuffer.mask.all(), view.name
        world = gbuffer.world_positions
        assert (np.abs(world[..., 0]) <= half_x + 1e-6).all() and (np.abs(world[..., 2]) <= half_z + 1e-6).all()
        shell = ((world[..., 1] < 1e-6) | (np.abs(world[..., 0]) > half_x - 1e-6)
                 | (np.abs(world[..., 2]) > half_z - 1e-6) | (world[..., 1] > scene.mesh.bounds[1, 1] - rooms.WALL - 1e-6))
        assert (~shell).mean() > 0.1, f"{name}/{view.name}: {(~shell).mean():.2f} of the view is furniture"


def test_furniture_pieces_are_what_they_say():
    legs = rooms.legs(0.0, 0.0, 1.0, 0.5, 0.7, 0.04)
    assert len(legs) == 4 and all(leg.bounds[0, 1] == 0.0 and leg.bounds[1, 1] == pytest.approx(0.7) for leg in legs)
    table = rooms.concatenate(rooms.table(0.0, 0.0, 1.0, 0.5, 0.75))
    assert np.allclose(table.bounds, [[0.0, 0.0, 0.0], [1.0, 0.75, 0.5]])
    books = rooms.books(0.0, 0.5, 0.3, 0.0, 0.2, (0.2, 0.25))
    assert books and max(b.bounds[1, 0] for b in books) <= 0.5 and all(b.bounds[0, 1] == pytest.approx(0.3) for b in books)
    cup = rooms.cylinder(1.0, 2.0, 0.5, 0.6, 0.04)
    assert np.allclose(cup.bounds, [[0.96, 0.5, 1.96], [1.04, 0.6, 2.04]], atol=1e-3)
    turned = rooms.concatenate(rooms.turned([rooms.box((0, 0, 0), (2, 1, 1))], 1))
    assert np.allclose(np.sort(turned.extents), [1, 1, 2])
    assert np.allclose(turned.extents[[0, 2]], [1, 2])  # its length now runs along z


def test_a_model_stands_on_the_floor_before_the_back_wall():
    model = trimesh.creation.icosphere(subdivisions=1, radius=3.0)  # any mesh: here 6 units tall
    placed = qs.standing(model, np.eye(3))
    lo, hi = placed.bounds
    assert lo[1] == pytest.approx(0.0) and hi[1] == pytest.approx(qs.MODEL_HEIGHT)
    assert lo[2] == pytest.approx(-qs.ROOM_HALF + qs.WALL_GAP)
    assert lo[0] == pytest.approx(-hi[0])


def test_the_suite_rows_cover_every_point(cases):
    rows = qs.run_suite(cases, samples=(4, 8))
    assert len(cases) == 2 * 1 * 2  # scenes x views x radii
    assert len(rows) == len(qs.METHODS) * len(cases) * 2
    assert {(r["method"], r["scene"], r["radius"], r["samples"]) for r in rows} == {
        (m, s, radius, n) for m in qs.METHODS for s in ("spheres", "crease") for radius in (0.5, 1.0) for n in (4, 8)}
    for r in rows:
        assert set(r) == {"method", "scene", "view", "split", "radius", "samples", *qs.FIGURES}
        assert r["split"] == "tune" and r["view"] == "default"
        assert 0 <= r["rmse"] <= 1 and 0 <= r["gradient_rmse"] <= 2 and -1 <= r["bias"] <= 1

    tuning = qs.tuning_figures(rows)
    assert set(tuning) == set(qs.METHODS)
    assert set(tuning["ibao"]) == {0.5, 1.0} and set(tuning["ibao"][1.0]) == {4, 8}
    assert set(tuning["ibao"][1.0][8]) == set(qs.FIGURES)
    assert qs.evaluation_figures(rows) == {}  # no evaluation scene here
    table = qs.summary_table(tuning, radius=1.0, samples=8)
    assert "| IBAO |" in table and "gradient RMSE" in table
    assert "| crease | default |" in qs.view_table(rows, radius=1.0, samples=8)


def test_scene_mean_weighs_each_scene_once():
    rows = [{"scene": "a", **dict.fromkeys(qs.FIGURES, 1.0)}, {"scene": "a", **dict.fromkeys(qs.FIGURES, 3.0)},
            {"scene": "b", **dict.fromkeys(qs.FIGURES, 6.0)}]
    assert qs.scene_mean(rows)["rmse"] == pytest.approx((2.0 + 6.0) / 2)


def test_names_run_the_library_functions_at_their_defaults(cases):
    case = cases[0]
    inputs = (case.depth, case.camera)
    expected = {
        "ssao-raw": ibao_cl.ssao(*inputs, normals=case.normals, radius=case.radius, samples=8, blur=False),
        "ssao": ibao_cl.ssao(*inputs, normals=case.normals, radius=case.radius, samples=8),
        "ibao": ibao_cl.ibao(*inputs, normals=case.normals, radius=case.radius, samples=8),
    }
    assert set(expected) <= set(qs.METHODS)
    for name, image in expected.items():
        got = qs.runner(name)(case.depth, case.camera, case.normals, radius=case.radius, samples=8)
        assert np.array_equal(got, image), name


def test_parameters_override_the_defaults_and_any_callable_scores(cases):
    off = qs.score("ibao", cases[:1], samples=(8,), params={"strength": 0.0})[0]
    case = cases[0]
    open_sky = 1.0 - case.reference[case.mask]  # an all-open image against the reference, by hand
    assert off["bias"] == pytest.approx(open_sky.mean(), abs=1e-6)
    assert off["rmse"] == pytest.approx(np.sqrt(np.mean(open_sky**2)), abs=1e-6)

    def flat(depth, camera, normals, *, radius, samples, device=None, level):
        return np.full(depth.shape, level, dtype=np.float32)

    row = qs.score(flat, cases[:1], samples=(4,), params={"level": 1.0})[0]
    assert row["method"] == "flat"
    assert row["rmse"] == pytest.approx(off["rmse"], abs=1e-6)


class CountingReference:
    """Stands in for reference_ao and counts the traces."""

    def __init__(self, real):
        self.real, self.calls = real, 0

    def __call__(self, *args, **kwargs):
        self.calls += 1
        return self.real(*args, **kwargs)


def test_the_reference_cache_returns_the_same_array_and_retraces_when_a_key_changes(tmp_path, monkeypatch,
                                                                                    procedural_scenes):
    counting = CountingReference(qs.reference_ao)
    monkeypatch.setattr(qs, "reference_ao", counting)
    scene = procedural_scenes[0]
    view = scene.views[0]
    key = {"size": SIZE, "radius": 0.5, "rays": RAYS}

    def get(scene=scene, view=view, **changes):
        k = {**key, **changes}
        return qs.cached_reference(tmp_path, scene, view, k["size"], k["radius"], k["rays"])

    first = get()
    assert counting.calls == 1
    again = get()
    assert counting.calls == 1 and np.array_equal(first, again) and again.dtype == first.dtype

    moved = qs.SuiteScene(scene.name, scene.mesh.copy().apply_translation((0.0, 0.0, 0.1)), scene.views, "procedural")
    other_view = qs.View("default", eye=(0.0, 3.0, 7.0), target=(0.0, 0.5, 0.0))
    changes = [{"radius": 1.0}, {"rays": 2 * RAYS}, {"size": (16, 9)}, {"view": other_view}, {"scene": moved}]
    for n, change in enumerate(changes, start=2):
        get(**change)
        assert counting.calls == n, change
        get(**change)
        assert counting.calls == n, change  # and cached from then on
    assert len(list(tmp_path.glob("*.npy"))) == 1 + len(changes)


def test_the_suite_command_line_prints_both_sets(tmp_path, capsys):
    out = tmp_path / "suite.json"
    qs.main(["--scenes", "crease", "--size", "32x18", "--rays", str(RAYS), "--samples", "4", "--cache",
             str(tmp_path / "cache"), "--shared", str(tmp_path), "--out", str(out)])
    text = capsys.readouterr().out
    assert "## evaluation scenes" in text and "## tuning scenes" in text and "| IBAO |" in text
    assert len(json.loads(out.read_text())["rows"]) == len(qs.METHODS) * len(qs.RADII)


def _study(name: str):
    """A module of studies/ (research scripts beside the package, not installed), loaded from this checkout."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "studies" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"studies_{name}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_tune_runs_on_the_suite_at_a_tiny_size(tmp_path, capsys):
    """studies/tune.py's command line, end to end on one procedural scene (structure only)."""
    tune = _study("tune")

    out = tmp_path / "tune.json"
    tune.main(["--scenes", "crease", "--size", "24x14", "--rays", str(RAYS), "--cache", str(tmp_path / "cache"),
               "--shared", str(tmp_path), "--out", str(out), "--check", "0.5"])
    data = json.loads(out.read_text())
    assert data["config"]["radii"] == [1.0, 0.5] and data["config"]["split"]["eval"] == list(qs.SPLIT["eval"])
    assert set(data["ibao"]["best"]) == set(tune.IBAO_DEFAULT) and set(data["ssao"]["best"]) == set(tune.SSAO_DEFAULT)
    assert data["ssao"]["default"]["params"] == tune.SSAO_DEFAULT
    assert {r["scene"] for r in data["defaults"]} == {"crease"}
    text = capsys.readouterr().out
    assert "## Current defaults" in text and "## SSAO" in text and "## IBAO" in text


def test_contact_sheets_of_the_chosen_views(cases, tmp_path):
    written = qs.write_sheets(cases, tmp_path, views=("crease/default",), methods=("ssao", "ibao"), samples=4)
    assert [p.name for p in written] == ["sheet-crease-default.png"]  # one view, at R = 1 only
    assert written[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert qs.write_sheets(cases, tmp_path / "none", views=("nowhere/default",)) == []
    assert not (tmp_path / "none").exists()


def test_retune_searches_from_the_defaults_and_scores_the_held_out_split(tmp_path, capsys):
    """studies/retune.py end to end at a tiny size: a tuning scene and a held-out furnished room; the searches
    start from the library's defaults and the held-out split is only scored."""
    import inspect

    retune = _study("retune")
    out = tmp_path / "retune.json"
    retune.main(["--scenes", "crease,study", "--size", "24x14", "--rays", str(RAYS), "--cache", str(tmp_path / "cache"),
                 "--methods", "gtao,ibao", "--out", str(out)])
    data = json.loads(out.read_text())
    assert set(data) == {"gtao", "ibao"}
    for name, result in data.items():
        defaults = inspect.signature(getattr(ibao_cl, name)).parameters
        assert result["start"] == {k: defaults[k].default for k in result["start"]}
        assert {(row["scene"], row["split"]) for row in result["tuned"]["eval_rows"]} == {("study", "eval")}
        assert {row["scene"] for row in result["tuned"]["tune_rows"]} == {"crease"}
        searched = {tuple(sorted(e["params"])) for e in result["evaluations"]}
        assert searched == {tuple(sorted(result["grid"]))}  # every setting tried sets each searched parameter
        assert result["tuned"]["tune"]["rmse"] <= result["default"]["tune"]["rmse"]
    assert "gtao:" in capsys.readouterr().out
