"""``python -m ibao_cl bench``: the paper's results (section VI) reproduced on the current OpenCL device.

- :mod:`.suites` -- what is measured (Fig. 5, the swings, quality), full and quick;
- :mod:`.ceilings` -- the device's own ceilings, from tiny calibration kernels;
- :mod:`.runner` -- the measurements;
- :mod:`.output` -- the table, ``bench.json`` and ``bench.png``.

Timings are never asserted anywhere: they are measured here, as ratios side
by side in one run.
"""

from .output import table, write_json, write_png
from .runner import run_suite, steps
from .suites import FIG5, QUICK, SUITES, Suite

__all__ = ["FIG5", "QUICK", "SUITES", "Suite", "run_suite", "steps", "table", "write_json", "write_png"]
