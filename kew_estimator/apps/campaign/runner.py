# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Run the flights of a campaign on dask.distributed and write ``campaign.csv``/``.json``.

:func:`run_campaign` takes the flights (anything with an ``id``: a manifest's
:class:`~kew_estimator.apps.campaign.manifest.Flight` or a Monte Carlo draw) and a task
function ``task(batch, out) -> rows`` (:func:`~kew_estimator.apps.campaign.flights.reduce_flights`
by default). Flights whose folder already holds ``summary.json`` are not run again:
their rows are read from disk. The others go to the cluster in batches, at most a few
batches per worker in flight at a time, so the scheduler never holds the whole list and
the client holds no flight's history: each row is appended to a spool file as it comes
back, and ``campaign.csv`` is written from the spool, in the manifest's order, at the
end (to a temporary name, then moved into place).

A worker that dies takes its task with it; the scheduler gives the task to another
worker (``distributed.scheduler.allowed-failures`` times), and the rerun finds the
flights the dead worker had finished. A task that exhausts those retries
(``KilledWorker``) fails its unfinished flights with that reason.
"""
from __future__ import annotations

import csv
import json
import logging
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Optional, Sequence

from kew_estimator.apps.campaign.flights import (FLIGHTS, failed_row, flight_dir, flight_row,
                                                 is_done, PARTIAL, reduce_flights)

CSV_NAME = 'campaign.csv'
JSON_NAME = 'campaign.json'
SPOOL_NAME = '.campaign-rows.jsonl'
#: columns before the per-state ones, and after them (campaign statistics)
LEAD_COLUMNS = ('id', 'status')
#: (what a run took is in campaign.json, not here: a rerun writes the same table)
TAIL_COLUMNS = ('nees', 'nees_dof', 'divert_duty', 'processed', 'rejected')
#: batches in flight per worker: enough to keep each busy while a result comes back
WINDOW_PER_WORKER = 3
Task = Callable[[Sequence[Any], str], list[dict[str, Any]]]
Progress = Callable[[int, int, int], None]


class CampaignError(RuntimeError):
    """The campaign could not run (no cluster, an unwritable folder); one line."""


@dataclass
class CampaignResult:
    """
    What a campaign run did.

    Attributes
    ----------
    out : Path
        The campaign folder.
    flights, ok : int
        Flights in the manifest, and those with status ``ok``.
    failed : list of str
        Ids of the others, in the manifest's order.
    reduced, reused : int
        Flights run by this call, and those whose outputs were already there.
    data : dict
        The whole ``campaign.json``.
    """

    out: Path
    flights: int
    ok: int
    failed: list[str]
    reduced: int
    reused: int
    data: dict[str, Any] = field(repr=False, default_factory=dict)


def has_dashboard() -> bool:
    """Return whether the scheduler can serve its dashboard (it needs bokeh, optional)."""
    from importlib.util import find_spec

    return find_spec('bokeh') is not None


def open_client(scheduler: Optional[str], workers: Optional[int]) -> tuple[Any, Any]:
    """
    Connect to a cluster: the one at ``scheduler``, or a new local one of ``workers``.

    Parameters
    ----------
    scheduler : str or None
        ``tcp://HOST:PORT`` of a running dask scheduler.
    workers : int or None
        Worker processes of the local cluster (one thread each); the machine's cores
        by default.

    Returns
    -------
    tuple
        ``(client, cluster)``; cluster is None for an existing one.

    Raises
    ------
    CampaignError
        The scheduler could not be reached, or no worker joined it within a minute.
    """
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout='20s')
            client.wait_for_workers(1, timeout=60)
        except (OSError, TimeoutError) as exc:
            raise CampaignError(f'{scheduler}: no dask scheduler with workers there '
                                f'({" ".join(str(exc).split()) or type(exc).__name__})'
                                ) from None
        return client, None
    n = int(workers or os.cpu_count() or 1)
    # the scheduler's HTTP server (health, metrics, the dashboard when it can) on a free
    # local port: never another interface, never a port another cluster may hold
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           host='127.0.0.1', dashboard_address='127.0.0.1:0',
                           worker_dashboard_address='127.0.0.1:0',
                           silence_logs=logging.ERROR,
                           scheduler_kwargs={'dashboard': has_dashboard()})
    return Client(cluster), cluster


def worker_count(client: Any) -> int:
    """Return the workers the scheduler knows now (at least 1)."""
    return max(1, len(client.scheduler_info().get('workers', {})))


def _batches(items: Sequence[Any], size: int) -> list[list[Any]]:
    return [list(items[i:i + size]) for i in range(0, len(items), size)]


def auto_batch(pending: int, workers: int) -> int:
    """
    Return the flights per task: one, unless there are many more flights than workers.

    Parameters
    ----------
    pending : int
        Flights to run.
    workers : int

    Returns
    -------
    int
        At most 8, and small enough that every worker gets ten tasks or more, so the
        last tasks do not leave workers idle.
    """
    return max(1, min(8, pending // (10 * workers)))


class _Spool:
    """The rows of a run, one JSON line each, as they come back; flat in memory."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.fh = open(path, 'w')
        self.offsets: dict[str, int] = {}
        self.columns: dict[str, None] = {}   # ordered union of the per-state columns
        self.counts = {'ok': 0, 'reduced': 0, 'reused': 0}
        self.elapsed: list[float] = []
        self.cpu = 0.0

    def add(self, row: dict[str, Any]) -> None:
        self.offsets[row['id']] = self.fh.tell()
        self.fh.write(json.dumps(row) + '\n')
        for key in row:
            if key.startswith(('final_', 'sigma_', 'truth_')):
                self.columns.setdefault(key, None)
        self.counts['ok'] += row['status'] == 'ok'
        if row.get('reduced'):
            self.counts['reduced'] += 1
            self.elapsed.append(float(row.get('elapsed_s', math.nan)))
            self.cpu += float(row.get('cpu_s', 0.0))
        elif row['status'] == 'ok' or row['status'].startswith('incomplete'):
            self.counts['reused'] += 1

    def rows(self, ids: Iterable[str]) -> Iterable[dict[str, Any]]:
        self.fh.flush()
        with open(self.path) as fh:
            for fid in ids:
                fh.seek(self.offsets[fid])
                yield json.loads(fh.readline())

    def close(self) -> None:
        self.fh.close()
        self.path.unlink(missing_ok=True)


