"""Running tasks: in this process, or on dask.distributed (a LocalCluster on loopback, or a
cluster that is already running).

* No ``workers`` and no ``scheduler``: every task runs here, one after the other; dask is not
  imported on that path.
* ``workers=N``: a ``LocalCluster`` of N worker processes (one thread each), its scheduler and
  workers listening on 127.0.0.1 at ephemeral ports and no dashboard (dask's default dashboard
  listens on every interface), stopped when the run ends.
* ``scheduler=ADDRESS``: the same tasks on an existing cluster (``tcp://host:8786``, or a
  ``dask_jobqueue`` cluster's address); its workers must see the same files at the same paths.

Tasks are submitted a few per worker at a time (never the whole run at once: a run of 10^7
points would otherwise sit in the scheduler's memory twice) and their results taken as they
complete. A task lost with its worker is run again by dask on another; a task that raises stops
the run with that error, and nothing is written.
"""

from __future__ import annotations

import contextlib
import logging
import os
import resource
import sys
import time as time_module
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from ..errors import ConfigError, InvalidQueryError

IN_FLIGHT_PER_WORKER = 3
# A LocalCluster on loopback only, every port ephemeral: without a dashboard the scheduler
# still serves its health and metrics routes over HTTP, at port 8787 unless told otherwise.
LOOPBACK_CLUSTER: dict[str, Any] = dict(
    threads_per_worker=1, processes=True, host="127.0.0.1", scheduler_port=0,
    dashboard_address="127.0.0.1:0", scheduler_kwargs={"dashboard": False},
    worker_dashboard_address=None)


def _check(workers: int | None, scheduler: str | None) -> None:
    if workers is not None and scheduler is not None:
        raise InvalidQueryError("give --workers (a local cluster) or --scheduler (an existing "
                                "one), not both")
    if workers is not None and workers < 1:
        raise InvalidQueryError(f"--workers must be at least 1 (got {workers})")


def peak_rss_mb() -> float:
    """This process's peak resident memory, MB."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


class Engine:
    """Where tasks run (see the module docstring); a context manager that stops what it
    started."""

    def __init__(self, workers: int | None = None, scheduler: str | None = None,
                 cluster_kwargs: dict | None = None) -> None:
        _check(workers, scheduler)
        self.workers = workers
        self.scheduler = scheduler
        self._cluster_kwargs = cluster_kwargs or {}
        self.client: Any = None
        self.cluster: Any = None

    @property
    def distributed(self) -> bool:
        """Whether tasks go to dask."""
        return self.workers is not None or self.scheduler is not None

    def __enter__(self) -> Engine:
        if not self.distributed:
            return self
        try:
            from distributed import Client, LocalCluster
        except ImportError:  # an optional part: the [dask] extra
            option = "--scheduler" if self.scheduler is not None else "--workers"
            raise ConfigError(f"{option} runs the tasks on dask.distributed, which is not "
                              "installed: pip install 'ocean_current[dask]' (or run without "
                              f"{option}, in this process)") from None

        if self.scheduler is not None:
            try:
                self.client = Client(self.scheduler)  # dask's connect timeout (config)
            except OSError as exc:
                raise InvalidQueryError(f"--scheduler {self.scheduler}: cannot connect ({exc})"
                                        ) from None
            return self
        kwargs: dict[str, Any] = dict(LOOPBACK_CLUSTER, n_workers=self.workers,
                                      silence_logs=logging.ERROR)
        kwargs.update(self._cluster_kwargs)
        self.cluster = LocalCluster(**kwargs)
        self.client = Client(self.cluster)
        return self

    def __exit__(self, *exc: object) -> None:
        if self.client is not None:
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()
        self.client = self.cluster = None
        if not self.distributed:
            from .tasks import close_all
            close_all()

    def worker_count(self) -> int:
        """Workers now (1 in this process)."""
        if self.client is None:
            return 1
        return max(len(self.client.scheduler_info()["workers"]), 1)

    def worker_pids(self) -> dict[str, int]:
        """Each worker's process id (this process's own when tasks run here)."""
        if self.client is None:
            return {"local": os.getpid()}
        return self.client.run(os.getpid)

    def worker_peak_rss_mb(self) -> dict[str, float]:
        """Each worker's peak resident memory, MB (since it started)."""
        if self.client is None:
            return {"local": peak_rss_mb()}
        return self.client.run(peak_rss_mb)

    def map(self, fn: Callable[[Any], Any], tasks: Iterable[Any]) -> Iterator[Any]:
        """``fn(task)`` for every task, results in the order they complete."""
        if self.distributed and self.client is None:
            raise RuntimeError("a distributed Engine is used inside its `with` block only")
        if self.client is None:
            for task in tasks:
                yield fn(task)
            return
        from distributed import as_completed

        it = iter(tasks)
        limit = IN_FLIGHT_PER_WORKER * self.worker_count()
        pending = as_completed()
        running = 0
        for task in it:
            pending.add(self.client.submit(fn, task, pure=False))
            running += 1
            if running >= limit:
                break
        try:
            for future in pending:
                result = future.result()
                future.release()
                running -= 1
                nxt = next(it, None)
                if nxt is not None:
                    pending.add(self.client.submit(fn, nxt, pure=False))
                    running += 1
                yield result
        except BaseException:
            for future in list(pending.futures):
                future.cancel()
            raise


def using(engine: Engine | None) -> contextlib.AbstractContextManager[Engine]:
    """``engine`` as it is (its caller stops it), or a new single-process one."""
    return Engine() if engine is None else contextlib.nullcontext(engine)


class Progress:
    """A progress line on stderr for runs longer than a couple of seconds: a bar that
    redraws on a terminal, a line every 10 % elsewhere."""

    def __init__(self, what: str, total: int, quiet: bool = False,
                 after_s: float = 2.0) -> None:
        self.what, self.total, self.quiet = what, max(total, 1), quiet
        self.t0 = time_module.monotonic()
        self.after_s = after_s
        self.tty = sys.stderr.isatty()
        self.shown = -1
        self.drawn = False

    def __call__(self, done: int) -> None:
        if self.quiet:
            return
        elapsed = time_module.monotonic() - self.t0
        if elapsed < self.after_s and done < self.total:
            return
        frac = done / self.total
        if not self.tty:
            step = int(frac * 10)
            if step == self.shown or (not self.drawn and done >= self.total):
                return
            self.shown = step
            print(f"{self.what}: {done}/{self.total} ({frac:.0%}, {elapsed:.0f} s)",
                  file=sys.stderr, flush=True)
            self.drawn = True
            return
        bar = "#" * int(frac * 30)
        print(f"\r{self.what}: [{bar:<30s}] {done}/{self.total} {frac:4.0%} {elapsed:5.0f} s",
              end="", file=sys.stderr, flush=True)
        self.drawn = True

    def close(self) -> None:
        """End the bar's line."""
        if self.drawn and self.tty:
            print(file=sys.stderr, flush=True)
