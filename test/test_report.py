# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
The post-flight report: ``kew-estimator reduce --report`` and ``kew-estimator report DIR``.

The shipped ``bags/case3`` is reduced with ``config/reference.yaml`` once; the report's
figures and summary tables are then checked against the files and ``summary.json``.
"""
from __future__ import annotations

import base64
import html
import json
import math
import os
import shutil
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from kew_estimator import icd
from kew_estimator.apps import report
from kew_estimator.apps.reduce import main as reduce_main

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / 'config' / 'reference.yaml'
BAG = ROOT / 'bags' / 'case3'
FIGURES = {'cg', 'misalignment', 'cg_variance', 'misalignment_variance', 'divert',
           'divert_zoom', 'innovations', 'nis', 'rates', 'mass_inertia'}
PNG_MAGIC = b'\x89PNG\r\n\x1a\n'


class Page(HTMLParser):
    """Collect elements with an id (attributes and text), figures and every URL."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.by_id: dict[str, dict] = {}
        self.figures: list[dict] = []
        self.urls: list[str] = []
        self.tags: list[str] = []
        self._open: list[dict] = []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        self.tags.append(tag)
        for key in ('src', 'href'):
            if key in a:
                self.urls.append(a[key])
        if tag == 'figure':
            self.figures.append({'attrs': a, 'img': None})
        if tag == 'img' and self.figures:
            self.figures[-1]['img'] = a.get('src')
        if 'id' in a:
            el = {'tag': tag, 'attrs': a, 'text': ''}
            self.by_id[a['id']] = el
            self._open.append(el)
        elif tag not in ('br', 'img', 'meta'):
            self._open.append(None)

    def handle_endtag(self, tag):
        if self._open:
            self._open.pop()

    def handle_data(self, data):
        for el in self._open:
            if el is not None:
                el['text'] += data


def parse(path: Path) -> Page:
    page = Page()
    page.feed(path.read_text(encoding='utf-8'))
    return page


@pytest.fixture(scope='module')
def reduced(tmp_path_factory):
    """``reduce bags/case3 --report`` into a fresh folder."""
    out = tmp_path_factory.mktemp('case3')
    code = reduce_main([str(BAG), '--params', str(CONFIG), '--out', str(out), '--quiet',
                        '--report'])
    assert code == 0
    return out


def value(page: Page, cell: str) -> float:
    el = page.by_id[cell]
    return float(el['attrs']['data-value'])


def shown(page: Page, cell: str) -> float:
    return float(page.by_id[cell]['text'].strip())


def text(page: Page, cell: str) -> str:
    return page.by_id[cell]['text'].strip()


def decimals_of(sigma_shown: float) -> int:
    """Decimals of σ to two significant figures ('%#.2g' keeps a trailing zero)."""
    t = '%#.2g' % sigma_shown
    assert 'e' not in t, t
    return len(t.split('.')[1]) if '.' in t else 0


def as_shown(value: float, decimals: int, sign: str = '') -> str:
    t = f'{value:{sign}.{decimals}f}'
    return f'{0.0:.{decimals}f}' if float(t) == 0.0 else t


def test_every_figure_is_written_and_embedded(reduced):
    html_path = reduced / 'report.html'
    page = parse(html_path)
    names = {Path(f['attrs']['data-file']).stem for f in page.figures}
    states = json.loads((reduced / 'summary.json').read_text())['states']
    extra = set(states) - set(report.RATE_NAMES + report.CG_NAMES + report.MISALIGNMENT_NAMES)
    assert names == FIGURES | ({'other_states'} if extra else set())
    for fig in page.figures:
        src = fig['img']
        assert src.startswith('data:image/png;base64,')
        png = base64.b64decode(src.split(',', 1)[1])
        assert png.startswith(PNG_MAGIC) and len(png) > 10_000
        on_disk = reduced / fig['attrs']['data-file']
        assert on_disk.read_bytes() == png
    assert {p.stem for p in (reduced / 'report').glob('*.png')} == names
    # atomic writes leave no temporary file behind
    leftovers = [p.name for p in [*reduced.iterdir(), *(reduced / 'report').iterdir()]
                 if p.name.startswith('.')]
    assert leftovers == []


