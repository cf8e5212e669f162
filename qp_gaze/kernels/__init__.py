"""Compiled (numba) numerics of the per-tick path.

- :mod:`~qp_gaze.kernels.chain` — tip positions and Jacobians of the head's kinematic tree;
- :mod:`~qp_gaze.kernels.box_qp` — a primal active-set solver for box-constrained QPs;
- :mod:`~qp_gaze.kernels.soft_tick` — the soft-priority QP of one tick (assembly, and the solve
  with ``boxqp``).

Compiled on first use and cached next to the sources (``__pycache__``), so only the first run
after an install pays the few seconds of compilation.
"""
