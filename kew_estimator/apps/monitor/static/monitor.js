// Copyright 2026 kew_estimator developers. Apache License 2.0.
'use strict';
(function () {
  const POLL_MS = 100;
  const MAX_POINTS = 40000;
  const RATES = ['p', 'q', 'r'];
  const VERDICT_TEXT = {go: 'GO', nogo: 'NO-GO', marginal: 'MARGINAL', none: 'NO TOLERANCES'};
  const st = {
    instance: null, flight: 0, seq: 0, t0: null, t: [], x: {}, s: {}, names: [],
    params: [], considered: [], kinds: {}, data: null, updates: 0, lastOk: null,
    failing: false, drawPending: false,
  };
  const $ = (id) => document.getElementById(id);

  // display scale and unit of a state, as the server's ICD table (kinds) gives them
  function scaleOf(name) {
    const kind = st.kinds[name];
    if (!kind) return {k: 1, unit: ''};
    return {k: kind.display_scale, unit: kind.display_unit};
  }

  function fmt(v, k, digits) {
    if (v === null || v === undefined || !Number.isFinite(v)) return '-';
    return (v * k).toFixed(digits);
  }

  function setValue(el, v, k, digits) {
    el.textContent = fmt(v, k, digits);
    el.dataset.value = (v === null || v === undefined) ? '' : String(v);
  }

  function clearHistory() {
    st.seq = 0; st.t = []; st.x = {}; st.s = {}; st.t0 = null;
  }

  // the parameters the flight is for get a card with a plot; the rest (rates aside:
  // thrust factors, structural deflections, mostly considered and never updated) one
  // folded table row each
  function isParameter(name) {
    const kind = st.kinds[name];
    return Boolean(kind && kind.parameter);
  }

  function buildConsidered(names) {
    const box = $('considered');
    const tab = $('considered-table');
    tab.textContent = '';
    box.hidden = names.length === 0;
    $('considered-summary').textContent =
      `${names.length} other states: thrust factors, structural deflection (those ` +
      'considered are carried for an honest \u03c3 and never updated)';
    for (const name of names) {
      const sc = scaleOf(name);
      const tr = document.createElement('tr');
      tr.id = 'row-' + name;
      tr.innerHTML = '<th></th><td><span class="v" data-value="">-</span> &plusmn; ' +
        '<span class="sig" data-value="">-</span> <span class="unit"></span></td>';
      tr.querySelector('th').textContent = name;
      tr.querySelector('.v').id = 'val-' + name;
      tr.querySelector('.sig').id = 'sig-' + name;
      tr.querySelector('.unit').textContent = sc.unit;
      tab.appendChild(tr);
    }
  }

  function buildCards(params) {
    const box = $('params');
    box.textContent = '';
    for (const name of params) {
      const sc = scaleOf(name);
      const card = document.createElement('div');
      card.className = 'card none';
      card.id = 'card-' + name;
      card.innerHTML =
        '<div class="card-head"><span class="card-name"></span>' +
        '<span class="badge none"></span></div>' +
        '<div class="value"><span class="v" data-value="">-</span> <span class="pm">&plusmn;' +
        '</span> <span class="sig" data-value="">-</span> <span class="unit"></span>' +
        ' <span class="pm">(1&sigma;)</span></div><div class="tol"></div><canvas></canvas>';
      card.querySelector('.card-name').textContent = name;
      card.querySelector('.badge').id = 'badge-' + name;
      card.querySelector('.v').id = 'val-' + name;
      card.querySelector('.sig').id = 'sig-' + name;
      card.querySelector('.unit').textContent = sc.unit;
      card.querySelector('.tol').id = 'tol-' + name;
      card.querySelector('canvas').id = 'plot-' + name;
      box.appendChild(card);
    }
  }

  function table(el, rows) {
    el.textContent = '';
    for (const row of rows) {
      const tr = document.createElement('tr');
      if (row.level && row.level !== 'ok') tr.className = row.level;
      if (row.key) tr.dataset.key = row.key;
      const th = document.createElement('th');
      th.textContent = row.label;
      const td = document.createElement('td');
      td.textContent = row.value;
      tr.appendChild(th); tr.appendChild(td);
      el.appendChild(tr);
    }
  }

  function apply(d, sentSince) {
    // the response holds the whole history when asked from 0 or when the server says so
    const full = d.history.reset || sentSince === 0;
    let take = true;
    if (d.server.instance !== st.instance || d.flight !== st.flight) {
      st.instance = d.server.instance;   // a restarted monitor or a new flight
      st.flight = d.flight;
      clearHistory();
      take = full;                       // otherwise the next poll asks from 0
    } else if (d.history.reset) {
      clearHistory();
    }
    st.kinds = d.kinds || {};
    const namesKey = d.names.join(',');
    if (namesKey !== st.names.join(',')) {
      st.names = d.names.slice();
      st.params = d.params.filter(isParameter);
      st.considered = d.params.filter((n) => !isParameter(n));
      buildCards(st.params);
      buildConsidered(st.considered);
    }
    if (!take) { st.data = d; render(d); return; }
    st.t0 = d.history.t0;
    for (const p of d.history.points) {
      st.t.push(p[1]);
      d.names.forEach((n, i) => {
        (st.x[n] = st.x[n] || []).push(p[2][i]);
        (st.s[n] = st.s[n] || []).push(p[3][i]);
      });
    }
    if (d.history.points.length) st.seq = d.history.points[d.history.points.length - 1][0];
    if (st.t.length > MAX_POINTS) {
      const keep = (a) => a.filter((_, i) => i % 2 === 0);
      st.t = keep(st.t);
      for (const n of st.names) { st.x[n] = keep(st.x[n]); st.s[n] = keep(st.s[n]); }
    }
    st.data = d;
    render(d);
    st.updates += 1;
    document.body.dataset.updates = String(st.updates);
    document.body.dataset.seq = String(st.seq);
    document.body.dataset.flight = String(st.flight);
    if (!st.drawPending) { st.drawPending = true; requestAnimationFrame(drawAll); }
  }

  function render(d) {
    const b = d.banner;
    const banner = $('banner');
    banner.className = 'banner ' + b.level;
    banner.dataset.mode = b.mode;
    $('banner-title').textContent = b.title;
    $('banner-detail').textContent = b.detail;
    const v = d.verdict.overall;
    const verdict = $('verdict');
    verdict.className = 'verdict ' + v;
    verdict.dataset.verdict = v;
    verdict.textContent = VERDICT_TEXT[v] || v;
    const stale = [d.staleness.estimate.text, d.staleness.diagnostics.text].filter((x) => x);
    showStale(stale.join(' \u2014 '));
    const clock = d.clock || {};
    $('clock').dataset.value = clock.elapsed_s === null || clock.elapsed_s === undefined
      ? '' : String(clock.elapsed_s);
    $('clock-elapsed').textContent = clock.elapsed || 'T+ -';
    $('clock-start').textContent = 'flight start ' + (clock.start_utc || '-');
    $('no-tolerances').hidden = Object.keys(d.config.tolerance).length > 0;
    const est = d.estimate;
    const tol = d.config.tolerance;
    for (const name of st.considered) {
      const sc = scaleOf(name);
      setValue($('val-' + name), est ? est.x[name] : null, sc.k, 3);
      setValue($('sig-' + name), est ? est.sigma[name] : null, sc.k, 3);
    }
    for (const name of st.params) {
      const sc = scaleOf(name);
      setValue($('val-' + name), est ? est.x[name] : null, sc.k, 3);
      setValue($('sig-' + name), est ? est.sigma[name] : null, sc.k, 3);
      const ver = d.verdict.states[name];
      const verdictName = ver ? ver.verdict : 'none';
      $('card-' + name).className = 'card ' + verdictName;
      $('card-' + name).dataset.verdict = verdictName;
      const badge = $('badge-' + name);
      badge.className = 'badge ' + verdictName;
      badge.textContent = ver ? VERDICT_TEXT[verdictName] : '';
      $('tol-' + name).textContent = ver
        ? `tolerance ${fmt(ver.nominal, sc.k, 1)} \u00b1 ${fmt(ver.tolerance, sc.k, 1)} ` +
          `${sc.unit}; deviation ${fmt(ver.deviation, sc.k, 2)} + ` +
          `${d.config.sigma_factor}\u03c3 ${fmt(ver.bound, sc.k, 2)}`
        : (name in tol ? '' : 'no tolerance configured');
    }
    const cg = d.cg;
    for (const a of ['x', 'y', 'z']) {
      const sc = scaleOf(a + '_cg');
      setValue($('cg-' + a), cg ? cg[a] : null, sc.k, 3);
      $('cg-unit-' + a).textContent = sc.unit;
    }
    // the stamp itself stays in data-value; people read time from the flight's start
    const cgt = cg && cg.t !== null ? cg.t : null;
    const t0 = clock.t0 === undefined ? null : clock.t0;
    $('cg-t').textContent = cgt === null ? '-'
      : (t0 === null ? cgt.toFixed(3) + ' s' : `T+${(cgt - t0).toFixed(3)} s`);
    $('cg-t').dataset.value = cgt === null ? '' : String(cgt);
    table($('rates'), RATES.filter((n) => est && n in est.x).map((n) => {
      const sc = scaleOf(n);
      return {label: n,
              value: `${fmt(est.x[n], sc.k, 2)} \u00b1 ${fmt(est.sigma[n], sc.k, 2)} ${sc.unit}`};
    }));
    const filt = d.filter;
    const rows = filt ? [{label: 'status', value: filt.message,
                          level: filt.level_name === 'stale' ? 'warn' : filt.level_name},
                         {label: 'mode', value: filt.mode || '-'}] : [];
    table($('filter'), rows.concat(d.filter_rows));
    table($('health'), d.health);
    const restarts = d.node_restarts ? `; node restarted ${d.node_restarts}\u00d7` : '';
    const rate = est ? `${est.rate_hz.toFixed(0)} estimates/s` : 'no estimates';
    const tolText = Object.keys(d.config.tolerance).length
      ? `tolerances from ${d.config.source}`
      : `no tolerances in ${d.config.source || '(no parameter file)'}`;
    $('footer').textContent = `flight ${d.flight}, ${st.t.length} points, ${rate}${restarts}` +
      `; ${tolText}; updated ` +
      new Date(d.server.wall_time * 1000).toISOString().replace('T', ' ').slice(0, 23) +
      ' UTC';
  }

  function showStale(text) {
    const el = $('staleness');
    el.hidden = !text;
    el.textContent = text;
  }

  function niceStep(range, n) {
    const raw = range / n;
    const p = Math.pow(10, Math.floor(Math.log10(raw)));
    const m = raw / p;
    return (m < 1.5 ? 1 : m < 3 ? 2 : m < 7 ? 5 : 10) * p;
  }

  // tick values in display units and their labels, all with the decimals of the step
  function ticks(lo, hi, step) {
    const decimals = Math.max(0, Math.min(8, -Math.floor(Math.log10(step) + 1e-9)));
    const out = [];
    for (let i = Math.ceil(lo / step); i * step <= hi + step * 1e-9; i++) {
      const v = i * step;
      out.push({v: v, text: (Math.abs(v) < step / 1e6 ? 0 : v).toFixed(decimals)});
    }
    return out;
  }

  function drawAll() {
    st.drawPending = false;
    const d = st.data;
    if (!d) return;
    for (const name of st.params) {
      const canvas = $('plot-' + name);
      if (canvas) draw(canvas, name, d);
    }
  }

  function draw(canvas, name, d) {
    const dpr = window.devicePixelRatio || 1;
    const w = canvas.clientWidth, h = canvas.clientHeight;
    if (canvas.width !== Math.round(w * dpr) || canvas.height !== Math.round(h * dpr)) {
      canvas.width = Math.round(w * dpr); canvas.height = Math.round(h * dpr);
    }
    const ctx = canvas.getContext('2d');
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.clearRect(0, 0, w, h);
    const T = st.t, X = st.x[name] || [], S = st.s[name] || [];
    const sc = scaleOf(name);
    // the unit and the band legend get a strip of their own above the plot, so no
    // tick label runs under them; the left margin is as wide as the widest label
    const R = 14, TOP = 18, B = 18;
    ctx.font = '11px system-ui, sans-serif';
    ctx.fillStyle = '#94a3b8';
    if (!T.length || st.t0 === null) {
      ctx.fillText('no estimate yet', 60, TOP + (h - TOP - B) / 2);
      return;
    }
    const t0 = st.t0;
    const tmax = Math.max(T[T.length - 1] - t0, 1e-3);
    let lo = Infinity, hi = -Infinity;
    for (const v of X) { if (v !== null) { lo = Math.min(lo, v); hi = Math.max(hi, v); } }
    const ver = d.verdict.states[name];
    if (ver) {
      lo = Math.min(lo, ver.nominal - ver.tolerance);
      hi = Math.max(hi, ver.nominal + ver.tolerance);
    }
    const k = d.config.sigma_factor;
    const kb = Math.max(k, 1);
    // the latest estimate's whole k-sigma band is always inside the axes (the early,
    // wide bands of the start-up may run off them)
    const lastS = S[S.length - 1];
    const lastX = X[X.length - 1];
    let bandLo = null, bandHi = null;
    if (lastS !== null && Number.isFinite(lastS) && lastX !== null) {
      bandLo = lastX - kb * lastS; bandHi = lastX + kb * lastS;
      lo = Math.min(lo, bandLo); hi = Math.max(hi, bandHi);
    }
    if (!Number.isFinite(lo) || !Number.isFinite(hi)) { lo = -1e-3; hi = 1e-3; }
    if (hi - lo < 1e-6) { lo -= 5e-4; hi += 5e-4; }
    const pad = 0.06 * (hi - lo); lo -= pad; hi += pad;
    const yt = ticks(lo * sc.k, hi * sc.k, niceStep((hi - lo) * sc.k, 4));
    let labelW = 0;
    for (const tk of yt) labelW = Math.max(labelW, ctx.measureText(tk.text).width);
    const L = Math.ceil(labelW) + 10;
    const pw = w - L - R, ph = h - TOP - B;
    const px = (t) => L + (t - t0) / tmax * pw;
    const py = (v) => TOP + (hi - v) / (hi - lo) * ph;
    // for tests and screen readers: what the axes hold, in display units
    Object.assign(canvas.dataset, {
      ylo: String(lo * sc.k), yhi: String(hi * sc.k), left: String(L),
      labelWidth: String(labelW), ticks: yt.map((tk) => tk.text).join(' '),
      bandLo: bandLo === null ? '' : String(bandLo * sc.k),
      bandHi: bandHi === null ? '' : String(bandHi * sc.k), unit: sc.unit,
    });
    // grid and y ticks in display units
    ctx.strokeStyle = '#334155'; ctx.lineWidth = 1;
    ctx.textAlign = 'right'; ctx.textBaseline = 'middle';
    for (const tk of yt) {
      const y = Math.round(py(tk.v / sc.k)) + 0.5;
      ctx.beginPath(); ctx.moveTo(L, y); ctx.lineTo(L + pw, y); ctx.stroke();
      ctx.fillText(tk.text, L - 4, y);
    }
    const tstep = niceStep(tmax, 6);
    ctx.textAlign = 'center'; ctx.textBaseline = 'top';
    for (let t = 0; t <= tmax + 1e-9; t += tstep) {
      const x = Math.round(px(t0 + t)) + 0.5;
      ctx.beginPath(); ctx.moveTo(x, TOP); ctx.lineTo(x, TOP + ph); ctx.stroke();
      ctx.fillText(t.toFixed(tstep < 1 ? 1 : 0) + ' s', x, TOP + ph + 3);
    }
    ctx.save();
    ctx.beginPath(); ctx.rect(L, TOP, pw, ph); ctx.clip();
    const stride = Math.max(1, Math.floor(T.length / (pw * 2)));
    const idx = [];
    for (let i = 0; i < T.length; i += stride) idx.push(i);
    if (idx[idx.length - 1] !== T.length - 1) idx.push(T.length - 1);
    // k-sigma (light) and 1-sigma (dark) bands
    const band = (m, colour) => {
      ctx.beginPath();
      let first = true;
      for (const i of idx) {
        if (X[i] === null || S[i] === null) continue;
        const y = py(X[i] + m * S[i]);
        if (first) { ctx.moveTo(px(T[i]), y); first = false; } else ctx.lineTo(px(T[i]), y);
      }
      for (let j = idx.length - 1; j >= 0; j--) {
        const i = idx[j];
        if (X[i] === null || S[i] === null) continue;
        ctx.lineTo(px(T[i]), py(X[i] - m * S[i]));
      }
      ctx.closePath();
      ctx.fillStyle = colour;
      ctx.fill();
    };
    if (k > 1) band(k, 'rgba(56, 189, 248, 0.16)');
    band(1, 'rgba(56, 189, 248, 0.38)');
    // tolerance band edges
    if (ver) {
      ctx.setLineDash([6, 4]); ctx.strokeStyle = '#f87171'; ctx.lineWidth = 1.2;
      for (const v of [ver.nominal - ver.tolerance, ver.nominal + ver.tolerance]) {
        ctx.beginPath(); ctx.moveTo(L, py(v)); ctx.lineTo(L + pw, py(v)); ctx.stroke();
      }
      ctx.setLineDash([]);
    }
    // estimate
    ctx.beginPath();
    let started = false;
    for (const i of idx) {
      if (X[i] === null) { started = false; continue; }
      if (!started) { ctx.moveTo(px(T[i]), py(X[i])); started = true; }
      else ctx.lineTo(px(T[i]), py(X[i]));
    }
    ctx.strokeStyle = '#f8fafc'; ctx.lineWidth = 1.6;
    ctx.stroke();
    ctx.restore();
    ctx.strokeStyle = '#475569';
    ctx.strokeRect(L + 0.5, TOP + 0.5, pw, ph);
    ctx.fillStyle = '#94a3b8'; ctx.textAlign = 'left'; ctx.textBaseline = 'top';
    ctx.fillText(sc.unit ? `[${sc.unit}]` : '[-]', 2, 2);
    ctx.textAlign = 'right';
    ctx.fillText((k > 1 ? `band 1\u03c3 and ${k}\u03c3` : 'band 1\u03c3') +
                 '; time from flight start', L + pw, 2);
  }

  async function poll() {
    const started = performance.now();
    const ctl = new AbortController();
    const timer = setTimeout(() => ctl.abort(), 3000);
    try {
      const since = st.seq;
      const r = await fetch(`/api/state?since=${since}&flight=${st.flight}`,
                            {cache: 'no-store', signal: ctl.signal});
      if (!r.ok) throw new Error('HTTP ' + r.status);
      apply(await r.json(), since);
      st.lastOk = performance.now();
      st.failing = false;
    } catch (e) {
      st.failing = true;
      const since = st.lastOk === null ? null : (performance.now() - st.lastOk) / 1000;
      const banner = $('banner');
      banner.className = 'banner stale';
      banner.dataset.mode = 'unreachable';
      $('banner-title').textContent = 'MONITOR OFFLINE';
      $('banner-detail').textContent = 'the monitor server does not answer';
      showStale(since === null ? 'no answer from the monitor server yet'
                               : `no answer from the monitor server for ${since.toFixed(1)} s`);
    } finally {
      clearTimeout(timer);
      setTimeout(poll, Math.max(0, POLL_MS - (performance.now() - started)));
    }
  }

  window.addEventListener('resize', () => {
    if (!st.drawPending) { st.drawPending = true; requestAnimationFrame(drawAll); }
  });
  poll();
})();
