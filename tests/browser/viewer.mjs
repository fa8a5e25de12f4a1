// The viewer page in Debian's chromium (headless, driven by playwright-core) against a real
// `volvault serve`: the page loads and converges; a drag, a key press and a transfer-function
// edit change the image; a stand-in 3D mouse orbits; hiding a label removes its colour; a
// slice click reports the voxel `volvault extract` reads; side by side doubles the width; a
// saved view state reloads the same image; a 2048x2048 screenshot is produced; a table of
// 100 000 32-bit label ids is paged and searched through the server.
// Usage: node viewer.mjs VOLVAULT
import { chromium } from 'playwright-core';
import { readdirSync, readFileSync, writeFileSync } from 'node:fs';
import { join, resolve } from 'node:path';
import { check, decodePng, fail, makeStore, makeWideStore, psnr, startServer } from './lib.mjs';

const vv = process.argv[2] && resolve(process.argv[2]); // commands run in a temporary folder
if (!vv) fail('usage: viewer.mjs VOLVAULT');
const st = makeStore(vv);
const srv = await startServer(vv, [st.store, '--cpu-cache', '128M', '--gpu-cache', '64M'], st.dir);
const browser = await chromium.launch({
  executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
  args: ['--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
         '--disable-background-networking', '--disable-component-update', '--disable-sync'],
});
let page = null;
const errors = [];
try {
  const ctx = await browser.newContext({ viewport: { width: 1280, height: 1000 } });
  page = await ctx.newPage();
  page.on('pageerror', (e) => errors.push(String(e)));
  // Chromium logs every 4xx response as a console error; a render request superseded by a
  // newer view is answered 409 by design (the page drops it), so that one is not an error.
  page.on('console', (m) => {
    if (m.type() !== 'error')
      return;
    if (/status of 409\b/.test(m.text()) && /\/api\/render\?/.test(m.location().url || ''))
      return;
    errors.push(m.text());
  });
  const idle = async (p = page) => {
    await p.waitForFunction(() => window.vv && window.vv.converged, null, { timeout: 60000 });
  };
  const pixels = async (p = page) => {
    const f = await p.evaluate(() => window.vv.framePixels());
    return { width: f.width, height: f.height, px: Buffer.from(f.b64, 'base64') };
  };
  const differs = (a, b) => a.px.length !== b.px.length || psnr(a.px, b.px, 4) < 40;

  // The page loads, asks for frames and converges to a complete one.
  await page.goto(srv.url);
  await page.waitForFunction(() => window.vv && window.vv.ready, null, { timeout: 30000 });
  await idle();
  const status = await page.textContent('#status');
  check(/complete/.test(status), `page loads and the frame completes (${status})`);
  const p0 = await pixels();
  check(p0.width === 512 && p0.height === 512, `frame is 512x512 (${p0.width}x${p0.height})`);
  let lit = 0;
  for (let i = 0; i < p0.px.length; i += 4) lit += p0.px[i] + p0.px[i + 1] + p0.px[i + 2] > 30;
  check(lit > 2000, `the frame shows the volume (${lit} lit pixels)`);

  // The frame size follows the Render panel's choice.
  await page.selectOption('#frame-size', '256');
  await idle();
  const small = await pixels();
  check(small.width === 256 && small.height === 256, `the frame size can be chosen (${small.width}x${small.height})`);
  await page.selectOption('#frame-size', '512');
  await idle();

  // A drag orbits the camera and changes the image.
  const vb = await page.locator('#view3d').boundingBox();
  const cx = vb.x + vb.width / 2, cy = vb.y + vb.height / 2;
  await page.mouse.move(cx, cy);
  await page.mouse.down();
  for (let i = 1; i <= 8; i++) await page.mouse.move(cx + i * 12, cy + i * 3);
  await page.mouse.up();
  await idle();
  const p1 = await pixels();
  check(differs(p0, p1), `a drag changes the image (PSNR ${psnr(p0.px, p1.px, 4).toFixed(1)} dB)`);

  // Fly-through: a key moves the eye and the look-at point together.
  const e0 = await page.evaluate(() => window.vv.state().camera);
  await page.locator('#view3d').focus();
  await page.keyboard.press('w');
  const e1 = await page.evaluate(() => window.vv.state().camera);
  const moved = [0, 1, 2].map((k) => e1.eye[k] - e0.eye[k]);
  const movedC = [0, 1, 2].map((k) => e1.center[k] - e0.center[k]);
  check(Math.hypot(...moved) > 0 && moved.every((d, k) => Math.abs(d - movedC[k]) < 1e-9),
        'W flies forward: eye and centre move by the same step');
  await idle();

  // A 3D mouse through the Gamepad API (six axes; the last one turns about the vertical):
  // a stand-in device, held until the camera has turned or for 30 s (the page polls it once
  // an animation frame, and a loaded machine may give few frames), orbits the camera.
  const g0 = await page.evaluate(() => window.vv.state().camera.eye);
  await page.evaluate(() => {
    navigator.getGamepads = () => [{ axes: [0, 0, 0, 0, 0, 0.8], buttons: [] }];
  });
  await page.waitForFunction((e0) => {
    const e = window.vv.state().camera.eye;
    return Math.hypot(...e0.map((v, k) => v - e[k])) > 1;
  }, g0, { timeout: 30000 }).catch(() => {});
  await page.evaluate(() => { navigator.getGamepads = () => []; });
  const g1 = await page.evaluate(() => window.vv.state().camera.eye);
  check(Math.hypot(...g0.map((v, k) => v - g1[k])) > 1, 'a 3D mouse (Gamepad API, six axes) orbits the camera');
  await idle();

  // A transfer-function edit: a new opaque control point changes the image.
  const before = await pixels();
  const tb = await page.locator('#tf').boundingBox();
  await page.mouse.click(tb.x + tb.width * 0.12, tb.y + tb.height * 0.2);
  await idle();
  const afterPoint = await pixels();
  check(differs(before, afterPoint),
        `adding a TF control point changes the image (PSNR ${psnr(before.px, afterPoint.px, 4).toFixed(1)} dB)`);
  await page.selectOption('#tf-preset', 'ct-bone');
  await idle();
  const bone = await pixels();
  check(differs(afterPoint, bone), 'choosing the ct-bone preset changes the image');

  // Labels: unlit opaque label surfaces in lossless frames show exact label colours; hiding
  // soft_tissue (id 1, 230 180 160) removes its colour from the image.
  await page.check('#lossless');
  await page.uncheck('#shading');
  await page.selectOption('#label-mode', 'surface');
  await idle();
  const count = (f, rgb) => {
    let n = 0;
    for (let i = 0; i < f.px.length; i += 4)
      n += f.px[i] === rgb[0] && f.px[i + 1] === rgb[1] && f.px[i + 2] === rgb[2];
    return n;
  };
  const soft = [230, 180, 160], boneRgb = [250, 250, 230];
  const withSoft = await pixels();
  const nSoft = count(withSoft, soft);
  check(nSoft > 1000, `soft_tissue's colour shows on its surface (${nSoft} pixels)`);
  await page.fill('#label-search', 'soft');
  const rows = await page.locator('#labels tbody tr:not([hidden])').count();
  check(rows === 1, `searching 'soft' leaves one label row (${rows})`);
  await page.locator('#labels tbody tr[data-id="1"] .label-on').uncheck();
  await idle();
  const noSoft = await pixels();
  check(count(noSoft, soft) === 0 && count(noSoft, boneRgb) > 100,
        `hiding soft_tissue removes its colour (${count(noSoft, soft)} pixels left; bone ` +
        `now shows in ${count(noSoft, boneRgb)})`);
  await page.fill('#label-search', '');

  // A click on the axial slice reads the voxel under it: the same value and label that
  // `volvault extract` reads from the store.
  await page.waitForFunction(() => window.vv.lastSlice.z, null, { timeout: 30000 });
  const sz = await page.locator('#canvas-z').boundingBox();
  const slice = await page.evaluate(() => window.vv.lastSlice.z);
  const fx = 0.37, fy = 0.58;
  await page.mouse.click(sz.x + sz.width * fx, sz.y + sz.height * fy);
  await page.waitForFunction(() => window.vv.lastProbe, null, { timeout: 30000 });
  const probe = await page.evaluate(() => window.vv.lastProbe);
  // Axial slices run x to the right and y up, one voxel a pixel at level 0.
  const want = [Math.floor(fx * slice.width), slice.height - 1 - Math.floor(fy * slice.height), slice.index];
  const box = `${want.join(',')},${want.map((v) => v + 1).join(',')}`;
  st.run('extract', 'p.vv', '--box', box, '-o', 'v.raw');
  st.run('extract', 'p.vv', '--channel', 'label', '--box', box, '-o', 'l.raw');
  const value = readFileSync(join(st.dir, 'v.raw')).readUInt16LE(0);
  const lraw = readFileSync(join(st.dir, 'l.raw'));
  const label = lraw.length >= 2 ? lraw.readUInt16LE(0) : lraw[0];
  const text = await page.textContent('#probe');
  check(probe.voxel.join(',') === want.join(',') && probe.value === value &&
        probe.label.id === label && text.includes(`value ${value}`),
        `slice click at voxel (${want}) reports value ${value}, label ${label}: "${text}"`);
  // The probe's position is the voxel centre in world coordinates (this store is placed by
  // its voxel sizes: voxel i at i x spacing), and the slice readout names the plane's place.
  const info = JSON.parse(st.run('info', 'p.vv', '--json'));
  check(probe.position.every((x, k) => Math.abs(x - probe.voxel[k] * info.spacing[k]) < 1e-9),
        `probe position (${probe.position}) is voxel (${probe.voxel}) x spacing (${info.spacing})`);
  const zText = await page.textContent('#slice-z-v');
  check(zText === `${slice.index} (z ${(slice.index * info.spacing[2]).toFixed(2)} ${info.unit})`,
        `slice readout "${zText}" names the index and the world z`);
  const linked = await page.evaluate(() => window.vv.state().slices);
  check(linked[0] === want[0] && linked[1] === want[1], 'the other two slices move to the clicked voxel');

  // Measurement on the slices: three clicks on the axial slice; the 2D distance of the last
  // two, the path's length and the angle, from the voxels x spacing (this store's placement).
  await page.check('#measure-on');
  const clicks = [[0.3, 0.3], [0.6, 0.35], [0.5, 0.7]];
  for (let i = 0; i < clicks.length; i++) {
    // (Ticking the box may have scrolled the page: the click is placed on the canvas itself.)
    await page.locator('#canvas-z').click({ position: { x: sz.width * clicks[i][0],
                                                        y: sz.height * clicks[i][1] } });
    await page.waitForFunction((n) => window.vv.measure && window.vv.measure.points.length === n,
                               i + 1, { timeout: 30000 });
  }
  const ms = await page.evaluate(() => window.vv.measure);
  const wpt = ms.points.map((q) => q.voxel.map((v, k) => v * info.spacing[k]));
  const dd = (a, b) => Math.hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]);
  const u1 = wpt[0].map((x, k) => x - wpt[1][k]), u2 = wpt[2].map((x, k) => x - wpt[1][k]);
  const ang = Math.acos((u1[0] * u2[0] + u1[1] * u2[1] + u1[2] * u2[2]) /
                        (Math.hypot(...u1) * Math.hypot(...u2))) * 180 / Math.PI;
  check(ms.planar && Math.abs(ms.distance - dd(wpt[1], wpt[2])) < 1e-9 &&
        Math.abs(ms.length - dd(wpt[0], wpt[1]) - dd(wpt[1], wpt[2])) < 1e-9 &&
        Math.abs(ms.angle - ang) < 1e-9 && ms.points.every((q) => q.voxel[2] === slice.index),
        `measured on slice ${slice.index}: 2D distance ${ms.distance.toFixed(3)}, path ` +
        `${ms.length.toFixed(3)}, angle ${ms.angle.toFixed(2)} (${ang.toFixed(2)} from the voxels)`);
  const mtext = await page.textContent('#measure');
  check(mtext.includes('2D distance (on one slice)') && mtext.includes('angle'),
        `the measurement readout: "${mtext}"`);
  await page.click('#measure-clear');

  // Picking in 3D: a click on the middle of the frame reads the volume where the ray's
  // opacity reaches one half (its voxel's value as the store holds it), and, measuring, adds
  // the point; a second click elsewhere gives a 3D distance.
  await idle();
  const fb = await page.locator('#frame').boundingBox();
  await page.mouse.click(fb.x + fb.width * 0.5, fb.y + fb.height * 0.5);
  await page.waitForFunction(() => window.vv.measure && window.vv.measure.points.length === 1,
                             null, { timeout: 30000 });
  const pk = await page.evaluate(() => window.vv.lastPick);
  const pbox = `${pk.voxel.join(',')},${pk.voxel.map((v) => v + 1).join(',')}`;
  st.run('extract', 'p.vv', '--box', pbox, '-o', 'pk.raw');
  const pval = readFileSync(join(st.dir, 'pk.raw')).readUInt16LE(0);
  const inside = pk.world.every((x, k) => x >= 0 && x <= info.dims[k] * info.spacing[k]);
  check(pk.hit === 'volume' && inside && pk.value === pval && pk.distance > 0,
        `a click on the 3D view picks the volume at voxel (${pk.voxel}), value ${pk.value} ` +
        `(the store holds ${pval}), world (${pk.world.map((x) => x.toFixed(2))})`);
  // The second point: a lit pixel of the frame some way from the first.
  const fp = await pixels();
  let sx = 0.5, sy = 0.5;
  for (let k = 40; k < 200 && sx === 0.5; k += 4)
    for (const [ox, oy] of [[k, 0], [-k, 0], [0, k], [0, -k]]) {
      const x = fp.width / 2 + ox, y = fp.height / 2 + oy, i = 4 * (y * fp.width + x);
      if (fp.px[i] + fp.px[i + 1] + fp.px[i + 2] > 120) { sx = x / fp.width; sy = y / fp.height; break; }
    }
  await page.mouse.click(fb.x + fb.width * sx, fb.y + fb.height * sy);
  await page.waitForFunction(() => window.vv.measure && window.vv.measure.points.length === 2,
                             null, { timeout: 30000 });
  const m3 = await page.evaluate(() => window.vv.measure);
  const [qa, qb] = m3.points.map((q) => q.world);
  check(!m3.planar && Math.abs(m3.distance - Math.hypot(qa[0] - qb[0], qa[1] - qb[1], qa[2] - qb[2])) < 1e-9 &&
        m3.distance > 0, `two 3D picks measure a 3D distance of ${m3.distance.toFixed(3)}`);
  const miss = await page.evaluate(async () => {
    const q = await fetch(`api/pick?client=${window.vv.clientId}&x=1&y=1`, { method: 'POST',
      body: JSON.stringify(Object.assign(window.vv.state(), { quality: 'final' })) });
    return q.json();
  });
  check(miss.hit === 'none', `a corner pixel picks nothing (${miss.hit})`);
  await page.click('#measure-clear');
  await page.uncheck('#measure-on');

  // Key frames, a recorded flight and its interaction log: exported, then rendered by
  // `volvault animate`; the log's first frame is the image `volvault render` draws for its
  // first view. Play walks the path in interactive frames and ends converged.
  await page.click('details:has(#key-add) > summary');
  await page.fill('#key-steps', '3');
  await page.click('#key-add');
  const drag = async (dx, dy) => {
    await page.mouse.move(cx, cy);
    await page.mouse.down();
    for (let i = 1; i <= 6; i++) await page.mouse.move(cx + i * dx, cy + i * dy);
    await page.mouse.up();
  };
  await drag(10, 2);
  await page.click('#key-add');
  const nkeys = await page.evaluate(() => window.vv.anim.keys.length);
  check(nkeys === 2, `two key frames added (${nkeys})`);
  await page.click('#rec');
  await drag(-8, 4);
  await page.waitForTimeout(300);
  await drag(6, -3);
  await page.click('#rec');
  const rec = await page.evaluate(() => ({ log: window.vv.anim.log, keys: window.vv.anim.keys.length }));
  const increasing = rec.log.every((e, i) => i === 0 || e.t >= rec.log[i - 1].t);
  check(rec.log.length >= 4 && increasing && rec.keys >= 2,
        `a recorded flight: ${rec.log.length} view changes over ${rec.log[rec.log.length - 1].t} ms, ${rec.keys} key frames`);
  writeFileSync(join(st.dir, 'flight.json'), await page.evaluate(() => window.vv.animJson()));
  writeFileSync(join(st.dir, 'ilog.json'), await page.evaluate(() => window.vv.logJson()));
  const flight = JSON.parse(readFileSync(join(st.dir, 'flight.json'), 'utf8'));
  const nf = 1 + flight.keyframes.slice(0, -1).reduce((n, k) => n + k.steps, 0);
  st.run('animate', 'flight.json', '--size', '48x48', '-o', 'fl/%04d.png', '--quiet');
  st.run('animate', 'ilog.json', '--size', '48x48', '-o', 'lg/%04d.png', '--quiet');
  const nfl = readdirSync(join(st.dir, 'fl')).length, nlg = readdirSync(join(st.dir, 'lg')).length;
  const lg = JSON.parse(readFileSync(join(st.dir, 'ilog.json'), 'utf8'));
  const c0 = lg.log[0].state.camera;
  writeFileSync(join(st.dir, 'ltf.json'), JSON.stringify(lg.log[0].state.tf));
  // The same settings as the logged state (animate takes them from the log's first entry).
  const s0 = lg.log[0].state;
  st.run('render', 'p.vv', '--camera', [...c0.eye, ...c0.center, ...c0.up].join(','), '--fov',
         String(c0.fov), '--tf', 'ltf.json', '--size', '48x48', '-o', 'l0.png', '--mode', s0.mode,
         ...(s0.labels.mode !== 'none' ? ['--labels-mode', s0.labels.mode] : []),
         ...(s0.labels.spec ? ['--labels', s0.labels.spec] : []),
         ...(s0.shading ? [] : ['--no-shading']));
  const lf0 = decodePng(readFileSync(join(st.dir, 'lg', '0000.png')));
  const lr0 = decodePng(readFileSync(join(st.dir, 'l0.png')));
  const same = Buffer.compare(lf0.rgb, lr0.rgb) === 0;
  check(nfl === nf && nlg >= 2 && same,
        `volvault animate renders the exported flight (${nfl} frames of ${nf}) and replays the log ` +
        `(${nlg} frames; its first equals 'volvault render' of the first logged view: ${same})`);
  const framesBefore = await page.evaluate(() => window.vv.frames);
  await page.click('#play');
  await page.waitForFunction(() => !window.vv.anim.playing, null, { timeout: 60000 });
  await idle();
  const after = await page.evaluate(() => window.vv.frames);
  check(after - framesBefore >= 2, `play shows the path (${after - framesBefore} frames)`);

  // Comparison views: side by side is twice as wide; split shows the two sides' halves.
  await page.click('details:has(#cmp-view) > summary');
  await page.selectOption('#cmp-view', 'side');
  await idle();
  const side = await pixels();
  check(side.width === 1024 && side.height === 512, `side by side is 1024x512 (${side.width}x${side.height})`);
  await page.selectOption('#cmp-view', 'none');
  await idle();

  // A saved view state (as a URL) reloads the same image in a new page.
  await page.selectOption('#label-mode', 'tint');
  await page.click('details:has(#cut-plane) > summary');
  await page.check('#cut-plane');
  await idle();
  const saved = await pixels();
  const url = await page.evaluate(() => window.vv.stateUrl());
  const page2 = await ctx.newPage();
  await page2.goto(url);
  await page2.waitForFunction(() => window.vv && window.vv.ready, null, { timeout: 30000 });
  await page2.check('#lossless');
  await idle(page2);
  const reloaded = await pixels(page2);
  const db = psnr(saved.px, reloaded.px, 4);
  check(db >= 45, `the saved view state reloads the same image (PSNR ${db} dB)`);
  const s1 = await page.evaluate(() => window.vv.state()), s2 = await page2.evaluate(() => window.vv.state());
  check(JSON.stringify(s1) === JSON.stringify(s2), 'the reloaded view state equals the saved one');
  await page2.close();

  // A screenshot at 2048x2048, rendered on the server in tiles.
  await page.click('details:has(#shot) > summary');
  await page.fill('#shot-w', '2048');
  await page.fill('#shot-h', '2048');
  await page.click('#shot');
  await page.waitForFunction(() => window.vv.lastShot, null, { timeout: 180000 });
  const shot = await page.evaluate(() => window.vv.lastShot);
  check(shot.width === 2048 && shot.height === 2048 && shot.bytes > 20000,
        `a 2048x2048 screenshot is produced (${shot.width}x${shot.height}, ${shot.bytes} bytes)`);
  // A table of 100 000 32-bit ids: a page of rows, more on demand, a search answered by the
  // server, and 'none' over its matches as one spec item.
  makeWideStore(st);
  const wsrv = await startServer(vv, [join(st.dir, 'w.vv')], st.dir);
  try {
    const p3 = await ctx.newPage();
    p3.on('pageerror', (e) => errors.push(String(e)));
    await p3.goto(wsrv.url);
    await p3.waitForFunction(() => window.vv && window.vv.ready, null, { timeout: 30000 });
    const wrows = () => p3.locator('#labels tbody tr:not([hidden])').count();
    check(await wrows() === 256 && await p3.isVisible('#labels-more'),
          `a table of 100 001 labels shows its first page (${await wrows()} rows) and 'more'`);
    await p3.click('#labels-more');
    await p3.waitForFunction(() => document.querySelectorAll('#labels tbody tr').length === 456, null,
                             { timeout: 30000 });
    check(true, "'more' adds the next 200 rows");
    await p3.fill('#label-search', 'cell_0123');
    await p3.waitForFunction(() => document.querySelectorAll('#labels tbody tr').length === 10, null,
                             { timeout: 30000 });
    check(await wrows() === 10, "a search beyond the listed rows is answered by the server (10 rows)");
    await p3.selectOption('#label-mode', 'surface');
    await p3.click('#labels-none');
    const spec = await p3.evaluate(() => window.vv.state().labels.spec);
    check(spec === '*cell_0123*:off', `'none' over a search is one spec item (${spec})`);
    await idle(p3);
    await p3.close();
  } finally {
    await wsrv.stop();
  }
  // A world with a label mesh: listed in the Meshes panel, picked by name in 3D, hidden by
  // its check box (the image changes and the pixel shows the volume instead).
  st.run('mesh', 'p.vv', '--label', '1-5', '--merge', '--level', '1', '-o', 'lm.ply', '--quiet');
  writeFileSync(join(st.dir, 'm.world.json'), JSON.stringify({
    volumes: [{ store: 'p.vv', tf: 'ct-soft' }],
    meshes: [{ file: 'lm.ply', name: 'head', color: [0.9, 0.7, 0.5] }] }));
  const msrv = await startServer(vv, [join(st.dir, 'm.world.json')], st.dir);
  try {
    const p4 = await ctx.newPage();
    p4.on('pageerror', (e) => errors.push(String(e)));
    await p4.goto(msrv.url);
    await p4.waitForFunction(() => window.vv && window.vv.ready, null, { timeout: 30000 });
    await idle(p4);
    const label = await p4.textContent('#mesh-list');
    const mb = await p4.locator('#frame').boundingBox();
    const pickAt = async () => {
      await p4.evaluate(() => { window.vv.lastPick = null; });
      await p4.mouse.click(mb.x + mb.width / 2, mb.y + mb.height / 2);
      await p4.waitForFunction(() => window.vv.lastPick, null, { timeout: 30000 });
      return p4.evaluate(() => window.vv.lastPick);
    };
    const on = await pickAt();
    const withMesh = await pixels(p4);
    await p4.uncheck('#mesh-0');
    await idle(p4);
    const without = await pixels(p4);
    const off = await pickAt();
    check(/head \(\d+ triangles\)/.test(label) && on.hit === 'mesh' && on.name === 'head' &&
          differs(withMesh, without) && off.hit !== 'mesh',
          `a world's label mesh is listed ("${label.trim()}"), picked in 3D (${on.hit} '${on.name}'), ` +
          `and hidden by its box (then ${off.hit})`);
    await p4.close();
  } finally {
    await msrv.stop();
  }
  check(errors.length === 0, `no script errors (${errors.join('; ')})`);
} catch (e) {
  if (errors.length) console.error('script errors: ' + errors.join('; '));
  if (page) await page.screenshot({ path: join(st.dir, '..', 'vv-viewer-failure.png') }).catch(() => {});
  console.error(srv.stderr());
  fail(e.stack || String(e));
}
await browser.close();
const code = await srv.stop();
if (code !== 0) console.error(srv.stderr());
st.cleanup();
check(code === 0, 'the server stops cleanly on SIGTERM (exit 0)');
