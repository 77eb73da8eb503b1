# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
``kew-estimator reduce BAG --params FILE --out DIR``: replay a bag through the filter.

The bag's input topics are read in stamp order (:mod:`kew_estimator.io.bagio`) and fed to
one :class:`~kew_estimator.core.estimator.Estimator` through the live node's guard
(:class:`~kew_estimator.core.ordering.CoreGuard`): a batch of events at a time through the
estimator's compiled event loop, and any event it leaves through the per-event call the
node makes (with ``--smooth``, every event, for the smoother's hook). Every record is
streamed to the outputs of ICD section 7 (:mod:`kew_estimator.io.writers`), with
``/diagnostics`` once per second of estimate time. Outputs replace earlier ones
atomically, at the end.

When ``<bag>.truth.json`` (or ``truth.json`` inside a bag directory) exists, written by
the simulator with ICD state names as keys, ``summary.json`` gains ``truth``,
``errors`` (final minus truth) and ``errors_sigma`` (errors in units of 1-sigma).

Exit status:

- 0: outputs written, bag read to its end;
- 1: no IRU sample processed, or the outputs could not be written;
- 2: usage error or a refused parameter file (nothing runs);
- 3: unreadable bag, missing input topic, wrong message type (nothing written);
- 4: the bag broke off part-way: outputs of what was readable are written and
  ``summary.json`` says ``"complete": false``.

Every failure prints one line ``kew-estimator reduce: <reason>`` on stderr.
"""
from __future__ import annotations

import argparse
import inspect
import json
import math
import sys
import time
from collections import Counter
from pathlib import Path
from types import SimpleNamespace
from typing import Any, Optional, Sequence

from numpy import ndarray as np_ndarray

from kew_estimator import __version__
from kew_estimator.io.bagio import BagError, BagTruncated, InputBag, OFFLINE_REORDER_WINDOW, TOPIC_IRU
from kew_estimator.io.bagio import TOPIC_VALVE
from kew_estimator.core.params import load_params, ParamError
from kew_estimator.core.diagnostics import filter_status, NisMonitor
from kew_estimator.core.events import IruSample, ValveCommand
from kew_estimator.core.ordering import clock_jump_threshold, CoreGuard
from kew_estimator.io.writers import correlation, OutputError, Outputs

PROG = 'kew-estimator reduce'
EXIT_OK, EXIT_FAIL, EXIT_PARAMS, EXIT_BAG, EXIT_TRUNCATED = 0, 1, 2, 3, 4
#: s of estimate time between /diagnostics messages (live rate)
DIAGNOSTICS_PERIOD = 1.0


def _load_core() -> Any:
    """Return the estimator module (a seam for tests)."""
    from kew_estimator.core import estimator

    return estimator


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog=PROG, description='Replay a bag through the filter and write estimates.csv, '
        'summary.json and estimates.mcap into DIR (ICD section 7).')
    ap.add_argument('bag', metavar='BAG', help='rosbag2 directory, .mcap file or ROS 1 .bag')
    ap.add_argument('--params', required=True, metavar='FILE', help='ROS 2 parameter file')
    ap.add_argument('--out', required=True, metavar='DIR', help='output folder')
    ap.add_argument('--no-progress', action='store_true',
                    help='no progress display (it is shown only when stderr is a terminal)')
    ap.add_argument('--quiet', action='store_true', help='no summary on stdout')
    ap.add_argument('--smooth', action='store_true',
                    help='also write DIR/smoothed.csv, a fixed-interval (RTS) smoothing of the '
                    'whole record, and a "smoothed" block in summary.json')
    ap.add_argument('--report', action='store_true',
                    help='also write DIR/report.html and DIR/report/*.png (kew-estimator report)')
    return ap


def _fail(reason: str, code: int) -> int:
    print(f'{PROG}: {reason}', file=sys.stderr)
    return code


class _Progress:
    """Cheap one-line progress on stderr: percent of the bag's span and samples/s."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.t0 = time.monotonic()
        self.next = self.t0 + 0.5
        self.shown = False

    def update(self, bag: InputBag, samples: int) -> None:
        now = time.monotonic()
        if now < self.next:
            return
        self.next = now + 0.5
        frac = bag.progress
        pct = f'{100 * frac:5.1f}%' if math.isfinite(frac) else '  ?  '
        rate = samples / max(now - self.t0, 1e-9)
        sys.stderr.write(f'\r{PROG}: {pct}  {samples} samples  {rate:,.0f} samples/s ')
        sys.stderr.flush()
        self.shown = True

    def close(self) -> None:
        if self.shown:
            sys.stderr.write('\r' + ' ' * 72 + '\r')
            sys.stderr.flush()


def find_truth(bag: Path) -> Optional[Path]:
    """
    Return the truth file of a simulated bag, if any.

    Parameters
    ----------
    bag : Path
        The bag path as given.

    Returns
    -------
    Path or None
        ``<bag>.truth.json``, ``<bag stem>.truth.json`` or ``<bag>/truth.json``.
    """
    bag = Path(str(bag).rstrip('/'))
    cands = [bag.with_name(bag.name + '.truth.json')]
    if bag.suffix:
        cands.append(bag.with_suffix('.truth.json'))
    if bag.is_dir():
        cands.append(bag / 'truth.json')
    return next((c for c in cands if c.is_file()), None)


def _truth_values(doc: Any, names: Sequence[str]) -> dict[str, float]:
    """Pick numeric ``state: value`` pairs from a truth document (flat or nested)."""
    if not isinstance(doc, dict):
        return {}
    flat = {k: float(v) for k, v in doc.items()
            if k in names and isinstance(v, (int, float)) and not isinstance(v, bool)}
    if flat:
        return flat
    for key in ('truth', 'final', 'states', 'values'):
        if isinstance(doc.get(key), dict):
            found = _truth_values(doc[key], names)
            if found:
                return found
    return {}


def _isp_scale(core: Any, params: Any, bag_path: Path, epoch_ns: int = 0) -> float:
    """Offline Isp calibration (ICD section 2): two extra streaming passes over the bag."""
    func = getattr(core, 'isp_scale_from_commands', None)
    if func is None or not params.filter.calibrate_isp or params.vehicle.mass_final <= 0.0:
        return 1.0
    first = last = None
    with InputBag(bag_path, epoch_ns=epoch_ns) as bag:
        for ev in bag.events(topics=(TOPIC_IRU,)):
            if isinstance(ev, IruSample) and math.isfinite(ev.t):
                first = ev.t if first is None else min(first, ev.t)
                last = ev.t if last is None else max(last, ev.t)
    if first is None:
        return 1.0
    T, offset = params.iru.sample_period, params.estimate_time_offset
    t_start, t_end = first - T - offset, last - offset
    with InputBag(bag_path, epoch_ns=epoch_ns) as bag:
        commands = (ev for ev in bag.events(topics=(TOPIC_VALVE,))
                    if isinstance(ev, ValveCommand))
        if 't_start' in inspect.signature(func).parameters:
            return float(func(params, commands, t_start, t_end))
        return float(func(params, list(commands), t_end))


def build_summary(est: Any, record: Any, *, params: Any, bag: InputBag, complete: bool,
                  failure: Optional[str], t_start: Optional[float], status: Any,
                  isp_scale: float, truth_path: Optional[Path]) -> dict[str, Any]:
    """
    Assemble ``summary.json``.

    Parameters
    ----------
    est : Estimator
        After the run.
    record : Record
        The last record.
    params : Params
        Parameters of the run.
    bag : InputBag
        The bag read (its reader statistics are reported).
    complete : bool
        Whether the bag was read to its end.
    failure : str or None
        Why not.
    t_start : float or None
        Estimate time of the first record.
    status : Status
        The last diagnostic status.
    isp_scale : float
        Isp factor the run used.
    truth_path : Path or None
        Truth file to compare with.

    Returns
    -------
    dict
        JSON-ready content; ``final``, ``sigma`` and ``samples`` as the ICD requires.
    """
    import numpy as np

    names = list(est.state_names)
    x = np.asarray(record.x, dtype=float)
    P = np.asarray(record.P, dtype=float)
    with np.errstate(invalid='ignore'):
        sig = np.sqrt(np.diagonal(P))
    rejected = dict(est.stats.rejected)
    for k, v in bag.stats.iru_rejected.items():
        rejected[k] = rejected.get(k, 0) + v
    valve_rejected = dict(est.stats.valve_rejected)
    for k, v in bag.stats.valve_rejected.items():
        valve_rejected[k] = valve_rejected.get(k, 0) + v
    # the core's times are seconds from the flight epoch; the summary's are on the input
    # clock, as before
    e = getattr(bag, 'epoch_ns', 0) / 1e9
    resets = [[float(t) + e, str(k)] for t, k in getattr(est.stats, 'resets', ())]
    out: dict[str, Any] = {
        'final': dict(zip(names, x.tolist())),
        'sigma': dict(zip(names, sig.tolist())),
        'samples': {'processed': int(est.stats.processed),
                    'rejected': int(sum(rejected.values()))},
        'complete': bool(complete),
        'failure': failure,
        'rejected_by_reason': dict(sorted(rejected.items())),
        'valve_rejected_by_reason': dict(sorted(valve_rejected.items())),
        'input': {'iru_messages': bag.stats.iru_messages,
                  'valve_messages': bag.stats.valve_messages,
                  'late_after_reorder_window': bag.stats.late,
                  'reorder_window_s': bag.reorder_window,
                  'notes': dict(sorted(bag.stats.notes.items()))},
        'switches': {'count': len(est.stats.switches),
                     'events': [[float(t) + e, str(k)] for t, k in est.stats.switches]},
        'resets': {'count': len(resets), 'events': resets,
                   'by_reason': dict(sorted(Counter(k for _, k in resets).items()))},
        'mode_time': {k: float(v) for k, v in est.stats.mode_time.items()},
        't_start': None if t_start is None else t_start + e,
        't_end': float(record.t) + e,
        'stamp_end': float(record.stamp) + e,
        'mode_final': record.mode,
        'mass_final': float(record.mass),
        'isp_scale': isp_scale,
        'states': names,
        'correlation': correlation(P),
        'diagnostics': status.as_dict(),
        'epoch_ns': bag.epoch_ns,
        'bag': str(bag.path),
        'params': {'path': params.source_path, 'sha256': params.source_sha256},
        'tool': {'name': 'kew_estimator', 'version': __version__},
    }
    if truth_path is not None:
        try:
            truth = _truth_values(json.loads(truth_path.read_text()), names)
        except (OSError, ValueError):
            truth = {}
        if truth:
            errs = {k: out['final'][k] - v for k, v in truth.items()}
            out['truth'] = truth
            out['truth_file'] = str(truth_path)
            out['errors'] = errs
            out['errors_sigma'] = {k: (e / out['sigma'][k] if out['sigma'][k] > 0 else None)
                                   for k, e in errs.items()}
    return out


def _input_values(bag: InputBag, guard: CoreGuard) -> dict[str, str]:
    """Reader-side rejections for the diagnostics, keyed as the live node keys them."""
    st = bag.stats
    vals = {f'rejected_adapter_iru_{k}': str(n) for k, n in sorted(st.iru_rejected.items())}
    vals.update({f'rejected_adapter_valve_{k}': str(n)
                 for k, n in sorted(st.valve_rejected.items())})
    vals.update({'iru_received': str(st.iru_messages), 'valve_received': str(st.valve_messages),
                 'late_after_reorder_window': str(st.late),
                 'clock_jumps': str(getattr(bag, 'clock_jumps', 0)),
                 'reordered': str(getattr(bag, 'reordered', 0)),
                 'iru_gaps': str(guard.gaps), 'iru_longest_gap_s': f'{guard.longest_gap:.3f}',
                 'restarts_by_guard': str(guard.restarts)})
    vals.update({f'error_core_{k}': str(n) for k, n in sorted(guard.errors.items())})
    vals.update({f'note_{k}': str(n) for k, n in sorted(st.notes.items())})
    return vals


def _print_summary(summary: dict[str, Any], out_dir: Path) -> None:
    s = summary['samples']
    state = 'complete' if summary['complete'] else 'INCOMPLETE'
    print(f'{summary["bag"]} -> {out_dir}: {s["processed"]} samples processed, '
          f'{s["rejected"]} rejected, {summary["switches"]["count"]} switches, {state}')
    truth = summary.get('truth', {})
    width = max((len(n) for n in summary['final']), default=8)
    for name, value in summary['final'].items():
        sig = summary['sigma'][name]
        line = f'  {name:<{width}} {value: .6e} +/- {sig:.2e}'
        if name in truth:
            line += f'   truth {truth[name]: .6e} ({summary["errors_sigma"][name]:+.1f} sigma)' \
                if summary['errors_sigma'].get(name) is not None else ''
        print(line)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """
    Run ``kew-estimator reduce``.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments after ``reduce``.

    Returns
    -------
    int
        Exit status (see the module docstring).
    """
    args = _parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        params = load_params(args.params)
    except ParamError as exc:
        return _fail(f'refused parameter file: {exc}', EXIT_PARAMS)
    bag_path = Path(args.bag)
    out_dir = Path(args.out)
    core = _load_core()
    try:
        # offline, stamps are put in order over OFFLINE_REORDER_WINDOW (5 s of stamps); a
        # stamp further off than twice that is a clock jump, not a late message
        # times in the core are seconds from the flight's first whole second (epoch_ns=None):
        # the output stamps are then the input stamps to the nanosecond
        bag = InputBag(bag_path, jump=max(clock_jump_threshold(params),
                                          2.0 * OFFLINE_REORDER_WINDOW), epoch_ns=None)
    except BagError as exc:
        return _fail(str(exc), EXIT_BAG)
    try:
        isp_scale = _isp_scale(core, params, bag_path, bag.epoch_ns)
        # the live node's guard: restarts on a long forward jump or a non-finite state,
        # counts an exception of the core as a rejection of that event
        guard = CoreGuard(lambda: core.Estimator(params, isp_scale=isp_scale),
                          sample_period=params.iru.sample_period)
        est = guard.estimator
        outputs = Outputs(out_dir, params, est.state_names, epoch_ns=bag.epoch_ns)
    except (BagError, OutputError) as exc:
        bag.close()
        return _fail(str(exc), EXIT_BAG if isinstance(exc, BagError) else EXIT_FAIL)

    progress = _Progress(sys.stderr.isatty() and not args.no_progress)
    nis = NisMonitor()
    complete, failure = True, None
    record = None
    t_start: Optional[float] = None
    next_diag = -math.inf
    write_record = outputs.write_record
    smoother = None
    if args.smooth:
        from kew_estimator.core.smoother import RtsSmoother

        # the guard hands the hook and the statistics on to a restarted estimator
        smoother = RtsSmoother(est.state_names, out_dir, resets=est.stats.resets)
        est.history = smoother.append
        write_record = smoother.recording(write_record)
    # a core without the compiled loop (a test seam): the guard goes event by event
    encode = core.EventEncoder(est).encode if hasattr(core, 'EventEncoder') else \
        (lambda events: SimpleNamespace(events=events))
    process_batch = guard.process_batch
    write_rows = outputs.write_rows
    nis_update, nis_many = nis.update, nis.update_many
    last_rows = None                    # rows of the latest records, until one is needed
    try:
        try:
            for batch in bag.column_batches():
                arrays = encode(batch)
                k, m = 0, len(batch)
                while k < m:
                    k, out = process_batch(arrays, k, next_diag)
                    for item in out:
                        if type(item) is np_ndarray:
                            lay = guard.estimator.layout
                            write_rows(item)
                            nis_many(item[:, lay.nis], item[:, lay.nis_dof])
                            last_rows, record = item, None
                            t_last = float(item[-1, lay.t])
                            if t_start is None:
                                t_start = float(item[0, lay.t])
                        else:
                            record, last_rows = item, None
                            write_record(item)
                            nis_update(item)
                            t_last = item.t
                            if t_start is None:
                                t_start = item.t
                        if t_last >= next_diag:
                            if record is None:
                                record = guard.estimator.layout.record(last_rows[-1])
                            status = filter_status(guard.estimator, record,
                                                   extra=_input_values(bag, guard),
                                                   nis_monitor=nis,
                                                   valve_seen=bag.stats.valve_messages > 0)
                            outputs.write_diagnostics([status], record.t)
                            next_diag = record.t + DIAGNOSTICS_PERIOD
                if progress.enabled:
                    progress.update(bag, guard.estimator.stats.processed)
        except BagTruncated as exc:
            complete, failure = False, str(exc)
        except BagError as exc:
            progress.close()
            outputs.abort()
            return _fail(str(exc), EXIT_BAG)
        finally:
            progress.close()
            bag.close()
        if last_rows is not None:
            record = guard.estimator.layout.record(last_rows[-1])
        if record is None:
            outputs.abort()
            reason = failure or f'{bag_path}: no IRU sample could be processed'
            return _fail(reason, EXIT_TRUNCATED if failure else EXIT_FAIL)
        est = guard.estimator
        status = filter_status(est, record, extra=_input_values(bag, guard), nis_monitor=nis,
                               valve_seen=bag.stats.valve_messages > 0)
        outputs.write_diagnostics([status], record.t)   # the state at the end of the record
        summary = build_summary(est, record, params=params, bag=bag, complete=complete,
                                failure=failure, t_start=t_start, status=status,
                                isp_scale=isp_scale, truth_path=find_truth(bag_path))
        summary['input'].update({'reordered': bag.reordered, 'clock_jumps': bag.clock_jumps,
                                 'gaps': guard.gaps, 'longest_gap_s': guard.longest_gap,
                                 'core_errors': dict(sorted(guard.errors.items()))})
        if smoother is not None:
            # the ICD keys stay the forward filter's; smoothed.csv is committed with the rest
            summary['smoothed'] = smoother.write(outputs, truth=summary.get('truth'))
        outputs.commit(summary)
    except OutputError as exc:
        outputs.abort()
        return _fail(str(exc), EXIT_FAIL)
    except BaseException:
        outputs.abort()
        raise
    if args.report:
        from kew_estimator.apps.report import ReportError, write_report

        try:
            write_report(out_dir, bag=bag_path, params=params)
        except ReportError as exc:
            return _fail(f'outputs written, but no report: {exc}', EXIT_FAIL)
    if not args.quiet:
        _print_summary(summary, out_dir)
    if not complete:
        return _fail(f'{failure}; outputs written and marked incomplete', EXIT_TRUNCATED)
    return EXIT_OK


if __name__ == '__main__':
    sys.exit(main())
