# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Parameter-file reading: one declaration per key, refusals that name the key.

Numbers are read as ROS 2 reads them; every key's bounds, type and presence are
refused by name in one line; the node keys ROS 2 would match are accepted; files that
would hang or crash a naive reader (alias bombs, deep nesting, huge numbers, huge
files) are refused in one line within a second. The declaration table also gives the
node's parameter declarations and ``docs/parameters.md``, which must be current.
"""
from __future__ import annotations

import math
import time
from dataclasses import fields
from pathlib import Path
from typing import Any

import pytest
import yaml

from kew_estimator.core import params as P
from kew_estimator.core.params import load_params, ParamError, yaml_load

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT / 'config' / 'reference.yaml'


def reference_root() -> dict[str, Any]:
    """The ``ros__parameters`` mapping of the reference file."""
    return yaml_load(REFERENCE.read_bytes())['/**']['ros__parameters']


def refusal(root: Any) -> str:
    """The one-line message with which ``root`` is refused."""
    with pytest.raises(ParamError) as exc:
        P.params_from_mapping(root)
    text = str(exc.value)
    assert '\n' not in text and len(text) < 300, text
    return text


def test_exponent_without_dot_is_a_number_as_in_ros():
    doc = yaml_load('a: 1e-5\nb: -2E+3\nc: .5e-2\nd: "1e-5"\ne: 3\nf: 0.25\n')
    assert doc == {'a': 1e-5, 'b': -2000.0, 'c': 0.005, 'd': '1e-5', 'e': 3, 'f': 0.25}


def _with_filter(tmp_path: Path, lines: str) -> Path:
    text = REFERENCE.read_text()
    path = tmp_path / 'p.yaml'
    path.write_text(text.rstrip('\n') + '\n    filter:\n' + lines)
    return path


def test_filter_keys_in_exponent_form_are_accepted(tmp_path):
    params = load_params(_with_filter(tmp_path, '      cg_process_noise: 1e-5\n'
                                                '      iru_lag: delay\n'))
    assert params.filter.cg_process_noise == 1e-5
    assert params.filter.iru_lag == 'delay'


def test_reference_file_states_every_filter_default():
    """config/reference.yaml shows the whole filter section, at the declared defaults."""
    root = reference_root()
    shown = root['filter']
    assert set(shown) == {k.name for k in P.KEYS if k.section == 'filter'}
    assert set(shown) == {f.name for f in fields(P.FilterParams)}
    defaults = P.params_from_mapping({k: v for k, v in root.items() if k != 'filter'})
    assert load_params(REFERENCE).filter == defaults.filter
    for key in P.KEYS:
        if key.section == 'filter':
            assert getattr(defaults.filter, key.name) == key.default, key.path


def test_table_and_dataclasses_name_the_same_keys_in_order():
    for section, cls in P._CLASSES.items():
        assert [f.name for f in fields(cls)] == [k.name for k in P.KEYS
                                                 if k.section == section], section
    assert len({k.path for k in P.KEYS}) == len(P.KEYS)


def test_every_key_has_meaning_and_numbers_have_finite_bounds():
    for key in P.KEYS:
        assert key.meaning and '\n' not in key.meaning, key.path
        if key.kind in (P.FLOAT, P.FLOATS):
            lo, hi, _, _ = key.interval
            assert math.isfinite(lo) and math.isfinite(hi) and lo < hi, key.path
            if not key.required:
                P.check_value(key, key.default)   # the default lies inside the bounds
        else:
            assert not key.bounds, key.path


def _with_estimate(tmp_path: Path, line: str) -> Path:
    text = REFERENCE.read_text()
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
    ('filter', 'iru_lag: second_order', 'filter.iru_lag:'),
    ('filter', 'cg_process_noise: "1e-5"', 'filter.cg_process_noise:'),
    ('filter', 'cg_proces_noise: 1.0e-5',
     'unknown key `filter.cg_proces_noise` (did you mean `cg_process_noise`?)'),
    ('estimate', 'iru_flex: [dvt5]', 'estimate.iru_flex[0]:'),
    ('estimate', 'iru_flex: dvt1', 'estimate.iru_flex:'),
    ('estimate', 'thrust_factors: [acs1, nozzle]', 'estimate.thrust_factors[1]:'),
    ('estimate', 'iru_flex: [dvt1]\n      mode: rate_only', 'estimate.mode:'),
])
def test_bad_keys_are_refused_by_name(tmp_path, section, line, named):
    path = (_with_filter(tmp_path, f'      {line}\n') if section == 'filter'
            else _with_estimate(tmp_path, line))
    with pytest.raises(ParamError) as exc:
        load_params(path)
    assert str(exc.value).startswith(named)
    assert '\n' not in str(exc.value)


def test_typo_names_the_unknown_key_and_the_one_it_resembles():
    root = reference_root()
    root['vehicle']['mass_initail'] = root['vehicle'].pop('mass_initial')
    assert refusal(root) == ('unknown key `vehicle.mass_initail` (did you mean '
                             '`mass_initial`?); vehicle.mass_initial: missing (required by '
                             'the ICD)')
    root = reference_root()
    root['vehicel'] = root.pop('vehicle')
    assert refusal(root) == 'unknown section `vehicel` (did you mean `vehicle`?)'
    root = reference_root()
    root['filter']['zzz'] = 1.0
    assert refusal(root) == 'unknown key `filter.zzz`'


def _outside(key: P.Key) -> list[float]:
    """Numbers just outside a key's bounds, on each side."""
    lo, hi, lo_in, hi_in = key.interval
    below = math.nextafter(lo, -math.inf) if lo_in else lo
    above = math.nextafter(hi, math.inf) if hi_in else hi
    return [below, above, -1e308, 1e308]


