# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Cost of the I/O side of ``kew-estimator reduce``, in microseconds per IRU sample.

A synthetic 60-s bag (100 Hz IRU, 100 Hz ACS and 20 Hz divert commands as separate
messages, small arrival jitter) is written in a temporary folder; then each stage is
timed on its own, and the whole reduction end to end with the estimator replaced by a
stand-in that returns ready-made records (its own cost is measured and subtracted):

- ``read``: bag read, CDR decode, events, stamp reordering (``InputBag.events``);
- ``batch``: copying each record's numbers into the writers' batch, then its columns;
- ``csv``: the ``estimates.csv`` rows of a batch, formatted and written;
- ``messages``: the estimate messages of a batch, serialised from the byte template;
- ``mcap``: appending them to ``estimates.mcap`` (chunking, compression, indexes);
- ``diagnostics``: the 1 Hz ``/diagnostics`` status, built and written;
- ``reduce``: ``reduce.main`` end to end, minus the stand-in.

Batches hold 100 records, as in a reduction, where ``/diagnostics`` (1 Hz of estimate
time at a 100 Hz IRU) writes out the batch before it.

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
from collections import Counter
from pathlib import Path
from types import SimpleNamespace
from typing import Any, Callable, Iterator

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from kew_estimator import reduce  # noqa: E402
from kew_estimator.bagio import InputBag  # noqa: E402
from kew_estimator.config import load_params  # noqa: E402
from kew_estimator.diagnostics import filter_status, NisMonitor  # noqa: E402
from kew_estimator.events import IruSample, Record, ValveCommand  # noqa: E402
from kew_estimator.writers import Outputs, write_input_bag  # noqa: E402
from msg_adapters import command_to_joint_state, sample_to_imu  # noqa: E402

PARAMS_FILE = ROOT / 'config' / 'reference.yaml'
T0 = 1.7e9
BUDGET_US = 25.0


