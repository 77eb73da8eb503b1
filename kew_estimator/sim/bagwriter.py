# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Output of a simulated flight: ICD bags, truth files and core events.

``write_bag`` writes a rosbag2 directory (``metadata.yaml`` + one ``.mcap``) holding
``/kew/iru`` (``sensor_msgs/msg/Imu``) and ``/kew/valve_cmd``
(``sensor_msgs/msg/JointState``) as ICD section 5 specifies. Messages are written in
arrival order: the bag log time is the stamp plus the simulated delivery latency, so
with latency the log order differs from the stamp order, as on the range.

``write_truth`` writes ``<bag>.truth.json`` (true ICD states, thrust factors, options,
seed, final mass) and ``<bag>.truth.npz`` (compressed truth time histories).
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Union

import numpy as np

from kew_estimator.core.events import IruSample, ValveCommand
from kew_estimator.sim.flight import SimResult

from kew_estimator.icd import IRU_FRAME, TOPIC_IRU as IRU_TOPIC
from kew_estimator.icd import TOPIC_VALVE as VALVE_TOPIC
_NS = 1_000_000_000


def _typestore():
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


def _imu(ts, rec) -> object:
    Imu = ts.types['sensor_msgs/msg/Imu']
    Header = ts.types['std_msgs/msg/Header']
    Time = ts.types['builtin_interfaces/msg/Time']
    Quaternion = ts.types['geometry_msgs/msg/Quaternion']
    Vector3 = ts.types['geometry_msgs/msg/Vector3']
    oc = np.zeros(9)
    oc[0] = -1.0
    gv = np.zeros(9)
    gv[[0, 4, 8]] = rec.gyro_var
    av = np.zeros(9)
    av[[0, 4, 8]] = rec.accel_var
    sec, nsec = divmod(rec.stamp_ns, _NS)
    return Imu(header=Header(stamp=Time(sec=int(sec), nanosec=int(nsec)), frame_id=IRU_FRAME),
               orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0), orientation_covariance=oc,
               angular_velocity=Vector3(x=rec.rate[0], y=rec.rate[1], z=rec.rate[2]),
               angular_velocity_covariance=gv,
               linear_acceleration=Vector3(x=rec.accel[0], y=rec.accel[1], z=rec.accel[2]),
               linear_acceleration_covariance=av)


def _joint_state(ts, rec) -> object:
    JointState = ts.types['sensor_msgs/msg/JointState']
    Header = ts.types['std_msgs/msg/Header']
    Time = ts.types['builtin_interfaces/msg/Time']
    sec, nsec = divmod(rec.stamp_ns, _NS)
    return JointState(header=Header(stamp=Time(sec=int(sec), nanosec=int(nsec)), frame_id=''),
                      name=list(rec.names), position=np.asarray(rec.positions, dtype=float),
                      velocity=np.zeros(0), effort=np.zeros(0))


def arrival_order(result: SimResult) -> list[tuple[int, str, object]]:
    """
    All messages as (log time ns, topic, record), in arrival (log-time) order.

    Ties keep stamp order, IRU samples before commands of the same log time.
    """
    items = [(r.log_ns, r.stamp_ns, 0, IRU_TOPIC, r) for r in result.iru]
    items += [(r.log_ns, r.stamp_ns, 1, VALVE_TOPIC, r) for r in result.commands]
    items.sort(key=lambda x: x[:3])
    return [(x[0], x[3], x[4]) for x in items]