def _set(root: dict, key: P.Key, value: Any) -> None:
    if key.kind == P.FLOATS:
        old = list(root[key.section].get(key.name, key.default))
        old[-1] = value
        value = old
    root.setdefault(key.section, {})[key.name] = value


@pytest.mark.parametrize('key', [k for k in P.KEYS if k.bounds], ids=lambda k: k.path)
def test_every_bound_is_refused_by_name(key):
    for value in _outside(key):
        root = reference_root()
        _set(root, key, value)
        text = refusal(root)
        named = key.path + (f'[{key.length - 1}]' if key.kind == P.FLOATS else '')
        assert text.startswith(named + ': must be '), text


@pytest.mark.parametrize('key', P.KEYS, ids=lambda k: k.path)
def test_every_key_refuses_a_wrong_type_and_required_keys_their_absence(key):
    wrong = {P.FLOAT: 'fast', P.FLOATS: 'fast', P.BOOL: 'yes please', P.ENUM: 7,
             P.THRUSTERS: 'one', P.VALVES: 3.5}[key.kind]
    root = reference_root()
    root.setdefault(key.section, {})[key.name] = wrong
    assert refusal(root).startswith(key.path + ': expected ')
    if key.required:
        root = reference_root()
        del root[key.section][key.name]
        assert refusal(root) == f'{key.path}: missing (required by the ICD)'


@pytest.mark.parametrize('section, name, value', [
    ('filter', 'rate_process_noise', 1e308), ('thrusters', 'divert_thrust', [1e308] * 4),
    ('iru', 'sample_period', 1e308), ('filter', 'jacobian_step', 1e308),
    ('vehicle', 'mass_initial', 10 ** 400), ('vehicle', 'mass_initial', math.nan),
])
def test_absurd_but_finite_values_are_refused_by_name(section, name, value):
    """Issue 22: these once reset the filter 1000 times or blamed the bag."""
    root = reference_root()
    root[section][name] = value
    assert refusal(root).startswith(f'{section}.{name}')


def test_relations_between_keys_are_refused_by_the_dependent_key():
    cases = [(('vehicle', 'mass_final', 120.0), 'vehicle.mass_final: must be 0'),
             (('iru', 'delay', 0.5), 'iru.delay: 0.5 s is implausible'),
             (('filter', 'cg_process_noise_off', 0.5), 'filter.cg_process_noise_off'),
             (('thrusters', 'divert_thrust', [0.0] * 4), 'thrusters.divert_thrust'),
             (('estimate', 'divert_thrusters', [1, 1]), 'estimate.divert_thrusters[1]')]
    for (section, name, value), named in cases:
        root = reference_root()
        root[section][name] = value
        assert refusal(root).startswith(named)


