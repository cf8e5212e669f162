"""Parameter studies and Monte Carlo: many independent runs of the experiment of ``qp-gaze run``,
on a local process pool by default or on a Dask cluster given its address.

    spec.py     SWEEP.yaml → checked axes → points
    point.py    a point validated on the driver, made portable, run on a worker (run_point)
    engine.py   jobs → a process pool | inline | Dask; deadlines, failures, Ctrl-C
    warm.py     a worker's one-off warm-up (imports, the OSQP kernel)
    results.py  DIR/runs/<run>/…, results.csv; what is done (resume)
    report.py   DIR/report.md and its figures
    runner.py   run_sweep: all of the above for ``qp-gaze sweep``

Python::

    from qp_gaze.sweep import load_sweep, run_sweep
    res = run_sweep(load_sweep("tasks/sweeps/example.yaml"), Path("out/example"), workers=2)

Other studies submit their own points: ``prepare(tasks, overrides)`` → a :class:`Point`,
``Job(point.key, run_point, (point,), cores=point.cores)`` → ``Engine(...).run(jobs)``
(any importable function and picklable arguments will do).
"""

from qp_gaze.sweep.engine import Engine, Job, Outcome
from qp_gaze.sweep.point import Point, PointResult, prepare, run_point
from qp_gaze.sweep.runner import SweepResult, prepare_points, run_sweep
from qp_gaze.sweep.spec import SweepSpec, load_sweep

__all__ = ["Engine", "Job", "Outcome", "Point", "PointResult", "SweepResult", "SweepSpec",
           "load_sweep", "prepare", "prepare_points", "run_point", "run_sweep"]
