"""Independent tasks on local worker processes or as Ray tasks, with one progress bar.

The benchmark's (site, method, seed) runs, a dataset's sites and DAgger's flights are
independent: each is ``fn(item)`` for a module-level ``fn`` (pickled by reference, so a worker
imports it from the installed package) and a picklable ``item``, and its result depends on the
item alone, so every backend returns the same results. :func:`run_tasks` yields one
:class:`Outcome` a task; a task that raised runs once more, and when that try fails too its
outcome carries the error while the other tasks go on. Ctrl-C (or closing the iterator early)
cancels what is queued or running and disconnects from a Ray this module connected to.

Backends: ``workers == 1`` runs the tasks in this process, one after another; more runs them in
a ``spawn`` process pool; a :class:`RayConfig` makes each one a Ray task of one CPU, on a Ray
started here (``"local"``) or on a running cluster. docs/scale-out.md says when to use which.
"""

from __future__ import annotations

import multiprocessing
import os
import socket
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any

from uivnav.errors import UivnavError

RAY_MISSING = "install the ray extra: pip install 'uivnav[ray]'"
LOCAL, AUTO = "local", "auto"
CONNECT_TIMEOUT_S = 3.0  # an unreachable head node fails fast instead of Ray's long retries
WORKER_ENV = {"OMP_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
_connected: RayConfig | None = None  # the Ray this module connected to (it disconnects it)


@dataclass(frozen=True)
class RayConfig:
    """Where Ray tasks run. ``address``: ``"local"`` starts a Ray on this machine with
    ``num_cpus`` CPUs (None: all of them); ``"auto"`` joins the Ray already running on this
    machine (or at ``RAY_ADDRESS``); ``HOST:PORT`` or ``ray://HOST:PORT``, a cluster's head."""

    address: str = LOCAL
    num_cpus: int | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.address, str) or not self.address.strip():
            raise UivnavError(
                f"the Ray address must be 'local', 'auto' or HOST:PORT, got {self.address!r}"
            )
        if self.num_cpus is not None:
            n = self.num_cpus
            if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 4096:
                raise UivnavError(f"Ray num_cpus must be an integer in 1..4096, got {n!r}")
            if self.address != LOCAL:
                raise UivnavError(
                    "Ray num_cpus applies to a local Ray only; a cluster's nodes declare theirs"
                )
        if self.address not in (LOCAL, AUTO):
            host_port(self.address)


@dataclass(frozen=True)
class Outcome:
    """One task's result: ``value``, or ``error`` (``"Type: message"``) when both tries failed."""

    index: int
    name: str
    value: Any = None
    error: str | None = None

    @property
    def ok(self) -> bool:
        return self.error is None


def host_port(address: str) -> tuple[str, int]:
    """``HOST:PORT`` of a Ray address (``ray://`` prefix allowed)."""
    rest = address.removeprefix("ray://")
    host, sep, port = rest.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise UivnavError(
            f"the Ray address must be 'local', 'auto', HOST:PORT or ray://HOST:PORT, got "
            f"{address!r}"
        )
    return host.strip("[]"), int(port)


def import_ray():
    """The ``ray`` module, or a one-line error naming the extra that installs it."""
    try:
        import ray
    except ImportError:
        raise UivnavError(RAY_MISSING) from None
    return ray