def _state_columns(columns: Iterable[str]) -> list[str]:
    """Order the per-state columns as the ICD lists them: all final, all sigma, all truth."""
    cols = list(columns)
    return [c for prefix in ('final_', 'sigma_', 'truth_') for c in cols if c.startswith(prefix)]


def write_atomic(path: Path, write: Callable[[Any], None]) -> None:
    """
    Write a text file under a temporary name, then move it into place.

    Parameters
    ----------
    path : Path
    write : callable
        Called with the open file.
    """
    tmp = path.with_name(f'.{path.name}.{os.getpid()}.tmp')
    try:
        with open(tmp, 'w', newline='') as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def _write_csv(path: Path, spool: _Spool, ids: Sequence[str]) -> None:
    columns = list(LEAD_COLUMNS) + _state_columns(spool.columns) + list(TAIL_COLUMNS)

    def write(fh: Any) -> None:
        out = csv.DictWriter(fh, fieldnames=columns, extrasaction='ignore', restval='',
                             lineterminator='\n')
        out.writeheader()
        for row in spool.rows(ids):
            out.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in row.items()})
    write_atomic(path, write)


def _run_pending(client: Any, task: Task, pending: Sequence[Any], out: str, batch: int,
                 spool: _Spool, progress: Optional[Progress], total: int) -> None:
    """Submit the pending flights in batches, a bounded window at a time."""
    from distributed import as_completed
    from distributed.scheduler import KilledWorker

    batches = iter(_batches(pending, batch))
    window = WINDOW_PER_WORKER * worker_count(client)
    futures = {}
    for b in batches:
        futures[client.submit(task, b, out, pure=False)] = b
        if len(futures) >= window:
            break
    done = total - len(pending)
    queue = as_completed(list(futures))
    for fut in queue:
        items = futures.pop(fut)
        try:
            rows = fut.result()
        except KilledWorker as exc:
            import dask

            tries = 1 + int(dask.config.get('distributed.scheduler.allowed-failures', 3))
            reason = f'its worker died {tries} times ({" ".join(str(exc).split())[:120]})'
            rows = [flight_row(it, flight_dir(out, it.id)) if is_done(out, it.id)
                    else failed_row(it, reason) for it in items]
        except Exception as exc:   # the task itself broke: each of its flights fails alone
            reason = f'{type(exc).__name__}: {" ".join(str(exc).split())}'
            rows = [failed_row(it, reason) for it in items]
        for row in rows:
            spool.add(row)
        done += len(rows)
        fut.release()
        if progress is not None:
            progress(done, total, len(spool.offsets) - spool.counts['ok'])
        nxt = next(batches, None)
        if nxt is not None:
            f = client.submit(task, nxt, out, pure=False)
            futures[f] = nxt
            queue.add(f)


