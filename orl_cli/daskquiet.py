"""A dask preload (``LocalCluster(preload=..., preload_nanny=...)``) for orl's local cluster.

The cluster's nannies and workers share the terminal's process group, so Ctrl-C reaches them
as well as orl; left alone, each prints a KeyboardInterrupt traceback while orl prints its own
one-line message. They ignore SIGINT instead: orl closes the cluster when it stops.
"""

from __future__ import annotations

import signal


def dask_setup(server) -> None:  # the hook dask calls in each nanny and worker process
    signal.signal(signal.SIGINT, signal.SIG_IGN)
