"""The engine of ``hil sweep``, ``hil compare`` and ``hil sweep-m``: independent cases on dask.distributed.

One scheduler interface for a laptop and a cluster: ``local:N`` starts a LocalCluster here
(N processes, one thread each: the closed loop is pure Python and holds the GIL, so threads
would not run in parallel), ``tcp://HOST:PORT`` uses a running scheduler. Every listener this
module starts binds to 127.0.0.1 and the dashboard is off: nothing is reachable from outside.

``run_on_dask(fn, cases, ...)`` runs ``fn(case)`` for every case, one task each, with the
progress bar, and is generic over what ``fn`` returns (anything picklable): a campaign's
``run_case`` (``hil.campaigns.grid``) returns a JSON-ready record, written to disk as it comes
back; ``run_sil_case`` (``hil compare``, ``hil sweep-m``) the whole ``RunResult``, series and
diagnostics included. A SIL run is bit-repeatable, so where a case runs does not change it.
"""

from __future__ import annotations

import logging
import os
import sys
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, TypeVar

from hil.config.scenario import Scenario
from hil.errors import ConfigError
from hil.progress import Progress

if TYPE_CHECKING:
    from hil.sil.loop import RunResult

C = TypeVar("C")  # a case, as submitted (picklable)
R = TypeVar("R")  # what the case function returns (picklable)


def parse_dask(spec: str | None) -> tuple[str, int | str]:
    """("local", N) or ("tcp", address); one-line ConfigError otherwise."""
    if spec is None or spec == "local":
        return "local", os.cpu_count() or 1
    if spec.startswith("local:"):
        n = spec[len("local:"):]
        if n.isdigit() and int(n) >= 1:
            return "local", int(n)
    elif spec.startswith("tcp://") and spec.rsplit(":", 1)[-1].isdigit():
        return "tcp", spec
    raise ConfigError("--dask", "dask", "local, local:N (N >= 1 worker processes) or tcp://HOST:PORT", spec)


@contextmanager
def dask_client(dask: str | None, n_tasks: int) -> Iterator:
    """A ``distributed.Client`` on ``--dask``'s scheduler, closed (with its LocalCluster) on exit."""
    from distributed import Client, LocalCluster

    kind, where = parse_dask(dask)
    cluster = None
    if kind == "local":
        # No more workers than tasks: a worker costs a process start and its imports (about a second
        # here), so a 5-run hil compare on a 16-core laptop starts 5. dashboard_address=None turns
        # the Bokeh pages off, but the scheduler still serves its health routes over HTTP, by
        # default on port 8787: on a random loopback port it cannot collide with another
        # engineer's cluster on this shared machine.
        # silence_logs: a worker whose heartbeat meets the scheduler closing logs two tracebacks at
        # ERROR at the end of a good campaign (and a cancelled task's at WARNING on Ctrl-C); what
        # goes wrong reaches this process as an exception or a case's error, not as a log line
        cluster = LocalCluster(n_workers=min(where, n_tasks), threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address=None, silence_logs=logging.CRITICAL,
                               scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})  # fmt: skip
        client = Client(cluster)
    else:
        try:
            client = Client(where, timeout=10)
        except OSError as exc:
            raise ConfigError("--dask", "dask", "the address of a running dask scheduler", f"{where} ({exc})") from None
    try:
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def run_on_dask(
    fn: Callable[[C], R],
    cases: Sequence[C],
    *,
    dask: str | None,
    describe: Callable[[C, R], tuple[str, bool]],
    key: Callable[[C], str] | None = None,
    on_result: Callable[[C, R], None] | None = None,
    quiet: bool = False,
    reused: int = 0,
    failed: int = 0,
) -> list[R]:
    """``fn(case)`` for every case, one dask task each, on ``dask``'s scheduler (``parse_dask``);
    the results in the order of ``cases``, whatever order they finish in. In this process, as
    each finishes: ``on_result(case, result)`` (a campaign writes the case's file there), then
    the progress bar, or without a terminal one line on stderr, ``[i/n] `` and the text of
    ``describe(case, result)``, which also says whether the case failed (for the bar's count).
    ``key(case)`` names a task; dask shares a key's result, so only a name for the computation
    itself will do (a campaign's case id); without it every task gets a fresh key. ``reused``
    and ``failed``: cases done before this call, for the counts shown. An exception ``fn``
    raises is raised here, once the cluster is closed."""
    results: list = [None] * len(cases)
    if not cases:
        return results
    from distributed import as_completed

    # the bar counts this call's cases only, so its time left is not flattered by reused ones
    bar = Progress(len(cases), "cases", unit="", enabled=False if quiet else None)
    try:
        with dask_client(dask, len(cases)) as client:
            # pure=False: equal arguments are not a promise that dask may run the case once
            futures = [client.submit(fn, c, pure=False, **({"key": key(c)} if key else {})) for c in cases]
            index = {id(f): i for i, f in enumerate(futures)}
            for n, fut in enumerate(as_completed(futures), 1):
                i = index[id(fut)]
                results[i] = fut.result()
                if on_result is not None:
                    on_result(cases[i], results[i])
                text, bad = describe(cases[i], results[i])
                failed += bad
                bar.update(n, note=f"{failed} failed" + (f", {reused} reused" if reused else ""))
                if not bar.enabled and not quiet:
                    print(f"[{reused + n}/{reused + len(cases)}] {text}", file=sys.stderr, flush=True)
    finally:
        bar.close()
    return results


@dataclass(frozen=True)
class SilCase:
    """One closed loop whose whole ``RunResult`` (series, metrics, diagnostics) comes back."""

    label: str
    scenario: Scenario
    controller: str
    options: dict = field(default_factory=dict)  # make_controller's options, e.g. an MPC tuning
    diagnostics: bool = False  # keep the controller's diagnostics, for a recording
    brakes: str = "internal"  # or ecu: the emulated brake ECU in the loop (run_sil)


def run_sil_case(case: SilCase) -> RunResult:
    """On a worker: ``run_sil`` as it is; an exception is the command's (a handful of runs, each wanted)."""
    from hil.sil.loop import run_sil

    return run_sil(case.scenario, case.controller, controller_options=case.options, diagnostics=case.diagnostics,
                   brakes=case.brakes)  # fmt: skip


def run_sil_cases(cases: Sequence[SilCase], *, dask: str | None = None, quiet: bool = False) -> dict[str, RunResult]:
    """Results by label, in the order of ``cases``."""

    def describe(case: SilCase, result: RunResult) -> tuple[str, bool]:
        return f"{case.label}: {result.end_reason}, max |y| {result.metrics['max_abs_lateral_m']:.2f} m", False

    results = run_on_dask(run_sil_case, cases, dask=dask, describe=describe, quiet=quiet)
    return {c.label: r for c, r in zip(cases, results, strict=True)}
