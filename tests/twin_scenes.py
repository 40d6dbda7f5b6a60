"""The inputs the kernel-against-twin and trace tests share: cameras, analytic scenes with holes, random depth.

Twin tests run small views of every analytic scene (perspective and an
orthographic view 6 world units across); trace tests run views whose sides
are not multiples of a work-group (partial groups on both axes), on two
analytic scenes and on random depth with holes and random (unnormalised)
normals.
"""

import numpy as np

import analytic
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
