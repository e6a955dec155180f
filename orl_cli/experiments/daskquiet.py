"""A dask preload (``LocalCluster(preload=..., preload_nanny=...)``) for orl's local cluster.

The cluster's workers share the terminal's process group, so Ctrl-C reaches them as well as
orl; left alone, each prints a KeyboardInterrupt traceback while orl prints its own one-line
message. They ignore SIGINT instead (orl closes the cluster when it stops), and log only
critical errors: a worker that loses the scheduler while orl shuts the cluster down is no news
(a task's own error still reaches orl, as the task's exception).
"""

from __future__ import annotations

import logging
import signal


def dask_setup(worker) -> None:  # the hook dask calls in each worker process
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    logging.getLogger("distributed").setLevel(logging.CRITICAL)
