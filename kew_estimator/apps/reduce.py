# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Replay a bag through the filter: :func:`reduce_bag` and ``kew-estimator reduce``.

``reduce_bag(bag, params, out)`` reads the bag's input topics in stamp order
(:mod:`kew_estimator.io.bagio`) and feeds them to the reducer's filter
(:class:`~kew_estimator.core.replay.GuardedFilter`: one estimator behind the live node's
guard, a batch of events at a time through its compiled loop, event by event where the
guard must, and with ``smooth`` every event, for the smoother's hook). Every record is
streamed to the outputs of ICD section 7 (:mod:`kew_estimator.io.writers`), with
``/diagnostics`` once per second of estimate time. Outputs replace earlier ones
atomically, at the end; it returns a :class:`Summary`.

When ``<bag>.truth.json`` (or ``truth.json`` inside a bag directory) exists, written by
the simulator with ICD state names as keys, ``summary.json`` gains ``truth``,
``errors`` (final minus truth) and ``errors_sigma`` (errors in units of 1-sigma).

``kew-estimator reduce BAG --params FILE --out DIR`` (:func:`main`) calls it and maps
its exceptions to the exit status:

- 0: outputs written, bag read to its end;
- 1: no IRU sample processed (:class:`NoSamplesError`), the outputs could not be written
  (:class:`~kew_estimator.io.writers.OutputError`) or the report not
  (:class:`ReportFailed`);
- 2: usage error or a refused parameter file (:class:`~kew_estimator.core.params.ParamError`;
  nothing runs);
- 3: unreadable bag, missing input topic, wrong message type
  (:class:`~kew_estimator.io.bagio.BagError`; nothing written);
- 4: the bag broke off part-way: outputs of what was readable are written and
  ``summary.json`` says ``"complete": false`` (``Summary.complete``); or it broke off
  before the first IRU sample (:class:`~kew_estimator.io.bagio.BagTruncated`, nothing
  written).

Every failure prints one line ``kew-estimator reduce: <reason>`` on stderr.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections import Counter
from contextlib import closing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Generator, Optional, Sequence

from numpy import ndarray as np_ndarray

from kew_estimator import __version__
from kew_estimator.core.diagnostics import filter_status, NisMonitor
from kew_estimator.core.events import IruSample, Record, ValveCommand
from kew_estimator.core.ordering import clock_jump_threshold, CoreGuard
from kew_estimator.core.params import load_params, ParamError, Params
from kew_estimator.core.replay import calibrated_isp_scale, GuardedFilter
from kew_estimator.io.bagio import (BagError, BagTruncated, InputBag, OFFLINE_REORDER_WINDOW,
                                    TOPIC_IRU, TOPIC_VALVE)
from kew_estimator.io.writers import (correlation, CSV_NAME, MCAP_NAME, OutputError, Outputs,
                                      SUMMARY_NAME)

PROG = 'kew-estimator reduce'
EXIT_OK, EXIT_FAIL, EXIT_PARAMS, EXIT_BAG, EXIT_TRUNCATED = 0, 1, 2, 3, 4
#: s of estimate time between /diagnostics messages (live rate)
DIAGNOSTICS_PERIOD = 1.0
#: progress callback of :func:`reduce_bag`: fraction of the bag's span read, samples used
Progress = Callable[[float, int], None]


class ReduceError(RuntimeError):
    """A reduction wrote nothing usable; the message is one line naming the bag."""


class NoSamplesError(ReduceError):
    """The bag was read, but no IRU sample could be processed (nothing written)."""


class ReportFailed(ReduceError):
    """
    The outputs were written, but ``report.html`` could not be.

    Attributes
    ----------
    summary : Summary or None
        The reduction, whose outputs stand.
    """

    summary: Optional['Summary'] = None


@dataclass(frozen=True)
class Summary:
    """
    What a reduction wrote: ``summary.json`` and where the files are.

    Attributes
    ----------
    final, sigma : dict of str to float
        Estimates and 1-sigma at the end of the record, by ICD state name (the forward
        filter's, also with smoothing).
    samples : dict of str to int
        ``processed`` and ``rejected`` IRU samples.
    complete : bool
        Whether the bag was read to its end.
    failure : str or None
        Why not.
    data : dict
        The whole ``summary.json`` mapping.
    out : Path
        The output folder.
    paths : dict of str to Path
        The files written, by name (``estimates.csv``, ``summary.json``,
        ``estimates.mcap``, and ``smoothed.csv``, ``report.html`` when asked for).
    """

    final: dict[str, float]
    sigma: dict[str, float]
    samples: dict[str, int]
    complete: bool
    failure: Optional[str]
    data: dict[str, Any] = field(repr=False)
    out: Path
    paths: dict[str, Path] = field(default_factory=dict)

    @classmethod
    def from_data(cls, data: dict[str, Any], out: str | Path,
                  paths: Optional[dict[str, Path]] = None) -> 'Summary':
        """
        Wrap a ``summary.json`` mapping.

        Parameters
        ----------
        data : dict
            The mapping.
        out : str or Path
            The output folder it belongs to.
        paths : dict, optional
            The files written; by default those of ``out`` the mapping names.

        Returns
        -------
        Summary
        """
        out = Path(out)
        if paths is None:
            names = [CSV_NAME, SUMMARY_NAME, MCAP_NAME]
            if isinstance(data.get('smoothed'), dict):
                names.append(data['smoothed'].get('file', 'smoothed.csv'))
            if (out / 'report.html').is_file():
                names.append('report.html')
            paths = {name: out / name for name in names}
        return cls(final=data['final'], sigma=data['sigma'], samples=data['samples'],
                   complete=bool(data.get('complete', True)), failure=data.get('failure'),
                   data=data, out=out, paths=dict(paths))

    @classmethod
    def read(cls, out: str | Path) -> 'Summary':
        """
        Read the summary of an earlier reduction.

        Parameters
        ----------
        out : str or Path
            Its output folder.

        Returns
        -------
        Summary

        Raises
        ------
        ReduceError
            When ``out/summary.json`` cannot be read.
        """
        path = Path(out) / SUMMARY_NAME
        try:
            data = json.loads(path.read_text())
            return cls.from_data(data, out)
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
            raise ReduceError(f'{path}: not a reduction summary ({exc})') from None


def _load_core() -> Any:
    """Return the estimator module (a seam for tests)."""
    from kew_estimator.core import estimator

    return estimator


def reduce_bag(bag: str | Path, params: Params | str | Path, out: str | Path, *,
               smooth: bool = False, report: bool = False, progress: Optional[Progress] = None,
               truth: Optional[str | Path] = None) -> Summary:
    """
    Reduce one flight: replay the bag through the filter and write the outputs.

    Parameters
    ----------
    bag : str or Path
        rosbag2 directory, ``.mcap`` file or ROS 1 ``.bag`` with the input topics.
    params : Params or str or Path
        The parameters (``load_params``), or their ROS 2 parameter file.
    out : str or Path
        Output folder: ``estimates.csv``, ``summary.json`` and ``estimates.mcap`` (ICD
        section 7) replace earlier ones there atomically.
    smooth : bool
        Also write ``smoothed.csv``, a fixed-interval (RTS) smoothing of the whole
        record, and a ``smoothed`` block in ``summary.json``.
    report : bool
        Also write ``report.html`` and ``report/*.png`` (``kew-estimator report``).
    progress : callable, optional
        Called after each batch of the bag with the fraction of its span read (nan when
        unknown) and the IRU samples used so far.
    truth : str or Path, optional
        Truth file to compare with (``state: value`` JSON, as the simulator writes);
        by default ``<bag>.truth.json`` or ``<bag>/truth.json`` when there is one.

    Returns
    -------
    Summary
        ``complete`` is False when the bag broke off part-way (its readable part was
        reduced and written).

    Raises
    ------
    ParamError
        A refused parameter file (nothing runs).
    BagError
        An unreadable bag, a missing input topic or a wrong message type (nothing
        written); :class:`~kew_estimator.io.bagio.BagTruncated` when it broke off
        before the first IRU sample.
    NoSamplesError
        No IRU sample could be processed (nothing written).
    OutputError
        The outputs could not be written (earlier ones are left as they were).
    ReportFailed
        The outputs were written (``exc.summary``), the report could not be.
    """
    if not isinstance(params, Params):
        params = load_params(params)
    bag_path, out_dir = Path(bag), Path(out)
    truth_path = Path(truth) if truth is not None else find_truth(bag_path)
    core = _load_core()
    source = _open_bag(bag_path, params)
    try:
        isp_scale = _isp_scale(core, params, bag_path, source.epoch_ns)
        filt = GuardedFilter(params, isp_scale, core=core)
        outputs = Outputs(out_dir, params, filt.estimator.state_names,
                          epoch_ns=source.epoch_ns)
    except BaseException:
        source.close()
        raise
    run = _Reduction(filt, source, outputs, out_dir if smooth else None)
    try:
        run.read(progress)
        data = run.finish(params, bag_path, isp_scale, truth_path)
        outputs.commit(data)
    except BaseException:
        outputs.abort()
        raise
    finally:
        run.close()
    summary = Summary.from_data(data, out_dir, run.paths(out_dir))
    if report:
        summary = _report(summary, bag_path, params)
    return summary


def _open_bag(bag_path: Path, params: Params) -> InputBag:
    """Open the bag for the reduction's pass."""
    # offline, stamps are put in order over OFFLINE_REORDER_WINDOW (5 s of stamps); a
    # stamp further off than twice that is a clock jump, not a late message. Times in
    # the core are seconds from the flight's first whole second (epoch_ns=None): the
    # output stamps are then the input stamps to the nanosecond
    return InputBag(bag_path, jump=max(clock_jump_threshold(params),
                                       2.0 * OFFLINE_REORDER_WINDOW), epoch_ns=None)


def _topic_events(bag_path: Path, topic: str, kind: type, epoch_ns: int
                  ) -> Generator[Any, None, None]:
    """Events of one kind from one topic, in stamp order; the bag opens on the first."""
    with InputBag(bag_path, epoch_ns=epoch_ns) as bag:
        for ev in bag.events(topics=(topic,)):
            if isinstance(ev, kind):
                yield ev


def _isp_scale(core: Any, params: Params, bag_path: Path, epoch_ns: int) -> float:
    """Offline Isp calibration (ICD section 2): two extra streaming passes over the bag."""
    iru_times = (ev.t for ev in _topic_events(bag_path, TOPIC_IRU, IruSample, epoch_ns))
    try:
        with closing(_topic_events(bag_path, TOPIC_VALVE, ValveCommand,
                                   epoch_ns)) as commands:
            return calibrated_isp_scale(params, iru_times, commands, core=core)
    except BagTruncated as exc:
        # before the reduction proper, a broken bag is refused as unreadable
        raise BagError(str(exc)) from None


def _report(summary: Summary, bag_path: Path, params: Params) -> Summary:
    """Write the report of a committed reduction; return the summary with its path."""
    from kew_estimator.apps.report import ReportError, write_report

    try:
        html = write_report(summary.out, bag=bag_path, params=params)
    except ReportError as exc:
        failed = ReportFailed(f'outputs written, but no report: {exc}')
        failed.summary = summary
        raise failed from None
    return Summary.from_data(summary.data, summary.out, {**summary.paths, html.name: html})


class _Reduction:
    """
    One pass over a bag: filter it, write every record, diagnostics once per second.

    Parameters
    ----------
    filt : GuardedFilter
        The filter.
    bag : InputBag
        The open bag (closed at the end of :meth:`read`).
    outputs : Outputs
        Where the records go.
    smooth_dir : Path, optional
        With it, an RTS smoother takes the filter history (its scratch file there).
    """

    def __init__(self, filt: GuardedFilter, bag: InputBag, outputs: Outputs,
                 smooth_dir: Optional[Path]) -> None:
        self.filter, self.bag, self.outputs = filt, bag, outputs
        self.nis = NisMonitor()
        self.record: Optional[Record] = None     # latest record, if made
        self.last_rows: Optional[np_ndarray] = None   # rows of the latest records, if any
        self.t_start: Optional[float] = None
        self.next_diag = -math.inf
        self.truncation: Optional[BagTruncated] = None
        self.write_record: Callable[[Any], None] = outputs.write_record
        self.smoother = None
        if smooth_dir is not None:
            from kew_estimator.core.smoother import RtsSmoother

            # the guard hands the hook and the statistics on to a restarted estimator
            est = filt.estimator
            self.smoother = RtsSmoother(est.state_names, smooth_dir, resets=est.stats.resets)
            est.history = self.smoother.append
            self.write_record = self.smoother.recording(self.write_record)

    def read(self, progress: Optional[Progress]) -> None:
        """Filter the whole bag; a break-off part-way ends it as :attr:`truncation`."""
        bag = self.bag
        try:
            for batch in bag.column_batches():
                self.feed(batch)
                if progress is not None:
                    progress(bag.progress, self.filter.estimator.stats.processed)
        except BagTruncated as exc:
            self.truncation = exc
        finally:
            bag.close()

    def feed(self, batch: Any) -> None:
        """Filter one batch of the bag and write what it gives."""
        for item in self.filter.feed(batch, self._next_diag):
            if isinstance(item, np_ndarray):
                t_last = self._take_rows(item)
            else:
                t_last = self._take_record(item)
            if t_last >= self.next_diag and (record := self.latest()) is not None:
                self.outputs.write_diagnostics([self.status(record)], record.t)
                self.next_diag = record.t + DIAGNOSTICS_PERIOD

    def _next_diag(self) -> float:
        return self.next_diag

    def _take_rows(self, rows: np_ndarray) -> float:
        """Write record rows; return the estimate time of the last."""
        lay = self.filter.estimator.layout
        self.outputs.write_rows(rows)
        self.nis.update_many(rows[:, lay.nis], rows[:, lay.nis_dof])
        # made a record only when one is needed
        self.last_rows, self.record = rows, None
        if self.t_start is None:
            self.t_start = float(rows[0, lay.t])
        return float(rows[-1, lay.t])

    def _take_record(self, record: Record) -> float:
        """Write one record; return its estimate time."""
        self.record, self.last_rows = record, None
        self.write_record(record)
        self.nis.update(record)
        if self.t_start is None:
            self.t_start = record.t
        return record.t

    def latest(self) -> Optional[Record]:
        """Return the latest record (None before the first)."""
        if self.record is None and self.last_rows is not None:
            self.record = self.filter.estimator.layout.record(self.last_rows[-1])
        return self.record

    def status(self, record: Record) -> Any:
        """Return the ``/diagnostics`` status at ``record``."""
        return filter_status(self.filter.estimator, record,
                             extra=_input_values(self.bag, self.filter.guard),
                             nis_monitor=self.nis,
                             valve_seen=self.bag.stats.valve_messages > 0)

    def finish(self, params: Params, bag_path: Path, isp_scale: float,
               truth_path: Optional[Path]) -> dict[str, Any]:
        """
        Write the closing diagnostics (and ``smoothed.csv``); return ``summary.json``.

        Raises
        ------
        BagTruncated
            The bag broke off before the first processed IRU sample.
        NoSamplesError
            No IRU sample was processed.
        """
        record = self.latest()
        if record is None:
            if self.truncation is not None:
                raise self.truncation
            raise NoSamplesError(f'{bag_path}: no IRU sample could be processed')
        est, guard, bag = self.filter.estimator, self.filter.guard, self.bag
        status = self.status(record)
        self.outputs.write_diagnostics([status], record.t)  # the state at the end of the record
        failure = None if self.truncation is None else str(self.truncation)
        failure = failure or _stopped_working(est.stats, guard)
        summary = build_summary(est, record, params=params, bag=bag, complete=failure is None,
                                failure=failure, t_start=self.t_start, status=status,
                                isp_scale=isp_scale, truth_path=truth_path)
        summary['input'].update({'reordered': bag.reordered, 'clock_jumps': bag.clock_jumps,
                                 'gaps': guard.gaps, 'longest_gap_s': guard.longest_gap,
                                 'core_errors': dict(sorted(guard.errors.items()))})
        if self.smoother is not None:
            from kew_estimator.io.smoothed import write_smoothed

            # the ICD keys stay the forward filter's; smoothed.csv is committed with the rest
            summary['smoothed'] = write_smoothed(self.smoother, self.outputs,
                                                 truth=summary.get('truth'))
        return summary

    def paths(self, out_dir: Path) -> dict[str, Path]:
        """Return the files the reduction wrote, by name."""
        names = [CSV_NAME, SUMMARY_NAME, MCAP_NAME]
        if self.smoother is not None:
            from kew_estimator.io.smoothed import SMOOTHED_NAME

            names.append(SMOOTHED_NAME)
        return {name: out_dir / name for name in names}

    def close(self) -> None:
        """Release the smoother's scratch file, if any."""
        if self.smoother is not None:
            self.smoother.close()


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
    # clock
    e = getattr(bag, 'epoch_ns', 0) / 1e9
    resets = [[float(t) + e, str(k)] for t, k in getattr(est.stats, 'resets', ())]
    out: dict[str, Any] = {
        'final': dict(zip(names, x.tolist())),
        'sigma': dict(zip(names, sig.tolist())),
        'samples': {'processed': int(est.stats.processed),
                    'rejected': int(sum(rejected.values()))},
        'complete': bool(complete),
        'failure': failure,
        'warnings': _rejection_warnings(int(est.stats.processed), rejected),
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
        'epoch_ns': getattr(bag, 'epoch_ns', 0),
        'bag': str(bag.path),
        'params': {'path': params.source_path, 'sha256': params.source_sha256},
        'tool': {'name': 'kew_estimator', 'version': __version__},
    }
    if truth_path is not None:
        out.update(_truth_comparison(truth_path, out['final'], out['sigma']))
    return out


def _truth_comparison(truth_path: Path, final: dict[str, float], sigma: dict[str, float]
                      ) -> dict[str, Any]:
    """Return the ``truth``, ``truth_file``, ``errors`` and ``errors_sigma`` keys, if any."""
    try:
        truth = _truth_values(json.loads(truth_path.read_text()), list(final))
    except (OSError, ValueError):
        truth = {}
    if not truth:
        return {}
    errs = {k: final[k] - v for k, v in truth.items()}
    return {'truth': truth, 'truth_file': str(truth_path), 'errors': errs,
            'errors_sigma': {k: (e / sigma[k] if sigma[k] > 0 else None)
                             for k, e in errs.items()}}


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


# ------------------------------------------------------------------ command line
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
    """The progress line of ``reduce``: percent of the bag's span read and samples/s."""

    def __init__(self, enabled: bool) -> None:
        from kew_estimator.progress import ProgressLine

        self.line = ProgressLine(PROG, enabled=enabled)
        self.enabled = self.line.enabled

    def update(self, frac: float, samples: int) -> None:
        """Show ``samples`` filtered with ``frac`` of the bag read."""
        rate = samples / max(time.monotonic() - self.line.t0, 1e-9)
        # the reader runs ahead of the filter: once the whole bag is read every update
        # is drawn, so that the line never stays at a count short of the last
        self.line.update('filtering', frac, f'{samples} samples  {rate:,.0f} samples/s',
                         force=math.isfinite(frac) and frac >= 0.9995)

    def close(self) -> None:
        """Clear the line."""
        self.line.close()


def _stopped_working(stats: Any, guard: Any) -> Optional[str]:
    """
    Say why the filter stopped working, when the core raised for most of the flight.

    The guard restarts a core that raises sample after sample, so the reduction goes on
    to the end of the bag; but estimates that rest on a fraction of the flight are not
    the flight's, and the result is then marked incomplete with this reason.
    """
    errors = int(stats.rejected.get('estimator_error', 0))
    total = int(stats.processed) + int(sum(stats.rejected.values()))
    if total == 0 or errors <= 0.5 * total:
        return None
    last = getattr(guard, 'last_error', '') or 'an exception'
    return (f'the filter stopped working: {errors} of {total} IRU samples raised in the '
            f'core (last: {last})')


def _rejection_warnings(processed: int, rejected: dict[str, int]) -> list[str]:
    """
    Return a warning when most of the flight's IRU samples were rejected.

    A reduction of the few samples left is still written, but an engineer must not take
    it for the flight's: say so in the summary and on stderr.
    """
    total = processed + sum(rejected.values())
    if total == 0 or sum(rejected.values()) <= 0.5 * total:
        return []
    reasons = ', '.join(f'{k} {v}' for k, v in sorted(rejected.items(), key=lambda kv: -kv[1])
                        if v)
    return [f'{sum(rejected.values())} of {total} IRU samples were rejected ({reasons}): '
            f'the estimates rest on {processed}']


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


def exit_status(exc: BaseException) -> int:
    """
    Return the exit status of ``kew-estimator reduce`` for an exception of :func:`reduce_bag`.

    Parameters
    ----------
    exc : BaseException
        What :func:`reduce_bag` raised.

    Returns
    -------
    int
        ``EXIT_*`` (see the module docstring).
    """
    if isinstance(exc, ParamError):
        return EXIT_PARAMS
    if isinstance(exc, BagTruncated):
        return EXIT_TRUNCATED
    if isinstance(exc, BagError):
        return EXIT_BAG
    return EXIT_FAIL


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
    progress = _Progress(sys.stderr.isatty() and not args.no_progress)
    try:
        summary = reduce_bag(args.bag, args.params, args.out, smooth=args.smooth,
                             report=args.report,
                             progress=progress.update if progress.enabled else None)
    except ParamError as exc:
        return _fail(f'refused parameter file: {exc}', EXIT_PARAMS)
    except (BagError, OutputError, ReduceError) as exc:
        progress.close()
        return _fail(str(exc), exit_status(exc))
    finally:
        progress.close()
    for warning in summary.data.get('warnings', ()):
        print(f'{PROG}: warning: {warning}', file=sys.stderr)
    if not args.quiet:
        _print_summary(summary.data, summary.out)
    if not summary.complete:
        return _fail(f'{summary.failure}; outputs written and marked incomplete',
                     EXIT_TRUNCATED)
    return EXIT_OK


if __name__ == '__main__':
    sys.exit(main())
