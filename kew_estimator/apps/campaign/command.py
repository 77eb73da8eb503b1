# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
``kew-estimator campaign MANIFEST --out DIR [--scheduler ADDRESS] [--workers N]``.

Exit status: 0 every flight reduced; 1 some failed (each recorded in ``campaign.csv``
with its reason) or the campaign could not run; 2 a bad manifest or usage error (one
line on stderr naming the problem).
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any, Optional, Sequence

EXIT_OK, EXIT_FAIL, EXIT_USAGE = 0, 1, 2
PROG = 'kew-estimator campaign'


class _Parser(argparse.ArgumentParser):
    """Argument parser whose errors are one line on stderr and exit status 2."""

    def error(self, message: str) -> None:  # noqa: D102 - argparse hook
        print(f'{self.prog}: {message}', file=sys.stderr)
        raise SystemExit(EXIT_USAGE)


def add_cluster_options(ap: argparse.ArgumentParser) -> None:
    """
    Add the options every campaign command shares (cluster, batching, output).

    Parameters
    ----------
    ap : ArgumentParser
    """
    ap.add_argument('--out', required=True, metavar='DIR', help='campaign folder')
    ap.add_argument('--scheduler', metavar='ADDRESS',
                    help='tcp://HOST:PORT of a running dask.distributed scheduler '
                    '(default: a local cluster)')
    ap.add_argument('--workers', type=int, metavar='N',
                    help="worker processes of the local cluster (default: the machine's cores)")
    ap.add_argument('--batch', type=int, metavar='K',
                    help='flights per task (default: 1, more when there are many flights)')
    ap.add_argument('--no-report', action='store_true', help='do not write DIR/report.html')
    ap.add_argument('--quiet', action='store_true', help='no summary on stdout')


def _parser() -> argparse.ArgumentParser:
    ap = _Parser(prog=PROG, description='Reduce every flight of a manifest on dask.distributed '
                 'into DIR/flights/<id>/ and write DIR/campaign.csv, DIR/campaign.json and '
                 'DIR/report.html (ICD section 8).')
    ap.add_argument('manifest', metavar='MANIFEST',
                    help='JSON or YAML file with a list "flights" of {id, bag, params[, truth]}')
    ap.add_argument('--params', metavar='FILE',
                    help='reduce every flight with this parameter file instead of its own '
                    '(another filter tuning of the same flights; use another --out)')
    add_cluster_options(ap)
    return ap


def show_dashboard(client: Any) -> None:
    """Print the dashboard's address on stderr, when the cluster serves one."""
    from kew_estimator.apps.campaign.runner import has_dashboard

    link = getattr(client, 'dashboard_link', None)
    if link and has_dashboard():
        print(f'dashboard: {link}', file=sys.stderr)


def finish(result: Any, args: argparse.Namespace, prog: str) -> int:
    """
    Write the report, print the summary, return the exit status of a finished campaign.

    Parameters
    ----------
    result : CampaignResult
    args : Namespace
        With ``no_report`` and ``quiet``.
    prog : str

    Returns
    -------
    int
    """
    if not args.no_report:
        from kew_estimator.apps.campaign.report import write_campaign_report

        try:
            write_campaign_report(result.out)
        except Exception as exc:   # the campaign's files stand without their report
            print(f'{prog}: no report: {" ".join(str(exc).split())}', file=sys.stderr)
    if not args.quiet:
        run = result.data.get('run', {})
        rate = run.get('flights_per_minute')
        speed = f', {rate:.1f} flights/min on {run.get("workers")} workers' if rate else ''
        print(f'{result.out}: {result.flights} flights, {result.ok} ok, '
              f'{len(result.failed)} failed; {result.reduced} run now, '
              f'{result.reused} already done{speed}')
    return EXIT_OK if not result.failed else EXIT_FAIL


def main(argv: Optional[Sequence[str]] = None) -> int:
    """
    Run ``kew-estimator campaign``.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments after ``campaign``.

    Returns
    -------
    int
        Exit status (see the module docstring).
    """
    from kew_estimator.apps.campaign.manifest import load_manifest, ManifestError
    from kew_estimator.apps.campaign.runner import (CampaignError, run_campaign,
                                                    terminal_progress)

    args = _parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    if args.workers is not None and args.workers < 1 or args.batch is not None and args.batch < 1:
        print(f'{PROG}: --workers and --batch must be >= 1', file=sys.stderr)
        return EXIT_USAGE
    try:
        flights = load_manifest(args.manifest)
    except ManifestError as exc:
        print(f'{PROG}: {exc}', file=sys.stderr)
        return EXIT_USAGE
    if args.params:
        flights = [replace(f, params=str(Path(args.params).resolve())) for f in flights]
    try:
        result = run_campaign(flights, args.out, scheduler=args.scheduler,
                              workers=args.workers, batch=args.batch,
                              progress=terminal_progress(PROG), on_connect=show_dashboard,
                              extra={'manifest': str(Path(args.manifest).resolve())})
    except CampaignError as exc:
        print(f'{PROG}: {exc}', file=sys.stderr)
        return EXIT_FAIL
    return finish(result, args, PROG)


if __name__ == '__main__':
    sys.exit(main())