def test_self_contained(reduced):
    page = parse(reduced / 'report.html')
    assert all(u.startswith(('data:', '#')) for u in page.urls), page.urls
    assert 'script' not in page.tags and 'link' not in page.tags
    text = (reduced / 'report.html').read_text(encoding='utf-8')
    assert 'http://' not in text and 'https://' not in text


def test_summary_table_matches_summary_json(reduced):
    summ = json.loads((reduced / 'summary.json').read_text())
    page = parse(reduced / 'report.html')
    assert summ['truth']                     # case3 has a truth file beside it
    for name in summ['states']:
        x, s = summ['final'][name], summ['sigma'][name]
        assert value(page, f'final-{name}') == x
        assert value(page, f'sigma-{name}') == s
        # shown in the row's display unit, stopping at σ's second significant figure
        scale = icd.state_kind(name).display_scale
        dec = decimals_of(s * scale)
        assert text(page, f'final-{name}') == as_shown(x * scale, dec), name
        assert text(page, f'sigma-{name}') == f'{s * scale:.{dec}f}', name
        assert shown(page, f'final-{name}') == pytest.approx(x * scale, abs=0.5 * 10 ** -dec)
        assert shown(page, f'sigma-{name}') == pytest.approx(s * scale, rel=0.05)
        if x != 0.0:
            assert value(page, f'relsigma-{name}') == pytest.approx(100 * s / abs(x), rel=1e-12)
        else:   # a considered state that stays at zero has no relative sigma
            assert page.by_id[f'relsigma-{name}']['attrs']['data-value'] == ''
        if name in summ['truth']:
            assert value(page, f'truth-{name}') == summ['truth'][name]
            assert value(page, f'error-{name}') == summ['errors'][name]
            assert value(page, f'errsigma-{name}') == summ['errors_sigma'][name]
            # one unit per row: truth and error in the estimate's unit and decimals
            assert text(page, f'truth-{name}') == as_shown(summ['truth'][name] * scale, dec)
            assert text(page, f'error-{name}') == as_shown(summ['errors'][name] * scale, dec,
                                                           '+')
    shown_est = [n for n in summ['states'] if not n.startswith(('k_', 'flex'))]
    for i, a in enumerate(summ['states']):
        for j, b in enumerate(summ['states']):
            assert value(page, f'corr-{a}-{b}') == summ['correlation'][i][j]
            flagged = 'flag' in page.by_id[f'corr-{a}-{b}']['attrs']['class'].split()
            assert flagged == (i != j and abs(summ['correlation'][i][j]) > 0.9)
            # the estimated states' matrix is the same numbers, without the considered
            if a in shown_est and b in shown_est:
                assert value(page, f'corre-{a}-{b}') == summ['correlation'][i][j]
            else:
                assert f'corre-{a}-{b}' not in page.by_id
    assert value(page, 'samples-processed') == summ['samples']['processed'] == 1000
    assert value(page, 'samples-rejected') == summ['samples']['rejected']
    for reason in ('non_finite', 'duplicate', 'out_of_order', 'gated'):
        assert value(page, f'rejected-{reason}') == summ['rejected_by_reason'].get(reason, 0)
    assert value(page, 'switches-count') == summ['switches']['count']
    for mode, seconds in summ['mode_time'].items():
        assert value(page, f'mode-time-{mode}') == seconds
    sha = summ['params']['sha256']
    assert page.by_id['params-sha256']['text'].strip() == sha
    assert page.by_id['header-sha256']['text'].strip() == sha
    assert page.by_id['params-status']['attrs']['data-value'] == 'verified'
    assert page.by_id['params-text']['text'] == CONFIG.read_text()
    assert page.by_id['header-complete']['attrs']['data-value'] == 'true'
    assert 'incomplete' not in page.by_id


