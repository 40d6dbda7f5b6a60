"""The inputs the kernel-against-twin and trace tests share: cameras, analytic scenes with holes, random depth.

Twin tests run small views of every analytic scene (perspective and an
orthographic view 6 world units across); trace tests run views whose sides
are not multiples of a work-group (partial groups on both axes), on two
analytic scenes and on random depth with holes and random (unnormalised)
normals.
"""

import numpy as np
from hypothesis import strategies as st

import analytic
import twins
from ibao_cl.camera import Camera
from ibao_cl.frame import upload_frame

PERSPECTIVE = Camera.from_fov(48, 36, 60.0)
ORTHOGRAPHIC = Camera.orthographic(48, 36, 8.0)  # 6 world units across
TRACE_PERSPECTIVE = Camera.from_fov(37, 23, 60.0)  # partial work-groups on both axes
TRACE_ORTHOGRAPHIC = Camera.orthographic(37, 23, 6.0)


def bumpy(camera: Camera, tilt: float = 0.0) -> analytic.Hit:
    """A wavy crease and a sphere with holes of every no-surface kind (inf, NaN, negative, 0): irregular normals."""
    hit = analytic.crease(camera, tilt=tilt).union(analytic.sphere(camera, (0.8, -0.5, -3.0), 0.4, tilt=tilt))
    depth = hit.depth.copy()
    j, i = np.meshgrid(np.arange(camera.width), np.arange(camera.height))
    depth *= 1.0 + 0.03 * np.sin(0.9 * j) * np.cos(0.7 * i)
    depth[(i * 7 + j * 3) % 23 == 0] = np.inf
    depth[(i * 5 + j) % 31 == 0] = np.nan
    depth[(i + j * 11) % 37 == 0] = -1.0
    depth[(i * 3 + j * 13) % 41 == 0] = 0.0
    return analytic.Hit(depth, hit.normals)


#: Scenes of the twin tests: each a function of (camera, tilt=...).
SCENES = {
    "facing": analytic.facing_plane,
    "inclined": analytic.inclined_plane,
    "crease": analytic.crease,
    "sphere": analytic.sphere_on_plane,
    "edge": analytic.convex_edge,
    "bumpy": bumpy,
}
#: (scene, camera kind, normals given) of the twin tests: every scene, both cameras, normals given or reconstructed.
CASES = [(s, c, g) for s in SCENES for c in ("perspective", "orthographic") for g in (False, True)]


def camera_of(kind: str) -> Camera:
    """The twin tests' camera of a kind of CASES."""
    return PERSPECTIVE if kind == "perspective" else ORTHOGRAPHIC


def scene_inputs(scene, camera, given_normals):
    """Depth (and normals) of a scene; the orthographic camera looks down on it by 30 degrees."""
    tilt = 30.0 if camera.is_orthographic else 8.0
    depth, normals = SCENES[scene](camera, tilt=tilt).float32()
    return depth, (normals if given_normals else None)


def random_hit(camera: Camera, seed: int) -> analytic.Hit:
    """Depth uniform in [1, 6] with a fifth of the pixels empty, and random normals."""
    rng = np.random.default_rng(seed)
    depth = rng.uniform(1.0, 6.0, camera.shape)
    depth[rng.random(camera.shape) < 0.2] = np.inf
    return analytic.Hit(depth, rng.normal(size=camera.shape + (3,)))


#: Scenes of the trace tests: each a function of the camera.
TRACE_SCENES = {
    "sphere": lambda c: analytic.sphere_on_plane(c, tilt=10.0),
    "crease": lambda c: analytic.crease(c, tilt=20.0),
    "random-1": lambda c: random_hit(c, 1),
    "random-2": lambda c: random_hit(c, 2),
}


def check_power_darkens_monotonically(method):
    """A larger exponent never brightens a pixel of ``method``'s raw pass on the bumpy scene, and pixels without a
    surface stay exactly 1."""
    depth, normals = scene_inputs("bumpy", PERSPECTIVE, True)
    empty = ~((depth > 0) & (depth < np.inf))
    previous = None
    for power in (0.5, 1.0, 1.5, 2.0, 4.0):
        ao = method(depth, PERSPECTIVE, normals=normals, power=power, blur=False)
        assert np.all(ao[empty] == 1.0) and ao.min() >= 0.0 and ao.max() <= 1.0
        if previous is not None:
            assert np.all(ao <= previous)
        previous = ao


def trace_inputs(scene, camera):
    """Depth and normals of a trace scene, and the octahedral normals its twin takes."""
    depth, normals = TRACE_SCENES[scene](camera).float32()
    return depth, normals, twins.pack_normals(depth, normals, camera)


#: The depths of pixels without a surface (their AO is 1; they never occlude).
INVALID = (np.inf, np.nan, 0.0, -1.0, -np.inf)


def holes_and_camera(draw, rng, depth):
    """For a hypothesis strategy: up to half of ``depth``'s pixels (a drawn fraction) made INVALID in place, and
    a drawn camera of its size, perspective or orthographic."""
    height, width = depth.shape
    holes = rng.random((height, width)) < draw(st.floats(0.0, 0.5))
    depth[holes] = rng.choice(INVALID, holes.sum())
    if draw(st.booleans()):
        return Camera.from_fov(width, height, draw(st.floats(10.0, 120.0)))
    return Camera.orthographic(width, height, draw(st.floats(0.5, 50.0)))


def frame_and_normals(depth, camera, normals, *, lanes=None, device=None):
    """The frame on the device and the octahedral normals its kernels read (what the twins take)."""
    frame = upload_frame(depth, camera, normals, lanes=lanes, device=device)
    packed = frame.runtime.download_image(frame.normals, frame.shape, np.uint32, wait_for=frame.events)
    return frame, packed


def run_pass(frame, enqueue, *args, tag: str = "test:out"):
    """``enqueue(frame, *args, out)`` into a float image buffer ``tag``: its output, downloaded."""
    rt = frame.runtime
    out = rt.buffer(tag, frame.shape.padded_pixels * 4)
    done = enqueue(frame, *args, out)
    return rt.download_image(out, frame.shape, wait_for=[done])


def kernel_output(enqueue, depth, camera, normals, params, lanes=None, *, tag: str):
    """The output of one pass ``enqueue(frame, params, out)`` at ``lanes``, and the octahedral normals it read."""
    frame, packed = frame_and_normals(depth, camera, normals, lanes=lanes)
    return run_pass(frame, enqueue, params, tag=tag), packed


def every_scene(enqueue, twin, params, camera, given_normals, lanes, *, tag: str):
    """``(scene, kernel, twin)`` of every scene of SCENES: the pass's output (a float32 accessibility image of the
    depth's shape, checked) and ``twin(depth, camera, packed, params)``."""
    for scene in SCENES:
        depth, normals = scene_inputs(scene, camera, given_normals)
        kernel, packed = kernel_output(enqueue, depth, camera, normals, params, lanes, tag=tag)
        expected = twin(depth, camera, packed, params)
        assert kernel.dtype == np.float32 and kernel.shape == depth.shape
        assert np.all(np.isfinite(kernel)) and kernel.min() >= 0.0 and kernel.max() <= 1.0
        yield scene, kernel, expected
