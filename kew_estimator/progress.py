# Copyright 2026 kew_estimator developers. Apache License 2.0.
r"""
One progress line on stderr for long commands: stage, fraction and elapsed time.

Shown only when stderr is a terminal: a ``\r`` line redrawn at most every ``period`` s
(and by a background ticker, so that a long single step still shows its elapsed time),
cleared when the work ends. When stderr is not a terminal nothing is written at all, so
logs and pipes get only the commands' final lines.
"""
from __future__ import annotations

import math
import sys
import threading
import time
from typing import Any, Optional, TextIO


class ProgressLine:
    """
    A progress line ``PROG: STAGE  FRACTION  DETAIL  (ELAPSED s)`` on a terminal.

    Parameters
    ----------
    prog : str
        Command name that starts the line.
    enabled : bool, optional
        Draw at all; by default when ``stream`` is a terminal.
    stream : file, optional
        Where to draw (default ``sys.stderr``).
    period : float
        s between redraws of the same stage.
    ticker : bool
        Redraw from a background thread too, for steps that report nothing meanwhile.
    """

    def __init__(self, prog: str, enabled: Optional[bool] = None,
                 stream: Optional[TextIO] = None, period: float = 0.5,
                 ticker: bool = False) -> None:
        self.stream = sys.stderr if stream is None else stream
        if enabled is None:
            isatty = getattr(self.stream, 'isatty', None)
            enabled = bool(isatty and isatty())
        self.enabled = enabled
        self.prog = prog
        self.period = period
        self.t0 = time.monotonic()
        self._next = self.t0
        self._width = 0
        self._state: tuple[str, float, str] = ('', math.nan, '')
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: Optional[threading.Thread] = None
        if enabled and ticker:
            self._thread = threading.Thread(target=self._tick, daemon=True)
            self._thread.start()

    def update(self, stage: str, frac: float = math.nan, detail: str = '',
               force: bool = False) -> None:
        """
        Note the current stage; redraw when the period has passed or ``force``.

        Parameters
        ----------
        stage : str
            What is being done.
        frac : float
            Fraction done, 0..1 (NaN: unknown, not shown).
        detail : str
            Counts to show after the fraction.
        force : bool
            Redraw now, e.g. for the last update of a stage.
        """
        if not self.enabled:
            return
        with self._lock:
            changed = stage != self._state[0]
            self._state = (stage, frac, detail)
            now = time.monotonic()
            if force or changed or now >= self._next:
                self._draw(now)

    def _tick(self) -> None:
        while not self._stop.wait(self.period):
            with self._lock:
                if self._state[0]:
                    self._draw(time.monotonic())

    def _draw(self, now: float) -> None:
        stage, frac, detail = self._state
        parts = [f'{self.prog}: {stage}']
        if math.isfinite(frac):
            parts.append(f'{100.0 * min(max(frac, 0.0), 1.0):5.1f} %')
        if detail:
            parts.append(detail)
        text = '  '.join(parts) + f'  ({now - self.t0:.0f} s)'
        pad = ' ' * max(self._width - len(text), 0)
        self.stream.write(f'\r{text}{pad}')
        self.stream.flush()
        self._width = len(text)
        self._next = now + self.period

    def close(self) -> None:
        """Stop the ticker and clear the line (nothing when nothing was drawn)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        with self._lock:
            if self._width:
                self.stream.write('\r' + ' ' * self._width + '\r')
                self.stream.flush()
                self._width = 0

    def __enter__(self) -> ProgressLine:
        """Return self."""
        return self

    def __exit__(self, *exc: Any) -> None:
        """Clear the line."""
        self.close()
