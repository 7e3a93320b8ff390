"""The study: dispatch the runs (local threads, or a Dask cluster), collect the table, write the report."""

from __future__ import annotations

import concurrent.futures
import hashlib
import os
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cosim.engine.errors import UserError
from cosim.engine.output import runfolder
from cosim.engine.output.progress import tqdm_class
from cosim.engine.process import isolate
from cosim.study.sweep.execute import PRELOAD, execute_run, read_result, robustness_task
from cosim.study.sweep.expand import RunSpec, expand
from cosim.study.sweep.spec import Sweep, load_sweep

if TYPE_CHECKING:
    import pandas as pd  # imported where the table is made: after the fork servers, not before them


class _LocalFuture:
    """A finished-or-not task of :class:`_LocalClient`, with the face of a Dask future we use."""

    def __init__(self, future: concurrent.futures.Future, key: str) -> None:
        self.future, self.key = future, key

    @property
    def status(self) -> str:
        return "error" if self.future.exception() is not None else "finished"

    def exception(self) -> BaseException | None:
        return self.future.exception()

    def result(self) -> Any:
        return self.future.result()

    def release(self) -> None:
        pass


class _LocalClient:
    """The runs of a study on this machine: ``n`` threads here, each run in a forked process.

    A thread only supervises (each run is a child of a fork server, :func:`isolate.server_pool`,
    forked from this warm process); the per-run cost is a fork and the run's metrics, not a
    cluster's start-up and a worker's imports (a Dask LocalCluster took seconds before the first
    run).  Ctrl-C stops every running child (``isolate.request_stop``) and waits for the threads.
    """

    def __init__(self, n: int) -> None:
        self.n = n

    def __enter__(self) -> _LocalClient:
        self._servers = isolate.server_pool(self.n, PRELOAD, threads=1)
        self._servers.__enter__()
        self.pool = concurrent.futures.ThreadPoolExecutor(self.n, thread_name_prefix="cosim-sweep")
        return self

    def submit(self, fn: Any, arg: Any, key: str, pure: bool = False) -> _LocalFuture:
        return _LocalFuture(self.pool.submit(fn, arg), key)

    @staticmethod
    def as_completed(futures: list[_LocalFuture]) -> Iterator[_LocalFuture]:
        by = {f.future: f for f in futures}
        for done in concurrent.futures.as_completed(by):
            yield by[done]

    def __exit__(self, kind: Any, exc: Any, tb: Any) -> None:
        if kind is not None:
            isolate.request_stop()  # the children stop; their threads then return
        try:
            self.pool.shutdown(wait=True, cancel_futures=True)
        finally:
            isolate.clear_stop()
            self._servers.__exit__(None, None, None)


def _as_completed(client: Any, futures: list[Any]) -> Iterator[Any]:
    if isinstance(client, _LocalClient):
        return client.as_completed(futures)
    from dask.distributed import as_completed  # noqa: PLC0415

    return as_completed(futures)


def _client(workers: int | None, scheduler: str | None, n_tasks: int, local: bool = False) -> Iterator[Any]:
    import contextlib
    import logging

    if local and not scheduler:
        return _LocalClient(workers or max(1, min(os.cpu_count() or 1, n_tasks)))
    from dask.distributed import Client, LocalCluster

    @contextlib.contextmanager
    def ctx() -> Iterator[Any]:
        if scheduler:
            try:
                client = Client(scheduler, timeout="20s")
            except OSError as exc:
                raise UserError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
            with client:
                yield client
            return
        n = workers or max(1, min(os.cpu_count() or 1, n_tasks))
        with (
            LocalCluster(
                n_workers=n,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",  # a local study listens on loopback only
                dashboard_address=None,
                # the scheduler's HTTP server (health routes) exists even without a dashboard:
                # a free loopback port, not 8787, which another study may hold
                scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                silence_logs=logging.ERROR,
            ) as cluster,
            Client(cluster) as client,
        ):
            yield client

    return ctx()


