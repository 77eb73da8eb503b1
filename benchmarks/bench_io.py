# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Cost of the I/O side of ``kew-estimator reduce``, in microseconds per IRU sample.

A simulated case-2 flight (the reference vehicle, as ``bench_reduce.py`` uses) is
written as a bag in a temporary folder; then each stage of the reduction's own path is
timed on its own, and the whole reduction end to end less the compiled filter loop:

- ``read``: bag read, CDR decode, stamp reordering, as columns, and their encoding for
  the loop (``InputBag.column_batches``, ``EventEncoder.encode``);
- ``batch``: copying the loop's record rows into the writers' batch, then its columns;
- ``csv``: the ``estimates.csv`` rows of a batch, formatted and written;
- ``messages``: the estimate messages of a batch, serialised from the byte template;
- ``mcap``: appending them to ``estimates.mcap`` (chunking, compression, indexes);
- ``diagnostics``: the 1 Hz ``/diagnostics`` status, built and written;
- ``reduce``: ``reduce.main`` end to end, less the time spent in the estimator's
  compiled loop (``Estimator.run_events``) and per-event calls (``Estimator.process``).

Batches hold 256 records, as in a reduction.

Usage: ``python benchmarks/bench_io.py [--seconds S] [--budget US] [--repeat N]``.
Exits 1 when the end-to-end I/O cost exceeds the budget (25 us per IRU sample).
"""
from __future__ import annotations

import argparse
import gc
import math
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from kew_estimator.apps import reduce  # noqa: E402
from kew_estimator.core import estimator as core  # noqa: E402
from kew_estimator.io.bagio import InputBag  # noqa: E402
from kew_estimator.core.params import load_params  # noqa: E402
from kew_estimator.core.diagnostics import filter_status, NisMonitor  # noqa: E402
from kew_estimator.core.ordering import CoreGuard  # noqa: E402
from kew_estimator.sim.bagwriter import write_bag  # noqa: E402
from kew_estimator.sim.flight import SimOptions, simulate  # noqa: E402
from kew_estimator.io.writers import BATCH_ROWS, Outputs, RecordBatch  # noqa: E402

PARAMS_FILE = ROOT / 'config' / 'reference.yaml'
BUDGET_US = 25.0


def best_of(repeat: int, fn: Callable[[], Any]) -> float:
    """
    Return the least CPU time of ``repeat`` runs of ``fn`` (s).

    CPU time of this process rather than wall time: the figure should not depend on
    what else the machine runs (fsync waits are not counted either).
    """
    best = math.inf
    for _ in range(repeat):
        gc.collect()
        t0 = time.process_time()
        fn()
        best = min(best, time.process_time() - t0)
    return best


def loop_rows(params: Any, batches: list) -> np.ndarray:
    """Return the record rows the compiled loop makes of the bag's event batches."""
    guard = CoreGuard(lambda: core.Estimator(params), sample_period=params.iru.sample_period)
    encode = core.EventEncoder(guard.estimator).encode
    rows = []
    for cols in batches:
        arrays = encode(cols)
        k = 0
        while k < len(cols):
            k, out = guard.process_batch(arrays, k, math.inf)
            rows += [o.copy() for o in out if type(o) is np.ndarray]
    return np.concatenate(rows)


class _CoreTime:
    """Wrap the estimator's filter entry points to add up the CPU time spent in them."""

    def __init__(self) -> None:
        self.spent = 0.0
        self._saved = (core.Estimator.run_events, core.Estimator.process)

    def _timed(self, fn: Callable) -> Callable:
        def call(*args: Any, **kw: Any) -> Any:
            t0 = time.process_time()
            try:
                return fn(*args, **kw)
            finally:
                self.spent += time.process_time() - t0
        return call

    def __enter__(self) -> '_CoreTime':
        core.Estimator.run_events = self._timed(self._saved[0])      # type: ignore
        core.Estimator.process = self._timed(self._saved[1])         # type: ignore
        return self

    def __exit__(self, *exc: Any) -> None:
        core.Estimator.run_events, core.Estimator.process = self._saved  # type: ignore


