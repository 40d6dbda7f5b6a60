"""Every registry kernel under Oclgrind's checks (tests/test_sanitizer.py runs this under ``oclgrind``).

``oclgrind --data-races --uninitialized python tests/sanitizer_runs.py MODE KERNEL`` runs kernel KERNEL of
:data:`ibao_cl.methods.KERNELS` on Oclgrind's simulator: MODE ``gpu`` plain at one pixel per work-item
(what a GPU runs), ``traced`` through the profiler (one pixel per work-item, the GPU's work-group), and
``cpu`` -- under ``oclgrind --data-races`` alone -- at 4, 8 and 16 lanes (what a CPU runs; the
local-memory tile runs at one lane only) -- without ``--uninitialized``, whose plugin (Oclgrind
21.10) crashes on the 8-lane surfel pass.  Both at sizes that fill no work-group, normals given and
reconstructed; Oclgrind's bounds checks are always on.  Oclgrind writes what it finds to stderr; before each step this prints
the step's name there too, so that every report follows the step it came from.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import twin_scenes  # noqa: E402
from ibao_cl import methods  # noqa: E402
from ibao_cl.camera import Camera  # noqa: E402
from ibao_cl.frame import upload_frame  # noqa: E402
from ibao_cl.profiler.trace import trace_kernel  # noqa: E402
from ibao_cl.runtime import Runtime  # noqa: E402

#: Small: Oclgrind interprets every instruction.  Neither side a multiple of a work-group or of 16 lanes.
SIZES = ((19, 11),)
LANES = {"gpu": (1,), "cpu": (4, 8, 16)}
#: Few samples (every kind of fetch is still made), the ray march short.
PARAMS = {"samples": 6, "radius": 1.0}
SSRT_PARAMS = {"rays": 3, "steps": 4}
#: The profiler's work-group for the traced runs.
LOCAL_SIZE = (8, 8)


def _params(name: str) -> dict:
    return {**PARAMS, **(SSRT_PARAMS if name == "ssrt" else {})}


def _step(text: str) -> None:
    print(f"step: {text}", file=sys.stderr, flush=True)


def _run(rt: Runtime, name: str, lanes: int, camera, depth, normals) -> np.ndarray:
    spec = methods.kernel(name)
    frame = upload_frame(depth, camera, normals, device=rt, lanes=lanes, tag=f"sanitizer:{name}")
    return spec.run_once(frame, spec.check(_params(name)), tag=f"sanitizer:{name}")


def main(mode: str, name: str) -> None:
    rt = Runtime("oclgrind")
    spec = methods.kernel(name)
    for width, height in SIZES:
        camera = Camera.from_fov(width, height, 60.0)
        depth, normals = twin_scenes.bumpy(camera).float32()
        for n in [None] if spec.reconstructs_normals else [normals, None]:
            kind = "given" if n is not None else "reconstructed"
            if mode == "traced":
                _step(f"{name} {width}x{height} traced, normals {kind}")
                trace_kernel(name, depth, camera, normals=n, local_size=LOCAL_SIZE, device=rt, **_params(name))
                continue
            for lanes in LANES[mode]:
                if spec.lanes is None or spec.lanes == lanes:  # ibao-tiled: one pixel per work-item only
                    _step(f"{name} {width}x{height} at {lanes} lanes, normals {kind}")
                    _run(rt, name, lanes, camera, depth, n)
    _step("done")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
