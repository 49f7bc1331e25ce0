"""Where independent pieces of training work run: this machine's processes or a Ray cluster.

Cross-validation folds, simulated data sets and study cells are independent tasks that read one
large shared input (a prepared dataset) and return a small result each. An :class:`Executor`
runs ``fn(shared, arg)`` for every named item and hands the outcomes back as they finish, so one
call site serves both back ends:

- :class:`LocalExecutor`: in this process (``jobs=1``) or in ``jobs`` spawned worker processes
  that receive the shared input once each, through their initializer;
- :class:`RayExecutor`: one Ray task per item on a running cluster (``address``: ``"auto"``,
  ``"ray://host:10001"``, ``"host:6379"``) or on a Ray instance it starts here (``"local"``).
  The shared input goes to the object store once (``ray.put``) and every task receives the
  reference; each task asks for ``cpus_per_task`` CPUs (the torch thread count), and a task whose
  worker process or node dies is run again by Ray up to ``max_retries`` times. An exception
  raised by the work itself is not retried: the same inputs would raise it again.

Either way a failed item does not stop the others: :meth:`Executor.run` collects every result
and then raises :class:`TaskFailed`, which names the failed items and carries the results of the
rest. Functions passed in must be importable module-level functions (they are pickled by name).

Ray is optional (``pip install './py[ray]'``); it is imported only when a Ray executor is made.
"""

from __future__ import annotations

import os
import sys
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from clf_rig.errors import ClfError

S = TypeVar("S")
A = TypeVar("A")
R = TypeVar("R")

# Ray's default for tasks whose worker dies; an explicit value so that the log can say it.
DEFAULT_RAY_RETRIES = 3


@dataclass(frozen=True)
class Outcome(Generic[R]):
    """What became of one item: its value, or the error that ended it (``"Type: message"``)."""

    name: str
    value: R | None = None
    error: str | None = None
    seconds: float = 0.0

    @property
    def ok(self) -> bool:
        return self.error is None


class TaskFailed(ClfError):
    """Some items failed for good. ``failures``: name -> error; ``results``: name -> value of
    every item that finished."""

    def __init__(self, what: str, failures: dict[str, str], results: dict[str, Any]) -> None:
        self.what = what
        self.failures = dict(failures)
        self.results = dict(results)
        total = len(failures) + len(results)
        detail = "; ".join(f"{n}: {e}" for n, e in failures.items())
        super().__init__(f"{len(failures)} of {total} {what}s failed ({detail})")


