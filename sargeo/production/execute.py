"""Where tasks run: in this process, or on dask.distributed (a LocalCluster started here, or a
running scheduler whose workers see the same paths). Both yield results as tasks finish, so
the caller records progress and finished tiles as they come.
"""

from __future__ import annotations

import contextlib
import logging
import os
from typing import Callable, Iterable, Iterator

from ..errors import InputError

log = logging.getLogger(__name__)


class SerialExecutor:
    """Runs every task here, in order (the compiled kernels use every core)."""

    workers = 1

    def run(self, fn: Callable, shared, items: Iterable[tuple], key=None) -> Iterator:
        for it in items:
            yield fn(shared, *it)

    def close(self):
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _check_scheduler_address(address: str):
    """InputError for a --scheduler that is no dask address ([tcp|tls|ws|wss|ucx]://HOST:PORT),
    before any Client is made: a failed Client, garbage-collected while the next one starts
    its event loop (a test calling the command twice in one process), deadlocked in its
    ``__del__``."""
    import re
    if not re.fullmatch(r"((tcp|tls|ws|wss|ucx)://)?(\[[0-9A-Fa-f:.]+\]|[^\s/:\[\]]+):\d{1,5}",
                        address.strip()):
        raise InputError("--scheduler", "address", "the tcp://HOST:PORT (or tls://, ws://, "
                         "wss://) of a running dask scheduler", got=address)


def _collect_failed_client():
    """Finalise a Client that failed to connect now, outside any other Client's start (its
    ``__del__`` stops its loop runner, which a starting Client holds locked)."""
    import gc
    gc.collect()


class DaskExecutor:
    """Runs tasks on dask.distributed: one task per item, at most ``in_flight`` submitted at
    a time (so a block of 100,000 tiles does not flood the scheduler), each retried up to
    ``retries`` times when its worker is lost. The shared argument (the job) is scattered to
    every worker once."""

    def __init__(self, workers: int = 0, scheduler: str = None, retries: int = 3,
                 in_flight: int = 0, timeout_s: float = 10.0):
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError:  # pragma: no cover - a dependency
            raise InputError("--workers", "dask", "dask[distributed] installed") from None
        self.cluster = None
        self.retries = retries
        if scheduler:
            _check_scheduler_address(scheduler)
            try:
                # not the default client: a failed one is never closed at exit (a hang)
                self.client = Client(scheduler, timeout=f"{timeout_s}s", set_as_default=False)
            except ValueError as exc:      # not an address: no scheme, no port
                _collect_failed_client()
                raise InputError("--scheduler", "address", "the tcp://HOST:PORT (or tls://, "
                                 "ws://, wss://) of a running dask scheduler",
                                 got=f"{scheduler} ({str(exc).split(' in address')[0]})"
                                 ) from None
            except (OSError, TimeoutError) as exc:
                _collect_failed_client()
                raise InputError("--scheduler", "address", "a reachable dask scheduler",
                                 got=f"{scheduler} ({type(exc).__name__} after "
                                     f"{timeout_s:g} s)") from None
            self.workers = max(1, len(self.client.scheduler_info().get("workers", {})))
        else:
            n = workers or os.cpu_count() or 1
            # one thread per worker; the compiled kernels and BLAS must not oversubscribe
            env = {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
                   "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
            # the worker processes inherit an ignored SIGINT (Python keeps it ignored), so
            # that a Ctrl-C reaches this process alone, which stops them: one message, not
            # a traceback per worker; and glibc's malloc keeps its own thresholds: the
            # nanny's default MALLOC_TRIM_THRESHOLD_ sends every array of a tile (MBs) back
            # to the system and faults its pages in again, which made the tasks up to 4x
            # slower
            import dask
            pre = {k: v for k, v in dask.config.get("distributed.nanny.pre-spawn-environ",
                                                    {}).items()
                   if k != "MALLOC_TRIM_THRESHOLD_"}
            try:
                with _sigint_ignored(), dask.config.set(
                        {"distributed.nanny.pre-spawn-environ": pre}):
                    self.cluster = LocalCluster(n_workers=n, threads_per_worker=1,
                                                processes=True, dashboard_address=None,
                                                env=env, silence_logs=logging.CRITICAL)
                    self.client = Client(self.cluster, set_as_default=False)
            except (OSError, TimeoutError) as exc:   # workers that do not come up in time
                raise InputError("--workers", "value", "a number of local worker processes "
                                 "this machine starts (fewer, or --workers 0)",
                                 got=f"{n} ({type(exc).__name__}: {exc})") from None
            self.workers = n
        self.in_flight = in_flight or max(64, 8 * self.workers)
        self._shared: dict = {}

    def run(self, fn: Callable, shared, items: Iterable[tuple], key=None) -> Iterator:
        from dask.distributed import as_completed
        sid = id(shared)
        if sid not in self._shared:
            # once per executor, kept until it closes (a released scatter is lost for good)
            self._shared[sid] = (shared, self.client.scatter(shared, broadcast=True,
                                                             hash=False))
        shared_f = self._shared[sid][1]
        it = iter(items)
        ac = as_completed(loop=self.client.loop)   # the client is not the default one

        def submit_next():
            try:
                args = next(it)
            except StopIteration:
                return False
            kw = {} if key is None else {"key": key(*args)}
            ac.add(self.client.submit(fn, shared_f, *args, retries=self.retries, pure=False,
                                      **kw))
            return True

        for _ in range(self.in_flight):
            if not submit_next():
                break
        for fut in ac:
            res = fut.result()
            fut.release()
            submit_next()
            yield res

    def close(self, quiet: bool = False):
        """Stop the client (and the LocalCluster). ``quiet`` after an interruption or a
        failure: the cluster's shutdown complaints about tasks cut short (scheduler and
        asyncio log records) are not shown; the caller reports what happened."""
        if quiet:
            for name in list(logging.root.manager.loggerDict):
                if name.split(".")[0] in ("asyncio", "distributed", "tornado"):
                    logging.getLogger(name).setLevel(logging.CRITICAL + 1)
            logging.getLogger("asyncio").setLevel(logging.CRITICAL + 1)
        try:
            self.client.close()
        finally:
            if self.cluster is not None:
                self.cluster.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close(quiet=exc[0] is not None)


@contextlib.contextmanager
def _sigint_ignored():
    """SIGINT ignored in this process (the main thread only) while the block runs."""
    import signal
    import threading
    old = None
    if threading.current_thread() is threading.main_thread():
        old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        if old is not None:
            signal.signal(signal.SIGINT, old)


def make_executor(workers=None, scheduler=None):
    """In this process when ``workers`` is 0 (or None without a scheduler), else dask."""
    if scheduler:
        return DaskExecutor(scheduler=scheduler)
    if not workers:
        return SerialExecutor()
    return DaskExecutor(workers=workers)