def main(argv: Any = None) -> int:
    """Run the benchmark; return 1 when the budget is exceeded."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--seconds', type=float, default=60.0, help='length of the flight (s)')
    ap.add_argument('--budget', type=float, default=BUDGET_US,
                    help='us per IRU sample allowed for the I/O side')
    ap.add_argument('--repeat', type=int, default=5, help='runs per stage (best is kept)')
    args = ap.parse_args(argv)

    params = load_params(str(PARAMS_FILE))
    with tempfile.TemporaryDirectory(prefix='bench_io.') as tmp:
        tmp_path = Path(tmp)
        bag = write_bag(simulate(params, SimOptions.for_case('2', duration=args.seconds,
                                                             seed=1)), tmp_path / 'bag')
        with InputBag(bag) as b:
            batches = list(b.column_batches())
        rows = loop_rows(params, batches)
        n = len(rows)
        n_valve = sum(int((c.row == 1).sum()) for c in batches)
        per = 1e6 / n
        res: dict[str, float] = {}
        encoder = core.EventEncoder(core.Estimator(params))

        def read() -> None:
            with InputBag(bag) as b:
                for cols in b.column_batches():
                    encoder.encode(cols)

        res['read'] = best_of(args.repeat, read) * per

        def outputs() -> Outputs:
            return Outputs(tmp_path / 'out', params, params.state_names)

        nstates = len(params.state_names)
        batch_rows = RecordBatch(nstates)

        def batch() -> None:
            for i in range(0, n, BATCH_ROWS):
                batch_rows.add_rows(rows[i:i + BATCH_ROWS])
                batch_rows.columns()
                batch_rows.clear()

        res['batch'] = best_of(args.repeat, batch) * per
        # columns are views of their batch: one batch per entry, so that all stay valid
        cols = []
        for i in range(0, n, BATCH_ROWS):
            rb = RecordBatch(nstates)
            rb.add_rows(rows[i:i + BATCH_ROWS])
            cols.append(rb.columns())

        def csv() -> None:
            o = outputs()
            write = o.csv.write_numbers
            for c in cols:
                write(c.numbers, c.mode_codes, c.mode_texts)
            o.abort()

        res['csv'] = best_of(args.repeat, csv) * per
        o = outputs()
        framed = []

        def messages() -> None:
            framed.clear()
            frame = o.framer.frame_rows
            seq = 0
            for c in cols:
                framed.append(frame(c.t, c.x, c.sigma, c.P, c.innovation, c.s_sigma, seq))
                seq += len(c.t) * o.framer.count

        res['messages'] = best_of(args.repeat, messages) * per
        o.abort()

        def mcap() -> None:
            o = outputs()
            write = o.mcap.write_framed_many
            layout, topics = o.framer.layout, o._topics
            for blocks, log_times in framed:
                write(blocks, layout, topics, log_times)
            o.mcap.finish()
            o.abort()

        res['mcap'] = best_of(args.repeat, mcap) * per
        est = core.Estimator(params)
        layout = est.layout
        recs = [layout.record(r) for r in rows[::100]]

        def diagnostics() -> None:
            o = outputs()
            nis = NisMonitor()
            for r in recs:
                o.write_diagnostics([filter_status(est, r, nis_monitor=nis,
                                                   valve_seen=True)], r.t)
            o.abort()

        res['diagnostics'] = best_of(args.repeat, diagnostics) * per
        argv_r = [str(bag), '--params', str(PARAMS_FILE), '--out', str(tmp_path / 'red'),
                  '--no-progress', '--quiet']
        reduce.main(argv_r)                      # compiled code loaded, files cached
        best = (math.inf, 0.0)
        for _ in range(args.repeat):
            with _CoreTime() as core_time:
                gc.collect()
                t0 = time.process_time()
                reduce.main(argv_r)
                spent = time.process_time() - t0
            if spent - core_time.spent < best[0]:
                best = (spent - core_time.spent, core_time.spent)
        total, filt = best[0] * per, best[1] * per

    print(f'bench_io: {n} IRU samples, {n_valve} valve commands, '
          f'{len(params.state_names)} states (us per IRU sample)')
    for k, v in res.items():
        print(f'  {k:<12} {v:7.2f}')
    print(f'  {"sum":<12} {sum(res.values()):7.2f}')
    print(f'  {"reduce":<12} {total:7.2f}   end to end, less the filter ({filt:.2f}); '
          f'budget {args.budget:.1f}')
    if total > args.budget:
        print(f'bench_io: I/O {total:.1f} us per IRU sample exceeds {args.budget:.1f}',
              file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