def synthetic_messages(seconds: float, types: Any, seed: int = 0
                       ) -> Iterator[tuple[str, int, Any]]:
    """
    Yield ``(topic, log ns, message)`` of a hover in arrival order.

    Parameters
    ----------
    seconds : float
        Length of the record.
    types : Mapping
        rosbags ROS 2 type map.
    seed : int
        Noise and jitter seed.

    Yields
    ------
    tuple
        100 Hz ``/kew/iru``, 100 Hz ACS and 20 Hz divert ``/kew/valve_cmd``.
    """
    rng = np.random.default_rng(seed)
    out = []
    var = (2.5e-7, 2.5e-7, 2.5e-7)
    for k in range(1, int(round(seconds * 100)) + 1):
        t = T0 + 0.01 * k
        on = (k // 20) % 5 == 1
        rate = tuple(rng.normal(0.0, 5e-4, 3).tolist())
        accel = (0.0, 0.0, (-15.57 if on else 0.0) + float(rng.normal(0.0, 5e-3)))
        s = IruSample(t, rate, accel, var, (2.5e-5, 2.5e-5, 2.5e-5))
        out.append(('/kew/iru', t + 0.0012 + rng.uniform(0, 2e-3), sample_to_imu(s, types)))
        acs = ValveCommand(t, tuple((f'acs{i}', float(rng.random() < 0.1))
                                    for i in range(1, 5)))
        out.append(('/kew/valve_cmd', t + 0.0005 + rng.uniform(0, 1e-3),
                    command_to_joint_state(acs, types)))
        if k % 5 == 0:
            dvt = ValveCommand(t, (('dvt1', float(on)), ('dvt2', 0.0), ('dvt3', 0.0),
                                   ('dvt4', 0.0)))
            out.append(('/kew/valve_cmd', t + 0.0007 + rng.uniform(0, 1e-3),
                        command_to_joint_state(dvt, types)))
    out.sort(key=lambda m: m[1])
    for topic, arrival, msg in out:
        yield topic, int(arrival * 1e9), msg


def record_pool(names: tuple[str, ...], size: int = 64, seed: int = 1) -> list[Record]:
    """Return ``size`` records with realistic, different numbers (t set by the stand-in)."""
    rng = np.random.default_rng(seed)
    n = len(names)
    pool = []
    for _ in range(size):
        A = rng.normal(0.0, 1e-3, (n, n))
        S = np.full((6, 6), np.nan)
        S[:6, :6] = np.diag(rng.uniform(1e-8, 1e-4, 6))
        pool.append(Record(
            t=0.0, stamp=0.0, x=rng.normal(0.0, 1e-3, n), P=A @ A.T + 1e-9 * np.eye(n),
            mode='active', active=np.ones(n, bool), innovation=rng.normal(0.0, 1e-4, 6), S=S,
            nis=float(rng.chisquare(6)), nis_dof=6, divert_predicted=rng.normal(0, 1, 3),
            divert_implied=rng.normal(0, 1, 3), mismatch=float(rng.random()),
            switch_bound=20.0, mass=float(100 - rng.random()),
            inertia=np.array([2.5, 20.0, 20.5]) * (1 - 1e-3 * rng.random()),
            attitude=rng.normal(0, 1e-3, 3), velocity=rng.normal(0, 1e-2, 3),
            position=rng.normal(0, 1e-2, 3), thrust=rng.uniform(0, 1557, 8)))
    return pool


class StandIn:
    """Estimator stand-in: one ready-made record per IRU sample, nothing else."""

    def __init__(self, params: Any, isp_scale: float = 1.0) -> None:
        self.state_names = params.state_names
        self.delay = params.iru.delay
        self.pool = record_pool(tuple(self.state_names))
        self.k = 0
        self.stats = SimpleNamespace(processed=0, rejected=Counter(), valve_rejected=Counter(),
                                     switches=[], mode_time={'active': 0.0})

    def process(self, ev: Any) -> Any:
        """Return a record for an IRU sample, None for a valve command."""
        if type(ev) is not IruSample:
            return None
        self.stats.processed += 1
        self.k += 1
        r = self.pool[self.k & 63]
        return Record(ev.t - self.delay, ev.t, r.x, r.P, r.mode, r.active, r.innovation, r.S,
                      r.nis, r.nis_dof, r.divert_predicted, r.divert_implied, r.mismatch,
                      r.switch_bound, r.mass, r.inertia, r.attitude, r.velocity, r.position,
                      r.thrust)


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


def main(argv: Any = None) -> int:
    """Run the benchmark; return 1 when the budget is exceeded."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--seconds', type=float, default=60.0, help='length of the bag (s)')
    ap.add_argument('--budget', type=float, default=BUDGET_US,
                    help='us per IRU sample allowed for the I/O side')
    ap.add_argument('--repeat', type=int, default=5, help='runs per stage (best is kept)')
    args = ap.parse_args(argv)

    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    params = load_params(str(PARAMS_FILE))
    with tempfile.TemporaryDirectory(prefix='bench_io.') as tmp:
        tmp_path = Path(tmp)
        bag = write_input_bag(tmp_path / 'bag', synthetic_messages(args.seconds, ts.types),
                              typestore=ts)
        with InputBag(bag) as b:
            events = list(b.events())
        n = sum(type(e) is IruSample for e in events)
        per = 1e6 / n
        res: dict[str, float] = {}

        def read() -> None:
            with InputBag(bag) as b:
                for _ in b.events():
                    pass

        res['read'] = best_of(args.repeat, read) * per

        def records() -> list[Record]:
            est = StandIn(params)
            return [r for r in map(est.process, events) if r is not None]

        stand_in = best_of(args.repeat, records) * per
        recs = records()

        def outputs() -> Outputs:
            return Outputs(tmp_path / 'out', params, params.state_names, typestore=ts)

        per_batch = 100
        o = outputs()
        cols = []

        def batch() -> None:
            cols.clear()
            b = o._batch
            add = b.add
            for i in range(0, len(recs), per_batch):
                for r in recs[i:i + per_batch]:
                    add(r)
                cols.append(b.columns())
                b.clear()

        res['batch'] = best_of(args.repeat, batch) * per
        o.abort()

        def csv() -> None:
            o = outputs()
            write = o.csv.write_numbers
            for c in cols:
                write(c.numbers, c.mode_codes, c.mode_texts)
            o.abort()

        o = outputs()
        res['csv'] = best_of(args.repeat, csv) * per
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

        def diagnostics() -> None:
            o = outputs()
            est = StandIn(params)
            nis = NisMonitor()
            nxt = -math.inf
            for r in recs:
                nis.update(r)
                if r.t >= nxt:
                    o.write_diagnostics([filter_status(est, r, nis_monitor=nis,
                                                       valve_seen=True)], r.t)
                    nxt = r.t + reduce.DIAGNOSTICS_PERIOD
            o.abort()

        res['diagnostics'] = best_of(args.repeat, diagnostics) * per
        reduce._load_core = lambda: SimpleNamespace(Estimator=StandIn)   # type: ignore
        argv_r = [str(bag), '--params', str(PARAMS_FILE), '--out', str(tmp_path / 'red'),
                  '--no-progress', '--quiet']
        total = best_of(args.repeat, lambda: reduce.main(argv_r)) * per - stand_in

    print(f'bench_io: {n} IRU samples, {len(events) - n} valve commands, '
          f'{len(params.state_names)} states (us per IRU sample)')
    for k, v in res.items():
        print(f'  {k:<12} {v:7.2f}')
    print(f'  {"sum":<12} {sum(res.values()):7.2f}')
    print(f'  {"reduce":<12} {total:7.2f}   end to end, stand-in estimator '
          f'({stand_in:.2f}) subtracted; budget {args.budget:.1f}')
    if total > args.budget:
        print(f'bench_io: I/O {total:.1f} us per IRU sample exceeds {args.budget:.1f}',
              file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