def test_long_values_are_shortened_in_the_message():
    root = reference_root()
    root['vehicle']['mass_initial'] = 'x' * 100_000
    assert len(refusal(root)) < 150
    root['vehicle']['mass_initial'] = [[[[list(range(1000))]]]] * 1000
    assert len(refusal(root)) < 150


# --- node keys ---------------------------------------------------------------------------

@pytest.mark.parametrize('key, node, matches', [
    ('/**', '/kew_estimator', True), ('/**', '/veh1/kew2', True),
    ('kew_estimator', 'kew_estimator', True), ('kew_estimator', '/veh1/kew_estimator', False),
    ('/kew_estimator', '/kew_estimator', True), ('/veh1/kew2', '/veh1/kew2', True),
    ('/veh1/*', '/veh1/kew2', True), ('/*', '/veh1/kew2', False),
    ('/**/kew2', '/a/b/kew2', True), ('kew2', '/kew_estimator', False), (3, '/x', False),
    ('/**' * 1000, '/x', False),
])
def test_node_keys_match_as_in_ros(key, node, matches):
    assert P.node_key_matches(key, node) is matches


def _write(path: Path, doc: Any) -> Path:
    path.write_text(yaml.safe_dump(doc))
    return path


def test_file_keyed_for_any_matching_node_is_accepted(tmp_path):
    root = reference_root()
    for key in ('/**', 'kew_estimator', '/kew_estimator'):
        p = load_params(_write(tmp_path / 'p.yaml', {key: {'ros__parameters': root}}))
        assert p.vehicle.mass_initial == 100.0
    path = _write(tmp_path / 'p.yaml', {'kew2': {'ros__parameters': root}})
    assert load_params(path, 'kew2').vehicle.mass_initial == 100.0
    assert load_params(path, '/kew2').vehicle.mass_initial == 100.0
    # a wildcard entry and the node's own entry are merged, the later one winning
    own = {'vehicle': {'mass_initial': 90.0}}
    path = _write(tmp_path / 'p.yaml', {'/**': {'ros__parameters': root},
                                        'kew_estimator': {'ros__parameters': own}})
    assert load_params(path).vehicle.mass_initial == 90.0


def test_key_mismatch_is_said_so(tmp_path):
    root = reference_root()
    path = _write(tmp_path / 'p.yaml', {'kew_estimator': {'ros__parameters': root}})
    with pytest.raises(ParamError) as exc:
        load_params(path, '/veh1/kew_estimator')
    assert 'top keys (`kew_estimator`) do not match it' in str(exc.value)
    assert 'key the file `/**:`' in str(exc.value)
    hint = P.node_key_mismatch([str(path)], '/veh1/kew2')
    assert hint.startswith("the parameter file's top keys (`kew_estimator`) do not match "
                           'node /veh1/kew2')
    assert P.node_key_mismatch([str(path)], '/kew_estimator') == ''
    assert P.node_key_mismatch([], '/kew_estimator') == ''


# --- files that would hang or crash a naive reader -------------------------------------

LAUGHS = ('a: &a [lol, lol, lol, lol, lol, lol, lol, lol, lol]\n'
          + ''.join(f'{b}: &{b} [{", ".join([f"*{a}"] * 9)}]\n'
                    for a, b in zip('abcdefgh', 'bcdefghi')))


def bombs() -> dict[str, bytes]:
    """Parameter files of issue 22 (and kin), by name."""
    ref = REFERENCE.read_text()
    key = 'mass_initial: 100.0'
    assert key in ref

    def value(text: str) -> str:
        return ref.replace(key, 'mass_initial: ' + text)

    texts = {
        'billion_laughs': LAUGHS + value('*i'),
        'anchor_only': value('&x 100.0'),
        'merge_key': ref.replace('    vehicle:\n', '    vehicle:\n      <<: *v\n'),
        'deep_flow': value('[' * 100_000 + ']' * 100_000),
        'deep_within_size': value('[' * 40 + ']' * 40),
        'digits_5000': value('7' * 5000),
        'sexagesimal': value('1' + ':1' * 20_000),
        'list_10_million': value('[' + '0, ' * 10_000_000 + '0]'),
        'many_values': value('[' + '0, ' * 10_000 + '0]'),
        'block_list': value('\n' + '      - 0\n' * 10_000),
        'bad_month': value('2026-13-45'),
        'python_tag': value('!!python/object/apply:os.system [ls]'),
        'two_documents': ref + '---\n' + ref,
        'nul': value('\x00'),
        'tab_indent': ref.replace('    vehicle:', '\tvehicle:'),
        'top_scalar': '42\n',
        'empty': '',
    }
    out = {name: text.encode() for name, text in texts.items()}
    out['not_utf8'] = value('@@').encode().replace(b'@@', b'\xff\xfe')
    return out