class Executor(ABC):
    """Runs ``fn(shared, arg)`` for named items; see the module's documentation."""

    #: CPUs each item occupies (the torch thread count); the local pool ignores it.
    cpus_per_task: int = 1

    @abstractmethod
    def imap(
        self, fn: Callable[[S, A], R], shared: S, items: Sequence[tuple[str, A]], what: str = "task"
    ) -> Iterator[Outcome[R]]:
        """The outcome of every item, in the order they finish."""

    @property
    @abstractmethod
    def workers(self) -> int:
        """How many items can run at once (for the log)."""

    @abstractmethod
    def describe(self) -> str:
        """One line for the log: where the work runs."""

    def run(
        self,
        fn: Callable[[S, A], R],
        shared: S,
        items: Sequence[tuple[str, A]],
        what: str = "task",
        progress: Callable[[Iterable[Outcome[R]]], Iterable[Outcome[R]]] | None = None,
        on_outcome: Callable[[Outcome[R]], None] | None = None,
    ) -> dict[str, R]:
        """Every item's value by name, in the order of ``items``; :class:`TaskFailed` (after all
        items have finished) if any failed. ``progress`` wraps the stream of outcomes (a tqdm
        bar); ``on_outcome`` sees each one as it arrives."""
        names = [n for n, _ in items]
        if len(set(names)) != len(names):
            raise ClfError(f"{what} names must be unique, got {names}")
        results: dict[str, R] = {}
        failures: dict[str, str] = {}
        stream: Iterable[Outcome[R]] = self.imap(fn, shared, items, what)
        for o in progress(stream) if progress else stream:
            if on_outcome is not None:
                on_outcome(o)
            if o.ok:
                results[o.name] = o.value  # type: ignore[assignment]
            else:
                failures[o.name] = o.error or "failed"
        if failures:
            raise TaskFailed(
                what,
                {n: failures[n] for n in names if n in failures},
                {n: results[n] for n in names if n in results},
            )
        return {n: results[n] for n in names}

    def map(
        self,
        fn: Callable[[A], R],
        items: Sequence[A],
        what: str = "task",
        names: Sequence[str] | None = None,
        progress: Callable[[Iterable[Outcome[R]]], Iterable[Outcome[R]]] | None = None,
    ) -> list[R]:
        """``[fn(item) for item in items]`` on this executor, in the order of ``items``
        (``names``, default ``0..n-1``, name them in the log and in :class:`TaskFailed`). For
        work whose items carry their own inputs: no shared object."""
        keys = [str(i) for i in range(len(items))] if names is None else [str(n) for n in names]
        if len(keys) != len(items):
            raise ClfError(f"{len(keys)} names for {len(items)} {what}s")
        out = self.run(_apply, None, list(zip(keys, [(fn, it) for it in items])), what, progress)
        return [out[k] for k in keys]

    def close(self) -> None:  # noqa: B027 - most executors hold nothing
        """Release what the executor holds (a Ray connection it opened)."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _apply(shared: None, fn_item: tuple[Callable[[Any], Any], Any]) -> Any:
    fn, item = fn_item
    return fn(item)


def _error_text(e: BaseException) -> str:
    return f"{type(e).__name__}: {e}"


# --- local processes ------------------------------------------------------------------------

_SHARED: dict[str, Any] = {}


def _init_local(shared: Any) -> None:
    _SHARED["shared"] = shared


def _local_call(fn: Callable[[Any, Any], Any], arg: Any) -> tuple[Any, float]:
    t0 = time.perf_counter()
    return fn(_SHARED["shared"], arg), time.perf_counter() - t0


class LocalExecutor(Executor):
    """In this process (``jobs <= 1``) or in ``jobs`` spawned worker processes."""

    def __init__(self, jobs: int = 1) -> None:
        self.jobs = max(1, int(jobs))

    @property
    def workers(self) -> int:
        return self.jobs

    def describe(self) -> str:
        return "this process" if self.jobs == 1 else f"{self.jobs} local processes"

    def imap(
        self, fn: Callable[[S, A], R], shared: S, items: Sequence[tuple[str, A]], what: str = "task"
    ) -> Iterator[Outcome[R]]:
        if self.jobs == 1 or len(items) <= 1:
            for name, arg in items:
                t0 = time.perf_counter()
                try:
                    value = fn(shared, arg)
                except Exception as e:  # reported per item; the others go on
                    yield Outcome(name, error=_error_text(e), seconds=time.perf_counter() - t0)
                else:
                    yield Outcome(name, value, seconds=time.perf_counter() - t0)
            return
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed

        with ProcessPoolExecutor(
            max_workers=min(self.jobs, len(items)),
            mp_context=mp.get_context("spawn"),
            initializer=_init_local,
            initargs=(shared,),
        ) as pool:
            futs = {pool.submit(_local_call, fn, arg): name for name, arg in items}
            for f in as_completed(futs):
                name = futs[f]
                try:
                    value, seconds = f.result()
                except Exception as e:  # a broken pool fails its items
                    yield Outcome(name, error=_error_text(e))
                else:
                    yield Outcome(name, value, seconds=seconds)


# --- Ray ------------------------------------------------------------------------------------


def _import_ray() -> Any:
    # Ray folds identical log lines of different workers into one: a retried item's second
    # start line must show. Read when ray is imported.
    os.environ.setdefault("RAY_DEDUP_LOGS", "0")
    try:
        import ray
    except ImportError:
        raise ClfError(
            "--ray needs Ray: pip install './py[ray]' (or `pip install \"ray[default]==2.60.0\"`)"
        ) from None
    return ray


def clf_rig_task(
    fn: Callable[[Any, Any], Any], shared: Any, name: str, arg: Any
) -> tuple[Any, float]:
    """The body of every Ray task: says where it started (Ray forwards it to the driver's log,
    so a retried item shows up twice), then runs the work."""
    import ray

    ctx = ray.get_runtime_context()
    print(
        f"clf_rig: {name} started (pid {os.getpid()}, node {ctx.get_node_id()[:8]})",
        file=sys.stderr,
        flush=True,
    )
    t0 = time.perf_counter()
    return fn(shared, arg), time.perf_counter() - t0


class RayExecutor(Executor):
    """One Ray task per item; see the module's documentation."""

    def __init__(
        self,
        address: str,
        cpus_per_task: int = 1,
        max_retries: int = DEFAULT_RAY_RETRIES,
        init_kwargs: dict[str, Any] | None = None,
    ) -> None:
        if cpus_per_task < 1:
            raise ClfError(f"cpus_per_task must be >= 1, got {cpus_per_task}")
        if max_retries < 0:
            raise ClfError(f"max_retries must be >= 0, got {max_retries}")
        ray = _import_ray()
        self.address = address
        self.cpus_per_task = int(cpus_per_task)
        self.max_retries = int(max_retries)
        self._owned = not ray.is_initialized()
        if self._owned:
            kwargs = {"log_to_driver": True, **(init_kwargs or {})}
            try:
                if address == "local":
                    ray.init(**kwargs)
                else:
                    ray.init(address=address, **kwargs)
            except (ConnectionError, ValueError, RuntimeError) as e:
                raise ClfError(f"cannot connect to the Ray cluster at {address!r}: {e}") from None
        self._ray = ray
        self._remote = ray.remote(clf_rig_task)

    @property
    def workers(self) -> int:
        cpus = int(self._ray.cluster_resources().get("CPU", 0))
        return max(1, cpus // self.cpus_per_task)

    def describe(self) -> str:
        res = self._ray.cluster_resources()
        nodes = sum(1 for n in self._ray.nodes() if n.get("Alive"))
        return (
            f"Ray cluster {self.address!r}: {nodes} node(s), {int(res.get('CPU', 0))} CPUs, "
            f"{self.cpus_per_task} CPU(s) per task, {self.max_retries} retries"
        )

    def imap(
        self, fn: Callable[[S, A], R], shared: S, items: Sequence[tuple[str, A]], what: str = "task"
    ) -> Iterator[Outcome[R]]:
        ray = self._ray
        if not items:
            return
        shared_ref = ray.put(shared)  # once, for every task
        pending = {}
        for name, arg in items:
            ref = self._remote.options(
                name=f"{what} {name}",
                num_cpus=self.cpus_per_task,
                max_retries=self.max_retries,
                retry_exceptions=False,
            ).remote(fn, shared_ref, f"{what} {name}", arg)
            pending[ref] = name
        try:
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1)
                for ref in done:
                    name = pending.pop(ref)
                    try:
                        value, seconds = ray.get(ref)
                    except ray.exceptions.RayTaskError as e:
                        # the work raised: name its own exception, not Ray's wrapper
                        cause = e.cause if e.cause is not None else e
                        yield Outcome(name, error=_error_text(cause))
                    except ray.exceptions.RayError as e:
                        # worker or node lost more often than the retries allow
                        yield Outcome(
                            name,
                            error=f"{type(e).__name__} after {self.max_retries} retries: "
                            f"{str(e).splitlines()[0] if str(e) else ''}",
                        )
                    else:
                        yield Outcome(name, value, seconds=seconds)
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)

    def close(self) -> None:
        if self._owned and self._ray.is_initialized():
            self._ray.shutdown()
            self._owned = False


def cpus_for_threads(threads: int) -> int:
    """The CPU request of a task that trains with ``threads`` torch threads (0: torch's
    default, which inside a Ray task is the task's CPU count, so one)."""
    return max(1, int(threads))


def make(ray: str | None, jobs: int = 1, threads: int = 1) -> Executor:
    """The executor of a command's ``--ray ADDRESS`` / ``--jobs N`` / ``--threads T``."""
    if ray is None:
        return LocalExecutor(jobs)
    return RayExecutor(ray, cpus_per_task=cpus_for_threads(threads))
