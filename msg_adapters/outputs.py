# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Core records and diagnostics to output messages (ICD section 5 and the README).

Messages are built by keyword construction from a *type map* (full type name to
class), so the same code builds rclpy messages (live node) and rosbags dataclasses
(offline ``estimates.mcap``). Numeric arrays are passed as float64 numpy arrays, which
both accept. Diagnostic levels are taken from the class's own ``OK``/``WARN``/``ERROR``
constants: ``bytes`` for rclpy (an int there is silently serialised as garbage), ``int``
for rosbags (which refuses ``bytes``).

Topics, all stamped with the record's estimate time ``record.t``:

==================================  ==============================  ==========================
topic                               type                            content
==================================  ==============================  ==========================
``/kew/estimate/cg``                geometry_msgs/PointStamped      x_cg, y_cg, z_cg (the
                                                                    configured z_cg when not
                                                                    estimated), frame kew_body
``/kew/estimate/misalignment/dvtN`` geometry_msgs/Vector3Stamped    x = dthetaN (1, 3) or
                                                                    dpsiN (2, 4), y = dphiN,
                                                                    z = 0; per estimated N
``/kew/estimate/state``             sensor_msgs/JointState          name = state names,
                                                                    position = value,
                                                                    velocity = 1-sigma
``/kew/estimate/covariance``        std_msgs/Float64MultiArray      row-major n x n; dims
                                                                    ``rows:<names>``, ``cols``
``/kew/estimate/rates``             geometry_msgs/Vector3Stamped    p, q, r (rad/s), kew_body
``/kew/estimate/innovation``        sensor_msgs/JointState          name = p,q,r,fx,fy,fz;
                                                                    position = z - h(x);
                                                                    velocity = sqrt(diag S),
                                                                    NaN for rows not used
``/diagnostics``                    diagnostic_msgs/DiagnosticArray one ``kew_estimator:
                                                                    filter`` status (1 Hz)