def run_sweep(
    sweep_path_or_obj: str | os.PathLike | Sweep,
    out_dir: str | os.PathLike | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
    report: bool = True,
    retry_failed: bool = False,
) -> pd.DataFrame:
    """Run a sweep on Dask and return its table (one row per run, in sweep order).

    Parameters
    ----------
    sweep_path_or_obj
        A sweep file or a ``Sweep``.
    out_dir
        The study's folder; the sweep's ``output`` if None.  Holds
        ``results.parquet``, ``results.csv``, ``runs/<key>/`` and the report.
    workers
        Runs at a time on this machine (default: one per core, at most one
        per run): threads here, each supervising a forked child per run
        (:class:`_LocalClient`).  Ignored with ``scheduler``.
    scheduler
        Address of a running Dask scheduler (``tcp://host:8786``).
    progress
        Show a tqdm bar over runs.
    report
        Write the figures and ``report.html`` (``cosim.study.sweep.plots``).
    retry_failed
        Run again the runs that failed last time (by default a failed run is
        finished: the same inputs fail the same way).

    Returns
    -------
    pandas.DataFrame
        Columns ``run``, the swept parameters, ``status``, ``message``,
        ``wall_time``, ``metrics_wall_time``, ``steps``, ``key``, ``run_dir`` (relative to out_dir),
        then one column per metric of ``cosim.study.report.run_metrics`` named
        ``"metric@window"``.  ``df.attrs["executed"]`` counts the runs this
        call ran, ``df.attrs["reused"]`` those read back from their folders.
    """

    sweep = sweep_path_or_obj if isinstance(sweep_path_or_obj, Sweep) else load_sweep(sweep_path_or_obj)
    out = Path(out_dir if out_dir is not None else sweep.output).resolve()
    specs = expand(sweep, out)  # a bad sweep stops here, before the study folder exists
    with runfolder.locked(out, "sweep folder"):  # a second sweep into it exits 2, naming the holder
        return _run_locked(sweep, out, specs, workers, scheduler, progress, report, retry_failed)


def _run_locked(
    sweep: Sweep,
    out: Path,
    specs: list[RunSpec],
    workers: int | None,
    scheduler: str | None,
    progress: bool,
    report: bool,
    retry_failed: bool,
) -> pd.DataFrame:
    results: dict[str, dict[str, Any]] = {}
    pending: dict[str, RunSpec] = {}
    for s in specs:
        if s.key in results or s.key in pending:
            continue
        done = read_result(s.run_dir(out), s.key, retry_failed)
        if done is None:
            runfolder.recover_if_dead(s.run_dir(out))  # left "running" by a killed sweep: readable again
        if done is not None:
            results[s.key] = done
        else:
            pending[s.key] = s
    reused = len(results)
    try:
        _dispatch(sweep, out, pending, results, reused, workers, scheduler, progress)
    except KeyboardInterrupt:
        save_table(_table(sweep, specs, results, out), out)  # what finished is on disk and in the table
        raise
    table = _table(sweep, specs, results, out)
    table.attrs["executed"] = len(pending)
    table.attrs["reused"] = reused
    save_table(table, out)
    if report:
        from cosim.study.sweep.plots import write_sweep_report

        write_sweep_report(table, sweep, out)
    return table


def _dispatch(
    sweep: Sweep,
    out: Path,
    pending: dict[str, RunSpec],
    results: dict[str, dict[str, Any]],
    reused: int,
    workers: int | None,
    scheduler: str | None,
    progress: bool,
) -> None:
    """Submit the pending runs to Dask; fill ``results`` (key -> marker dict) as they finish."""
    tqdm = _bar_class(progress)

    if pending:
        tasks = [
            {
                "index": s.index,
                "key": s.key,
                "scenario": s.scenario,
                "source": s.source,
                "run_dir": str(s.run_dir(out)),
                "fmu_hashes": s.fmu_hashes,
                "timeout": sweep.timeout,
                "cwd": os.getcwd(),
            }
            for s in pending.values()
        ]
        with (
            _client(workers, scheduler, len(tasks), local=True) as client,
            tqdm(
                total=len(pending) + reused, initial=reused, desc=sweep.name, unit="run", disable=not progress
            ) as bar,
        ):
            # The study folder is part of the task key: two studies of one run on a shared cluster
            # must not be merged by the scheduler, each writes its own folder.
            tag = hashlib.sha256(str(out).encode()).hexdigest()[:8]
            futures = [
                client.submit(execute_run, t, key=f"sweep-run-{t['key']}-{tag}", pure=False) for t in tasks
            ]
            by_future = {f.key: t for f, t in zip(futures, tasks, strict=True)}
            # the metrics and the table need pandas (a third of a second): imported here, while the
            # first runs run, not before the fork servers (they never need it) nor by the first
            # metrics, which would wait for it with no run going
            import pandas  # noqa: F401, PLC0415

            import cosim.study.metrics  # noqa: F401, PLC0415
            for fut in _as_completed(client, futures):
                t = by_future[fut.key]
                if fut.status == "error":
                    exc = fut.exception()
                    res = {
                        "key": t["key"],
                        "index": t["index"],
                        "status": "failed",
                        "steps": 0,
                        "message": f"task failed on the cluster: {type(exc).__name__}: {exc}",
                        "metrics": {},
                        "wall_time": float("nan"),
                    }
                else:
                    res = fut.result()
                results[t["key"]] = res
                bar.update(1)
                fut.release()
    if sweep.report.get("robustness"):
        _add_robustness(sweep, out, results, workers, scheduler, progress)


