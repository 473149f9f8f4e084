// S3D-OWNS live view: plain JavaScript, no build step, nothing loaded from elsewhere.
// It uses the planner's HTTP API (docs/architecture.md 3.3): /v1/maps, /v1/plans, /v1/executions, and
// /v1/robots/stream (Server-Sent Events read with fetch, so that the API token travels as a header).
// The token, when the planner has one (S3D_API_TOKEN), is kept in sessionStorage for this tab only.
// window.s3dView exposes the page's state (maps, plans, robots, execution) for tests and the console.
'use strict';

(() => {
  const TOKEN_KEY = 's3d_api_token';
  const SVG_NS = 'http://www.w3.org/2000/svg';
  const TRAIL_MAX = 4000;
  const TERMINAL = new Set(['succeeded', 'failed', 'error']);
  // viridis, 9 stops
  const VIRIDIS = [[68, 1, 84], [71, 44, 122], [59, 81, 139], [44, 113, 142], [33, 144, 141], [39, 173, 129],
    [92, 200, 99], [170, 220, 50], [253, 231, 37]];
  const MAP_BRIGHTNESS = 0.8;  // the height image a little darker than the plans drawn over it

  const $ = (id) => document.getElementById(id);
  const view = {
    maps: [], map: null, plans: [], selected: null, robots: {}, execution: null,
    stream: 'off', streamMessages: 0, query: {start: null, goal: null, next: 'start'},
  };
  window.s3dView = view;

  // ---------------------------------------------------------------- API
  const token = () => sessionStorage.getItem(TOKEN_KEY) || '';
  function authHeaders(extra) {
    const h = Object.assign({}, extra || {});
    if (token()) h.Authorization = 'Bearer ' + token();
    return h;
  }
  class ApiError extends Error {
    constructor(status, code, detail) { super(code ? `${code}: ${detail}` : `HTTP ${status}`); this.status = status; this.code = code; }
  }
  async function api(method, path, body) {
    const opt = {method, headers: authHeaders(body === undefined ? {} : {'Content-Type': 'application/json'})};
    if (body !== undefined) opt.body = JSON.stringify(body);
    const r = await fetch(path, opt);
    let data = null;
    try { data = await r.json(); } catch (e) { data = null; }
    if (!r.ok) {
      if (r.status === 401) needToken();
      throw new ApiError(r.status, data && data.code, data && data.detail);
    }
    return data;
  }
  function say(msg, isError) {
    const s = $('status');
    s.textContent = msg;
    s.className = isError ? 'error' : '';
  }
  function needToken() {
    say('This planner needs its API token (S3D_API_TOKEN): enter it at the top right.', true);
    $('token').focus();
  }
  const sleep = (ms) => new Promise((res) => setTimeout(res, ms));

  // ---------------------------------------------------------------- geometry
  // The overlay's user units are world metres with y flipped: (x, y) -> (x, -y).
  const P = (x, y) => `${x.toFixed(3)},${(-y).toFixed(3)}`;
  function svg(tag, attrs, parent) {
    const el = document.createElementNS(SVG_NS, tag);
    for (const [k, v] of Object.entries(attrs || {})) el.setAttribute(k, v);
    if (parent) parent.appendChild(el);
    return el;
  }
  function worldAt(ev) {
    const m = $('overlay').getScreenCTM();
    if (!m) return null;
    const p = new DOMPoint(ev.clientX, ev.clientY).matrixTransform(m.inverse());
    return {x: p.x, y: -p.y};
  }
  const deg = (rad) => rad * 180 / Math.PI;
  const rad = (d) => d * Math.PI / 180;
  const fmt = (v, n) => (v === null || v === undefined || Number.isNaN(v) ? '–' : Number(v).toFixed(n));

  // ---------------------------------------------------------------- map
  function colour(t) {
    const u = Math.min(1, Math.max(0, t)) * (VIRIDIS.length - 1);
    const i = Math.min(VIRIDIS.length - 2, Math.floor(u));
    const f = u - i;
    return VIRIDIS[i].map((a, k) => MAP_BRIGHTNESS * (a + f * (VIRIDIS[i + 1][k] - a)));
  }
  function drawLegend(zmin, zmax) {
    const bar = $('legend-bar');
    const ctx = bar.getContext('2d');
    const img = ctx.createImageData(bar.width, 1);
    for (let i = 0; i < bar.width; i++) {
      const c = colour(i / (bar.width - 1));
      img.data.set([c[0], c[1], c[2], 255], 4 * i);
    }
    ctx.putImageData(img, 0, 0);
    $('legend-min').textContent = `${zmin.toFixed(2)} m`;
    $('legend-max').textContent = `${zmax.toFixed(2)} m  height`;
  }
  function drawHeights(detail) {
    const [rows, cols] = detail.shape;
    const h = detail.heights;
    let zmin = Infinity, zmax = -Infinity;
    for (const row of h) for (const z of row) if (z !== null) { if (z < zmin) zmin = z; if (z > zmax) zmax = z; }
    if (!(zmax > zmin)) { zmax = zmin + 1; }
    const canvas = $('map-canvas');
    canvas.width = cols; canvas.height = rows;
    const ctx = canvas.getContext('2d');
    const img = ctx.createImageData(cols, rows);
    const res = detail.resolution;
    const at = (r, c) => {
      const z = h[Math.min(rows - 1, Math.max(0, r))][Math.min(cols - 1, Math.max(0, c))];
      return z === null ? 0 : z;
    };
    for (let r = 0; r < rows; r++) {
      for (let c = 0; c < cols; c++) {
        const z = h[r][c];
        const o = 4 * (r * cols + c);
        if (z === null) {  // unknown: a grey checker
          const g = ((r >> 2) + (c >> 2)) % 2 ? 90 : 60;
          img.data.set([g, g, g, 255], o);
          continue;
        }
        // hillshade from the upper left, so steps and walls show as edges
        const dzdx = (at(r, c + 1) - at(r, c - 1)) / (2 * res);
        const dzdy = (at(r - 1, c) - at(r + 1, c)) / (2 * res);
        const shade = Math.min(1.15, Math.max(0.55, 1 + 0.35 * (dzdy - dzdx) / Math.sqrt(1 + dzdx * dzdx + dzdy * dzdy)));
        const col = colour((z - zmin) / (zmax - zmin));
        img.data.set([col[0] * shade, col[1] * shade, col[2] * shade, 255], o);
      }
    }
    ctx.putImageData(img, 0, 0);
    drawLegend(zmin, zmax);
  }
  function layout() {
    const m = view.map;
    if (!m) return;
    const stage = $('stage');
    const [x0, x1, y0, y1] = m.extent;
    const w = x1 - x0, hgt = y1 - y0;
    const availW = stage.clientWidth - 16, availH = stage.clientHeight - 48;
    const scale = Math.max(1, Math.min(availW / w, availH / hgt));
    const v = $('view');
    v.style.width = `${Math.floor(w * scale)}px`;
    v.style.height = `${Math.floor(hgt * scale)}px`;
    const o = $('overlay');
    o.setAttribute('viewBox', `${x0} ${-y1} ${w} ${hgt}`);
    o.setAttribute('preserveAspectRatio', 'none');
  }
  async function loadMaps() {
    view.maps = await api('GET', '/v1/maps');
    const sel = $('map');
    const keep = sel.value || new URLSearchParams(location.search).get('map') || 'min_energy';
    sel.replaceChildren();
    for (const m of view.maps) {
      const o = document.createElement('option');
      o.value = m.map_id;
      o.textContent = m.builtin ? m.name : `${m.name || m.map_id} (${m.map_id})`;
      sel.appendChild(o);
    }
    sel.value = view.maps.some((m) => m.map_id === keep) ? keep : (view.maps[0] || {}).map_id;
    await selectMap(sel.value);
  }
  async function selectMap(mapId) {
    if (!mapId) return;
    say(`loading map ${mapId} …`);
    const detail = await api('GET', `/v1/maps/${encodeURIComponent(mapId)}`);
    view.map = detail;
    const [x0, x1, y0, y1] = detail.extent;
    $('map-info').textContent = `${(x1 - x0).toFixed(1)} × ${(y1 - y0).toFixed(1)} m, ${detail.resolution} m/cell` +
      (detail.description ? ` — ${detail.description}` : '');
    drawHeights(detail);
    layout();
    const s = detail.suggested_start, g = detail.suggested_goal;
    setQuery(s ? {x: s.x, y: s.y, heading: s.heading || 0} : null, g ? {x: g.x, y: g.y} : null);
    renderPlans();
    say(`map ${detail.name || mapId}: click the map to set the start, then the goal; then Plan.`);
  }

  // ---------------------------------------------------------------- query (start, goal)
  function setQuery(start, goal) {
    if (start) { $('sx').value = fmt(start.x, 2); $('sy').value = fmt(start.y, 2); $('sh').value = fmt(deg(start.heading || 0), 0); }
    if (goal) { $('gx').value = fmt(goal.x, 2); $('gy').value = fmt(goal.y, 2); }
    drawQuery();
  }
  function readQuery() {
    const num = (id) => { const v = $(id).value.trim(); return v === '' ? null : Number(v); };
    const start = {x: num('sx'), y: num('sy'), heading: rad(num('sh') || 0)};
    const goal = {x: num('gx'), y: num('gy')};
    const gh = num('gh');
    if (gh !== null) goal.heading = rad(gh);
    return {start, goal};
  }
  function drawQuery() {
    const layer = $('layer-query');
    layer.replaceChildren();
    const {start, goal} = readQuery();
    if (start.x !== null && start.y !== null) {
      svg('line', {class: 'q-head', x1: start.x, y1: -start.y, x2: start.x + 0.5 * Math.cos(start.heading),
        y2: -(start.y + 0.5 * Math.sin(start.heading))}, layer);
      svg('circle', {class: 'q-start', cx: start.x, cy: -start.y, r: 0.15}, layer);
    }
    if (goal.x !== null && goal.y !== null) {
      if (goal.heading !== undefined) {
        svg('line', {class: 'q-goal-head', x1: goal.x, y1: -goal.y, x2: goal.x + 0.5 * Math.cos(goal.heading),
          y2: -(goal.y + 0.5 * Math.sin(goal.heading))}, layer);
      }
      const s = 0.18;
      svg('rect', {class: 'q-goal', x: goal.x - s / 2, y: -goal.y - s / 2, width: s, height: s}, layer);
    }
  }
  function onMapClick(ev) {
    const p = worldAt(ev);
    if (!p || !view.map) return;
    if (view.query.next === 'start') {
      $('sx').value = p.x.toFixed(2); $('sy').value = p.y.toFixed(2);
      view.query.next = 'goal';
      say(`start (${p.x.toFixed(2)}, ${p.y.toFixed(2)}); now click the goal`);
    } else {
      $('gx').value = p.x.toFixed(2); $('gy').value = p.y.toFixed(2);
      view.query.next = 'start';
      say(`goal (${p.x.toFixed(2)}, ${p.y.toFixed(2)}); Plan when ready (the next click moves the start)`);
    }
    drawQuery();
  }

  // ---------------------------------------------------------------- plans
  async function plan() {
    if (!view.map) return;
    const {start, goal} = readQuery();
    if ([start.x, start.y, goal.x, goal.y].some((v) => v === null || Number.isNaN(v))) {
      say('set a start and a goal first (click the map)', true);
      return;
    }
    const which = $('planner').value === 'both' ? ['s3d', 'obstacle_avoidance'] : [$('planner').value];
    const btn = $('plan-btn');
    btn.disabled = true;
    let first = null;
    try {
      for (const planner of which) {
        const body = {map_id: view.map.map_id, start, goal, objective: $('objective').value, planner,
          cost_model: $('cost-model').value, samples: Number($('samples').value) || 1000,
          seed: Number($('seed').value) || 0};
        say(`planning ${planner === 's3d' ? 'S3D' : 'baseline'} on ${view.map.name} (${body.objective}) …`);
        const t0 = performance.now();
        try {
          const p = await api('POST', '/v1/plans', body);
          view.plans.push(p);
          first = first || p.plan_id;
          view.selected = first;  // with "both", the S3D plan stays the one to execute
          renderPlans();
          const t = p.totals || {};
          say(`${label(p)}: ${p.waypoints.length} waypoints, ${fmt(t.energy_j, 0)} J, ${fmt(t.time_s, 1)} s, ` +
            `p = ${fmt(t.success_p, 2)} (${((performance.now() - t0) / 1000).toFixed(1)} s)`);
        } catch (e) {
          say(`plan failed: ${e.message}`, true);
        }
      }
    } finally {
      btn.disabled = false;
    }
  }
  const kind = (p) => (p.request.planner === 's3d' ? 's3d' : 'baseline');
  const label = (p) => `${kind(p) === 's3d' ? 'S3D' : 'baseline'} ${p.request.objective}`;
  function renderPlans() {
    const list = $('plans');
    list.replaceChildren();
    const layer = $('layer-plans');
    layer.replaceChildren();
    const here = view.plans.filter((p) => view.map && p.map_id === view.map.map_id);
    for (const p of here) {
      const li = document.createElement('li');
      li.dataset.planId = p.plan_id;
      if (p.plan_id === view.selected) li.className = 'selected';
      const sw = document.createElement('span'); sw.className = `swatch ${kind(p)}`;
      const what = document.createElement('span'); what.className = 'what';
      const t = p.totals || {};
      what.textContent = `${label(p)} · ${fmt(t.energy_j, 0)} J · ${fmt(t.time_s, 1)} s · p ${fmt(t.success_p, 2)}`;
      what.title = p.plan_id;
      const del = document.createElement('button'); del.textContent = '×'; del.title = 'remove from the view';
      del.addEventListener('click', (ev) => {
        ev.stopPropagation();
        view.plans = view.plans.filter((q) => q.plan_id !== p.plan_id);
        if (view.selected === p.plan_id) view.selected = null;
        renderPlans();
      });
      li.append(sw, what, del);
      li.addEventListener('click', () => { view.selected = p.plan_id; renderPlans(); });
      list.appendChild(li);
      drawPlan(p, layer);
    }
    $('exec-btn').disabled = !view.selected;
    renderFailure();
  }
  function drawPlan(p, layer) {
    const g = svg('g', {class: `plan ${kind(p)}${p.plan_id === view.selected ? ' selected' : ' dim'}`,
      'data-plan-id': p.plan_id, 'data-planner': p.request.planner}, layer);
    const pts = p.waypoints.map((w) => P(w.x, w.y)).join(' ');
    svg('polyline', {class: 'plan-halo', points: pts}, g);
    svg('polyline', {class: 'plan-line', points: pts, 'data-points': p.waypoints.length}, g);
    p.waypoints.forEach((w, i) => {
      const h = w.heading === null || w.heading === undefined ? null : w.heading;
      if (h !== null) {
        svg('line', {class: 'hd', x1: w.x, y1: -w.y, x2: w.x + 0.3 * Math.cos(h), y2: -(w.y + 0.3 * Math.sin(h))}, g);
      }
      svg('circle', {class: 'wp', cx: w.x, cy: -w.y, r: i === 0 ? 0.09 : 0.07}, g);
    });
    (p.edges || []).forEach((e, i) => {
      const a = p.waypoints[i], b = p.waypoints[i + 1];
      const hit = svg('line', {class: 'edge-hit', x1: a.x, y1: -a.y, x2: b.x, y2: -b.y, 'data-edge': i}, g);
      hit.addEventListener('mousemove', (ev) => showEdge(ev, p, i));
      hit.addEventListener('mouseleave', () => { $('tooltip').hidden = true; });
      hit.addEventListener('click', (ev) => { ev.stopPropagation(); view.selected = p.plan_id; renderPlans(); });
    });
  }
  function showEdge(ev, p, i) {
    const e = p.edges[i];
    const lines = [`${label(p)} — edge ${i} (waypoint ${i} → ${i + 1})`,
      `length ${fmt(e.length_m, 2)} m, turn ${fmt(deg(e.turn_rad), 0)}°`,
      `predicted: ${fmt(e.energy_j, 0)} J, ${fmt(e.time_s, 2)} s, success ${fmt(e.success_p, 3)}`];
    const ex = view.execution;
    if (ex && ex.plan_id === p.plan_id) {
      const m = (ex.edges || []).find((r) => r.edge === i);
      if (m) lines.push(`measured: ${m.status}, ${fmt(m.energy_j, 0)} J, ${fmt(m.time_s, 2)} s`);
    }
    const tip = $('tooltip');
    tip.textContent = lines.join('\n');
    const box = $('stage').getBoundingClientRect();
    tip.style.left = `${ev.clientX - box.left + 14}px`;
    tip.style.top = `${ev.clientY - box.top + 14}px`;
    tip.hidden = false;
  }

  // ---------------------------------------------------------------- executions
  async function execute() {
    const p = view.plans.find((q) => q.plan_id === view.selected);
    if (!p) return;
    const body = {robot_id: $('robot').value, trials: Number($('trials').value) || 1};
    const policy = $('policy').value.trim();
    if (policy) body.policy = policy;
    const btn = $('exec-btn');
    btn.disabled = true;
    view.starting = true;  // states of the new execution may come before its id: do not adopt it meanwhile
    try {
      const rec = await api('POST', `/v1/plans/${p.plan_id}/executions`, body);
      adopted.add(rec.execution_id);
      view.execution = rec;
      const r = view.robots[body.robot_id];
      if (r) r.trail = [];
      renderExecution();
      say(`${rec.execution_id}: ${label(p)} sent to ${body.robot_id}`);
      await follow(rec.execution_id);
    } catch (e) {
      const hint = e.code === 'robot_unavailable' ? ' — is a sim running? `make serve` starts one' : '';
      say(`execution failed: ${e.message}${hint}`, true);
    } finally {
      view.starting = false;
      btn.disabled = !view.selected;
    }
  }
  async function follow(eid) {
    for (;;) {
      if (!view.execution || view.execution.execution_id !== eid) return;
      try {
        view.execution = await api('GET', `/v1/executions/${eid}`);
      } catch (e) {
        say(`execution ${eid}: ${e.message}`, true);
        return;
      }
      renderExecution();
      if (TERMINAL.has(view.execution.status)) {
        const x = view.execution;
        say(`${eid}: ${x.status}${x.outcome ? ` (${x.outcome})` : ''}${x.message ? ` — ${x.message}` : ''}`,
          x.status !== 'succeeded');
        return;
      }
      await sleep(400);
    }
  }
  // Watch an execution this page did not start (curl, another tab, ?execution=): load its plan, show its map.
  const adopted = new Set();
  async function adopt(eid) {
    if (adopted.has(eid)) return;
    adopted.add(eid);
    try {
      const x = await api('GET', `/v1/executions/${encodeURIComponent(eid)}`);
      const p = await loadPlan(x.plan_id);
      if (view.map && p.map_id !== view.map.map_id) {
        $('map').value = p.map_id;
        await selectMap(p.map_id);
      }
      view.selected = p.plan_id;
      view.execution = x;
      renderPlans();
      renderExecution();
      say(`watching ${eid} on ${x.robot_id} (${label(p)})`);
      await follow(eid);
    } catch (e) {
      say(`could not follow ${eid}: ${e.message}`, true);
    }
  }
  async function loadPlan(pid) {
    let p = view.plans.find((q) => q.plan_id === pid);
    if (!p) {
      p = await api('GET', `/v1/plans/${encodeURIComponent(pid)}`);
      if (!view.plans.some((q) => q.plan_id === pid)) view.plans.push(p);
    }
    return p;
  }

  // The edge an execution failed on: the first measured edge not reached, else the one after the last reached.
  function failedEdge(x) {
    if (!x || (x.status !== 'failed' && x.status !== 'error')) return null;
    const bad = (x.edges || []).find((e) => e.status !== 'reached');
    if (bad) return {edge: bad.edge, why: bad.status};
    return {edge: x.waypoints_reached || 0, why: x.outcome || x.status};
  }
  function renderLive(s) {
    const el = $('exec-live');
    if (!el) return;
    el.textContent = s.status === 'executing'
      ? `live: toward waypoint ${s.waypoint_index ?? '–'}, ${fmt(s.energy_j, 0)} J, sim ${fmt(s.sim_time_s, 1)} s`
      : '';
  }
  function renderExecution() {
    const x = view.execution;
    const box = $('execution');
    box.replaceChildren();
    if (!x) return;
    const head = document.createElement('p');
    const st = document.createElement('b'); st.className = `st-${x.status}`; st.textContent = x.status;
    head.append(`${x.execution_id} on ${x.robot_id}: `, st, x.outcome ? ` (${x.outcome})` : '',
      ` — ${x.waypoints_reached} waypoint(s) reached`);
    head.id = 'exec-status';
    head.dataset.status = x.status;
    box.appendChild(head);
    const live = document.createElement('p');
    live.id = 'exec-live';
    live.className = 'muted';
    box.appendChild(live);
    const r = view.robots[x.robot_id];
    if (r && r.state.execution_id === x.execution_id && !TERMINAL.has(x.status)) renderLive(r.state);
    const fe = failedEdge(x);
    if (fe) {
      const f = document.createElement('p');
      f.className = 'st-failed';
      f.id = 'exec-failed-edge';
      f.textContent = `failed on edge ${fe.edge}: ${fe.why}${x.message ? ` — ${x.message}` : ''}`;
      box.appendChild(f);
    }
    const p = view.plans.find((q) => q.plan_id === x.plan_id);
    const tbl = document.createElement('table');
    tbl.innerHTML = '<tr><th>edge</th><th>status</th><th>energy J</th><th>pred.</th><th>time s</th><th>pred.</th></tr>';
    for (const e of x.edges || []) {
      const pe = p && p.edges ? p.edges[e.edge] : null;
      const tr = document.createElement('tr');
      for (const [v, cls] of [[e.edge, ''], [e.status, `st-${e.status}`], [fmt(e.energy_j, 0), ''],
        [pe ? fmt(pe.energy_j, 0) : '–', 'muted'], [fmt(e.time_s, 2), ''], [pe ? fmt(pe.time_s, 2) : '–', 'muted']]) {
        const td = document.createElement('td'); td.textContent = v; if (cls) td.className = cls; tr.appendChild(td);
      }
      tbl.appendChild(tr);
    }
    if (x.totals) {
      const tr = document.createElement('tr');
      const pt = x.predicted_totals || {};
      for (const v of ['total', '', fmt(x.totals.energy_j, 0), fmt(pt.energy_j, 0), fmt(x.totals.time_s, 2), fmt(pt.time_s, 2)]) {
        const td = document.createElement('td'); td.textContent = v; tr.appendChild(td);
      }
      tbl.appendChild(tr);
    }
    box.appendChild(tbl);
    renderFailure();
  }
  function renderFailure() {
    const layer = $('layer-fail');
    layer.replaceChildren();
    const x = view.execution;
    const fe = failedEdge(x);
    const p = x && view.plans.find((q) => q.plan_id === x.plan_id);
    if (!fe || !p || !view.map || p.map_id !== view.map.map_id) return;
    const i = Math.min(fe.edge, p.waypoints.length - 2);
    const a = p.waypoints[Math.max(0, i)], b = p.waypoints[Math.max(0, i) + 1];
    svg('line', {class: 'fail-edge', x1: a.x, y1: -a.y, x2: b.x, y2: -b.y, 'data-edge': i}, layer);
    const mx = (a.x + b.x) / 2, my = (a.y + b.y) / 2, s = 0.18;
    svg('line', {class: 'fail-mark', x1: mx - s, y1: -(my - s), x2: mx + s, y2: -(my + s)}, layer);
    svg('line', {class: 'fail-mark', x1: mx - s, y1: -(my + s), x2: mx + s, y2: -(my - s)}, layer);
  }

  // ---------------------------------------------------------------- robots (SSE over fetch)
  let streamAbort = null;
  let drawPending = false;
  function setLive(state, text) {
    view.stream = state;
    const b = $('live');
    b.className = `badge ${state === 'on' ? 'on' : state === 'wait' ? 'wait' : 'off'}`;
    b.textContent = text;
  }
  function onState(s) {
    let r = view.robots[s.robot_id];
    if (!r) {
      r = view.robots[s.robot_id] = {state: s, trail: [], execution_id: null};
      const sel = $('robot');
      if (![...sel.options].some((o) => o.value === s.robot_id)) {
        const o = document.createElement('option'); o.value = o.textContent = s.robot_id; sel.appendChild(o);
      }
    }
    if (s.execution_id && s.execution_id !== r.execution_id) { r.trail = []; r.execution_id = s.execution_id; }
    const last = r.trail[r.trail.length - 1];
    if (!last || Math.hypot(s.x - last[0], s.y - last[1]) > 0.02) {
      r.trail.push([s.x, s.y]);
      if (r.trail.length > TRAIL_MAX) r.trail.splice(0, r.trail.length - TRAIL_MAX);
    }
    r.state = s;
    const x = view.execution;
    if (s.execution_id && s.status === 'executing' && !adopted.has(s.execution_id) && !view.starting &&
        (!x || TERMINAL.has(x.status))) adopt(s.execution_id);
    if (x && s.execution_id === x.execution_id && !TERMINAL.has(x.status)) renderLive(s);
    if (!drawPending) { drawPending = true; requestAnimationFrame(drawRobots); }
  }
  function drawRobots() {
    drawPending = false;
    const layer = $('layer-robots');
    layer.replaceChildren();
    for (const [id, r] of Object.entries(view.robots)) {
      const g = svg('g', {class: 'robot', 'data-robot-id': id, 'data-trail': r.trail.length}, layer);
      if (r.trail.length > 1) svg('polyline', {class: 'trail', points: r.trail.map(([x, y]) => P(x, y)).join(' ')}, g);
      const s = r.state;
      const body = svg('g', {transform: `translate(${s.x.toFixed(3)} ${(-s.y).toFixed(3)}) rotate(${(-deg(s.yaw)).toFixed(1)})`}, g);
      svg('path', {class: 'robot-body', d: 'M 0.36 0 L -0.3 0.17 L -0.2 0 L -0.3 -0.17 Z'}, body);
      const t = svg('text', {class: 'robot-label', x: (s.x + 0.3).toFixed(3), y: (-s.y - 0.3).toFixed(3)}, g);
      t.textContent = `${id}${s.status === 'executing' ? ' ▶' : ''}`;
    }
  }
  function onEvent(e) {
    const x = view.execution;
    if (x && e.execution_id === x.execution_id && !TERMINAL.has(x.status) && e.kind === 'waypoint_reached') {
      say(`${e.robot_id}: waypoint ${e.waypoint} reached (${fmt(e.time_s, 1)} s)`);
    }
  }
  function handleBlock(block) {
    let ev = 'message';
    const data = [];
    for (const line of block.split('\n')) {
      if (line.startsWith('event:')) ev = line.slice(6).trim();
      else if (line.startsWith('data:')) data.push(line.slice(5).trim());
    }
    if (!data.length) return;
    const d = JSON.parse(data.join('\n'));
    view.streamMessages++;
    if (ev === 'hello') { for (const s of d.robots) onState(s); }
    else if (ev === 'state') onState(d);
    else if (ev === 'event') onEvent(d);
  }
  async function stream() {
    if (streamAbort) streamAbort.abort();
    const ctl = streamAbort = new AbortController();
    while (!ctl.signal.aborted) {
      try {
        setLive('wait', 'live: connecting');
        const r = await fetch('/v1/robots/stream', {headers: authHeaders({Accept: 'text/event-stream'}), signal: ctl.signal});
        if (r.status === 503) { setLive('off', 'live: off (no zenoh)'); return; }
        if (r.status === 401) { setLive('off', 'live: needs token'); return; }
        if (!r.ok) throw new Error(`HTTP ${r.status}`);
        setLive('on', 'live: connected');
        const reader = r.body.pipeThrough(new TextDecoderStream()).getReader();
        let buf = '';
        for (;;) {
          const {value, done} = await reader.read();
          if (done) break;
          buf += value;
          let i;
          while ((i = buf.indexOf('\n\n')) >= 0) {
            handleBlock(buf.slice(0, i));
            buf = buf.slice(i + 2);
          }
        }
      } catch (e) {
        if (ctl.signal.aborted) return;
      }
      setLive('wait', 'live: reconnecting');
      await sleep(2000);
    }
  }

  // ---------------------------------------------------------------- start
  async function start() {
    $('token').value = token();
    $('token-form').addEventListener('submit', (ev) => {
      ev.preventDefault();
      const t = $('token').value.trim();
      if (t) sessionStorage.setItem(TOKEN_KEY, t); else sessionStorage.removeItem(TOKEN_KEY);
      boot();
    });
    $('map').addEventListener('change', () => selectMap($('map').value).catch((e) => say(e.message, true)));
    $('overlay').addEventListener('click', onMapClick);
    for (const id of ['sx', 'sy', 'sh', 'gx', 'gy', 'gh']) $(id).addEventListener('input', drawQuery);
    $('plan-btn').addEventListener('click', () => plan());
    $('exec-btn').addEventListener('click', () => execute());
    window.addEventListener('resize', layout);
    await boot();
  }
  async function boot() {
    try {
      await loadMaps();
    } catch (e) {
      if (e.status !== 401) say(`could not load maps: ${e.message}`, true);
      return;
    }
    stream();
    const q = new URLSearchParams(location.search);
    if (q.get('execution')) { adopt(q.get('execution')); return; }
    for (const pid of q.getAll('plan')) {
      try {
        const p = await loadPlan(pid);
        if (p.map_id !== view.map.map_id) { $('map').value = p.map_id; await selectMap(p.map_id); }
        view.selected = p.plan_id;
        renderPlans();
      } catch (e) {
        say(`plan ${pid}: ${e.message}`, true);
      }
    }
  }
  start();
})();