def test_whiteness_and_nis_from_the_csv(reduced):
    page = parse(reduced / 'report.html')
    fl = report.read_estimates(reduced / 'estimates.csv', ['innov_q', 'innov_sigma_q',
                                                           'nis', 'nis_dof'])
    e = fl['innov_q'] / fl['innov_sigma_q']
    e = e - e.mean()
    # mean product over the complete pairs over the variance
    rho1 = float(np.dot(e[:-1], e[1:]) / (e.size - 1) / np.mean(e * e))
    assert value(page, 'white-rho1-q') == pytest.approx(rho1, rel=1e-9)
    assert value(page, 'white-n-q') == 1000
    assert value(page, 'white-bound-q') == pytest.approx(1.96 / math.sqrt(1000))
    assert value(page, 'nis-mean') == pytest.approx(fl['nis'].sum() / fl['nis_dof'].sum())


def test_units_are_the_icds(reduced):
    """Each row's unit is its state kind's display unit (icd.py), for every number in it."""
    summ = json.loads((reduced / 'summary.json').read_text())
    text_ = (reduced / 'report.html').read_text(encoding='utf-8')
    assert any(n.startswith('k_') for n in summ['states'])   # a thrust factor (issue 21)
    for name in summ['states']:
        kind = icd.state_kind(name)
        row = (f'<td>{html.escape(report.state_label(name))} <span class="small">({name})'
               f'</span></td><td>{html.escape(kind.display_unit)}</td>')
        assert row in text_, name
    page = parse(reduced / 'report.html')
    assert text(page, 'final-k_dvt1') == '100.0' and text(page, 'sigma-k_dvt1') == '3.0'
    assert text(page, 'final-x_cg') == as_shown(summ['final']['x_cg'] * 1e3,
                                                decimals_of(summ['sigma']['x_cg'] * 1e3))


def test_considered_states_in_their_own_table(reduced):
    """The never-updated k_* and flex* states are apart from the estimated ones."""
    summ = json.loads((reduced / 'summary.json').read_text())
    doc = (reduced / 'report.html').read_text(encoding='utf-8')
    estimates = doc[doc.index('<table id="estimates"'):]
    estimates = estimates[:estimates.index('</table>')]
    considered = doc[doc.index('<table id="considered"'):]
    considered = considered[:considered.index('</table>')]
    never = [n for n in summ['states'] if n.startswith(('k_', 'flex'))]
    assert len(never) == 11
    for name in summ['states']:
        inside = f'id="final-{name}"'
        assert (inside in considered) == (name in never), name
        assert (inside in estimates) == (name not in never), name


@pytest.mark.parametrize('sigma,decimals', [(0.1806, 2), (0.0996, 2), (9.96, 0), (20.0, 0),
                                            (3.0166, 1), (1.0, 1), (0.00123, 4)])
def test_sigma_decimals(sigma, decimals):
    from kew_estimator.apps.report.page import fixed, sigma_decimals

    assert sigma_decimals(sigma) == decimals == decimals_of(sigma)
    assert sigma_decimals(0.0) is None and sigma_decimals(math.nan) is None
    assert fixed(-0.0001, 2) == '0.00' and fixed(-0.004, 2, sign=True) == '0.00'
    assert fixed(0.016, 2, sign=True) == '+0.02' and fixed(None, 2) == '–'


def test_consistency_verdict():
    """One verdict from the NIS band; correlated innovations and truth as notes."""
    from kew_estimator.apps.report.stats import consistency, Stats

    white = [{'axis': 'q', 'rho': [-0.8, 0.4], 'n': 1000}, {'axis': 'fz', 'rho': [0.1, 0.0],
                                                             'n': 1000}]
    st = Stats(white, 0.25, (0.965, 1.036), 0.611, 1000, 0.609, 0.002)
    v = consistency(st, {'x_cg': -0.09, 'y_cg': 0.24})
    assert (v.verdict, v.level) == ('conservative', 'good')
    assert v.title == 'CONSERVATIVE: σ are upper bounds'
    assert '60.9 % of the samples lie below' in v.reason and '0.2 % above' in v.reason
    assert 'correlated in time on 1 of 2 measurements (largest |ρ(1)| 0.80, q)' in v.notes[0]
    assert 'largest |error| / σ is 0.24 (y_cg)' in v.notes[1]
    st = Stats(white, 2.0, (0.965, 1.036), 0.3, 1000, 0.0, 0.3)
    assert consistency(st).verdict == 'optimistic' and consistency(st).level == 'bad'
    st = Stats(white[1:], 1.0, (0.965, 1.036), 0.05, 1000, 0.025, 0.025)
    v = consistency(st)
    assert v.verdict == 'consistent' and v.notes == [
        'Innovations close to white: every |ρ(1)| is at most 0.10.']
    assert consistency(Stats([], math.nan, (math.nan, math.nan), math.nan, 0)).verdict == \
        'unknown'