def _add_robustness(
    sweep: Sweep,
    out: Path,
    results: dict[str, dict[str, Any]],
    workers: int | None,
    scheduler: str | None,
    progress: bool,
) -> None:
    """Robustness figures for the finished runs whose markers do not hold them yet (Dask tasks)."""
    from dask.distributed import as_completed

    tqdm = tqdm_class(auto=True)

    todo = sorted(k for k, r in results.items() if r.get("status") == "ok" and "robustness" not in r)
    if not todo:
        return
    with (
        _client(workers, scheduler, len(todo)) as client,
        tqdm(total=len(todo), desc=f"{sweep.name} robustness", unit="run", disable=not progress) as bar,
    ):
        futures = {client.submit(robustness_task, str(out / "runs" / k), pure=False): k for k in todo}
        for fut in as_completed(futures):
            if fut.status == "error":
                results[futures[fut]]["robustness_error"] = str(fut.exception())
            else:
                results[futures[fut]] = fut.result()
            bar.update(1)


class _NoBar:
    """tqdm's face where no bar is shown (``tqdm.auto`` costs tens of ms to import)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        pass

    def __enter__(self) -> _NoBar:
        return self

    def __exit__(self, *exc: Any) -> None:
        pass

    def update(self, n: int = 1) -> None:
        pass


def _bar_class(progress: bool) -> Any:
    if not progress:
        return _NoBar
    return tqdm_class(auto=True)


def _column(values: list[Any]) -> pd.Series:
    """A column Parquet can hold: numbers stay numbers, anything mixed becomes text."""
    import pandas as pd  # noqa: PLC0415

    s = pd.Series(values)
    if s.dtype == object and not all(isinstance(v, str) for v in values):
        s = s.map(str)
    return s


def _table(sweep: Sweep, specs: list[RunSpec], results: dict[str, dict[str, Any]], out: Path) -> pd.DataFrame:
    params = sweep.parameters
    metric_names: dict[str, None] = {}
    for s in specs:
        r = results.get(s.key, {})
        for m in [*r.get("metrics", {}), *r.get("robustness", {})]:
            metric_names.setdefault(m, None)
    cols: dict[str, list[Any]] = {"run": [s.index for s in specs]}
    for p in params:
        cols[p] = [s.params[p] for s in specs]
    res = [results.get(s.key, {"status": "interrupted", "message": "not run"}) for s in specs]
    cols["status"] = [r.get("status", "failed") for r in res]
    cols["message"] = [r.get("message", "") or "" for r in res]
    cols["wall_time"] = [float(r.get("wall_time", float("nan"))) for r in res]
    cols["metrics_wall_time"] = [float(r.get("metrics_wall_time", float("nan"))) for r in res]
    cols["steps"] = [int(r.get("steps", 0) or 0) for r in res]
    cols["key"] = [s.key for s in specs]
    cols["run_dir"] = [str(s.run_dir(out).relative_to(out)) for s in specs]
    for m in sorted(metric_names):  # one column order, however the markers were written
        cols[m] = [
            float({**r.get("metrics", {}), **r.get("robustness", {})}.get(m, float("nan"))) for r in res
        ]
    import pandas as pd  # noqa: PLC0415

    return pd.DataFrame({k: _column(v) for k, v in cols.items()})


def save_table(table: pd.DataFrame, out: Path) -> tuple[Path, Path]:
    """Write ``results.parquet`` and ``results.csv`` (atomically) into ``out``."""
    pq, csv = out / "results.parquet", out / "results.csv"
    plain = table.copy()
    plain.attrs = {}
    tmp = out / f".results.{os.getpid()}.parquet"
    plain.to_parquet(tmp, index=False)
    os.replace(tmp, pq)
    tmp = out / f".results.{os.getpid()}.csv"
    plain.to_csv(tmp, index=False)
    os.replace(tmp, csv)
    return pq, csv
