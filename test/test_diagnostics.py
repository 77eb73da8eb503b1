# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
The levels of the ``kew_estimator: filter`` status (issue 21).

WARN is for what the crew must act on: a long freeze, no valve data, an optimistic
filter (NIS above its band), a filter that was lost and restarted. A conservative σ
(NIS below its band) is information on an OK status. The shipped flights, reduced
offline through the same status function the node uses, raise no WARN.
"""
from __future__ import annotations

import json
import math
from collections import Counter
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from kew_estimator.core import diagnostics as diag

REPO = Path(__file__).resolve().parents[1]
NAMES = ('p', 'q', 'r', 'x_cg', 'y_cg', 'dtheta1', 'dphi1')


def fake(mode: str = 'active', t: float = 100.0, resets: Any = (), switches: Any = ()
         ) -> tuple[Any, Any]:
    """An estimator (its stats and names) and a record, as filter_status reads them."""
    stats = SimpleNamespace(rejected=Counter(), valve_rejected=Counter(),
                            switches=list(switches), mode_time={'active': 1.0},
                            processed=100, resets=list(resets))
    est = SimpleNamespace(stats=stats, state_names=NAMES)
    n = len(NAMES)
    record = SimpleNamespace(x=np.zeros(n), P=np.eye(n) * 1e-6, mode=mode, t=t, nis=6.0,
                             nis_dof=6, mass=100.0)
    return est, record


def nis_at(mean: float) -> diag.NisMonitor:
    """A warmed-up NIS monitor whose mean per dof is ``mean``."""
    m = diag.NisMonitor(span=10)
    for _ in range(20):
        m.update(SimpleNamespace(nis=6.0 * mean, nis_dof=6))
    assert m.mean == pytest.approx(mean)
    return m


def test_conservative_sigma_is_information_not_a_warning() -> None:
    """NIS/dof persistently 0.21 (the default σ is conservative): OK, and said."""
    est, rec = fake()
    st = diag.filter_status(est, rec, nis_monitor=nis_at(0.21), valve_seen=True)
    assert st.level == diag.OK
    assert st.message == ('estimating c.g. and misalignments; σ conservative '
                          '(NIS/dof 0.21, below 0.25)')
    values = dict(st.values)
    assert float(values['nis_mean_per_dof']) == pytest.approx(0.21)


def test_consistent_filter_is_ok_without_remark() -> None:
    est, rec = fake()
    st = diag.filter_status(est, rec, nis_monitor=nis_at(1.0), valve_seen=True)
    assert (st.level, st.message) == (diag.OK, 'estimating c.g. and misalignments')


def test_optimistic_filter_warns() -> None:
    """NIS above its band: the σ understate the errors, a go/no-go on them is not safe."""
    est, rec = fake()
    mon = nis_at(6.0)
    assert mon.above and mon.out_of_band and not mon.below
    st = diag.filter_status(est, rec, nis_monitor=mon, valve_seen=True)
    assert st.level == diag.WARN
    assert 'NIS/dof persistently 6, above 4: σ optimistic' in st.message


def test_nis_not_judged_before_warm_up() -> None:
    m = diag.NisMonitor(span=100)
    m.update(SimpleNamespace(nis=0.0, nis_dof=6))
    assert not (m.above or m.below or m.out_of_band)
    est, rec = fake()
    assert diag.filter_status(est, rec, nis_monitor=m).level == diag.OK


def test_no_valve_data_warns() -> None:
    """A valve topic gone: only rates can be estimated, the crew must know."""
    est, rec = fake(mode='off')
    st = diag.filter_status(est, rec, valve_seen=False)
    assert st.level == diag.WARN and st.message.endswith('; no valve data')


def test_long_freeze_warns_a_short_one_does_not() -> None:
    est, rec = fake(mode='frozen', t=100.0, switches=[(99.0, 'freeze')])
    assert diag.filter_status(est, rec).level == diag.OK
    est, rec = fake(mode='frozen', t=100.0, switches=[(97.0, 'freeze')])
    st = diag.filter_status(est, rec)
    assert st.level == diag.WARN and 'frozen for 3.0 s' in st.message


@pytest.mark.parametrize('reason,warns', [('gated_run', True), ('non_finite_state', True),
                                          ('gap', False), ('clock_jump', False)])
def test_lost_filter_warns_for_a_while(reason: str, warns: bool) -> None:
    """A run of gated samples restarted the filter: WARN for RESET_WARN_S, then OK."""
    est, rec = fake(t=100.0, resets=[(97.5, reason)])
    st = diag.filter_status(est, rec, valve_seen=True)
    assert st.level == (diag.WARN if warns else diag.OK), st.message
    if warns:
        assert f'filter restarted 2.5 s ago ({reason})' in st.message
    est, rec = fake(t=97.5 + diag.RESET_WARN_S + 0.1, resets=[(97.5, reason)])
    assert diag.filter_status(est, rec, valve_seen=True).level == diag.OK


def test_errors_stay_errors() -> None:
    est, _ = fake()
    assert diag.filter_status(est, None).level == diag.ERROR
    est, rec = fake()
    rec.x[3] = math.nan
    st = diag.filter_status(est, rec, nis_monitor=nis_at(0.2), valve_seen=False)
    assert st.level == diag.ERROR and st.message == 'estimate or covariance not finite'


def test_caller_warnings_raise_the_level() -> None:
    est, rec = fake()
    st = diag.filter_status(est, rec, nis_monitor=nis_at(0.2),
                            warnings=['no valve command on /kew/valve_cmd for 2.0 s'])
    assert st.level == diag.WARN
    assert 'σ conservative' in st.message and 'no valve command' in st.message


def _statuses(out: Path) -> list[tuple[int, str]]:
    """(level, message) of every kew_estimator: filter status in the reduction's MCAP."""
    from rosbags.highlevel import AnyReader

    found = []
    with AnyReader([out / 'estimates.mcap']) as reader:
        conns = [c for c in reader.connections if c.topic == '/diagnostics']
        for c, _, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, c.msgtype)
            for s in msg.status:
                if s.name == diag.STATUS_NAME:
                    level = s.level if isinstance(s.level, int) else s.level[0]
                    found.append((int(level), s.message))
    return found


