"""bench/gpu_check.py's parsing: Nsight Compute's CSV, the bench and profile files, the summary (no GPU needed)."""

import json

import pytest

from ibao_cl.bench import gpu_check

#: ncu --csv output as Nsight Compute writes it: ==PROF== lines, then one row per kernel launch and metric.
NCU_OUTPUT = """==PROF== Connected to process 4242
==PROF== Profiling "ssao": 0%....50%....100% - 1 pass
"ID","Process ID","Process Name","Host Name","Kernel Name","Context","Stream","Block Size","Grid Size","Device","CC","Section Name","Metric Name","Metric Unit","Metric Value"
"0","4242","python","gpu","ssao","1","7","(64, 8, 1)","(30, 135, 1)","0","9.0","Command line profiler metrics","l1tex__t_sector_hit_rate.pct","%","41.50"
"0","4242","python","gpu","ssao","1","7","(64, 8, 1)","(30, 135, 1)","0","9.0","Command line profiler metrics","lts__t_sector_hit_rate.pct","%","97.25"
"1","4242","python","gpu","ibao","1","7","(16, 8, 1)","(120, 135, 1)","0","9.0","Command line profiler metrics","l1tex__t_sector_hit_rate.pct","%","12.00"
"1","4242","python","gpu","ibao","1","7","(16, 8, 1)","(120, 135, 1)","0","9.0","Command line profiler metrics","lts__t_sector_hit_rate.pct","%","100.00"
"""


def test_ncu_rates_are_read_per_kernel_as_fractions():
    rates = gpu_check.ncu_hit_rates(NCU_OUTPUT)
    assert rates["ssao"] == {"l1": 0.415, "l2": 0.9725}
    assert rates["ibao"] == {"l1": 0.12, "l2": 1.0}
    assert gpu_check.ncu_hit_rates("==PROF== No kernels were profiled.\n") == {}


def test_presets_follow_the_device_name():
    assert gpu_check.preset_for("NVIDIA CUDA / NVIDIA H200 [GPU, 132 compute units]") == "h100"
    assert gpu_check.preset_for("NVIDIA CUDA / NVIDIA GeForce RTX 3080") == "ga102"
    assert gpu_check.preset_for("Portable Computing Language / pthread-Intel(R) Xeon(R)") == "h100"


def _bench(folder, ms):
    folder.mkdir(parents=True)
    rows = [{"method": m, "samples": n, "device_ms_median": t * n / 16} for m, t in ms.items() for n in (8, 16)]
    (folder / "bench.json").write_text(json.dumps({"results": rows}))


def test_summary_sets_the_targets_and_the_prediction_beside_the_measurement(tmp_path):
    _bench(tmp_path / "bench-1280x720", {"ssao": 0.6, "ibao": 0.2})
    _bench(tmp_path / "bench-1920x1080", {"ssao": 1.2, "ibao": 0.3})
    (tmp_path / "profile-h100").mkdir()
    overall = {"l1": {"sector_hit_rate": 0.4}, "l2": {"sector_hit_rate": 0.9}}
    (tmp_path / "profile-h100" / "profile.json").write_text(
        json.dumps({"reports": {"ssao-raw": {"overall": overall}, "ibao": {"overall": overall}}}))
    (tmp_path / "ncu.log").write_text(NCU_OUTPUT)
    steps = gpu_check.Steps(tmp_path, 60)
    result = gpu_check.summary(tmp_path, "NVIDIA H100", "h100", steps)
    speedups = [v for k, v in result["targets"].items() if k.startswith("ibao vs ssao")]
    assert speedups == pytest.approx([3.0, 4.0])
    assert result["bench_ms_16"]["1920x1080"]["ibao"] == 0.3
    assert result["predicted"]["ibao"] == {"l1": 0.4, "l2": 0.9}
    gpu_check.write_markdown(tmp_path, result)
    text = (tmp_path / "summary.md").read_text()
    assert "| ssao-raw | 0.400 | 0.900 | 0.415 | 0.973 |" in text
    assert "| ibao | 0.400 | 0.900 | 0.120 | 1.000 |" in text


def test_a_failing_step_is_recorded_and_the_next_still_runs(tmp_path):
    import sys

    steps = gpu_check.Steps(tmp_path, 60)
    assert steps.run("bad", [sys.executable, "-c", "raise SystemExit('no device')"], limit_s=30) is None
    assert steps.run("good", [sys.executable, "-c", "print('fine')"], limit_s=30) == "fine\n"
    assert [s["step"] for s in steps.log] == ["bad", "good"]
    assert steps.log[0]["status"].startswith("failed (exit 1): no device")
    assert (tmp_path / "bad.log").read_text().strip() == "no device"
