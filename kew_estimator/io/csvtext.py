# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
CSV lines of a block of numbers, each as the shortest text that reads back as itself.

``orjson`` writes a whole float64 array as JSON in one call, every finite double as its
shortest round-trip decimal text (``repr``'s digits; ``1e-05`` is written ``0.00001``)
and NaN and the infinities as ``null``. :func:`csv_lines` turns that ``[[a,b],[c,d]]``
into the lines ``a,b`` and ``c,d``: the commas are found at once (``numpy``), and a
compiled pass (:func:`_lines`) copies each line's run of numbers with one ``memcpy``,
puts a text field in at its place (``estimates.csv``'s ``mode``), drops the ``.0`` of
an integer column (``nis_dof``), and writes ``nan``, ``inf`` or ``-inf`` for a ``null``
from the number itself. A 256-row block of ``estimates.csv`` costs ~2.2 us a row this
way, against ~3.6 us for an ``orjson`` call and a ``%`` format per row.
"""
from __future__ import annotations

from typing import Any, Optional, Sequence

import numpy as np
import orjson

from kew_estimator.core._jit import ENABLED, jit

_NUMPY = orjson.OPT_SERIALIZE_NUMPY
_COMMA, _NL, _DOT, _ZERO, _N = 44, 10, 46, 48, 110
_NAN = np.frombuffer(b'nan', np.uint8).copy()
_INF = np.frombuffer(b'-inf', np.uint8).copy()


def csv_lines(values: np.ndarray, *, integer: int = -1, text_at: int = -1,
              texts: Sequence[bytes] = (), codes: Optional[Sequence[int]] = None,
              as_array: bool = False) -> Any:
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
        Return the text as a uint8 array (a view of the buffer it was written in, for a
        binary file's ``write``) rather than copied into ``bytes``.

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
        width = max(len(t) for t in texts)
        table = np.zeros((len(texts), max(width, 1)), np.uint8)
        lengths = np.zeros(len(texts), np.int64)
        for i, t in enumerate(texts):
            if b',' in t or b'\n' in t:
                raise ValueError(f'csv_lines: text {t!r} needs quoting')
            table[i, :len(t)] = np.frombuffer(t, np.uint8)
            lengths[i] = len(t)
        rows = np.asarray(codes, np.int64)
        if rows.min() < 0 or rows.max() >= len(texts):
            raise ValueError('csv_lines: text code out of range')
    else:
        width, table, lengths = 0, np.zeros((1, 1), np.uint8), np.zeros(1, np.int64)
        rows = np.zeros(k, np.int64)
    raw = np.frombuffer(orjson.dumps(M, option=_NUMPY), np.uint8)
    commas = np.flatnonzero(raw == _COMMA)
    finite = np.isfinite(M).all(axis=1)
    out = np.empty(raw.size + k * (width + 2), np.uint8)
    size = _lines(raw, commas, M, finite, int(text_at), int(integer), table, lengths, rows,
                  out)
    return out[:size] if as_array else out[:size].tobytes()


if ENABLED:
    from numba import types
    from numba.core import cgutils
    from numba.extending import intrinsic

    @intrinsic
    def _move(typingctx: Any, dst: Any, o: Any, src: Any, a: Any, n: Any) -> Any:
        """``dst[o:o + n] = src[a:a + n]`` of two uint8 arrays as one ``memcpy``."""
        sig = types.void(dst, o, src, a, n)

        def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
            d, oo, s, aa, nn = args
            dp = builder.gep(context.make_array(signature.args[0])(context, builder, d).data,
                             [oo])
            sp = builder.gep(context.make_array(signature.args[2])(context, builder, s).data,
                             [aa])
            cgutils.raw_memcpy(builder, dp, sp, nn, 1)
            return context.get_dummy_value()

        return sig, codegen
else:
    def _move(dst: np.ndarray, o: int, src: np.ndarray, a: int, n: int) -> None:
        """``dst[o:o + n] = src[a:a + n]``."""
        dst[o:o + n] = src[a:a + n]


@jit
def _text(out: np.ndarray, o: int, table: np.ndarray, n: int, c: int) -> int:
    """Write text ``c`` of ``table`` (``n`` bytes) at ``out[o:]``; return the end."""
    for b in range(n):
        out[o + b] = table[c, b]
    return o + n


@jit
def _lines(raw: np.ndarray, commas: np.ndarray, M: np.ndarray, finite: np.ndarray, at: int,
           dof: int, table: np.ndarray, lengths: np.ndarray, rows: np.ndarray,
           out: np.ndarray) -> int:
    """
    Rewrite ``orjson``'s ``[[..],[..]]`` of ``M`` as CSV lines into ``out``.

    ``commas`` are the positions of every comma of ``raw``: ``m - 1`` inside each row
    and one between rows, so the field boundaries follow from their indices. A row
    whose numbers are all finite is copied in runs between the columns that need work
    (the text's place, the integer column); the others field by field.

    Returns the number of bytes written.
    """
    k, m = M.shape
    o = 0
    for i in range(k):
        base = i * m
        rs = 2 if i == 0 else commas[base - 1] + 2           # past ',[' (or '[[')
        re = commas[base + m - 1] - 1 if i < k - 1 else raw.size - 2   # at ']'
        j = 0
        while j < m:
            if j == at:
                o = _text(out, o, table, lengths[rows[i]], rows[i])
                out[o] = _COMMA
                o += 1
            e = j + 1                       # fields j .. e - 1 in one run
            if finite[i] and j != dof:
                e = m
                if j < at < e:
                    e = at
                if j < dof < e:
                    e = dof
            fs = rs if j == 0 else commas[base + j - 1] + 1
            fe = re if e == m else commas[base + e - 1]
            if e == j + 1 and raw[fs] == _N:            # null: NaN or an infinity
                v = M[i, j]
                if v != v:
                    for b in range(3):
                        out[o] = _NAN[b]
                        o += 1
                else:
                    for b in range(0 if v < 0.0 else 1, 4):
                        out[o] = _INF[b]
                        o += 1
            else:
                if j == dof and fe - fs > 2 and raw[fe - 2] == _DOT and raw[fe - 1] == _ZERO:
                    fe -= 2
                _move(out, o, raw, fs, fe - fs)
                o += fe - fs
            if e < m:
                out[o] = _COMMA
                o += 1
            j = e
        if at == m:
            out[o] = _COMMA
            o = _text(out, o + 1, table, lengths[rows[i]], rows[i])
        out[o] = _NL
        o += 1
    return o