def test_consistency_verdict_on_the_page(reduced):
    page = parse(reduced / 'report.html')
    fl = report.read_estimates(reduced / 'estimates.csv', ['nis', 'nis_dof'])
    lo, hi = report.chi2_interval(float(fl['nis_dof'].sum()))
    mean = fl['nis'].sum() / fl['nis_dof'].sum()
    expected = 'conservative' if mean < lo / fl['nis_dof'].sum() else 'consistent'
    assert page.by_id['consistency']['attrs']['data-value'] == expected
    below, above = value(page, 'nis-below'), value(page, 'nis-above')
    assert below + above == pytest.approx(value(page, 'nis-outside'))
    lo6, hi6 = report.chi2_interval(6.0)
    six = fl['nis_dof'] == 6
    assert below >= 100 * float((fl['nis'][six] < lo6).sum()) / fl['nis'].size - 1e-9


def test_innovation_axes_hold_band_and_peaks(reduced):
    """Each innovation panel shows its largest innovation and the edge of its 2σ band."""
    page = parse(reduced / 'report.html')
    fig = next(f for f in page.figures if f['attrs']['id'] == 'fig-innovations')
    limits = json.loads(fig['attrs']['data-limits'])
    cols = [f'innov_{a}' for a in report.common.AXES6]
    fl = report.read_estimates(reduced / 'estimates.csv',
                               cols + [f'innov_sigma_{a}' for a in report.common.AXES6])
    assert len(limits) == 6
    for a in report.common.AXES6:
        scale = 1e3 if a in 'pqr' else 1.0
        name = a if a in 'pqr' else f'f_{a[1]}'
        lo, hi = limits[name]['ylim']
        v = fl[f'innov_{a}'] * scale
        s = fl[f'innov_sigma_{a}'] * scale
        assert hi >= np.nanmax(np.abs(v)) and lo <= -np.nanmax(np.abs(v)), name
        assert hi >= 2 * np.nanmedian(s) and hi >= 2 * np.nanpercentile(s, 99), name
        assert hi <= 1.1 * max(np.nanmax(np.abs(v)), 2 * np.nanpercentile(s, 99)), name


def test_page_text_is_escaped(reduced, tmp_path):
    """Text from summary.json cannot add markup: the template escapes everything."""
    out = tmp_path / 'copy'
    shutil.copytree(reduced, out)
    summ = json.loads((out / 'summary.json').read_text())
    summ['bag'] = '<script>alert(1)</script>'
    summ['failure'] = '<img src=x onerror=alert(1)>'
    summ['complete'] = False
    summ['input'] = dict(summ.get('input') or {}, notes={'<b>': '<i>x</i>'})
    (out / 'summary.json').write_text(json.dumps(summ))
    assert report.main([str(out), '--quiet']) == 0
    page = parse(out / 'report.html')
    assert 'script' not in page.tags and 'i' not in page.tags
    assert page.tags.count('img') == len(page.figures)
    assert all(u.startswith(('data:', '#')) for u in page.urls), page.urls
    assert summ['failure'] in page.by_id['incomplete']['text']     # shown as text
    text = (out / 'report.html').read_text(encoding='utf-8')
    assert '&lt;script&gt;alert(1)&lt;/script&gt;' in text and '&lt;img src=x' in text
    assert '&lt;i&gt;x&lt;/i&gt;' in text


@pytest.mark.slow
def test_report_subcommand_rewrites_in_place(reduced, tmp_path, capsys):
    out = tmp_path / 'copy'
    shutil.copytree(reduced, out)
    before = (out / 'report' / 'cg.png').stat().st_ino
    assert report.main([str(out), '--bag', str(BAG)]) == 0
    assert capsys.readouterr().out.startswith(str(out / 'report.html'))
    # replaced (new inode), not rewritten in place
    assert (out / 'report' / 'cg.png').stat().st_ino != before
    assert FIGURES <= {p.stem for p in (out / 'report').glob('*.png')}