@pytest.mark.parametrize('name', ['billion_laughs', 'anchor_only', 'merge_key', 'deep_flow',
                                  'deep_within_size', 'digits_5000', 'sexagesimal',
                                  'list_10_million', 'many_values', 'block_list', 'bad_month',
                                  'python_tag', 'two_documents', 'not_utf8', 'nul',
                                  'tab_indent', 'top_scalar', 'empty'])
def test_bombs_are_refused_in_one_line_within_a_second(tmp_path, name):
    path = tmp_path / f'{name}.yaml'
    path.write_bytes(bombs()[name])
    t0 = time.perf_counter()
    with pytest.raises(ParamError) as exc:
        load_params(path)
    spent = time.perf_counter() - t0
    msg = str(exc.value)
    assert '\n' not in msg and len(msg) < 300, msg
    assert spent < 1.0, (name, spent)


def test_what_the_bombs_are_refused_for(tmp_path):
    found = {}
    for name in ('billion_laughs', 'merge_key', 'digits_5000', 'list_10_million',
                 'many_values', 'deep_within_size'):
        path = tmp_path / 'p.yaml'
        path.write_bytes(bombs()[name])
        with pytest.raises(ParamError) as exc:
            load_params(path)
        found[name] = str(exc.value)
    assert 'YAML anchor `&a`: anchors and aliases are not accepted at line 1' \
        in found['billion_laughs']
    assert 'YAML alias `*v`' in found['merge_key']
    assert 'an integer of 5000 characters' in found['digits_5000']
    assert f'larger than {P.MAX_FILE_BYTES} bytes' in found['list_10_million']
    assert f'more than {P.MAX_NODES} values' in found['many_values']
    assert f'nested deeper than {P.MAX_DEPTH} levels' in found['deep_within_size']


def test_yaml_load_caps_what_it_reads_from_a_stream():
    class Endless:
        def read(self, n: int) -> bytes:
            return b'#' * n

    with pytest.raises(P.UnsafeYaml):
        yaml_load(Endless())
    with pytest.raises(yaml.YAMLError):   # what every reader of the monitor section catches
        yaml_load(LAUGHS)


# --- what the table gives the node and the documentation ------------------------------

def test_ros_declarations_one_per_key_with_the_validated_values():
    params = load_params(ROOT / 'config' / 'thrust_factors.yaml')
    decls = P.ros_declarations(params)
    assert [d.name for d in decls] == [k.path for k in P.KEYS]
    by_name = {d.name: d for d in decls}
    assert by_name['vehicle.mass_initial'].value == 100.0
    assert by_name['vehicle.mass_initial'].read_only
    assert by_name['thrusters.divert_thrust'].value == [1557.0] * 4
    assert by_name['thrusters.divert_thrust'].ros_type == 'double_array'
    assert by_name['iru.sample_period'].read_only
    assert by_name['estimate.thrust_factors'].value == ['acs1', 'acs2', 'acs3', 'acs4', 'dvt1']
    assert by_name['estimate.thrust_factors'].ros_type == 'string_array'
    gate = by_name['filter.gate_threshold']
    assert not gate.read_only and gate.ros_type == 'double'
    assert (gate.low, gate.high) == (0.0, 1e12) and gate.constraints == '[0, 1e12]'
    assert by_name['filter.iru_lag'].constraints == 'one of first_order, delay'
    for d in decls:
        assert d.read_only == (not d.name.startswith('filter.')), d.name
        assert d.description and '\n' not in d.description
        if d.low is not None:
            assert d.ros_type == 'double' and d.low <= d.value <= d.high, d.name


def test_parameters_doc_is_current():
    """docs/parameters.md is generated: ``python -m kew_estimator.core.params``."""
    text = (ROOT / 'docs' / 'parameters.md').read_text()
    assert text == P.parameters_markdown()
    for key in P.KEYS:
        assert f'| `{key.path}` |' in text
