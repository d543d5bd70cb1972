"""Dask scheduler and worker classes of the engine's local cluster: no HTTP server.

A dask scheduler and every dask worker start an HTTP server (dashboard, metrics, health
check) even when the dashboard is off. The engine's local cluster has no use for it, and
an unauthenticated HTTP port beside the TLS comm port would undo the point of TLS; these
classes keep the routing table (which the rest of distributed reads) and listen nowhere.
The worker also leaves SIGINT/SIGTERM to the process that started the cluster and exits
when that process dies.
"""

from __future__ import annotations

import os

from distributed import Scheduler, Worker
from distributed.http.routing import RoutingApplication

from hexloc._io.processes import die_with_parent, ignore_interrupts

__all__ = ["QuietScheduler", "QuietWorker"]


class _NoHTTP:
    def start_http_server(self, routes, dashboard_address, default_port=0, ssl_options=None):
        self.http_application = RoutingApplication([])
        self.http_server = None


class QuietScheduler(_NoHTTP, Scheduler):
    """A :class:`distributed.Scheduler` that opens no HTTP port."""


class QuietWorker(_NoHTTP, Worker):
    """A :class:`distributed.Worker` that opens no HTTP port, ignores SIGINT/SIGTERM (its
    parent handles them) and dies with its parent."""

    def __init__(self, *args, **kwargs) -> None:
        ignore_interrupts()
        parent = os.environ.get("HEXLOC_PARENT_PID", "")
        if parent.isdigit():
            die_with_parent(int(parent))
        super().__init__(*args, **kwargs)
