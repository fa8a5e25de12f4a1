// The VolVault viewer: the page asks `volvault serve` for frames of its view state and shows
// them; every rendering happens on the server. docs/SERVE.md describes the API.
'use strict';
(() => {
  const $ = (id) => document.getElementById(id);
  const query = new URLSearchParams(location.search);
  const token = query.get('token');
  const authHeaders = token ? { 'X-VV-Token': token } : {};
  const clientId = Array.from(crypto.getRandomValues(new Uint8Array(12)),
                              (b) => b.toString(16).padStart(2, '0')).join('');
  const AXES = ['x', 'y', 'z'];

  let stores = [], presets = [], info = null;
  let state = null;         // the view state (what the server renders; docs/SERVE.md)
  let labelEdits = {};      // id -> {on, opacity, color}: the label table's overrides
  let labelBulk = [];       // {q, on}: all / none over the labels a search matched, in order
  let tfSel = -1;           // selected TF control point
  const box = { lo: [0, 0, 0], hi: [1, 1, 1] };

  // ---- vectors ------------------------------------------------------------------------
  const sub = (a, b) => a.map((x, i) => x - b[i]);
  const add = (a, b) => a.map((x, i) => x + b[i]);
  const mul = (a, s) => a.map((x) => x * s);
  const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
  const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                           a[0] * b[1] - a[1] * b[0]];
  const len = (a) => Math.sqrt(dot(a, a));
  const norm = (a) => mul(a, 1 / (len(a) || 1));
  // Rotates v about the unit axis k by angle t (Rodrigues).
  const rot = (v, k, t) => {
    const c = Math.cos(t), s = Math.sin(t);
    return add(add(mul(v, c), mul(cross(k, v), s)), mul(k, dot(k, v) * (1 - c)));
  };
  const diag = () => len(sub(box.hi, box.lo));
  const frame = () => {
    const c = state.camera, f = norm(sub(c.center, c.eye));
    const r = norm(cross(f, c.up));
    return { f, r, u: cross(r, f) };
  };

  // ---- the view state -----------------------------------------------------------------
  function orbitCamera(az, el, dist) {
    // The same placement as the server's orbit (vv_view_orbit).
    const c = mul(add(box.lo, box.hi), 0.5), d = dist * diag();
    const a = az * Math.PI / 180, e = el * Math.PI / 180;
    const dir = [Math.sin(a) * Math.cos(e), -Math.cos(a) * Math.cos(e), Math.sin(e)];
    return { eye: add(c, mul(dir, d)), center: c, up: [0, 0, 1], fov: 30,
             ortho: $('ortho').checked, height: diag() };
  }

  function defaultState(i) {
    const s = stores[i];
    box.lo = [0, 0, 0];
    box.hi = s.dims.map((n, k) => n * s.spacing[k]);
    const [w, l] = s.window;
    return {
      store: i,
      camera: orbitCamera(30, 20, 1.8),
      size: [512, 512],
      mode: 'dvr',
      shading: true,
      trace: false,
      hidden_meshes: [],
      pixel_error: 1,
      tf: { space: 'value', points: [[l - w / 2, 0.2, 0.2, 0.2, 0], [l, 0.9, 0.6, 0.45, 0.02],
                                     [l + w / 2, 1, 1, 1, 0.15]] },
      labels: { mode: 'none', channel: 'label', spec: '' },
      compare: { view: 'none', param: 0.5, left: 'scan', right: 'surface' },
      cuts: [],
      slices: s.dims.map((n) => Math.floor(n / 2)),
    };
  }

  // The label table's edits as the server's override list (vv_label_lut_apply).
  function labelSpec() {
    const items = [];
    for (const b of labelBulk) {
      const sel = b.q === '' ? '*' : /^[0-9]+$/.test(b.q) ? b.q : '*' + b.q.replace(/[*?[\],:]/g, '?') + '*';
      items.push(sel + ':' + (b.on ? 'on' : 'off'));
    }
    for (const [id, e] of Object.entries(labelEdits)) {
      const acts = [];
      if (e.on === false) acts.push('off');
      else if (e.opacity !== undefined && e.opacity !== 1) acts.push('opacity=' + e.opacity);
      if (e.color) acts.push('color=' + e.color.replace('#', ''));
      if (acts.length) items.push(id + ':' + acts.join(':'));
    }
    return items.join(',');
  }

  function parseSpec(spec) {
    labelEdits = {};
    labelBulk = [];
    for (const item of (spec || '').split(',').filter(Boolean)) {
      const [id, ...acts] = item.split(':');
      if (!/^[0-9]+$/.test(id) && (acts[0] === 'on' || acts[0] === 'off') && acts.length === 1) {
        labelBulk.push({ q: id === '*' ? '' : id.replace(/^\*|\*$/g, '').toLowerCase(), on: acts[0] === 'on' });
        continue;
      }
      const e = (labelEdits[id] = {});
      for (const a of acts) {
        if (a === 'off') e.on = false;
        else if (a === 'on') e.on = true;
        else if (a.startsWith('opacity=')) e.opacity = Number(a.slice(8));
        else if (a.startsWith('color=')) e.color = '#' + a.slice(6);
      }
    }
  }

  function viewState() {
    state.labels.spec = labelSpec();
    state.cuts = cutsFromUi();
    return JSON.parse(JSON.stringify(state));
  }

  // ---- frames ---------------------------------------------------------------------------
  let seq = 0, shownSeq = 0, inflight = 0, queued = null, idleTimer = 0, frameUrl = null;
  const vv = (window.vv = { converged: false, frameInfo: null, frames: 0, errors: [],
                            clientId, lastProbe: null, lastShot: null, lastSlice: {},
                            measure: null, lastPick: null });
  // Key frames, the recorded flight and the interaction log (every view-state change with
  // its time in ms), which `volvault animate` renders or replays (docs/ANIMATION.md).
  const anim = (vv.anim = { keys: [], log: [], recording: false, t0: 0, playing: false });

  function changed() {
    vv.converged = false;
    if (anim.recording) anim.log.push({ t: Math.round(performance.now() - anim.t0), state: viewState() });
    request('interactive');
    clearTimeout(idleTimer);
    idleTimer = setTimeout(() => request('final'), 180);
  }

  async function request(quality) {
    if (inflight >= 2) { // the server supersedes what waits; keep only the newest here too
      if (queued !== 'final') queued = quality;
      return;
    }
    inflight++;
    const my = ++seq, t0 = performance.now();
    const body = JSON.stringify(Object.assign(viewState(), {
      quality, format: $('lossless').checked ? 'png' : 'jpeg' }));
    try {
      const r = await fetch('api/render?client=' + clientId,
                            { method: 'POST', headers: authHeaders, body });
      if (r.status === 409) return; // superseded by a newer view
      if (!r.ok) { showError(await r.text()); return; }
      const blob = await r.blob();
      const fi = JSON.parse(r.headers.get('X-VV-Frame') || '{}');
      if (my < shownSeq) return;
      shownSeq = my;
      if (frameUrl) URL.revokeObjectURL(frameUrl);
      frameUrl = URL.createObjectURL(blob);
      const img = $('frame');
      await new Promise((ok) => { img.onload = ok; img.onerror = ok; img.src = frameUrl; });
      vv.frames++;
      vv.frameInfo = fi;
      showStatus(fi, performance.now() - t0);
      drawOverlay();
      const latest = my === seq && !queued;
      if (quality !== 'interactive' && latest && !fi.converged)
        setTimeout(() => { if (my === seq) request('final'); }, 60); // keep refining
      vv.converged = quality !== 'interactive' && latest && fi.converged;
    } catch (e) {
      showError(String(e));
    } finally {
      inflight--;
      if (queued) { const q = queued; queued = null; request(q); }
    }
  }

  function showStatus(fi, ms) {
    const lv = fi.finest_level === fi.coarsest_level ? fi.finest_level
                                                    : fi.finest_level + '–' + fi.coarsest_level;
    $('status').textContent = `${fi.width}×${fi.height} ${fi.quality} · ${ms.toFixed(0)} ms ` +
      `(render ${fi.ms.toFixed(0)}) · level ${lv} · ${fi.loads} bricks loaded` +
      (fi.pending ? ` · loading ${fi.pending}` : '') + (fi.converged ? ' · complete' : '');
    const done = fi.desired ? Math.min(1, fi.resident / fi.desired) : 1;
    $('loadbar').style.width = (fi.converged ? 100 : 100 * done).toFixed(0) + '%';
  }

  function showError(text) {
    vv.errors.push(text.trim());
    $('status').textContent = 'error: ' + text.trim();
  }

  // ---- camera interaction -------------------------------------------------------------------
  function orbit(dx, dy) {
    const c = state.camera, { r } = frame();
    let v = sub(c.eye, c.center);
    v = rot(v, norm(c.up), -dx * 0.01);
    const v2 = rot(v, r, -dy * 0.01);
    // Keep off the poles, where up and the view direction meet.
    if (Math.abs(dot(norm(v2), norm(c.up))) < 0.995) v = v2;
    c.eye = add(c.center, v);
    changed();
  }
  function pan(dx, dy) {
    const c = state.camera, { r, u } = frame();
    const s = len(sub(c.eye, c.center)) * 0.0015;
    const d = add(mul(r, -dx * s), mul(u, dy * s));
    c.eye = add(c.eye, d);
    c.center = add(c.center, d);
    changed();
  }
  function zoom(factor) {
    const c = state.camera;
    c.eye = add(c.center, mul(sub(c.eye, c.center), factor));
    if (c.height) c.height *= factor;
    changed();
  }
  // Fly-through (VolVis's navigator): move the eye and the point looked at together, or
  // turn the view about the eye.
  function fly(fwd, strafe, rise) {
    const c = state.camera, { f, r, u } = frame(), s = diag() * 0.02;
    const d = add(add(mul(f, fwd * s), mul(r, strafe * s)), mul(u, rise * s));
    c.eye = add(c.eye, d);
    c.center = add(c.center, d);
    changed();
  }
  function turn(yaw, pitch) {
    const c = state.camera, { r } = frame();
    let v = sub(c.center, c.eye);
    v = rot(v, norm(c.up), -yaw);
    const v2 = rot(v, r, pitch);
    if (Math.abs(dot(norm(v2), norm(c.up))) < 0.995) v = v2;
    c.center = add(c.eye, v);
    changed();
  }
  function resetView() {
    state.camera = orbitCamera(30, 20, 1.8);
    changed();
  }

  const view = $('view3d'), pointers = new Map();
  let pinch = 0;
  view.addEventListener('contextmenu', (e) => e.preventDefault());
  view.addEventListener('pointerdown', (e) => {
    view.focus();
    view.setPointerCapture(e.pointerId);
    pointers.set(e.pointerId, { x: e.clientX, y: e.clientY, b: e.button, shift: e.shiftKey,
                                x0: e.clientX, y0: e.clientY, moved: 0 });
    if (pointers.size === 2) {
      const [a, b] = [...pointers.values()];
      pinch = Math.hypot(a.x - b.x, a.y - b.y);
    }
  });
  view.addEventListener('pointermove', (e) => {
    const p = pointers.get(e.pointerId);
    if (!p) return;
    const dx = e.clientX - p.x, dy = e.clientY - p.y;
    p.x = e.clientX;
    p.y = e.clientY;
    p.moved = Math.max(p.moved, Math.hypot(e.clientX - p.x0, e.clientY - p.y0));
    if (p.moved < 3) return; // a click picks (below), it does not turn the view
    if (pointers.size === 2) { // two fingers: pinch zooms, moving together pans
      const [a, b] = [...pointers.values()];
      const d = Math.hypot(a.x - b.x, a.y - b.y);
      if (pinch > 0 && d > 0) zoom(pinch / d);
      pinch = d;
      pan(dx / 2, dy / 2);
    } else if (p.b === 2 || p.b === 1 || p.shift) {
      pan(dx, dy);
    } else {
      orbit(dx, dy);
    }
  });
  const release = (e) => { pointers.delete(e.pointerId); pinch = 0; };
  view.addEventListener('pointerup', (e) => {
    const p = pointers.get(e.pointerId);
    release(e);
    if (p && p.moved < 3 && p.b === 0 && !p.shift && pointers.size === 0) pick3d(e);
  });
  view.addEventListener('pointercancel', release);
  view.addEventListener('wheel', (e) => {
    e.preventDefault();
    zoom(Math.exp(Math.sign(e.deltaY) * 0.1));
  }, { passive: false });
  window.addEventListener('keydown', (e) => {
    if (!state || ['INPUT', 'TEXTAREA', 'SELECT'].includes(document.activeElement.tagName))
      return;
    const k = e.key.toLowerCase(), a = 0.04;
    const acts = { w: () => fly(1, 0, 0), s: () => fly(-1, 0, 0), a: () => fly(0, -1, 0),
                   d: () => fly(0, 1, 0), q: () => fly(0, 0, -1), e: () => fly(0, 0, 1),
                   arrowleft: () => turn(-a, 0), arrowright: () => turn(a, 0),
                   arrowup: () => turn(0, a), arrowdown: () => turn(0, -a),
                   r: resetView, '+': () => zoom(0.9), '=': () => zoom(0.9),
                   '-': () => zoom(1.1) };
    if (acts[k]) { e.preventDefault(); acts[k](); }
  });

  // A 3D input device or game pad through the Gamepad API: six axes (a 3D mouse) translate
  // and rotate; a pad's left stick orbits, its right stick flies.
  function pollGamepads() {
    const pads = navigator.getGamepads ? navigator.getGamepads() : [];
    for (const g of pads) {
      if (!g || !state) continue;
      const ax = g.axes.map((v) => (Math.abs(v) < 0.12 ? 0 : v));
      if (ax.length >= 6) {
        if (ax[0] || ax[1]) pan(ax[0] * 8, ax[1] * 8);
        if (ax[2]) zoom(1 + ax[2] * 0.03);
        if (ax[3] || ax[5]) orbit(ax[5] * 8, ax[3] * 8);
      } else if (ax.length >= 4) {
        if (ax[0] || ax[1]) orbit(ax[0] * 6, ax[1] * 6);
        if (ax[2] || ax[3]) fly(-ax[3] * 0.5, ax[2] * 0.5, 0);
      }
      const b = g.buttons;
      if (b[6] && b[6].value > 0.1) zoom(1 + b[6].value * 0.03);
      if (b[7] && b[7].value > 0.1) zoom(1 - b[7].value * 0.03);
      if (b[9] && b[9].pressed) resetView();
      break;
    }
    requestAnimationFrame(pollGamepads);
  }

  // Slice planes in the 3D view: each plane's rectangle projected with the camera.
  function project(p) {
    const c = state.camera, { f, r, u } = frame(), d = sub(p, c.eye);
    const x = dot(d, r), y = dot(d, u), z = dot(d, f);
    const [w, h] = state.size, aspect = w / h;
    let nx, ny;
    if (c.ortho) {
      const hh = 0.5 * (c.height || diag());
      nx = x / (hh * aspect); ny = y / hh;
    } else {
      if (z <= 1e-6) return null;
      const t = Math.tan(0.5 * c.fov * Math.PI / 180);
      nx = x / (z * t * aspect); ny = y / (z * t);
    }
    return [(nx + 1) / 2, (1 - ny) / 2];
  }
  // Where slice `index` along axis a lies in world coordinates: the axis's coordinate for a
  // store whose axes are the world's, the position of the slice's centre voxel otherwise.
  function slicePlace(s, a, index) {
    const m = s.world.matrix, c = s.dims.map((n) => (n - 1) / 2);
    c[a] = index;
    const w = [0, 1, 2].map((r) => m[4 * r] * c[0] + m[4 * r + 1] * c[1] + m[4 * r + 2] * c[2] + m[4 * r + 3]);
    const aligned = [0, 1, 2].every((r) => [0, 1, 2].every((k) => r === k || m[4 * r + k] === 0));
    const sp = s.world.space ? ' ' + s.world.space : '';
    return aligned ? `${'xyz'[a]} ${w[a].toFixed(2)} ${s.unit}${sp}`
                   : `centre ${w.map((x) => x.toFixed(1)).join(', ')} ${s.unit}${sp}`;
  }
  function drawOverlay() {
    const cv = $('overlay'), g = cv.getContext('2d');
    cv.width = cv.clientWidth; cv.height = cv.clientHeight;
    g.clearRect(0, 0, cv.width, cv.height);
    if (!state || state.compare.view === 'side') return;
    const s = stores[state.store], colors = ['#e55', '#5c5', '#59f'];
    for (let a = 0; a < 3; a++) {
      const pos = (state.slices[a] + 0.5) * s.spacing[a];
      const b = (a + 1) % 3, c = (a + 2) % 3, corners = [];
      for (const [i, j] of [[0, 0], [1, 0], [1, 1], [0, 1]]) {
        const p = [0, 0, 0];
        p[a] = pos; p[b] = i ? box.hi[b] : box.lo[b]; p[c] = j ? box.hi[c] : box.lo[c];
        corners.push(project(p));
      }
      if (corners.some((q) => !q)) continue;
      g.strokeStyle = colors[a];
      g.lineWidth = 1.5;
      g.beginPath();
      corners.forEach((q, i) => (i ? g.lineTo : g.moveTo).call(g, q[0] * cv.width, q[1] * cv.height));
      g.closePath();
      g.stroke();
    }
  }

  // ---- transfer-function editor ------------------------------------------------------------
  const tfc = $('tf');
  const valueRange = () => {
    const s = stores[state.store];
    return s.stored_range.map((v) => v * s.scale + s.offset);
  };
  const tfX = (v) => { const [lo, hi] = valueRange(); return (v - lo) / (hi - lo || 1) * tfc.width; };
  const tfV = (x) => { const [lo, hi] = valueRange(); return lo + x / tfc.width * (hi - lo); };
  const tfY = (a) => tfc.height * (1 - Math.sqrt(Math.max(0, Math.min(1, a))));
  const tfA = (y) => Math.pow(1 - Math.max(0, Math.min(tfc.height, y)) / tfc.height, 2);
  const hex = (r, g, b) => '#' + [r, g, b].map((x) => Math.round(x * 255).toString(16).padStart(2, '0')).join('');

  function drawTf() {
    const g = tfc.getContext('2d'), s = stores[state.store], h = s.histogram;
    g.fillStyle = '#111';
    g.fillRect(0, 0, tfc.width, tfc.height);
    const log = $('tf-log').checked;
    const vals = h.map((c) => (log ? Math.log1p(c) : c));
    const max = Math.max(...vals.slice(1), 1);
    g.fillStyle = '#3a4250';
    const bw = tfc.width / h.length;
    vals.forEach((v, i) => { const bh = Math.min(1, v / max) * tfc.height;
                             g.fillRect(i * bw, tfc.height - bh, Math.ceil(bw), bh); });
    const tf = state.tf;
    g.fillStyle = '#aab';
    if (tf.preset) { g.fillText('preset: ' + tf.preset + ' (click to edit points)', 6, 14); return; }
    if (tf.window) {
      const x0 = tfX(tf.level - tf.window / 2), x1 = tfX(tf.level + tf.window / 2);
      g.strokeStyle = '#ddd';
      g.beginPath(); g.moveTo(x0, tfc.height); g.lineTo(x1, 0); g.stroke();
      g.fillText(`window ${tf.window} level ${tf.level}`, 6, 14);
      return;
    }
    const pts = tf.points.slice().sort((p, q) => p[0] - q[0]);
    g.strokeStyle = '#ddd';
    g.beginPath();
    pts.forEach((p, i) => (i ? g.lineTo : g.moveTo).call(g, tfX(p[0]), tfY(p[4])));
    g.stroke();
    tf.points.forEach((p, i) => {
      g.fillStyle = hex(p[1], p[2], p[3]);
      g.strokeStyle = i === tfSel ? '#6cf' : '#000';
      g.beginPath(); g.arc(tfX(p[0]), tfY(p[4]), 5, 0, 2 * Math.PI); g.fill(); g.stroke();
    });
  }
  function tfPoints() {
    if (!state.tf.points) { // editing a preset or a window starts from a ramp over the window
      const [w, l] = stores[state.store].window;
      state.tf = { space: 'value', points: [[l - w / 2, 0, 0, 0, 0], [l + w / 2, 1, 1, 1, 0.15]] };
    }
    return state.tf.points;
  }
  function tfHit(x, y) {
    if (!state.tf.points) return -1;
    return state.tf.points.findIndex((p) => Math.hypot(tfX(p[0]) - x, tfY(p[4]) - y) < 8);
  }
  const tfPos = (e) => { const r = tfc.getBoundingClientRect();
                         return [(e.clientX - r.left) * tfc.width / r.width,
                                 (e.clientY - r.top) * tfc.height / r.height]; };
  let tfDrag = -1;
  tfc.addEventListener('contextmenu', (e) => {
    e.preventDefault();
    const i = tfHit(...tfPos(e));
    if (i >= 0 && state.tf.points.length > 1) {
      state.tf.points.splice(i, 1); tfSel = -1; $('tf-preset').value = ''; drawTf(); changed();
    }
  });
  tfc.addEventListener('pointerdown', (e) => {
    if (e.button !== 0) return;
    const [x, y] = tfPos(e);
    let i = tfHit(x, y);
    const pts = tfPoints();
    if (i < 0) {
      const c = $('tf-color').value, rgb = [1, 3, 5].map((k) => parseInt(c.substr(k, 2), 16) / 255);
      pts.push([tfV(x), ...rgb, tfA(y)]);
      i = pts.length - 1;
    }
    tfSel = tfDrag = i;
    const p = pts[i];
    $('tf-color').value = hex(p[1], p[2], p[3]);
    $('tf-preset').value = '';
    tfc.setPointerCapture(e.pointerId);
    drawTf();
    changed();
  });
  tfc.addEventListener('pointermove', (e) => {
    if (tfDrag < 0) return;
    const [x, y] = tfPos(e), p = state.tf.points[tfDrag];
    const [lo, hi] = valueRange();
    p[0] = Math.max(lo, Math.min(hi, tfV(x)));
    p[4] = tfA(y);
    drawTf();
    changed();
  });
  tfc.addEventListener('pointerup', () => { tfDrag = -1; });
  $('tf-color').addEventListener('input', () => {
    if (!state.tf.points || tfSel < 0) return;
    const c = $('tf-color').value, p = state.tf.points[tfSel];
    [1, 3, 5].forEach((k, j) => { p[1 + j] = parseInt(c.substr(k, 2), 16) / 255; });
    drawTf();
    changed();
  });
  $('tf-log').addEventListener('change', drawTf);
  $('tf-preset').addEventListener('change', () => {
    const p = $('tf-preset').value;
    if (!p) return;
    state.tf = { preset: p };
    tfSel = -1;
    drawTf();
    changed();
  });
  $('wl-apply').addEventListener('click', () => {
    const w = Number($('wl-w').value), l = Number($('wl-l').value);
    if (!(w > 0)) return showError('window: wants a positive width');
    state.tf = { window: w, level: l };
    $('tf-preset').value = '';
    drawTf();
    changed();
  });

  // ---- labels ---------------------------------------------------------------------------------
  // The store's label list arrives a page at a time: the first with the store, the rest (and
  // searches, when the list is longer than what was sent) from api/labels.
  let labelRows = [], labelTotal = 0, labelQuery = '', labelSeq = 0, labelTimer = 0;
  function labelRow(l) {
    const tr = document.createElement('tr');
    tr.dataset.id = l.id;
    tr.dataset.name = l.name.toLowerCase();
    const e = labelEdits[l.id] || {};
    const on = document.createElement('input');
    on.type = 'checkbox'; on.checked = e.on !== undefined ? e.on : labelBulkOn(l) && l.id !== 0;
    on.className = 'label-on';
    on.title = 'visible';
    const col = document.createElement('input');
    col.type = 'color'; col.value = e.color || hex(...l.rgb.map((x) => x / 255));
    const op = document.createElement('input');
    op.type = 'range'; op.min = 0; op.max = 1; op.step = 0.05;
    op.value = e.opacity !== undefined ? e.opacity : 1;
    const edit = () => {
      const x = (labelEdits[l.id] = labelEdits[l.id] || {});
      x.on = on.checked;
      x.name = l.name;
      x.opacity = Number(op.value);
      if (col.value !== hex(...l.rgb.map((v) => v / 255))) x.color = col.value;
      changed();
      refreshSlices();
    };
    on.addEventListener('change', edit);
    col.addEventListener('input', edit);
    op.addEventListener('input', edit);
    const cells = [on, String(l.id), l.name, col, op];
    for (const c of cells) {
      const td = document.createElement('td');
      if (typeof c === 'string') td.textContent = c; else td.appendChild(c);
      tr.appendChild(td);
    }
    return tr;
  }
  function showLabels(list, total, append) {
    const tb = $('labels').tBodies[0];
    if (!append) { tb.textContent = ''; labelRows = []; }
    for (const l of list) { tb.appendChild(labelRow(l)); labelRows.push(l); }
    labelTotal = total;
    const more = $('labels-more');
    more.hidden = labelRows.length >= total;
    more.textContent = 'more (' + labelRows.length + ' of ' + total + ')';
  }
  function buildLabels() {
    const s = stores[state.store];
    labelQuery = '';
    showLabels(s.labels, s.label_total !== undefined ? s.label_total : s.labels.length, false);
    filterLabels();
  }
  async function fetchLabels(q, offset) {
    const seqNow = ++labelSeq;
    const url = 'api/labels?store=' + state.store + '&q=' + encodeURIComponent(q) +
                '&offset=' + offset + '&limit=200';
    const r = await fetch(url, { headers: authHeaders });
    if (!r.ok) return showError(await r.text());
    const page = await r.json();
    if (seqNow !== labelSeq) return; // a newer search went out
    labelQuery = q;
    showLabels(page.labels, page.total, offset > 0);
  }
  // The search: the rows at hand at once; the server's answer when the list is longer.
  function filterLabels() {
    const q = $('label-search').value.trim().toLowerCase();
    for (const tr of $('labels').tBodies[0].rows)
      tr.hidden = q !== '' && !tr.dataset.name.includes(q) && tr.dataset.id !== q;
    const s = stores[state.store];
    const partial = (s.label_total || 0) > s.labels.length;
    if (partial && q !== labelQuery) {
      clearTimeout(labelTimer);
      labelTimer = setTimeout(() => fetchLabels(q, 0), 150);
    }
  }
  $('label-search').addEventListener('input', filterLabels);
  $('labels-more').addEventListener('click', () => fetchLabels(labelQuery, labelRows.length));
  // all / none: every label that matches the search, listed or not, as one spec item (a
  // name pattern, or the id) ahead of the single edits, which it replaces where they match.
  function labelBulkOn(l) {
    let on = true;
    for (const b of labelBulk)
      if (b.q === '' || l.name.toLowerCase().includes(b.q) || String(l.id) === b.q) on = b.on;
    return on;
  }
  for (const [id, on] of [['labels-all', true], ['labels-none', false]])
    $(id).addEventListener('click', () => {
      const q = $('label-search').value.trim().toLowerCase();
      // A search that matches nothing has nothing to switch (and a name pattern that names
      // no label would be refused).
      if (q !== '' && ![...$('labels').tBodies[0].rows].some((tr) => !tr.hidden)) return;
      for (const [k, e] of Object.entries(labelEdits))
        if (q === '' || k === q || (e.name && e.name.toLowerCase().includes(q))) delete labelEdits[k];
      if (q === '') labelBulk = [];
      labelBulk.push({ q, on });
      for (const tr of $('labels').tBodies[0].rows)
        if (!tr.hidden) tr.querySelector('.label-on').checked = on && tr.dataset.id !== '0';
      changed();
      refreshSlices();
    });

  // ---- slices -------------------------------------------------------------------------------
  const sliceGeom = {};
  async function refreshSlice(a) {
    const s = stores[state.store], ax = AXES[a];
    const wl = state.tf.window ? [state.tf.window, state.tf.level] : s.window;
    // The finest level whose slice is at most 512 pixels a side: gigavoxel planes are read
    // from the pyramid, not from every level-0 brick they cross.
    let level = 0;
    while (level + 1 < s.levels &&
           Math.max(...s.dims.filter((_, k) => k !== a)) / 2 ** level > 512) level++;
    const body = JSON.stringify({ store: state.store, axis: ax, index: state.slices[a], level,
                                  window: wl, overlay: 'outline', spec: labelSpec(),
                                  channel: state.labels.channel });
    $('slice-' + ax + '-v').textContent = state.slices[a] + ' (' + slicePlace(s, a, state.slices[a]) + ')';
    const r = await fetch('api/slice', { method: 'POST', headers: authHeaders, body });
    if (!r.ok) return showError(await r.text());
    sliceGeom[ax] = JSON.parse(r.headers.get('X-VV-Frame'));
    const bmp = await createImageBitmap(await r.blob());
    const cv = $('canvas-' + ax);
    cv.width = bmp.width; cv.height = bmp.height;
    cv.getContext('2d').drawImage(bmp, 0, 0);
    vv.lastSlice[ax] = { index: state.slices[a], width: bmp.width, height: bmp.height };
  }
  let sliceTimer = 0;
  function refreshSlices() {
    clearTimeout(sliceTimer);
    sliceTimer = setTimeout(() => { for (let a = 0; a < 3; a++) refreshSlice(a); }, 60);
  }
  for (let a = 0; a < 3; a++) {
    const ax = AXES[a];
    $('slice-' + ax).addEventListener('input', (e) => {
      state.slices[a] = Number(e.target.value);
      refreshSlice(a);
      drawOverlay();
    });
    $('canvas-' + ax).addEventListener('click', async (e) => {
      const g = sliceGeom[ax], cv = e.target, r = cv.getBoundingClientRect();
      if (!g) return;
      const px = Math.floor((e.clientX - r.left) * cv.width / r.width);
      const py = Math.floor((e.clientY - r.top) * cv.height / r.height);
      const s = stores[state.store];
      const p = [0, 1, 2].map((k) => g.origin[k] + (px + 0.5) * g.pixel * g.right[k] +
                                     (py + 0.5) * g.pixel * g.down[k]);
      const vox = p.map((x, k) => Math.max(0, Math.min(s.dims[k] - 1, Math.floor(x / s.spacing[k]))));
      const q = await fetch(`api/probe?store=${state.store}&voxel=${vox.join(',')}`,
                            { headers: authHeaders });
      if (!q.ok) return showError(await q.text());
      const pr = await q.json();
      vv.lastProbe = pr;
      const lab = (l) => (l ? ` · label ${l.id}${l.name ? ' ' + l.name : ''}` : '');
      $('probe').textContent = `voxel (${pr.voxel.join(', ')}) · value ${+pr.value.toFixed(4)}` +
        ` (stored ${pr.stored})` + lab(pr.label) + (pr.label2 ? ' · label2 ' + pr.label2.id : '') +
        ` · position (${pr.position.map((x) => x.toFixed(2)).join(', ')}) ${pr.unit}` +
        (pr.space ? ' ' + pr.space : '');
      if ($('measure-on').checked) addMeasurePoint(pr, a);
      // Linked views: the other slices move through the voxel.
      for (let k = 0; k < 3; k++) {
        if (k === a) continue;
        state.slices[k] = vox[k];
        $('slice-' + AXES[k]).value = vox[k];
        refreshSlice(k);
      }
      drawOverlay();
    });
  }

  // ---- measurement on the slices: points probed in order; the distance of the last two (2D
  // when both lie on one slice of the axis clicked), the polyline's length, the angle of the
  // last three, in world units with the voxels beside them (volvault measure's figures).
  const mpoints = [];
  function addMeasurePoint(pr, axis) {
    mpoints.push({ voxel: pr.voxel ? pr.voxel.slice() : null, world: pr.position.slice(), axis,
                   unit: pr.unit });
    showMeasure();
  }
  function showMeasure() {
    const n = mpoints.length;
    const d = (p, q) => Math.hypot(q[0] - p[0], q[1] - p[1], q[2] - p[2]);
    const out = { points: mpoints.map((p) => ({ voxel: p.voxel, world: p.world })) };
    const lines = [];
    if (n > 0) {
      const u = mpoints[n - 1].unit;
      const last = mpoints[n - 1];
      lines.push(`${n} point${n > 1 ? 's' : ''}; last at ` +
                 (last.voxel ? `voxel (${last.voxel.join(', ')}), ` : '') +
                 `world (${last.world.map((x) => x.toFixed(2)).join(', ')}) ${u}`);
      if (n >= 2) {
        const a = mpoints[n - 2], b = mpoints[n - 1];
        out.distance = d(a.world, b.world);
        out.distance_voxels = a.voxel && b.voxel ? d(a.voxel, b.voxel) : null;
        out.planar = a.axis >= 0 && a.axis === b.axis && a.voxel[a.axis] === b.voxel[a.axis];
        lines.push(`${out.planar ? '2D distance (on one slice)' : '3D distance'} ` +
                   `${out.distance.toFixed(3)} ${u}` +
                   (out.distance_voxels !== null ? ` (${out.distance_voxels.toFixed(2)} voxels)` : ''));
        let len = 0;
        for (let i = 1; i < n; i++) len += d(mpoints[i - 1].world, mpoints[i].world);
        out.length = len;
        if (n > 2) lines.push(`path of ${n} points ${len.toFixed(3)} ${u}`);
      }
      if (n >= 3) {
        const [a, b, c] = mpoints.slice(n - 3).map((p) => p.world);
        const u1 = [0, 1, 2].map((k) => a[k] - b[k]), u2 = [0, 1, 2].map((k) => c[k] - b[k]);
        const l1 = Math.hypot(...u1), l2 = Math.hypot(...u2);
        if (l1 > 0 && l2 > 0) {
          const cs = Math.max(-1, Math.min(1, (u1[0] * u2[0] + u1[1] * u2[1] + u1[2] * u2[2]) / (l1 * l2)));
          out.angle = Math.acos(cs) * 180 / Math.PI;
          lines.push(`angle at the middle of the last three ${out.angle.toFixed(2)}°`);
        }
      }
    }
    vv.measure = out;
    $('measure').textContent = lines.join(' · ');
  }
  $('measure-clear').addEventListener('click', () => { mpoints.length = 0; showMeasure(); });

  // ---- picking in the 3D view: what the clicked pixel shows (a volume where its opacity
  // reaches one half, a surface or a mesh; /api/pick), read out and, when measuring, added as
  // a point (a volume's through the voxel probe, as the slices add theirs).
  const pickClient = clientId.slice(0, -1) + (clientId.endsWith('0') ? '1' : '0');
  async function pick3d(e) {
    const img = $('frame'), r = img.getBoundingClientRect();
    if (!r.width || !r.height) return;
    const px = Math.floor((e.clientX - r.left) * state.size[0] / r.width);
    const py = Math.floor((e.clientY - r.top) * state.size[1] / r.height);
    if (px < 0 || py < 0 || px >= state.size[0] || py >= state.size[1]) return;
    const q = await fetch(`api/pick?client=${pickClient}&x=${px}&y=${py}`,
                          { method: 'POST', headers: authHeaders,
                            body: JSON.stringify(Object.assign(viewState(), { quality: 'final' })) });
    if (!q.ok) return showError(await q.text());
    const pk = await q.json();
    vv.lastPick = pk;
    if (pk.hit === 'none') { $('probe').textContent = 'The ray of that pixel meets nothing.'; return; }
    const at = `(${pk.world.map((x) => x.toFixed(2)).join(', ')})`;
    const named = pk.name ? ` '${pk.name}'` : '';
    let pr = null;
    if (pk.hit === 'volume') {
      const p2 = await fetch(`api/probe?store=${state.store}&voxel=${pk.voxel.join(',')}`,
                             { headers: authHeaders });
      pr = p2.ok && pk.index === 0 ? await p2.json() : null;
    }
    $('probe').textContent = pk.hit === 'volume'
      ? `3D pick: volume ${pk.index}${named} at voxel (${pk.voxel.join(', ')}), value ` +
        `${+pk.value.toFixed(4)}, world ${at}`
      : pk.hit === 'mesh'
        ? `3D pick: mesh ${pk.index}${named} (${pk.triangles} triangles) at ${at}`
        : `3D pick: surface ${pk.index}${named} at ${at}`;
    if ($('measure-on').checked)
      addMeasurePoint(pr || { voxel: pk.voxel || null, position: pk.world,
                              unit: stores[state.store].unit }, -1);
  }

  // ---- key frames, flights and the interaction log ---------------------------------------
  const ANIM_FPS = 25;
  function keyOf(st) {
    const c = st.camera, k = { view: { eye: c.eye, center: c.center, up: c.up, fov: c.fov } };
    if (st.tf && st.tf.points) k.tf = st.tf;
    if (st.labels && st.labels.spec) k.labels = st.labels.spec;
    k.cuts = st.cuts || [];
    return k;
  }
  function animDoc() {
    const keys = anim.keys.map((k, i) => {
      const o = Object.assign({}, k);
      if (i === anim.keys.length - 1) delete o.steps;
      return o;
    });
    return { scene: stores[state.store].name, fps: ANIM_FPS, size: state.size, keyframes: keys };
  }
  function logDoc() {
    return { scene: stores[state.store].name, fps: ANIM_FPS, size: state.size, log: anim.log };
  }
  vv.animJson = () => JSON.stringify(animDoc(), null, 1);
  vv.logJson = () => JSON.stringify(logDoc());
  function animInfo() {
    const frames = 1 + anim.keys.slice(0, -1).reduce((n, k) => n + k.steps, 0);
    $('anim-info').textContent = anim.recording
      ? `recording: ${anim.log.length} view changes`
      : `${anim.keys.length} key frame${anim.keys.length === 1 ? '' : 's'}` +
        (anim.keys.length ? `, ${frames} frames at ${ANIM_FPS} fps` : '') +
        (anim.log.length ? `; log of ${anim.log.length} changes over ` +
                           `${(anim.log[anim.log.length - 1].t / 1000).toFixed(1)} s` : '');
  }
  $('key-add').addEventListener('click', () => {
    const steps = Math.max(1, Math.min(100000, Math.round(Number($('key-steps').value) || 50)));
    anim.keys.push(Object.assign(keyOf(viewState()), { steps }));
    animInfo();
  });
  // Recording: every view change goes in the log with its time; stopping makes the flight's
  // key frames, one per frame of 1 / 25 s the log has changes in (the last of them).
  $('rec').addEventListener('click', () => {
    if (!anim.recording) {
      anim.recording = true;
      anim.t0 = performance.now();
      anim.log = [{ t: 0, state: viewState() }];
      $('rec').textContent = 'Stop';
    } else {
      anim.recording = false;
      $('rec').textContent = 'Record flight';
      anim.log.push({ t: Math.round(performance.now() - anim.t0), state: viewState() });
      const keys = [];
      let last = -1;
      for (const e of anim.log) {
        const f = Math.round(e.t * ANIM_FPS / 1000);
        if (keys.length && f === last) keys[keys.length - 1] = keyOf(e.state);
        else {
          if (keys.length) keys[keys.length - 1].steps = f - last;
          keys.push(keyOf(e.state));
          last = f;
        }
      }
      keys[keys.length - 1].steps = 1;
      anim.keys = keys;
    }
    animInfo();
  });
  // Play: the key frames' cameras (positions and up interpolated, up renormalised) at 25
  // frames a second, interactive frames on the way (a coarser level of detail), a final one
  // at the end.
  $('play').addEventListener('click', () => {
    if (anim.playing || anim.keys.length < 2) return;
    anim.playing = true;
    const seq = [];
    for (let i = 0; i + 1 < anim.keys.length; i++) {
      const a = anim.keys[i].view, b = anim.keys[i + 1].view, n = anim.keys[i].steps;
      for (let s = 0; s < n; s++) {
        const u = s / n, l = (p, q) => p.map((x, k) => x + (q[k] - x) * u);
        seq.push({ eye: l(a.eye, b.eye), center: l(a.center, b.center), up: norm(l(a.up, b.up)),
                   fov: a.fov + (b.fov - a.fov) * u, key: s === 0 ? anim.keys[i] : null });
      }
    }
    seq.push(Object.assign({ key: anim.keys[anim.keys.length - 1] },
                           anim.keys[anim.keys.length - 1].view));
    let i = 0;
    const step = () => {
      const f = seq[i++];
      Object.assign(state.camera, { eye: f.eye, center: f.center, up: f.up, fov: f.fov });
      if (f.key && f.key.tf) state.tf = JSON.parse(JSON.stringify(f.key.tf));
      vv.converged = false;
      if (i < seq.length) {
        request('interactive');
        setTimeout(step, 1000 / ANIM_FPS);
      } else {
        anim.playing = false;
        request('final');
      }
    };
    step();
  });
  $('anim-clear').addEventListener('click', () => {
    anim.keys = [];
    anim.log = [];
    animInfo();
  });
  function download(name, text) {
    const a = document.createElement('a');
    a.href = URL.createObjectURL(new Blob([text], { type: 'application/json' }));
    a.download = name;
    a.click();
    setTimeout(() => URL.revokeObjectURL(a.href), 1000);
  }
  $('anim-export').addEventListener('click', () => download('animation.json', vv.animJson()));
  $('log-export').addEventListener('click', () => download('interaction-log.json', vv.logJson()));

  // ---- cuts, compare, render settings ----------------------------------------------------------
  function cutsFromUi() {
    const cuts = [], size = sub(box.hi, box.lo);
    if ($('cut-plane').checked) {
      const a = Number($('cut-axis').value), point = box.lo.slice(), normal = [0, 0, 0];
      point[a] += Number($('cut-pos').value) * size[a];
      normal[a] = $('cut-flip').checked ? -1 : 1;
      cuts.push({ type: 'plane', point, normal });
    }
    if ($('cut-box').checked) {
      const f = (id) => { const v = $(id).value.split(',').map(Number);
                          return v.length === 3 && v.every((x) => x >= 0 && x <= 1) ? v : null; };
      const mn = f('box-min'), mx = f('box-max');
      if (mn && mx && mn.every((x, k) => mx[k] > x))
        cuts.push({ type: 'box', min: mn.map((x, k) => box.lo[k] + x * size[k]),
                    max: mx.map((x, k) => box.lo[k] + x * size[k]),
                    keep: $('box-outside').checked ? 'outside' : 'inside' });
    }
    return cuts;
  }
  for (const id of ['cut-plane', 'cut-axis', 'cut-pos', 'cut-flip', 'cut-box', 'box-min',
                    'box-max', 'box-outside'])
    $(id).addEventListener('input', changed);

  const sides = ['scan', 'surface', 'tint', 'outline', 'mask', 'compare', 'label2'];
  for (const id of ['cmp-left', 'cmp-right'])
    for (const s of sides) $(id).add(new Option(s, s));
  function bindSelect(id, get, set) {
    $(id).addEventListener('change', () => { set($(id).value); changed(); });
    return () => { $(id).value = get(); };
  }
  const syncs = [
    bindSelect('mode', () => state.mode, (v) => { state.mode = v; showIso(); }),
    bindSelect('label-mode', () => state.labels.mode, (v) => { state.labels.mode = v; }),
    bindSelect('label-channel', () => state.labels.channel, (v) => { state.labels.channel = v; refreshSlices(); }),
    bindSelect('cmp-view', () => state.compare.view, (v) => { state.compare.view = v;
      if (v === 'checker') state.compare.param = 16; else state.compare.param = 0.5; syncCompare(); }),
    bindSelect('cmp-left', () => state.compare.left, (v) => { state.compare.left = v; }),
    bindSelect('cmp-right', () => state.compare.right, (v) => { state.compare.right = v; }),
  ];
  function syncCompare() {
    const p = $('cmp-param'), ch = state.compare.view === 'checker';
    p.min = ch ? 2 : 0; p.max = ch ? 128 : 1; p.step = ch ? 1 : 0.01;
    p.value = state.compare.param;
  }
  $('cmp-param').addEventListener('input', () => { state.compare.param = Number($('cmp-param').value); changed(); });
  function showIso() {
    $('iso-row').hidden = state.mode !== 'iso';
    if (state.mode === 'iso' && state.iso === undefined) state.iso = stores[state.store].median;
    $('iso').value = state.iso !== undefined ? state.iso : '';
  }
  $('iso').addEventListener('change', () => { state.iso = Number($('iso').value); changed(); });
  $('shading').addEventListener('change', () => { state.shading = $('shading').checked; changed(); });
  $('trace').addEventListener('change', () => { state.trace = $('trace').checked; changed(); });
  $('quality').addEventListener('input', () => {
    state.pixel_error = Number($('quality').value);
    $('quality-v').textContent = state.pixel_error;
    changed();
  });
  // Frame size: a fixed square, or the 3D view's size in device pixels (at most 2048).
  function frameSize() {
    const v = $('frame-size').value;
    if (v !== 'fit') return [Number(v), Number(v)];
    const el = $('view3d'), n = Math.round(el.clientWidth * (window.devicePixelRatio || 1));
    const side = Math.max(64, Math.min(2048, n));
    return [side, side];
  }
  $('frame-size').addEventListener('change', () => { state.size = frameSize(); changed(); });
  window.addEventListener('resize', () => {
    if ($('frame-size').value === 'fit' && state) { state.size = frameSize(); changed(); }
  });
  $('lossless').addEventListener('change', changed);
  $('ortho').addEventListener('change', () => {
    state.camera.ortho = $('ortho').checked;
    state.camera.height = state.camera.height || diag();
    changed();
  });
  $('reset').addEventListener('click', resetView);

  // ---- screenshot and view state --------------------------------------------------------------
  $('shot').addEventListener('click', async () => {
    const w = Number($('shot-w').value), h = Number($('shot-h').value);
    const out = $('shot-result');
    out.textContent = `rendering ${w}×${h}…`;
    const t0 = performance.now();
    const body = JSON.stringify(Object.assign(viewState(), { size: [w, h], quality: 'screenshot',
                                                             format: 'png' }));
    const r = await fetch('api/render?client=' + clientId + 'ff',
                          { method: 'POST', headers: authHeaders, body });
    if (!r.ok) { out.textContent = ''; return showError(await r.text()); }
    const blob = await r.blob(), bmp = await createImageBitmap(blob);
    const a = document.createElement('a');
    a.href = URL.createObjectURL(blob);
    a.download = `volvault-${w}x${h}.png`;
    a.textContent = `${a.download} (${(blob.size / 1024).toFixed(0)} KiB, ` +
                    `${((performance.now() - t0) / 1000).toFixed(1)} s)`;
    out.textContent = '';
    out.appendChild(a);
    vv.lastShot = { width: bmp.width, height: bmp.height, bytes: blob.size };
  });
  const encodeState = (s) => btoa(unescape(encodeURIComponent(JSON.stringify(s))))
    .replace(/\+/g, '-').replace(/\//g, '_').replace(/=+$/, '');
  const decodeState = (t) => JSON.parse(decodeURIComponent(escape(
    atob(t.replace(/-/g, '+').replace(/_/g, '/')))));
  vv.stateUrl = () => location.origin + location.pathname + location.search + '#state=' +
                      encodeState(viewState());
  const copy = (text) => { $('state-text').value = text;
                           if (navigator.clipboard) navigator.clipboard.writeText(text).catch(() => {}); };
  $('state-copy').addEventListener('click', () => copy(JSON.stringify(viewState(), null, 1)));
  $('url-copy').addEventListener('click', () => copy(vv.stateUrl()));
  $('state-load').addEventListener('click', () => {
    try { applyState(JSON.parse($('state-text').value)); } catch (e) { showError('state: ' + e.message); }
  });

  function applyState(s) {
    const i = Number.isInteger(s.store) && s.store >= 0 && s.store < stores.length ? s.store : 0;
    const base = defaultState(i);
    state = Object.assign(base, s);
    state.store = i;
    for (const k of ['labels', 'compare'])
      state[k] = Object.assign(base[k], s[k] || {});
    parseSpec(state.labels.spec);
    setupStore();
    // The cut controls from the state's cuts (the forms the page writes).
    $('cut-plane').checked = $('cut-box').checked = false;
    const size = sub(box.hi, box.lo);
    for (const c of state.cuts || []) {
      if (c.type === 'plane') {
        const a = c.normal.findIndex((x) => x !== 0);
        $('cut-plane').checked = true;
        $('cut-axis').value = a;
        $('cut-flip').checked = c.normal[a] < 0;
        $('cut-pos').value = (c.point[a] - box.lo[a]) / size[a];
      } else if (c.type === 'box') {
        $('cut-box').checked = true;
        $('box-min').value = c.min.map((x, k) => +((x - box.lo[k]) / size[k]).toFixed(4)).join(',');
        $('box-max').value = c.max.map((x, k) => +((x - box.lo[k]) / size[k]).toFixed(4)).join(',');
        $('box-outside').checked = c.keep === 'outside';
      }
    }
    syncs.forEach((f) => f());
    syncCompare();
    const sizes = ['256', '512', '768', '1024'];
    $('frame-size').value = state.size[0] === state.size[1] && sizes.includes(String(state.size[0]))
      ? String(state.size[0]) : 'fit';
    $('shading').checked = state.shading;
    $('trace').checked = !!state.trace;
    $('quality').value = state.pixel_error;
    $('quality-v').textContent = state.pixel_error;
    $('ortho').checked = !!state.camera.ortho;
    $('tf-preset').value = state.tf.preset || '';
    showIso();
    drawTf();
    refreshSlices();
    changed();
  }

  function setupStore() {
    const s = stores[state.store];
    info = s;
    for (let a = 0; a < 3; a++) {
      const r = $('slice-' + AXES[a]);
      r.max = s.dims[a] - 1;
      r.value = state.slices[a];
    }
    $('wl-w').value = +s.window[0].toFixed(3);
    $('wl-l').value = +s.window[1].toFixed(3);
    $('store').value = state.store;
    buildLabels();
    buildMeshes();
  }

  // A world's meshes (label meshes from `volvault mesh` among them): shown or hidden each.
  function buildMeshes() {
    const ms = stores[state.store].meshes || [], list = $('mesh-list');
    list.textContent = '';
    $('meshes-panel').hidden = ms.length === 0;
    ms.forEach((m, i) => {
      const row = document.createElement('label'), cb = document.createElement('input');
      cb.type = 'checkbox';
      cb.id = 'mesh-' + i;
      cb.checked = !(state.hidden_meshes || []).includes(i) && m.visible;
      cb.addEventListener('change', () => {
        const off = new Set(state.hidden_meshes || []);
        if (cb.checked) off.delete(i); else off.add(i);
        state.hidden_meshes = [...off].sort((a, b) => a - b);
        changed();
      });
      row.appendChild(cb);
      row.appendChild(document.createTextNode(` ${m.name || m.file} (${m.triangles} triangles)`));
      list.appendChild(row);
    });
  }

  $('store').addEventListener('change', () => {
    labelEdits = {};
    labelBulk = [];
    applyState({ store: Number($('store').value) });
  });

  async function start() {
    const r = await fetch('api/stores', { headers: authHeaders });
    if (!r.ok) return showError(await r.text());
    const j = await r.json();
    stores = j.stores;
    presets = j.presets;
    for (const s of stores) $('store').add(new Option(`${s.name} (${s.dims.join('×')})`, s.index));
    for (const p of presets) $('tf-preset').add(new Option(p, p));
    let s = {};
    if (location.hash.startsWith('#state=')) {
      try { s = decodeState(location.hash.slice(7)); } catch (e) { showError('state in the address: ' + e.message); }
    }
    applyState(s);
    vv.ready = true;
    requestAnimationFrame(pollGamepads);
    window.addEventListener('resize', drawOverlay);
  }
  // The frame shown, as RGBA bytes in base64 (for tests and tools driving the page).
  vv.framePixels = () => {
    const img = $('frame'), c = document.createElement('canvas');
    c.width = img.naturalWidth;
    c.height = img.naturalHeight;
    const g = c.getContext('2d');
    g.drawImage(img, 0, 0);
    const d = g.getImageData(0, 0, c.width, c.height).data;
    let bin = '';
    for (let i = 0; i < d.length; i += 32768)
      bin += String.fromCharCode.apply(null, d.subarray(i, i + 32768));
    return { width: c.width, height: c.height, b64: btoa(bin) };
  };
  vv.state = () => viewState();
  vv.info = () => info;
  vv.apply = applyState;
  start();
})();