@pytest.mark.slow
@pytest.mark.parametrize('case', ['case1', 'case2', 'case3'])
def test_shipped_flights_raise_no_warning(tmp_path: Path, case: str) -> None:
    """Each shipped flight, reduced with the reference parameters: OK all flight."""
    from kew_estimator.apps.reduce import main as reduce_main

    bag = REPO / 'bags' / case
    out = tmp_path / case
    assert reduce_main([str(bag), '--params', str(REPO / 'config' / 'reference.yaml'),
                        '--out', str(out), '--quiet']) == 0
    statuses = _statuses(out)
    assert len(statuses) >= 10
    assert [s for s in statuses if s[0] != diag.OK] == []
    final = json.loads((out / 'summary.json').read_text())['diagnostics']
    assert final['level'] == diag.OK


def _copy_cut(bag: Path, path: Path, topic: str, after: float) -> Path:
    """Write a bag's messages to one MCAP file, those of ``topic`` only up to ``after`` s."""
    from mcap.writer import CompressionType, Writer
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import get_typestore, Stores

    ts = get_typestore(Stores.ROS2_JAZZY)
    with AnyReader([bag]) as reader, path.open('wb') as fh:
        w = Writer(fh, compression=CompressionType.NONE)
        w.start(profile='ros2', library='test')
        channels = {}
        for c in reader.connections:
            text = ts.generate_msgdef(c.msgtype, ros_version=2)[0]
            sid = w.register_schema(name=c.msgtype, encoding='ros2msg', data=text.encode())
            channels[c.topic] = w.register_channel(topic=c.topic, message_encoding='cdr',
                                                   schema_id=sid)
        cut = reader.start_time + int(after * 1e9)
        for c, t, raw in reader.messages():
            if c.topic != topic or t <= cut:
                w.add_message(channels[c.topic], log_time=t, data=bytes(raw), publish_time=t)
        w.finish()
    return path


@pytest.mark.slow
def test_flight_whose_valve_topic_goes_warns(tmp_path: Path) -> None:
    """
    A real fault still warns: case 3 whose valve commands stop after 3 s.

    The divert thrusters keep firing while the valve model says they are off: the
    innovations outgrow their σ (NIS above its band) and runs of gated samples restart
    the filter; both warn.
    """
    from kew_estimator.apps.reduce import main as reduce_main

    bag = _copy_cut(REPO / 'bags' / 'case3', tmp_path / 'cut.mcap', '/kew/valve_cmd', 3.0)
    out = tmp_path / 'out'
    assert reduce_main([str(bag), '--params', str(REPO / 'config' / 'reference.yaml'),
                        '--out', str(out), '--quiet']) == 0
    statuses = _statuses(out)
    warned = [m for level, m in statuses if level == diag.WARN]
    assert warned, statuses
    assert all(level == diag.OK for level, _ in statuses[:3]), statuses
    assert any('(gated_run)' in m for m in warned), warned
    assert any('σ optimistic' in m for m in warned), warned
