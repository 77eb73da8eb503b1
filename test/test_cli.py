# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Messages and progress of the command line (issue 21).

Errors are one line on stderr. Progress (stage and fraction) is drawn on stderr only
when it is a terminal: each command is run with stderr on a pseudo-terminal, bounded by
time, and once more with stderr a pipe, where nothing but the final lines may appear.
"""
from __future__ import annotations

import io
import os
import random
import select
import subprocess
import sys
import time
from pathlib import Path
from typing import Optional

import pytest

from kew_estimator.progress import ProgressLine

REPO = Path(__file__).resolve().parents[1]
REFERENCE = REPO / 'config' / 'reference.yaml'
CASE1 = REPO / 'bags' / 'case1'
#: s, the most any command here may take on a loaded 2-core machine
TIMEOUT = 240.0


def _cmd(*args: str) -> list[str]:
    return [sys.executable, '-m', 'kew_estimator.apps.cli', *args]


def _env(domain: Optional[int] = None) -> dict[str, str]:
    env = dict(os.environ)
    env['PYTHONPATH'] = str(REPO)
    env['PYTHONUNBUFFERED'] = '1'
    if domain is not None:
        env['ROS_DOMAIN_ID'] = str(domain)
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    return env


def run_on_pty(args: list[str], env: Optional[dict[str, str]] = None
               ) -> tuple[int, str, str]:
    """Run ``args`` with stderr on a pseudo-terminal; return (code, stdout, terminal)."""
    master, slave = os.openpty()
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=slave, stdin=subprocess.DEVNULL,
                            env=env or _env(), cwd=str(REPO))
    os.close(slave)
    chunks: list[bytes] = []
    deadline = time.monotonic() + TIMEOUT
    try:
        while time.monotonic() < deadline:
            ready, _, _ = select.select([master], [], [], 0.1)
            if ready:
                try:
                    data = os.read(master, 65536)
                except OSError:   # EIO: the child closed the terminal's last descriptor
                    break
                if not data:
                    break
                chunks.append(data)
            elif proc.poll() is not None:
                break
        else:
            proc.kill()
            raise AssertionError(f'{args} did not finish in {TIMEOUT:g} s')
        out = proc.communicate(timeout=TIMEOUT)[0]
    finally:
        os.close(master)
    return proc.returncode, out.decode(), b''.join(chunks).decode(errors='replace')


def run_piped(args: list[str], env: Optional[dict[str, str]] = None
              ) -> subprocess.CompletedProcess:
    """Run ``args`` with stdout and stderr pipes."""
    return subprocess.run(args, capture_output=True, text=True, timeout=TIMEOUT,
                          env=env or _env(), cwd=str(REPO))


def _drawn(terminal: str) -> list[str]:
    """The progress lines drawn, in order, without their padding."""
    return [t.strip() for t in terminal.replace('\r\n', '\n').split('\r') if t.strip()]


def assert_progress(terminal: str, prog: str, stage: str) -> list[str]:
    """Check a progress line naming ``stage`` was drawn and cleared at the end."""
    lines = _drawn(terminal)
    assert any(line.startswith(f'{prog}: {stage}') for line in lines), terminal
    # cleared: the last \r-line on the terminal is blank (spaces only), then \r
    tail = terminal.replace('\r\n', '\n').rsplit('\n', 1)[-1]
    assert tail.endswith('\r') and not tail.rsplit('\r', 2)[-2].strip(), repr(tail[-200:])
    return lines


# --- the helper ---------------------------------------------------------------------------

class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_line_silent_off_a_terminal() -> None:
    """Not a terminal: nothing is written, however often it is updated."""
    out = io.StringIO()
    with ProgressLine('prog', stream=out, ticker=True) as line:
        assert not line.enabled
        for i in range(10):
            line.update('working', i / 10, f'{i} items', force=True)
    assert out.getvalue() == ''


def test_progress_line_on_a_terminal() -> None:
    """A terminal: stage, percent and detail on a \\r line, padded over, cleared at the end."""
    out = _Tty()
    line = ProgressLine('prog', stream=out, period=3600.0)
    assert line.enabled
    line.update('reading', 0.5, '10 items')
    line.update('reading', 0.75, '15 items')   # within the period: not drawn
    line.update('reading', 1.0, '20 items', force=True)
    line.update('writing')                      # a new stage is drawn at once
    line.close()
    text = out.getvalue()
    drawn = _drawn(text)
    assert drawn[0].startswith('prog: reading   50.0 %  10 items  (')
    assert drawn[1].startswith('prog: reading  100.0 %  20 items  (')
    assert drawn[2].startswith('prog: writing  (')
    assert '15 items' not in text
    assert text.endswith('\r') and text.rsplit('\r', 2)[-2].strip() == ''


def test_progress_ticker_redraws_a_long_step() -> None:
    """The ticker shows the elapsed time of a step that reports nothing meanwhile."""
    out = _Tty()
    with ProgressLine('prog', stream=out, period=0.05, ticker=True) as line:
        line.update('simulating')
        time.sleep(0.4)
    assert len(_drawn(out.getvalue())) >= 3


# --- the commands -------------------------------------------------------------------------

@pytest.mark.slow
def test_simulate_progress(tmp_path: Path) -> None:
    """``simulate``: its stages on a terminal; off one, only the summary line."""
    args = _cmd('simulate', '--params', str(REFERENCE), '--duration', '1', '--no-history')
    code, out, term = run_on_pty(args + ['--out', str(tmp_path / 'a')])
    assert code == 0, term
    lines = assert_progress(term, 'kew-estimator simulate', 'simulating a 1-s flight')
    assert any(s.startswith('kew-estimator simulate: writing the bag') for s in lines), lines
    assert len(out.splitlines()) == 1
    done = run_piped(args + ['--out', str(tmp_path / 'b')])
    assert done.returncode == 0 and done.stderr == '', done.stderr
    assert len(done.stdout.splitlines()) == 1


@pytest.mark.slow
def test_reduce_and_report_progress(tmp_path: Path) -> None:
    """``reduce`` ends its line on the count processed; ``report`` shows its stages."""
    args = _cmd('reduce', str(CASE1), '--params', str(REFERENCE), '--quiet')
    code, out, term = run_on_pty(args + ['--out', str(tmp_path / 'a')])
    assert code == 0, term
    lines = assert_progress(term, 'kew-estimator reduce', 'filtering')
    # the last line drawn counts every sample the summary says was processed
    assert ' 1000 samples ' in lines[-1], lines
    assert out == ''
    done = run_piped(args + ['--out', str(tmp_path / 'b')])
    assert done.returncode == 0 and done.stderr == '' and done.stdout == '', done

    code, out, term = run_on_pty(_cmd('report', str(tmp_path / 'a')))
    assert code == 0, term
    lines = assert_progress(term, 'kew-estimator report', 'reading the estimates')
    assert any('drawing the figures' in s for s in lines), lines
    assert out.strip().endswith('s)') and len(out.splitlines()) == 1
    done = run_piped(_cmd('report', str(tmp_path / 'b')))
    assert done.returncode == 0 and done.stderr == '', done.stderr
    assert len(done.stdout.splitlines()) == 1


@pytest.mark.dds
def test_play_progress() -> None:
    """``play``: the fraction of messages sent on a terminal; off one, the report line."""
    domain = random.SystemRandom().randint(1, 200)
    args = _cmd('play', str(CASE1), '--rate', '5', '--wait-subscribers', '0')
    code, out, term = run_on_pty(args, _env(domain))
    assert code == 0, term
    lines = assert_progress(term, 'kew-estimator play', 'playing')
    assert any(' %  ' in s and 'messages' in s for s in lines), lines
    assert out.startswith('kew-estimator play: published ') and len(out.splitlines()) == 1
    done = run_piped(args, _env(domain))
    assert done.returncode == 0 and done.stderr == '', done.stderr
    assert len(done.stdout.splitlines()) == 1


# --- error messages -----------------------------------------------------------------------

def _one_line(done: subprocess.CompletedProcess) -> str:
    lines = done.stderr.splitlines()
    assert len(lines) == 1, done.stderr
    assert 'Traceback' not in done.stderr and 'PosixPath' not in done.stderr
    return lines[0]


def test_play_missing_bag_is_one_line(tmp_path: Path) -> None:
    """A bag that is not there: its name and why, without a Python repr."""
    done = run_piped(_cmd('play', str(tmp_path / 'nope')))
    assert done.returncode == 1
    assert _one_line(done) == f'kew-estimator play: {tmp_path / "nope"}: no such bag'


def test_play_missing_params_file_is_one_line(tmp_path: Path) -> None:
    """``--ros-args --params-file`` of a missing file: one line, not rcl's and a traceback."""
    missing = tmp_path / 'nope.yaml'
    done = run_piped(_cmd('play', str(CASE1), '--wait-subscribers', '0', '--ros-args',
                          '--params-file', str(missing)))
    assert done.returncode == 1
    line = _one_line(done)
    assert line.startswith(f'kew-estimator play: {missing}: cannot read parameter file'), line


def test_node_missing_params_file_is_one_line(tmp_path: Path) -> None:
    """The node refuses a missing ``--params-file`` in one line, exit status 2."""
    missing = tmp_path / 'nope.yaml'
    done = run_piped(_cmd('node', '--ros-args', '--params-file', str(missing)),
                     _env(random.SystemRandom().randint(1, 200)))
    assert done.returncode == 2
    line = _one_line(done)
    assert str(missing) in line and 'cannot read parameter file' in line, line
