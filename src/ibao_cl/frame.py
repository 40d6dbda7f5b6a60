"""A depth map and its normals on the device: the input every AO kernel reads.

:func:`upload_frame` checks the arrays, copies the depth into a pitched device
image and builds the octahedral normal buffer with ``kernels/normals.cl`` --
from the given normals, or reconstructed from depth (docs/CONVENTIONS.md, section 1).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import _checks
from .camera import Camera
from .runtime import LaunchShape, Runtime, get_runtime
from .tracing import trace_switches

#: Trace slots per work-item of kernels/normals.cl: reconstruct_normals (depth, 4 neighbours), pack_normals
#: (depth, the given normal's 3 components).
RECONSTRUCT_TRACE_STRIDE = 5
PACK_TRACE_STRIDE = 4


@dataclass
class DeviceFrame:
    """Depth and normals of one view, resident on a device."""

    runtime: Runtime
    camera: Camera
    shape: LaunchShape
    depth: object  #: pyopencl.Buffer, float32, ``shape.pitch`` per row
    normals: object  #: pyopencl.Buffer, uint32 octahedral normals
    events: list  #: events the kernels reading this frame must wait for
    #: Events of the host-to-device copies: held so that dropping them never waits (pyopencl waits for a
    #: non-blocking copy's event when it is released, holding the GIL, which stalls every other thread).
    transfers: list = field(default_factory=list)

    def image_args(self) -> tuple:
        """``width, height, pitch`` as the kernels take them (kernels/common.h, IMAGE_PARAMS)."""
        s = self.shape
        return np.int32(s.width), np.int32(s.height), np.int32(s.pitch)

    def camera_args(self) -> tuple:
        """``width, height, pitch, fx, fy, cx, cy`` as the kernels take them (kernels/common.h, CAMERA_PARAMS)."""
        c = self.camera
        return (*self.image_args(), np.float32(c.fx), np.float32(c.fy), np.float32(c.cx), np.float32(c.cy))

    def lanes(self, kernel: str) -> int:
        """Pixels per work-item of ``kernel`` on this frame (fixed by the shape, or the device's choice)."""
        return self.shape.lanes if self.shape.lanes is not None else self.runtime.kernel_lanes(kernel)

    def defines(self, kernel: str, **extra) -> dict:
        """Build-time switches of ``kernel`` ("ssao", "ibao", "bilateral", "normals") on this frame."""
        return {"LANES": self.lanes(kernel), "IBAO_ORTHO": int(self.camera.is_orthographic), **extra}

    def ndrange(self, kernel: str):
        """``(global_size, local_size)`` of ``kernel`` on this frame."""
        return self.shape.ndrange(self.lanes(kernel))

    def launch(self, kernel: str, source: str, entry: str, *args, defines: dict | None = None, trace=None,
               trace_stride: int = 0, ndrange=None, wait_for=None):
        """Build ``entry`` of ``kernels/<source>`` for ``kernel``'s lanes on this frame and run it with ``args``.

        ``defines`` are the build's own switches on top of :meth:`defines`;
        ``trace`` (None: untraced) adds the trace switches with
        ``trace_stride`` slots per work-item and the trace buffer after
        ``args``; ``ndrange`` (default: :meth:`ndrange`, the frame's pixels)
        the launch's ``(global_size, local_size)``.  The launch waits for
        this frame's events and ``wait_for``; returns its event.
        """
        rt = self.runtime
        built = self.defines(kernel, **(defines or {}))
        trace_args = trace_switches(built, trace, trace_stride)
        return rt.run(rt.kernel(source, entry, built), self.ndrange(kernel) if ndrange is None else ndrange,
                      *args, *trace_args, wait_for=list(self.events) + list(wait_for or []))


def check_inputs(depth, camera: Camera, normals=None) -> tuple[np.ndarray, np.ndarray | None]:
    """``depth`` (and ``normals``) as contiguous float32 arrays matching ``camera``."""
    depth = _checks.depth_image(depth)
    _checks.check_camera(camera, depth.shape)
    if normals is not None:
        normals = _checks.as_image(normals, "normals", ndim=3, channels=3)
        _checks.check_same_shape("normals", normals, "depth", depth.shape)
    return depth, normals


def upload_frame(
    depth,
    camera: Camera,
    normals=None,
    *,
    device=None,
    lanes: int | None = None,
    local_size: tuple[int, int] | None = None,
    tag: str = "frame",
    copy_queue=None,
) -> DeviceFrame:
    """Copy a depth map (and optional normals) to the device and build its normal buffer.

    Parameters
    ----------
    depth : (H, W) array_like
        Linear view depth in world units; ``inf``, ``NaN`` or ``<= 0`` mark
        pixels without a surface.
    camera : Camera
        Intrinsics of the view (its size must match ``depth``).
    normals : (H, W, 3) array_like, optional
        View-space normals; normalised and turned toward the camera on the
        device.  Without them normals are reconstructed from depth.
    device : str, pyopencl.Device or Runtime, optional
        Where to run (see :func:`ibao_cl.runtime.find_device`).
    lanes, local_size : optional
        Override the device's launch shape (pixels per work-item, work-group
        size in work-items); the profiler uses ``lanes=1``.
    tag : str
        Name of the pooled device buffers, so that two frames can coexist.
    copy_queue : pyopencl.CommandQueue, optional
        Where the host-to-device copies go (default the runtime's queue; e.g.
        ``rt.copy_queue("upload")``, so that they overlap other kernels); the
        normals pass waits for them, and ``frame.transfers`` holds their events.
    """
    depth, normals = check_inputs(depth, camera, normals)
    rt = get_runtime(device)
    shape = rt.launch_shape(camera.width, camera.height, lanes=lanes, local_size=local_size)
    depth_buf, copied = rt.upload_image(f"{tag}:depth", depth, shape, queue=copy_queue)
    if copy_queue is not None:
        copy_queue.flush()  # before the kernels' queue waits for it
    normals_buf = rt.buffer(f"{tag}:normals", shape.padded_pixels * 4)
    frame = DeviceFrame(rt, camera, shape, depth_buf, normals_buf, [copied], [copied])
    frame.events = [enqueue_normals(frame, normals, tag=tag, copy_queue=copy_queue)]
    return frame


def enqueue_normals(frame: DeviceFrame, normals: np.ndarray | None, *, tag: str = "frame", trace=None,
                    out=None, wait_for=None, copy_queue=None):
    """Fill ``frame.normals`` (or ``out``): pack the given normals or reconstruct them from depth.

    ``copy_queue``: where the given normals' copy goes (default the runtime's queue).
    """
    target = frame.normals if out is None else out
    if normals is None:
        return frame.launch("normals", "normals.cl", "reconstruct_normals", frame.depth, target, *frame.camera_args(),
                            trace=trace, trace_stride=RECONSTRUCT_TRACE_STRIDE, wait_for=wait_for)
    given, copied = frame.runtime.upload_image(f"{tag}:given_normals", normals, frame.shape, queue=copy_queue)
    if copy_queue is not None:
        copy_queue.flush()  # before the kernels' queue waits for it
    frame.transfers.append(copied)
    return frame.launch("normals", "normals.cl", "pack_normals", frame.depth, given, target, *frame.camera_args(),
                        trace=trace, trace_stride=PACK_TRACE_STRIDE, wait_for=[copied, *(wait_for or [])])