def write_bag(result: SimResult, path: Union[str, Path], overwrite: bool = True) -> Path:
    """
    Write the flight's input topics as a rosbag2 (mcap) directory.

    Parameters
    ----------
    result : SimResult
    path : str or Path
        Bag directory to create.
    overwrite : bool
        Replace an existing directory at ``path``.

    Returns
    -------
    Path
        The bag directory.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer

    path = Path(path)
    if path.exists():
        if not overwrite:
            raise FileExistsError(f'{path}: exists')
        shutil.rmtree(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ts = _typestore()
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = {
            IRU_TOPIC: writer.add_connection(IRU_TOPIC, 'sensor_msgs/msg/Imu', typestore=ts),
            VALVE_TOPIC: writer.add_connection(VALVE_TOPIC, 'sensor_msgs/msg/JointState',
                                               typestore=ts),
        }
        for log_ns, topic, rec in arrival_order(result):
            if topic == IRU_TOPIC:
                msg, kind = _imu(ts, rec), 'sensor_msgs/msg/Imu'
            else:
                msg, kind = _joint_state(ts, rec), 'sensor_msgs/msg/JointState'
            writer.write(conns[topic], int(log_ns), ts.serialize_cdr(msg, kind))
    return path


def truth_dict(result: SimResult) -> dict:
    """
    Return the truth file's content.

    Returns
    -------
    dict
        ``states`` (ICD name to true value), ``thrust_factors`` (valve name to factor),
        ``final_mass`` (kg), ``seed``, ``case``, ``options``, ``start_time_ns``,
        ``params_sha256``, ``divert1_duty`` and summary figures of the flight.
    """
    from kew_estimator.core.params import VALVE_NAMES

    from dataclasses import asdict

    from kew_estimator.sim.iru import default_vibration

    opt = result.options
    alt = -result.position[:, 2]
    options = opt.to_dict()
    if opt.vibration and opt.vibration_modes is None:
        # record the modes actually flown, not just 'default'
        options['vibration_modes'] = [asdict(m) for m in default_vibration(result.params)]
    return {
        'case': opt.case,
        'seed': opt.seed,
        'states': result.truth.states(),
        'thrust_factors': dict(zip(VALVE_NAMES, result.truth.thrust_factors)),
        'final_mass': result.final_mass,
        'final_inertia': result.inertia[-1].tolist(),
        'start_time_ns': opt.start_time_ns,
        'duration': opt.duration,
        'iru_samples': len(result.iru),
        'valve_messages': len(result.commands),
        'divert1_duty': result.divert_duty(1),
        'altitude_range': [float(alt.min()), float(alt.max())],
        'params_sha256': result.params.source_sha256,
        'params_path': result.params.source_path,
        'options': options,
    }


def write_truth(result: SimResult, bag_path: Union[str, Path], history: bool = True
                ) -> tuple[Path, Path | None]:
    """
    Write ``<bag>.truth.json`` and, optionally, ``<bag>.truth.npz`` beside the bag.

    Parameters
    ----------
    result : SimResult
    bag_path : str or Path
        The bag directory (``bags/case1`` gives ``bags/case1.truth.json``).
    history : bool
        Also write the compressed truth histories: ``t`` (s from ``start_time_ns``),
        ``rates``, ``attitude``, ``position``, ``velocity``, ``mass``, ``inertia``,
        ``thrust`` at ``options.history_rate``, plus ``iru_stamp``, ``iru_rate``,
        ``iru_accel`` (noise-free IRU outputs) and ``estimate_time`` /
        ``estimate_rates`` (true rates at ``stamp - iru.delay``).

    Returns
    -------
    (Path, Path or None)
    """
    bag_path = Path(bag_path)
    js = bag_path.with_name(bag_path.name + '.truth.json')
    js.write_text(json.dumps(truth_dict(result), indent=2, sort_keys=False) + '\n')
    npz = None
    if history:
        npz = bag_path.with_name(bag_path.name + '.truth.npz')
        hist = result.history()
        t_est = result.iru_true['t'] - result.params.iru.delay
        est_rates = np.stack([np.interp(t_est, result.t, result.rates[:, i]) for i in range(3)],
                             axis=1)
        hist.update(iru_stamp=result.start_time_ns / _NS + result.iru_true['t'],
                    iru_rate=result.iru_true['rate'], iru_accel=result.iru_true['accel'],
                    estimate_time=result.start_time_ns / _NS + t_est,
                    estimate_rates=est_rates)
        hist.pop('stamp')
        exact = ('t', 'iru_stamp', 'estimate_time')
        with open(npz, 'wb') as fh:
            # float32 keeps the overlays' resolution and halves the file; times stay exact
            arrays = {k: np.asarray(v, dtype=np.float64 if k in exact else np.float32)
                      for k, v in hist.items()}
            np.savez_compressed(fh, **arrays)
    return js, npz


def to_events(result: SimResult, relative: bool = False, order: str = 'arrival'
              ) -> list[Union[IruSample, ValveCommand]]:
    """
    Return the flight's messages as the core's event types, without a bag.

    Parameters
    ----------
    result : SimResult
    relative : bool
        Times in s from the simulation start instead of absolute (epoch) s.
    order : str
        ``arrival`` (log-time order, as a bag or a subscriber delivers them) or
        ``stamp``.

    Returns
    -------
    list of IruSample and ValveCommand
        ``receipt`` carries the arrival (log) time on the same clock.
    """
    if order not in ('arrival', 'stamp'):
        raise ValueError(f"order: expected 'arrival' or 'stamp', got {order!r}")
    base = result.start_time_ns if relative else 0

    def sec(ns: int) -> float:
        # integer subtraction first keeps the float64 stamps exact to the ns grid
        return (ns - base) / _NS

    events = []
    for log_ns, topic, rec in arrival_order(result):
        if topic == IRU_TOPIC:
            diag = any(rec.gyro_var) or any(rec.accel_var)
            events.append(IruSample(
                t=sec(rec.stamp_ns), rate=rec.rate, accel=rec.accel,
                gyro_var=rec.gyro_var if diag else None,
                accel_var=rec.accel_var if diag else None, receipt=sec(log_ns)))
        else:
            events.append(ValveCommand(t=sec(rec.stamp_ns),
                                       commands=tuple(zip(rec.names, rec.positions)),
                                       receipt=sec(log_ns)))
    if order == 'stamp':
        events.sort(key=lambda e: (e.t, isinstance(e, ValveCommand)))
    return events
