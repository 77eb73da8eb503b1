# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
CRC-32 of MCAP chunks and summaries (zlib's checksum), from ISA-L when it is installed.

``isal.isal_zlib.crc32`` computes the same checksum as :func:`zlib.crc32`, with the same
arguments, an order of magnitude faster (a 1-MB chunk: ~0.02 ms against ~0.25 ms); a
reduction checksums every byte it reads and writes. Without ``isal`` (it is not a ROS
package), zlib's is used.
"""
from __future__ import annotations

try:
    from isal.isal_zlib import crc32
except ImportError:                     # pragma: no cover - isal is a pinned dependency
    from zlib import crc32

__all__ = ['crc32']