def truncated_copy(path: Path) -> Path:
    """Write case3's messages to one MCAP file in small chunks and cut it in half."""
    from mcap.writer import CompressionType, Writer
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import get_typestore, Stores

    ts = get_typestore(Stores.ROS2_JAZZY)
    with AnyReader([BAG]) as reader, path.open('wb') as fh:
        w = Writer(fh, chunk_size=1 << 15, compression=CompressionType.NONE)
        w.start(profile='ros2', library='test')
        channels = {}
        for c in reader.connections:
            text = ts.generate_msgdef(c.msgtype, ros_version=2)[0]
            sid = w.register_schema(name=c.msgtype, encoding='ros2msg', data=text.encode())
            channels[c.topic] = w.register_channel(topic=c.topic, message_encoding='cdr',
                                                   schema_id=sid)
        for c, t, raw in reader.messages():
            w.add_message(channels[c.topic], log_time=t, data=bytes(raw), publish_time=t)
        w.finish()
    data = path.read_bytes()
    path.write_bytes(data[:len(data) // 2])
    return path


@pytest.mark.slow
def test_incomplete_reduction_is_flagged(tmp_path, capsys):
    bag = truncated_copy(tmp_path / 'cut.mcap')
    out = tmp_path / 'out'
    code = reduce_main([str(bag), '--params', str(CONFIG), '--out', str(out), '--quiet'])
    assert code == 4                         # truncated: outputs written, marked incomplete
    capsys.readouterr()
    assert report.main([str(out), '--quiet']) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'incomplete' in err[0]
    summ = json.loads((out / 'summary.json').read_text())
    assert summ['complete'] is False
    page = parse(out / 'report.html')
    assert 'INCOMPLETE' in page.by_id['incomplete']['text']
    assert 'complete: false' in page.by_id['incomplete']['text']
    assert page.by_id['header-complete']['attrs']['data-value'] == 'false'
    assert 'complete' not in page.by_id      # no "complete" banner
    assert value(page, 'samples-processed') == summ['samples']['processed'] < 1000
    text = (out / 'report.html').read_text(encoding='utf-8')
    assert '<title>INCOMPLETE' in text
    # the same through reduce --report: the report is written, the exit status stays 4
    out2 = tmp_path / 'out2'
    code = reduce_main([str(bag), '--params', str(CONFIG), '--out', str(out2), '--quiet',
                        '--report'])
    assert code == 4
    assert 'incomplete' in parse(out2 / 'report.html').by_id


@pytest.mark.parametrize('make', ['missing', 'empty', 'no_csv', 'bad_json'])
def test_bad_dir_exits_nonzero_with_one_line(tmp_path, make):
    target = tmp_path / 'd'
    if make != 'missing':
        target.mkdir()
    if make == 'no_csv':
        (target / 'summary.json').write_text(json.dumps(
            {'final': {'p': 0.0}, 'sigma': {'p': 1.0}, 'samples': {'processed': 1}}))
    if make == 'bad_json':
        (target / 'summary.json').write_text('{not json')
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get('PYTHONPATH', ''))
    proc = subprocess.run([sys.executable, '-m', 'kew_estimator.apps.cli', 'report', str(target)],
                          capture_output=True, text=True, env=env, cwd=ROOT)
    assert proc.returncode != 0
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('kew-estimator report: ')
    assert str(target) in lines[0]
    assert not (target / 'report.html').exists()


def test_decimation_keeps_extremes():
    rng = np.random.default_rng(1)
    y = rng.normal(size=100_003)
    y[777] = 50.0
    y[55_555] = -40.0
    y[1000:1010] = np.nan
    idx = report.decimate_index(y, bins=500)
    assert idx.size <= 2 * 500 + 10 and np.all(np.diff(idx) > 0)
    assert {777, 55_555, 0, y.size - 1} <= set(idx.tolist())
    assert np.array_equal(report.decimate_index(y[:900], bins=500), np.arange(900))


def test_intervals_cover_each_sample_and_merge_short_gaps():
    t = np.arange(1, 11) * 0.01
    mask = np.array([0, 1, 1, 0, 0, 1, 0, 1, 1, 1], dtype=bool)

    def flat(iv):
        return [v for pair in iv for v in pair]

    assert flat(report.intervals(mask, t, 0.01)) == pytest.approx(
        [0.01, 0.02, 0.05, 0.01, 0.07, 0.03])
    assert flat(report.intervals(mask, t, 0.01, merge=0.015)) == pytest.approx(
        [0.01, 0.02, 0.05, 0.05])
    assert report.intervals(np.zeros(10, dtype=bool), t, 0.01) == []


def test_autocorrelation_of_white_noise_within_bound_and_gaps_ignored():
    rng = np.random.default_rng(2)
    e = rng.normal(size=20_000)
    rho, n = report.autocorrelation(e, (1, 2, 3))
    assert n == e.size and max(abs(r) for r in rho) < 1.96 / math.sqrt(n) * 1.5
    ar = np.empty(20_000)
    ar[0] = 0.0
    for k in range(1, ar.size):
        ar[k] = 0.8 * ar[k - 1] + e[k]
    ar[::7] = np.nan                         # gaps: only complete pairs count
    rho, _ = report.autocorrelation(ar, (1, 2))
    assert rho[0] == pytest.approx(0.8, abs=0.03) and rho[1] == pytest.approx(0.64, abs=0.04)


def test_chi2_interval():
    lo, hi = report.chi2_interval(6)
    assert lo == pytest.approx(1.2373, abs=1e-4) and hi == pytest.approx(14.4494, abs=1e-4)


@pytest.mark.browser
def test_report_in_a_browser_at_1400_px(reduced, tmp_path):
    """
    The rendered page at 1400 px: no sideways scroll (full matrix folded or not), the
    estimated states' matrix shown, the considered states apart, one verdict on top of
    its detail. The screenshot is docs/report.png when ``KEW_SCREENSHOTS`` names a folder.
    """
    from test_monitor import Chromium

    exe = shutil.which('chromium')
    if exe is None:
        pytest.skip('chromium is not installed (`bash scripts/setup.sh --test` installs it)')
    b = Chromium(exe, tmp_path / 'profile', tmp_path / 'chromium.log', size=(1400, 1500))
    try:
        b.open((reduced / 'report.html').as_uri())
        assert b.js('document.documentElement.scrollWidth') <= 1400
        assert b.js("document.getElementById('correlation-full-fold').open") is False
        assert b.js("document.getElementById('correlation').checkVisibility()") is False
        shown = b.js("document.getElementById('correlation-estimated').getBoundingClientRect()"
                     '.right')
        assert 0 < shown <= 1400
        # opened, the full matrix scrolls in its own box, the page still does not
        b.js("document.getElementById('correlation-full-fold').open = true")
        assert b.js("document.getElementById('correlation').checkVisibility()") is True
        assert b.js('document.documentElement.scrollWidth') <= 1400
        b.js("document.getElementById('correlation-full-fold').open = false")
        # the verdict comes before its detail
        order = b.js("['consistency', 'nis-stats', 'whiteness'].map((id) => "
                     'document.getElementById(id).getBoundingClientRect().top)')
        assert order == sorted(order)
        assert b.js("document.getElementById('consistency-title').textContent").startswith(
            ('CONSERVATIVE', 'CONSISTENT', 'OPTIMISTIC'))
        top_est = b.js("document.getElementById('estimates').getBoundingClientRect().bottom")
        top_con = b.js("document.getElementById('considered').getBoundingClientRect().top")
        assert top_con > top_est
        # the first screen of the summary, for the README
        b.js("document.getElementById('summary').scrollIntoView()")
        b.screenshot(tmp_path / 'report.png')
        assert (tmp_path / 'report.png').stat().st_size > 10_000
        shots = os.environ.get('KEW_SCREENSHOTS')
        if shots:
            shutil.copy(tmp_path / 'report.png', Path(shots) / 'report.png')
        assert b.page_errors() == []
    finally:
        b.close()
