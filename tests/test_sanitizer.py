"""Every registry kernel is clean under Oclgrind: no out-of-bounds access, data race or uninitialised value.

Each kernel runs in a process of its own under ``oclgrind`` (tests/sanitizer_runs.py): plain at one pixel
per work-item and traced, the shapes a GPU runs (``--data-races --uninitialized``), and at 4, 8 and 16
lanes, the shapes a CPU runs (``--data-races``; Oclgrind 21.10's uninitialised-value plugin crashes on
the 8-lane surfel pass).  Oclgrind's bounds checks are always on.  Any report, or a crash, fails the
test with the step it followed.  This is also where the one-pixel-per-work-item code paths (local tiles,
barriers, predicated loads) run on a second implementation.  Without ``oclgrind`` (Debian's package;
``.ci/run`` installs it where it runs as root) the tests skip with the reason.
"""

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from ibao_cl import methods

HERE = Path(__file__).resolve().parent
OCLGRIND = shutil.which("oclgrind")
#: The first line of every Oclgrind report (its plugins' messages, and its own errors).
REPORT = re.compile(r"^(Invalid|Uninitialized|Controlflow depends|Data race|Read-write data race|"
                    r"Write-write data race|Work-group divergence|Barrier divergence|OCLGRIND|Oclgrind:|"
                    r"Unsupported|Atomic)", re.MULTILINE)
FLAGS = {"gpu": ("--data-races", "--uninitialized"), "traced": ("--data-races", "--uninitialized"),
         "cpu": ("--data-races",)}

pytestmark = pytest.mark.skipif(OCLGRIND is None, reason="oclgrind is not installed (apt-get install oclgrind)")


def _reports(stderr: str) -> list[str]:
    """``step: report`` for every report, with the step (printed by sanitizer_runs.py) it followed."""
    step, found = "start", []
    for line in stderr.splitlines():
        if line.startswith("step: "):
            step = line[6:]
        elif REPORT.match(line):
            found.append(f"{step}: {line.strip()}")
    return found


@pytest.mark.parametrize("mode", list(FLAGS))
@pytest.mark.parametrize("kernel", list(methods.KERNELS))
def test_kernel_is_clean_under_oclgrind(kernel, mode):
    env = {**os.environ, "IBAO_CL_DEVICE": "oclgrind"}
    done = subprocess.run([OCLGRIND, *FLAGS[mode], sys.executable, str(HERE / "sanitizer_runs.py"), mode, kernel],
                          env=env, capture_output=True, text=True, timeout=600)
    reports = _reports(done.stderr)
    steps = [line for line in done.stderr.splitlines() if line.startswith("step: ")]
    assert done.returncode == 0, (f"exit {done.returncode} after {steps[-1:] or 'no step'}\n"
                                  f"{done.stderr[-3000:]}")
    assert steps and steps[-1] == "step: done", f"stopped after {steps[-1:]}"
    assert not reports, f"{len(reports)} Oclgrind reports, the first: " + "\n".join(reports[:5])


#: A kernel that reads one element past its buffer and one it never initialised: the harness must see both.
FAULTY = """
import numpy as np, pyopencl as cl
ctx = cl.create_some_context(interactive=False)
q = cl.CommandQueue(ctx)
a = cl.Buffer(ctx, cl.mem_flags.READ_WRITE, 16)
cl.enqueue_copy(q, a, np.ones(2, np.float32))  # the first half only
o = cl.Buffer(ctx, cl.mem_flags.READ_WRITE, 16)
prg = cl.Program(ctx, "__kernel void k(__global const float *a, __global float *o) {"
                      "int i = get_global_id(0); o[i] = a[i + 1] > 0.5f ? 1.0f : 0.0f; }").build()
print("step: faulty", flush=True, file=__import__("sys").stderr)
prg.k(q, (4,), None, a, o)
q.finish()
"""


def test_the_harness_sees_an_overrun_and_an_uninitialised_read():
    done = subprocess.run([OCLGRIND, "--uninitialized", sys.executable, "-c", FAULTY], capture_output=True,
                          text=True, timeout=300, env={**os.environ, "PYOPENCL_CTX": "0"})
    reports = _reports(done.stderr)
    assert any("faulty: Invalid read" in r for r in reports), done.stderr[-2000:]
    assert any("faulty: Uninitialized value" in r for r in reports), done.stderr[-2000:]
