"""The profiler times the pass it names: ``kernel_timer(k)`` agrees with pass k's event in the method's pipeline.

The bench times a method's pipeline (its passes' events, :mod:`ibao_cl.pipeline`);
``profile`` times each kernel alone (:func:`ibao_cl.profiler.profile.kernel_timer`).
Both measure the same pass, so their medians agree as a ratio -- within a factor
of three on this noisy 2-core machine, where a timer of the wrong pass was off
by 20x (it timed IBAO's last de-interleaving pass instead of its sampling pass).
The check is on each method's sampling pass (passes of a few tenths of a
millisecond, such as the surfel prepass, vary by 2x from round to round here).
This is a check of what is timed, not of how fast anything is.
"""

import numpy as np
import pytest

import twin_scenes
from ibao_cl import methods
from ibao_cl.camera import Camera
from ibao_cl.frame import upload_frame
from ibao_cl.profiler.profile import kernel_timer

CAMERA = Camera.from_fov(320, 180, 60.0)
ROUNDS = 9
AGREEMENT = 3.0


def _duration_ms(event) -> float:
    event.wait()
    return (event.profile.end - event.profile.start) * 1e-6


@pytest.mark.parametrize("name", ["ibao", "ssao"])
def test_profile_and_bench_time_the_same_passes(name):
    m = methods.method(name)
    hit = twin_scenes.bumpy(CAMERA)
    depth, normals = hit.depth.astype(np.float32), hit.normals.astype(np.float32)
    frame = upload_frame(depth, CAMERA, normals, tag="pass-timing")
    out = frame.runtime.buffer("pass-timing:out", frame.shape.padded_pixels * 4)
    enqueue = m.pipeline(frame, {"samples": 16}, out)
    passes = m.passes_of({"samples": 16})
    assert {k for k, _ in passes} <= set(m.kernels)
    timers = [kernel_timer(k, depth, CAMERA, normals=normals, samples=16, **extra) for k, extra in passes]
    assert len(enqueue()) == len(passes)  # one event per pass, in the order of m.passes_of (and a warm-up)
    in_pipeline = [[] for _ in passes]
    alone = [[] for _ in passes]
    for _ in range(ROUNDS):  # interleaved, so that the machine's load affects both alike
        for times, event in zip(in_pipeline, enqueue()):
            times.append(_duration_ms(event))
        for times, timer in zip(alone, timers):
            times.append(timer())
    main = [k for k, _ in passes].index(m.main)
    ratio = np.median(alone[main]) / np.median(in_pipeline[main])
    assert 1 / AGREEMENT < ratio < AGREEMENT, (f"{m.main}: profile's timer {np.median(alone[main]):.3f} ms, the "
                                               f"pipeline's pass {np.median(in_pipeline[main]):.3f} ms")
