# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
CSV lines of a block of numbers, each as the shortest text that reads back as itself.

``orjson`` writes a whole float64 array as JSON in one call, every finite double as its
shortest round-trip decimal text (``repr``'s digits; ``1e-05`` is written ``0.00001``)
and NaN and the infinities as ``null``. :func:`csv_lines` cuts that ``[[a,b],[c,d]]``
into the lines ``a,b`` and ``c,d`` with ``bytes.split``, one run of columns at a time
between the columns that need work (the place of a text field, ``estimates.csv``'s
``mode``, and an integer column, ``nis_dof``, written without its ``.0``), and joins
each row's runs. Only rows holding a non-finite number are taken apart field by field,
to write ``nan``, ``inf`` or ``-inf`` for each ``null``. ``repr`` of every float would
cost ~5x as much (docs/performance.md).
"""
from __future__ import annotations

from typing import Any, Optional, Sequence

import numpy as np
import orjson

_NUMPY = orjson.OPT_SERIALIZE_NUMPY


def _run_lines(M: np.ndarray) -> list[bytes]:
    """Return each row of ``M`` as ``orjson``'s comma-separated numbers."""
    raw = orjson.dumps(np.ascontiguousarray(M), option=_NUMPY)
    # splitting at each ']' is twice as fast as at '],['; the rows after the first then
    # begin with ',['
    lines = raw[2:-2].split(b']')
    lines[1:] = [line[2:] for line in lines[1:]]
    for i in np.flatnonzero(~np.isfinite(M).all(axis=1)).tolist():
        fields = lines[i].split(b',')
        for j, v in enumerate(M[i].tolist()):
            if fields[j] == b'null':
                fields[j] = b'nan' if v != v else (b'inf' if v > 0.0 else b'-inf')
        lines[i] = b','.join(fields)
    return lines


def time_texts(t: np.ndarray, epoch_ns: int = 0) -> list[bytes]:
    """
    Return times as the exact decimal seconds of their stamps (``1765000000.02``).

    Parameters
    ----------
    t : ndarray
        Float seconds from ``epoch_ns``.
    epoch_ns : int
        Flight epoch, ns.

    Returns
    -------
    list of bytes
        :func:`~msg_adapters.stamps.ns_text` of
        :func:`~msg_adapters.stamps.sec_to_ns` of each time (same operations, for the
        whole array); ``nan``, ``inf``, ``-inf`` for a non-finite one.
    """
    from msg_adapters.stamps import ns_text

    t = np.asarray(t, dtype=np.float64)
    with np.errstate(invalid='ignore'):
        ok = np.abs(t) < 2.0 ** 62 / 1e9          # finite, and its ns fit an int64
    sec_f = np.floor(np.where(ok, t, 0.0))
    ns = (np.int64(epoch_ns) + sec_f.astype(np.int64) * 1_000_000_000
          + np.round((np.where(ok, t, 0.0) - sec_f) * 1e9).astype(np.int64))
    return [ns_text(n).encode() if good else repr(v).encode()
            for n, good, v in zip(ns.tolist(), ok.tolist(), t.tolist())]


def _integer_lines(col: np.ndarray) -> list[bytes]:
    """Return a column of integral values as text without the ``.0``."""
    return [f[:-2] if len(f) > 2 and f.endswith(b'.0') else f
            for f in _run_lines(col.reshape(-1, 1))]


def csv_lines(values: np.ndarray, *, integer: int = -1, text_at: int = -1,
              texts: Sequence[bytes] = (), codes: Optional[Sequence[int] | np.ndarray] = None,
              as_array: bool = False, lead: Optional[Sequence[bytes]] = None) -> Any:
    """
    Format the rows of a float array as comma-separated lines.

    Parameters
    ----------
    values : ndarray, shape (k, m)
        The numbers, ``m >= 1``.
    integer : int
        A column of integral values, written without a fractional part (``6``, not
        ``6.0``); -1 for none.
    text_at : int
        Put a text field in before numeric column ``text_at`` (``m``: after the last);
        -1 for none.
    texts : sequence of bytes
        The texts that field takes (ASCII, without commas or newlines).
    codes : sequence of int, length k
        Which of ``texts`` each row has.
    as_array : bool
        Return the text as a uint8 array (a view of it, for a binary file's ``write``)
        rather than as ``bytes``.
    lead : sequence of bytes, length k, optional
        Text written at the start of each row, before a comma (fields formatted by the
        caller, such as exact times).

    Returns
    -------
    bytes or ndarray of uint8
        One line per row, each ending with a newline: every number as the shortest
        decimal text that reads back as the same double, or ``nan``, ``inf``, ``-inf``.
    """
    M = np.ascontiguousarray(values, dtype=np.float64)
    if M.ndim != 2 or M.shape[1] == 0:
        raise ValueError('csv_lines: values must be 2-D with at least one column')
    k, m = M.shape
    if k == 0:
        return np.zeros(0, np.uint8) if as_array else b''
    if not -1 <= integer < m:
        raise ValueError(f'csv_lines: no integer column {integer}')
    if text_at >= 0:
        if text_at > m or codes is None or len(codes) != k or not texts:
            raise ValueError('csv_lines: a text field needs its place, texts and a code '
                             'per row')
        for t in texts:
            if b',' in t or b'\n' in t:
                raise ValueError(f'csv_lines: text {t!r} needs quoting')
        rows = np.asarray(codes, np.int64)
        if rows.min() < 0 or rows.max() >= len(texts):
            raise ValueError('csv_lines: text code out of range')
    # the runs of columns between the places that need work, each as lines of text
    cuts = {0, m}
    if integer >= 0:
        cuts |= {integer, integer + 1}
    if text_at >= 0:
        cuts.add(text_at)
        text = [texts[c] for c in rows.tolist()]
    edges = sorted(cuts)
    parts: list[list[bytes]] = []
    for a, b in zip(edges, edges[1:]):
        if a == text_at:
            parts.append(text)
        parts.append(_integer_lines(M[:, a]) if a == integer else _run_lines(M[:, a:b]))
    if text_at == m:
        parts.append(text)
    if lead is not None:
        if len(lead) != k:
            raise ValueError('csv_lines: one lead text per row is needed')
        parts.insert(0, list(lead))
    lines = parts[0] if len(parts) == 1 else [b','.join(p) for p in zip(*parts)]
    out = b'\n'.join(lines) + b'\n'
    return np.frombuffer(out, np.uint8) if as_array else out
