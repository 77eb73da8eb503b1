# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""The process's rosbags type store for ROS 2 Jazzy, made once and shared."""
from __future__ import annotations

from typing import Any

_JAZZY: list[Any] = []


def jazzy_typestore() -> Any:
    """
    Return the process's ROS 2 Jazzy type store (made on first use).

    A type store compiles the (de)serialisers of a type the first time it is used
    (several ms per type), so the bag reader, the output writers and every reduction
    in one process share this one. Nothing registers types in it.

    Returns
    -------
    rosbags.typesys.store.Typestore
        ``get_typestore(Stores.ROS2_JAZZY)``.
    """
    if not _JAZZY:
        from rosbags.typesys import Stores, get_typestore

        _JAZZY.append(get_typestore(Stores.ROS2_JAZZY))
    return _JAZZY[0]
