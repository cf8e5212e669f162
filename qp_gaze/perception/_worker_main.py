"""``python -m qp_gaze.perception._worker_main FD``: the render worker process of
:mod:`qp_gaze.perception.worker` (a module of its own, so that running it does not re-import
the module that defines it)."""

import sys

from qp_gaze.perception.worker import main

if __name__ == "__main__":
    main(int(sys.argv[1]))
