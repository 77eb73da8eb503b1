# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""Parameter-file reading: numbers as ROS 2 reads them, refusals that name the key."""
from pathlib import Path

import pytest

from kew_estimator.core.params import load_params, ParamError, yaml_load

ROOT = Path(__file__).resolve().parents[1]


def test_exponent_without_dot_is_a_number_as_in_ros():
    doc = yaml_load('a: 1e-5\nb: -2E+3\nc: .5e-2\nd: "1e-5"\ne: 3\nf: 0.25\n')
    assert doc == {'a': 1e-5, 'b': -2000.0, 'c': 0.005, 'd': '1e-5', 'e': 3, 'f': 0.25}


def _with_filter(tmp_path: Path, lines: str) -> Path:
    text = (ROOT / 'config' / 'reference.yaml').read_text()
    path = tmp_path / 'p.yaml'
    path.write_text(text.rstrip('\n') + '\n    filter:\n' + lines)
    return path


def test_filter_keys_in_exponent_form_are_accepted(tmp_path):
    params = load_params(_with_filter(tmp_path, '      cg_process_noise: 1e-5\n'
                                                '      iru_lag: delay\n'))
    assert params.filter.cg_process_noise == 1e-5
    assert params.filter.iru_lag == 'delay'


def test_reference_file_states_every_filter_default():
    """config/reference.yaml shows the whole filter section, at the code's defaults."""
    from dataclasses import fields

    from kew_estimator.core.params import FilterParams

    doc = yaml_load((ROOT / 'config' / 'reference.yaml').read_bytes())
    shown = doc['kew_estimator']['ros__parameters']['filter']
    assert set(shown) == {f.name for f in fields(FilterParams)}
    assert load_params(ROOT / 'config' / 'reference.yaml').filter == FilterParams()


def _with_estimate(tmp_path: Path, line: str) -> Path:
    text = (ROOT / 'config' / 'reference.yaml').read_text()
    old = '    estimate:\n'
    assert old in text
    path = tmp_path / 'p.yaml'
    path.write_text(text.replace(old, old + '      ' + line + '\n'))
    return path


def test_valve_lists_of_the_estimate_section(tmp_path):
    params = load_params(_with_estimate(tmp_path, 'iru_flex: [dvt1, dvt1]'))
    assert params.estimate.iru_flex == ('dvt1',)
    assert params.flex_names == ('flex_dvt1_x', 'flex_dvt1_y', 'flex_dvt1_z',
                                 'flexv_dvt1_x', 'flexv_dvt1_y', 'flexv_dvt1_z')
    assert params.state_names[-6:] == params.flex_names
    assert 'flex_dvt1_y' not in params.parameter_names
    # what a ROS 2 parameter override makes of an empty list
    assert load_params(_with_estimate(tmp_path, 'iru_flex:')).estimate.iru_flex == ()


@pytest.mark.parametrize('section, line, named', [
    ('filter', 'iru_lag: second_order', 'filter.iru_lag'),
    ('filter', 'cg_process_noise: "1e-5"', 'filter.cg_process_noise'),
    ('filter', 'cg_proces_noise: 1.0e-5', 'filter.cg_proces_noise'),
    ('estimate', 'iru_flex: [dvt5]', 'estimate.iru_flex[0]'),
    ('estimate', 'iru_flex: dvt1', 'estimate.iru_flex'),
    ('estimate', 'thrust_factors: [acs1, nozzle]', 'estimate.thrust_factors[1]'),
    ('estimate', 'iru_flex: [dvt1]\n      mode: rate_only', 'estimate.mode'),
])
def test_bad_keys_are_refused_by_name(tmp_path, section, line, named):
    path = (_with_filter(tmp_path, f'      {line}\n') if section == 'filter'
            else _with_estimate(tmp_path, line))
    with pytest.raises(ParamError) as exc:
        load_params(path)
    assert str(exc.value).startswith(named + ':')
    assert '\n' not in str(exc.value)
