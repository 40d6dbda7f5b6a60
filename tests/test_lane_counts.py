"""Every kernel at every lane count the runtime builds (1, 4, 8, 16), each in a process of its own.

A kernel that crashes (a segfault in the OpenCL runtime kills the whole
process) fails its lane count here with the step it died in, instead of
ending the test run without a summary.  The outputs must be finite, in
[0, 1] where they are AO, and the same bits at every lane count: a lane
count changes how pixels are packed into work-items, not what is computed.
"""

import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ibao_cl import methods
from lane_runs import SIZES

HERE = Path(__file__).resolve().parent
LANE_COUNTS = (1, 4, 8, 16)
TIMEOUT_S = 900


def _describe(returncode: int) -> str:
    if returncode < 0:
        return f"killed by {signal.Signals(-returncode).name}"
    return f"exit status {returncode}"


@pytest.fixture(scope="module")
def outputs(tmp_path_factory):
    """``{lanes: (folder, completed process)}`` for every lane count, each run in its own process."""
    runs = {}
    for lanes in LANE_COUNTS:
        folder = tmp_path_factory.mktemp(f"lanes-{lanes}")
        runs[lanes] = folder, subprocess.run(
            [sys.executable, str(HERE / "lane_runs.py"), str(lanes), str(folder)], capture_output=True, text=True,
            timeout=TIMEOUT_S, env={**os.environ, "PYTHONFAULTHANDLER": "1"})
    return runs


@pytest.mark.parametrize("lanes", LANE_COUNTS)
def test_every_kernel_runs_at_every_lane_count(outputs, lanes):
    folder, run = outputs[lanes]
    steps = [line for line in run.stdout.splitlines() if line.strip()]
    assert run.returncode == 0, (f"{lanes} lanes: the process died ({_describe(run.returncode)}) during "
                                 f"'{steps[-1] if steps else 'start-up'}'\n{run.stderr[-3000:]}")
    assert steps[-1] == "done"
    for path in folder.glob("*.npy"):
        out = np.load(path)
        if out.dtype == np.float32 and not path.name.startswith("ibao-surfels"):
            assert np.all(np.isfinite(out)) and out.min() >= 0.0 and out.max() <= 1.0, path.name


@pytest.mark.parametrize("lanes", LANE_COUNTS[1:])
def test_every_lane_count_gives_the_bits_of_one_lane(outputs, lanes):
    one, _ = outputs[1]
    folder, run = outputs[lanes]
    if run.returncode != 0:
        pytest.fail(f"{lanes} lanes did not run (see test_every_kernel_runs_at_every_lane_count)")
    names = sorted(path.name for path in folder.glob("*.npy"))
    expected = {f"{name}-{w}x{h}.npy" for name, spec in methods.KERNELS.items() if spec.lanes is None
                for w, h in SIZES}
    assert set(names) == expected
    for name in names:
        got, want = np.load(folder / name), np.load(one / name)
        assert got.dtype == want.dtype and got.tobytes() == want.tobytes(), name