def run_campaign(flights: Sequence[Any], out: str | Path, *, scheduler: Optional[str] = None,
                 workers: Optional[int] = None, batch: Optional[int] = None,
                 task: Task = reduce_flights, progress: Optional[Progress] = None,
                 on_connect: Optional[Callable[[Any], None]] = None,
                 extra: Optional[dict[str, Any]] = None, client: Any = None
                 ) -> CampaignResult:
    """
    Run every flight without outputs on the cluster; write ``campaign.csv`` and ``.json``.

    Parameters
    ----------
    flights : sequence
        Flights with a unique ``id`` (a folder name), in the order of the manifest.
    out : str or Path
        The campaign folder ``DIR``; flights go to ``DIR/flights/<id>/``.
    scheduler : str, optional
        ``tcp://HOST:PORT`` of an existing dask.distributed scheduler.
    workers : int, optional
        Worker processes of the local cluster (without ``scheduler``).
    batch : int, optional
        Flights per task; :func:`auto_batch` by default.
    task : callable
        ``task(batch, out) -> rows``, run on the workers.
    progress : callable, optional
        ``progress(done, total, failed)`` after each task.
    on_connect : callable, optional
        Called with the client once connected (to show the dashboard address).
    extra : dict, optional
        More keys for ``campaign.json``.
    client : distributed.Client, optional
        Run on this client's cluster (left open) instead of connecting.

    Returns
    -------
    CampaignResult

    Raises
    ------
    CampaignError
        No cluster, or the folder cannot be written.
    """
    from kew_estimator.apps.campaign.stats import campaign_stats

    out = Path(out)
    try:
        (out / FLIGHTS).mkdir(parents=True, exist_ok=True)
        spool = _Spool(out / SPOOL_NAME)
    except OSError as exc:
        raise CampaignError(f'{out}: cannot write the campaign folder '
                            f'({exc.strerror or exc})') from None
    t0 = time.perf_counter()
    try:
        pending = []
        for f in flights:
            if is_done(out, f.id):
                spool.add(dict(flight_row(f, flight_dir(out, f.id)), reduced=False))
            else:
                pending.append(f)
        n_workers = 0
        if pending:
            own = client is None
            client, cluster = open_client(scheduler, workers) if own else (client, None)
            try:
                n_workers = worker_count(client)
                if on_connect is not None:
                    on_connect(client)
                size = batch or auto_batch(len(pending), n_workers)
                _run_pending(client, task, pending, str(out), size, spool, progress,
                             len(flights))
            finally:
                if own:
                    client.close()
                if cluster is not None:
                    cluster.close()
        wall = time.perf_counter() - t0
        ids = [f.id for f in flights]
        _write_csv(out / CSV_NAME, spool, ids)
        failed = [r['id'] for r in spool.rows(ids) if r['status'] != 'ok']
        data = {'flights': len(ids), 'ok': len(ids) - len(failed), 'failed': failed,
                'reduced': spool.counts['reduced'], 'reused': spool.counts['reused'],
                'run': _run_figures(spool, n_workers, wall, scheduler),
                'statistics': campaign_stats(out / CSV_NAME)}
        data.update(extra or {})
        write_atomic(out / JSON_NAME, lambda fh: json.dump(data, fh, indent=2))
    finally:
        spool.close()
        _clear_partial(out)
    return CampaignResult(out=out, flights=data['flights'], ok=data['ok'], failed=failed,
                          reduced=data['reduced'], reused=data['reused'], data=data)


def _run_figures(spool: _Spool, workers: int, wall: float, scheduler: Optional[str]
                 ) -> dict[str, Any]:
    """Throughput of this run: flights per minute, time in the task, overhead per flight."""
    n = len(spool.elapsed)
    busy = math.fsum(e for e in spool.elapsed if math.isfinite(e))
    per_flight = busy / n if n else math.nan
    # wall time x workers, less the time spent in reductions, is what the cluster cost
    overhead = (wall * workers - busy) / n if n and workers else math.nan
    return {'workers': workers, 'scheduler': scheduler or 'local', 'wall_s': wall,
            'run_flights': n, 'flights_per_minute': 60.0 * n / wall if n and wall > 0 else None,
            'task_s_per_flight': per_flight, 'cpu_s_per_flight': spool.cpu / n if n else None,
            'overhead_s_per_flight': overhead}


def _clear_partial(out: Path) -> None:
    """Remove what killed workers left half-written (never read: flights are renamed whole)."""
    import shutil

    for folder in (FLIGHTS, 'bags'):
        shutil.rmtree(out / folder / PARTIAL, ignore_errors=True)


def terminal_progress(prog: str) -> Optional[Progress]:
    """
    Return a one-line progress display on stderr, or None when stderr is not a terminal.

    Parameters
    ----------
    prog : str
        The command's name, the line's prefix.

    Returns
    -------
    callable or None
    """
    if not sys.stderr.isatty():
        return None
    t0 = time.monotonic()

    def show(done: int, total: int, failed: int) -> None:
        rate = 60.0 * done / max(time.monotonic() - t0, 1e-9)
        sys.stderr.write(f'\r{prog}: {done}/{total} flights, {failed} failed, '
                         f'{rate:,.1f} flights/min ')
        if done >= total:
            sys.stderr.write('\n')
        sys.stderr.flush()
    return show
