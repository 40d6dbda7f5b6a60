"""How fast the profiler replays: single-cache ``simulate`` and the full hierarchy replay, on both engines.

``python bench/profiler_speed.py [--size 1280x720] [--samples 16] [--repeats 3]``

1. ``simulate`` (one LRU cache) on 4 M random byte addresses over 4x its
   capacity and on the L1 line stream of the real trace below, for the
   hd3870 L1 (32 KiB, 16 ways, 64 B lines) and a sectored GA102 L1 (128 KiB,
   4 ways, 128 B lines of 32 B sectors): accesses per second.
2. The trace of IBAO's kernel on the nave (``trace_kernel("ibao")``, as
   ``ibao_cl.profile`` makes it), replayed through the hd3870 and GA102
   presets (``issue.replay``: issue order, coalescing, L1 and L2, DRAM
   attribution): fetches per second, and the L1 and L2 accesses simulated;
   then the whole report (``build_report``, reuse histogram included).

Both engines give the same arrays (tests/test_cache_model.py); each figure
is the median of the repeats after one warm-up call (numba's compilation or
cache load is reported apart, as "first call").
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def _median_s(function, repeats: int) -> tuple[float, float]:
    start = time.perf_counter()
    function()
    first = time.perf_counter() - start
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return float(np.median(times)), first


def main(argv=None) -> None:
    import ibao_cl
    from ibao_cl.gbuffer import render_gbuffer
    from ibao_cl.profiler import Cache, _jit, build_report, issue, presets, simulate
    from ibao_cl.profiler.trace import trace_kernel
    from ibao_cl.scenes import builtin

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--size", default="1280x720")
    parser.add_argument("--samples", type=int, default=16)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--no-report", action="store_true", help="skip build_report")
    parser.add_argument("--trace", default=None, help="replay this saved trace (.npy of TRACE_DTYPE rows) instead")
    args = parser.parse_args(argv)
    width, height = (int(v) for v in args.size.lower().split("x"))
    scene = builtin("nave")
    camera = scene.camera(width, height)
    gb = render_gbuffer(scene.mesh, camera, scene.pose)
    run = trace_kernel("ibao", gb.depth, camera, normals=gb.normals, local_size=(8, 8), radius=scene.radius,
                       samples=args.samples)
    trace = run.trace if args.trace is None else np.load(args.trace)
    print(f"{ibao_cl.__version__}: nave {width}x{height}, IBAO({args.samples}) trace of {trace.size / 1e6:.2f} M "
          f"fetches; numba {'installed' if _jit.AVAILABLE else 'absent'}")
    engines = ["numpy"] + (["auto"] if _jit.AVAILABLE else [])
    label = {"numpy": "NumPy", "auto": "compiled"}
    caches = {"hd3870 L1": Cache(64, 32768, 16), "GA102 L1": Cache(128, 131072, 4, 32)}
    rng = np.random.default_rng(0)
    streams = {}
    for name, cache in caches.items():
        streams[(name, "random")] = rng.integers(0, 4 * cache.capacity_bytes, 4_000_000)
    rp = issue.replay(trace, width=width, height=height, local_size=run.local_size, global_size=run.global_size,
                      preset="hd3870", texel_bytes=run.texel_bytes)
    for name, cache in caches.items():
        streams[(name, "trace L1 lines")] = rp.acc_line * 64  # the hd3870 replay's L1 accesses, as addresses
    for engine in engines:
        _jit.ENGINE = engine
        for (name, kind), addresses in streams.items():
            seconds, first = _median_s(lambda: simulate(addresses, caches[name]), args.repeats)
            print(f"  simulate {label[engine]:8s} {name:10s} {kind:15s} {addresses.size / 1e6:6.2f} M accesses "
                  f"{addresses.size / seconds / 1e6:7.1f} M/s   (first call {first:.2f} s)")
    for preset in ("hd3870", "ga102"):
        p = presets.preset(preset)
        for engine in engines:
            _jit.ENGINE = engine
            out = {}

            def replay():
                out["rp"] = issue.replay(trace, width=width, height=height, local_size=run.local_size,
                                         global_size=run.global_size, preset=p, texel_bytes=run.texel_bytes)

            seconds, first = _median_s(replay, args.repeats)
            r = out["rp"]
            l1, l2 = r.acc_line.size, int(np.count_nonzero(r.acc_l1_missed))
            print(f"  replay   {label[engine]:8s} {preset:7s} {seconds:6.2f} s  {trace.size / seconds / 1e6:6.1f} M "
                  f"fetches/s  ({l1 / 1e6:.2f} M L1 + {l2 / 1e6:.2f} M L2 accesses: "
                  f"{(l1 + l2) / seconds / 1e6:.1f} M/s; first call {first:.2f} s)")
            if not args.no_report:
                seconds, _ = _median_s(lambda: build_report(trace, gb.depth, local_size=run.local_size, preset=p,
                                                            global_size=run.global_size,
                                                            texel_bytes=run.texel_bytes), 1)
                print(f"  report   {label[engine]:8s} {preset:7s} {seconds:6.2f} s (build_report, reuse included)")
    _jit.ENGINE = "auto"


if __name__ == "__main__":
    main()