def check_reachable(address: str, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
    """A TCP connection to the head node within ``timeout_s``, else a one-line error."""
    host, port = host_port(address)
    try:
        socket.create_connection((host, port), timeout=timeout_s).close()
    except OSError as exc:
        why = exc.strerror or str(exc) or type(exc).__name__
        raise UivnavError(
            f"cannot reach the Ray cluster at {address!r} ({why}); is its head node running "
            "(`ray start --head`)?"
        ) from None


def connect(cfg: RayConfig) -> None:
    """Connect to (or start) the Ray of ``cfg`` unless this process already is connected.

    A Ray that someone else initialised in this process (a test, a notebook) is used as it is.
    """
    global _connected
    ray = import_ray()
    if ray.is_initialized() and (_connected is None or _connected == cfg):
        return
    if cfg.address not in (LOCAL, AUTO):
        check_reachable(cfg.address)
    elif cfg.address == AUTO and os.environ.get("RAY_ADDRESS"):
        check_reachable(os.environ["RAY_ADDRESS"])
    disconnect()
    kwargs: dict[str, Any] = {"runtime_env": {"env_vars": WORKER_ENV}, "log_to_driver": False}
    if cfg.address == LOCAL:
        kwargs |= {"num_cpus": cfg.num_cpus or os.cpu_count(), "include_dashboard": False}
    try:
        ray.init(address=cfg.address, logging_level="ERROR", **kwargs)
    except Exception as exc:  # Ray raises many types (no cluster, a version mismatch, …)
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise UivnavError(f"cannot connect to Ray at {cfg.address!r} ({first})") from None
    _connected = cfg


def disconnect() -> None:
    """Shut down the Ray this module connected to (a no-op otherwise)."""
    global _connected
    if _connected is not None:
        import_ray().shutdown()
        _connected = None


def describe(exc: BaseException) -> str:
    """``"Type: first line of the message"``."""
    lines = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {lines[0]}" if lines else type(exc).__name__


def failure_report(failed: Sequence[Outcome], total: int) -> str:
    """One line naming every task that failed twice, with its error."""
    listed = "; ".join(f"{o.name} ({o.error})" for o in failed)
    return f"{len(failed)} of {total} tasks failed twice: {listed}"


def _call(fn: Callable, item: Any, initializer: Callable | None) -> Any:
    """A Ray task: the worker's initializer (before ``fn`` imports anything), then ``fn``."""
    if initializer is not None:
        initializer()
    return fn(item)


def run_tasks(
    fn: Callable[[Any], Any],
    items: Sequence[Any],
    names: Sequence[str],
    *,
    workers: int = 1,
    ray: RayConfig | None = None,
    initializer: Callable[[], None] | None = None,
    ordered: bool = False,
    desc: str = "tasks",
    unit: str = "task",
    progress: bool = True,
) -> Iterator[Outcome]:
    """Run ``fn(item)`` for every item (see the module docstring); ``names[i]`` names item ``i``
    in failure reports. Outcomes come as tasks finish, or in the items' order with ``ordered``
    (a finished task then waits for the ones before it). ``initializer`` runs once in each
    worker process before its first task (not when running in this process)."""
    from tqdm import tqdm

    items, names = list(items), [str(n) for n in names]
    if len(items) != len(names):
        raise ValueError(f"{len(items)} items but {len(names)} names")
    if ray is not None:
        connect(ray)
        source = _ray_outcomes(fn, items, names, initializer)
    elif workers <= 1 or len(items) <= 1:
        source = _inline_outcomes(fn, items, names)
    else:
        source = _pool_outcomes(fn, items, names, workers, initializer)
    bar = tqdm(total=len(items), desc=desc, unit=unit, disable=not progress)
    waiting: dict[int, Outcome] = {}
    upcoming = 0
    try:
        for outcome in source:
            bar.update()
            if not ordered:
                yield outcome
                continue
            waiting[outcome.index] = outcome
            while upcoming in waiting:
                yield waiting.pop(upcoming)
                upcoming += 1
    finally:
        source.close()
        bar.close()


def run_all(fn, items, names, **kwargs) -> tuple[list[Any], list[Outcome]]:
    """:func:`run_tasks` collected: the values of the tasks that succeeded (in the items'
    order) and the outcomes of those that failed twice."""
    outcomes = sorted(run_tasks(fn, items, names, **kwargs), key=lambda o: o.index)
    return [o.value for o in outcomes if o.ok], [o for o in outcomes if not o.ok]


def _inline_outcomes(fn, items, names) -> Iterator[Outcome]:
    for i, item in enumerate(items):
        error = None
        for _try in range(2):
            try:
                value = fn(item)
            except Exception as exc:  # a task's failure is reported, the others go on
                error = describe(exc)
                continue
            error = None
            break
        yield Outcome(i, names[i], error=error) if error else Outcome(i, names[i], value)


def _pool_outcomes(fn, items, names, workers, initializer) -> Iterator[Outcome]:
    # spawn, not fork: the parent may already run OpenMP/numba threads (a fork of such a
    # process can hang)
    pool = ProcessPoolExecutor(
        max_workers=min(workers, len(items)),
        mp_context=multiprocessing.get_context("spawn"),
        initializer=initializer,
    )
    try:
        futures = {pool.submit(fn, item): (i, 1) for i, item in enumerate(items)}
        while futures:
            done, _ = wait(futures, return_when=FIRST_COMPLETED)
            for future in done:
                i, tries = futures.pop(future)
                try:
                    value = future.result()
                except Exception as exc:
                    if tries == 1 and not isinstance(exc, BrokenProcessPool):
                        futures[pool.submit(fn, items[i])] = (i, 2)
                        continue
                    yield Outcome(i, names[i], error=describe(exc))
                    continue
                yield Outcome(i, names[i], value)
    except BaseException:  # Ctrl-C or an early close: drop the queue, let running tasks end
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown()


def _ray_outcomes(fn, items, names, initializer) -> Iterator[Outcome]:
    ray = import_ray()
    # Ray runs a task that raised once more itself (retry_exceptions), and one whose worker died
    remote = ray.remote(_call).options(num_cpus=1, max_retries=1, retry_exceptions=True)
    refs = {remote.remote(fn, item, initializer): i for i, item in enumerate(items)}
    pending = list(refs)
    try:
        while pending:
            done, pending = ray.wait(pending, num_returns=1, timeout=0.5)
            for ref in done:
                i = refs[ref]
                try:
                    outcome = Outcome(i, names[i], ray.get(ref))
                except ray.exceptions.RayError as exc:
                    cause = getattr(exc, "cause", None)
                    outcome = Outcome(i, names[i], error=describe(cause or exc))
                yield outcome
    except BaseException:
        for ref in pending:
            ray.cancel(ref, force=True)
        disconnect()
        raise