==================================  ==============================  ==========================
"""
from __future__ import annotations

import importlib
from typing import Any, Iterable, Mapping, Optional, Sequence

import numpy as np

from kew_estimator.core.params import IN_PLANE, ROLL_PLANE
# the ICD's names, re-exported for the writers and the node
from kew_estimator.icd import BODY_FRAME, TOPIC_CG, TOPIC_COVARIANCE, TOPIC_DIAGNOSTICS  # noqa: F401
from kew_estimator.icd import MEASUREMENT_NAMES as INNOVATION_NAMES
from kew_estimator.icd import T_F64_ARRAY, T_JOINT_STATE
from kew_estimator.icd import TOPIC_INNOVATION, TOPIC_MISALIGNMENT, TOPIC_RATES
from kew_estimator.icd import TOPIC_STATE, TOPIC_TORQUE

from .stamps import ns_to_sec_nanosec, sec_to_ns

T_TIME = 'builtin_interfaces/msg/Time'
T_HEADER = 'std_msgs/msg/Header'
T_POINT = 'geometry_msgs/msg/Point'
T_POINT_STAMPED = 'geometry_msgs/msg/PointStamped'
T_VECTOR3 = 'geometry_msgs/msg/Vector3'
T_VECTOR3_STAMPED = 'geometry_msgs/msg/Vector3Stamped'
T_LAYOUT = 'std_msgs/msg/MultiArrayLayout'
T_DIM = 'std_msgs/msg/MultiArrayDimension'
T_DIAG_ARRAY = 'diagnostic_msgs/msg/DiagnosticArray'
T_DIAG_STATUS = 'diagnostic_msgs/msg/DiagnosticStatus'
T_KEY_VALUE = 'diagnostic_msgs/msg/KeyValue'

#: Every type the output builders construct.
OUTPUT_TYPES = (T_TIME, T_HEADER, T_POINT, T_POINT_STAMPED, T_VECTOR3, T_VECTOR3_STAMPED,
                T_JOINT_STATE, T_F64_ARRAY, T_LAYOUT, T_DIM, T_DIAG_ARRAY, T_DIAG_STATUS,
                T_KEY_VALUE)
_EMPTY = np.empty(0)


def import_types(names: Iterable[str] = OUTPUT_TYPES) -> dict[str, type]:
    """
    Build a type map from the installed ROS 2 Python message packages (live node).

    Parameters
    ----------
    names : iterable of str
        Full type names such as ``geometry_msgs/msg/PointStamped``.

    Returns
    -------
    dict
        Type name to the generated message class.
    """
    out = {}
    for name in names:
        pkg, sub, cls = name.split('/')
        out[name] = getattr(importlib.import_module(f'{pkg}.{sub}'), cls)
    return out


class EstimateMessages:
    """
    Build the per-record estimate messages; the per-record constant work is done once.

    Parameters
    ----------
    params : kew_estimator.core.params.Params
        Determines the state layout and the estimated thrusters.
    types : Mapping
        Type name to class (rosbags ``typestore.types`` or :func:`import_types`).
    state_names : sequence of str, optional
        The estimator's state order; ``params.state_names`` by default.
    epoch_ns : int
        Flight epoch, ns: records' times are seconds from it, stamps are ns.
    """

    def __init__(self, params: Any, types: Mapping[str, type],
                 state_names: Optional[Sequence[str]] = None, epoch_ns: int = 0) -> None:
        self.types = types
        self.epoch_ns = int(epoch_ns)
        names = tuple(state_names if state_names is not None else params.state_names)
        self.state_names = names
        idx = {n: i for i, n in enumerate(names)}
        # rate-only mode has no c.g. states: its disturbance torques take their place
        self._i_cg = (idx['x_cg'], idx['y_cg'], idx.get('z_cg')) if 'x_cg' in idx else None
        rate_only = any(s.startswith('torque_') for s in names)
        self._torque = [(TOPIC_TORQUE.format(n),
                         [idx.get(f'torque_{a}_dvt{n}') for a in ('x', 'y', 'z')])
                        for n in params.estimate.divert_thrusters if rate_only]
        self._z_cg = float(params.vehicle.z_cg)
        self._i_rates = (idx['p'], idx['q'], idx['r'])
        self._mis = [(TOPIC_MISALIGNMENT.format(n), idx[IN_PLANE[n]], idx[ROLL_PLANE[n]])
                     for n in params.estimate.divert_thrusters
                     if IN_PLANE[n] in idx and ROLL_PLANE[n] in idx]
        n = len(names)
        self._n = n
        self._Time = types[T_TIME]
        self._Header = types[T_HEADER]
        self._Point = types[T_POINT]
        self._PointStamped = types[T_POINT_STAMPED]
        self._Vector3 = types[T_VECTOR3]
        self._Vector3Stamped = types[T_VECTOR3_STAMPED]
        self._JointState = types[T_JOINT_STATE]
        self._F64 = types[T_F64_ARRAY]
        dim = types[T_DIM]
        self._dims = [dim(label='rows:' + ','.join(names), size=n, stride=n * n),
                      dim(label='cols', size=n, stride=n)]
        self._Layout = types[T_LAYOUT]
        self._names = list(names)
        self._innov_names = list(INNOVATION_NAMES)

    def topics(self) -> list[tuple[str, str]]:
        """Return ``(topic, type name)`` of every estimate topic, in build order."""
        out = [(TOPIC_CG, T_POINT_STAMPED)] if self._i_cg is not None else []
        out += [(t, T_VECTOR3_STAMPED) for t, _, _ in self._mis]
        out += [(t, T_VECTOR3_STAMPED) for t, _ in self._torque]
        out += [(TOPIC_STATE, T_JOINT_STATE), (TOPIC_COVARIANCE, T_F64_ARRAY),
                (TOPIC_RATES, T_VECTOR3_STAMPED), (TOPIC_INNOVATION, T_JOINT_STATE)]
        return out

    def header(self, t: float) -> Any:
        """Return a ``std_msgs/Header`` stamped ``t`` (s from the epoch), frame ``kew_body``."""
        sec, nanosec = ns_to_sec_nanosec(sec_to_ns(t, self.epoch_ns))
        return self._Header(stamp=self._Time(sec=sec, nanosec=nanosec), frame_id=BODY_FRAME)

    def build(self, record: Any) -> list[tuple[str, Any]]:
        """
        Return ``(topic, message)`` for every estimate topic of one record.

        Parameters
        ----------
        record : kew_estimator.core.events.Record
            The estimator's output for one IRU sample.

        Returns
        -------
        list of (str, message)
            In the order of :meth:`topics`.
        """
        h = self.header(record.t)
        x = np.asarray(record.x, dtype=np.float64)
        xl = x.tolist()
        P = np.asarray(record.P, dtype=np.float64)
        with np.errstate(invalid='ignore'):
            sigma = np.sqrt(np.diagonal(P))
            s_sig = np.sqrt(np.diagonal(np.asarray(record.S, dtype=np.float64)))
        V3 = self._Vector3
        V3S = self._Vector3Stamped
        out = []
        if self._i_cg is not None:
            ix, iy, iz = self._i_cg
            out.append((TOPIC_CG, self._PointStamped(
                header=h, point=self._Point(x=xl[ix], y=xl[iy],
                                            z=self._z_cg if iz is None else xl[iz]))))
        for topic, i_a, i_b in self._mis:
            out.append((topic, V3S(header=h, vector=V3(x=xl[i_a], y=xl[i_b], z=0.0))))
        for topic, ijk in self._torque:
            tx, ty, tz = (0.0 if i is None else xl[i] for i in ijk)
            out.append((topic, V3S(header=h, vector=V3(x=tx, y=ty, z=tz))))
        ip, iq, ir = self._i_rates
        JS = self._JointState
        out.append((TOPIC_STATE, JS(header=h, name=self._names, position=x, velocity=sigma,
                                    effort=_EMPTY)))
        out.append((TOPIC_COVARIANCE, self._F64(
            layout=self._Layout(dim=self._dims, data_offset=0), data=P.reshape(-1))))
        out.append((TOPIC_RATES, V3S(header=h, vector=V3(x=xl[ip], y=xl[iq], z=xl[ir]))))
        out.append((TOPIC_INNOVATION, JS(
            header=h, name=self._innov_names,
            position=np.asarray(record.innovation, dtype=np.float64), velocity=s_sig,
            effort=_EMPTY)))
        return out


def record_to_messages(record: Any, params: Any, types: Mapping[str, type]
                       ) -> list[tuple[str, Any]]:
    """
    Return ``(topic, message)`` for every estimate topic of one record.

    Convenience wrapper of :class:`EstimateMessages`; keep one of those for a stream.

    Parameters
    ----------
    record : kew_estimator.core.events.Record
        The estimator's output.
    params : kew_estimator.core.params.Params
        The parameters the estimator ran with.
    types : Mapping
        Type name to class.

    Returns
    -------
    list of (str, message)
        See :meth:`EstimateMessages.build`.
    """
    return EstimateMessages(params, types).build(record)


def diagnostics_to_msg(statuses: Iterable[Any], t: float, types: Mapping[str, type],
                       epoch_ns: int = 0) -> Any:
    """
    Build a ``diagnostic_msgs/msg/DiagnosticArray``.

    Parameters
    ----------
    statuses : iterable
        Objects with ``level`` (0 OK, 1 WARN, 2 ERROR, 3 STALE), ``name``, ``message``,
        ``hardware_id`` and ``values`` (sequence of (key, value) strings), such as
        :class:`kew_estimator.core.diagnostics.Status`.
    t : float
        Stamp, s from ``epoch_ns``.
    types : Mapping
        Type name to class.
    epoch_ns : int
        Flight epoch, ns.

    Returns
    -------
    object
        The message.
    """
    DS = types[T_DIAG_STATUS]
    KV = types[T_KEY_VALUE]
    levels = (DS.OK, DS.WARN, DS.ERROR, DS.STALE)
    sec, nanosec = ns_to_sec_nanosec(sec_to_ns(t, epoch_ns))
    header = types[T_HEADER](stamp=types[T_TIME](sec=sec, nanosec=nanosec), frame_id='')
    status = [DS(level=levels[int(s.level)], name=str(s.name), message=str(s.message),
                 hardware_id=str(s.hardware_id),
                 values=[KV(key=str(k), value=str(v)) for k, v in s.values])
              for s in statuses]
    return types[T_DIAG_ARRAY](header=header, status=status)
