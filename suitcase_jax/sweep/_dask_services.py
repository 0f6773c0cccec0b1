"""A Dask scheduler and worker that open no HTTP server (`distributed.py`'s LocalCluster).

A `distributed` Scheduler always starts an HTTP server (its dashboard, or at least the
health/JSON/Prometheus routes, on port 8787), and so does every Worker (a random port), even
with ``dashboard_address=None``; those routes have no authentication.  A local cluster of
``run --workers N`` needs none of them: its client talks to the scheduler over Dask's own
comm (bound to 127.0.0.1), so these subclasses skip `start_http_server`.  ``run --workers N
--dashboard`` uses the stock classes instead.

Imported only when such a cluster is made (it imports `distributed`), and by the spawned
worker processes, which unpickle `QuietWorker` by name.
"""

from __future__ import annotations

from distributed import Scheduler, Worker
from distributed.http.routing import RoutingApplication


def _no_http_server(self, routes, dashboard_address, default_port=0, ssl_options=None):
    """`ServerNode.start_http_server` without the server: nothing listens."""
    self.http_application = RoutingApplication([])  # closed by _stop_services: empty
    self.http_server = None


class QuietScheduler(Scheduler):
    """A Scheduler that opens no HTTP port."""

    start_http_server = _no_http_server


class QuietWorker(Worker):
    """A Worker that opens no HTTP port."""

    start_http_server = _no_http_server
