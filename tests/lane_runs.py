"""Run every registry kernel at one lane count, in a process of its own (tests/test_lane_counts.py).

``python tests/lane_runs.py LANES OUT_DIR`` runs each kernel of
:data:`ibao_cl.methods.KERNELS` on frames of ``LANES`` pixels per work-item
(the local-memory tile at one lane only) at sizes that fill no work-group,
then times each through the profiler's ``kernel_timer`` at its defaults, and
saves every output as ``OUT_DIR/<kernel>-<width>x<height>.npy``.  Before each
step it prints the step's name, so that a crash (which kills the process)
names the kernel and size it happened in.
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
from ibao_cl.profiler.profile import kernel_timer  # noqa: E402

#: Sizes that fill no work-group on either axis (and one pixel alone).
SIZES = ((1, 1), (7, 13), (37, 23))
#: Small enough to run every kernel quickly, with every kind of pixel (twin_scenes.bumpy).
PARAMS = {"samples": 6, "radius": 1.0}


def _inputs(width: int, height: int):
    camera = Camera.from_fov(width, height, 60.0)
    hit = twin_scenes.bumpy(camera)
    return camera, hit.depth.astype(np.float32), hit.normals.astype(np.float32)


def _run(name: str, lanes: int, camera, depth, normals) -> np.ndarray:
    spec = methods.kernel(name)
    frame = upload_frame(depth, camera, None if spec.reconstructs_normals else normals, lanes=lanes,
                         tag=f"lanes:{name}")
    return spec.run_once(frame, spec.check(dict(PARAMS)), tag=f"lanes:{name}")


def main(lanes: int, out_dir: Path) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    for name, spec in methods.KERNELS.items():
        if spec.lanes is not None and spec.lanes != lanes:
            continue  # ibao-tiled: one pixel per work-item only
        for width, height in SIZES:
            print(f"run {name} at {lanes} lanes, {width}x{height}", flush=True)
            camera, depth, normals = _inputs(width, height)
            np.save(out_dir / f"{name}-{width}x{height}.npy", _run(name, lanes, camera, depth, normals))
    camera, depth, normals = _inputs(37, 23)
    for name in methods.KERNELS:
        print(f"kernel_timer {name} at its defaults, 37x23", flush=True)
        timer = kernel_timer(name, depth, camera, normals=normals)
        timer()
    print("done", flush=True)


if __name__ == "__main__":
    main(int(sys.argv[1]), Path(sys.argv[2]))
