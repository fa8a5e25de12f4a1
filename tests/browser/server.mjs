// `volvault serve` over HTTP: 8 concurrent clients with different views for a bounded time
// all get their own correct frames while the server's memory stays bounded; a newer view
// supersedes a waiting frame (409); malformed and oversized requests, unknown paths, path
// traversal, bad ids and missing or wrong tokens are refused with the right status while a
// client keeps getting frames; a non-loopback bind without a token, a missing store and a
// store named twice are refused at start; two stores and a world of both are served side by
// side; a label table of 100 000 32-bit ids is paged and searched.
// Usage: node server.mjs VOLVAULT
import { spawnSync } from 'node:child_process';
import { readFileSync, writeFileSync } from 'node:fs';
import { connect } from 'node:net';
import { join, resolve } from 'node:path';
import { check, decodePng, fail, makeStore, makeWideStore, psnr, rss, shown, startServer } from './lib.mjs';

const vv = process.argv[2] && resolve(process.argv[2]); // commands run in a temporary folder
if (!vv) fail('usage: server.mjs VOLVAULT');
const st = makeStore(vv);
const SIZE = 128;
const servers = [];

const view = (k, extra = {}) => JSON.stringify(Object.assign({
  orbit: [k * 45, 10 + 5 * (k % 3), 1.7], size: [SIZE, SIZE], tf: { preset: 'ct-bone' },
  format: 'png' }, extra));

async function render(base, client, body) {
  const r = await fetch(`${base}api/render?client=${client}`, { method: 'POST', body });
  const buf = Buffer.from(await r.arrayBuffer());
  return { status: r.status, buf, info: JSON.parse(r.headers.get('x-vv-frame') || '{}') };
}

// One raw request on a socket: the status line's code, or 0 when the server closed.
function raw(host, port, text) {
  return new Promise((done) => {
    const s = connect(port, host, () => s.write(text));
    let got = '';
    s.setTimeout(10000, () => { s.destroy(); done(0); });
    s.on('data', (d) => { got += d; const m = got.match(/^HTTP\/1\.[01] (\d{3})/); if (m) { s.destroy(); done(Number(m[1])); } });
    // A reset after the answer (the server closes on a request it refused) keeps its status.
    const status = () => Number((got.match(/^HTTP\/1\.[01] (\d{3})/) || [0, 0])[1]);
    s.on('error', () => done(status()));
    s.on('close', () => done(status()));
  });
}

try {
  // A second store, 48^3, served beside the first.
  st.run('phantom', '--size', '48', '-o', 'q', '--quiet');
  st.run('ingest', 'q.nhdr', '--brick', '16', '-o', 'q.vv', '--quiet');
  // A world of both, served as a third entry.
  writeFileSync(join(st.dir, 'pq.world.json'), JSON.stringify({
    lights: [{ type: 'directional', direction: [1, -1, 1] }], volumes: [
    { store: 'p.vv', tf: 'ct-bone' },
    { store: 'q.vv', tf: 'ct-bone', transform: { translate: [40, 10, 0] } }] }));
  const srv = await startServer(vv, [st.store, join(st.dir, 'q.vv'), join(st.dir, 'pq.world.json'),
                                     '--cpu-cache', '64M', '--gpu-cache', '64M', '--max-wait', '20'],
                                st.dir);
  servers.push(srv);
  const base = srv.url;

  // References: each view alone, converged, and the CPU reference renderer for one of them.
  const refs = [];
  for (let k = 0; k < 8; k++) {
    const r = await render(base, 'feed0000', view(k));
    if (r.status !== 200 || !r.info.converged) fail(`reference view ${k}: ${r.status} ${r.buf}`);
    refs.push(decodePng(r.buf));
  }
  st.run('render', 'p.vv', '--orbit', '0,10,1.7', '--size', `${SIZE}x${SIZE}`, '--tf', 'ct-bone',
         '--reference', '-o', 'cpu.png');
  const cpu = decodePng(readFileSync(join(st.dir, 'cpu.png')));
  const dbCpu = psnr(cpu.rgb, refs[0].rgb);
  check(dbCpu >= 35 && shown(cpu) >= 0.01 && shown(refs[0]) >= 0.01,
        `a served frame against the CPU reference renderer: ${dbCpu.toFixed(1)} dB, ` +
        `${(100 * shown(refs[0])).toFixed(1)} % of the pixels shown`);
  const list = await (await fetch(base + 'api/stores')).json();
  check(list.stores.length === 3 && list.stores[1].dims.join() === '48,48,48' &&
        list.stores[0].labels.length === 6 && list.stores[1].labels.length === 0 &&
        list.stores[2].volumes === 2 && list.stores[0].volumes === 1,
        'both stores and the world are listed with their grids and label tables');
  // The world: a frame equals 'volvault render' of the world file; label modes draw the
  // labelled volume.
  const wq = await render(base, 'feed0003', view(0, { store: 2 }));
  st.run('render', 'pq.world.json', '--orbit', '0,10,1.7', '--size', `${SIZE}x${SIZE}`, '-o', 'pq.png');
  const wImg = wq.status === 200 ? decodePng(wq.buf) : null;
  const dbW = wImg ? psnr(wImg.rgb, decodePng(readFileSync(join(st.dir, 'pq.png'))).rgb) : -1;
  check(dbW >= 40 && shown(wImg) >= 0.01,
        `a frame of the world equals 'volvault render' of its file (${dbW.toFixed(1)} dB, ${wq.status})`);
  const wl = await render(base, 'feed0003', view(0, { store: 2, labels: { mode: 'surface' } }));
  st.run('render', 'pq.world.json', '--orbit', '0,10,1.7', '--size', `${SIZE}x${SIZE}`,
         '--labels-mode', 'surface', '-o', 'pql.png');
  const wlImg = wl.status === 200 ? decodePng(wl.buf) : null;
  const dbWl = wlImg ? psnr(wlImg.rgb, decodePng(readFileSync(join(st.dir, 'pql.png'))).rgb) : -1;
  check(dbWl >= 40 && shown(wlImg) >= 0.01 && psnr(wlImg.rgb, wImg.rgb) < 30,
        `label surfaces in the served world equal 'volvault render --labels-mode surface' (${dbWl.toFixed(1)} dB)`);
  // The ray tracer: a final frame equals 'volvault render --trace' of the world; an
  // interactive one is cast; a mode it does not draw is refused with 400.
  const wt = await render(base, 'feed0004', view(0, { store: 2, trace: true }));
  st.run('render', 'pq.world.json', '--orbit', '0,10,1.7', '--size', `${SIZE}x${SIZE}`,
         '--trace', '-o', 'pqt.png');
  const wtImg = wt.status === 200 ? decodePng(wt.buf) : null;
  const dbT = wtImg ? psnr(wtImg.rgb, decodePng(readFileSync(join(st.dir, 'pqt.png'))).rgb) : -1;
  const wti = await render(base, 'feed0004', view(0, { store: 2, trace: true, quality: 'interactive' }));
  const wtm = await render(base, 'feed0004', view(0, { store: 2, trace: true, mode: 'mip' }));
  const dbTC = wtImg && wImg ? psnr(wtImg.rgb, wImg.rgb) : 99;
  check(dbT >= 40 && shown(wtImg) >= 0.01 && dbTC < 35 && wti.status === 200 && wti.info.quality === 'interactive' &&
        wtm.status === 400 && /dvr or iso/.test(wtm.buf.toString()),
        `a traced frame of the world equals 'volvault render --trace' (${dbT.toFixed(1)} dB; ` +
        `${dbTC.toFixed(1)} dB against the cast one); ` +
        `interactive frames ${wti.status}, mip refused ${wtm.status}`);
  const q = await render(base, 'feed0001', view(0, { store: 1 }));
  st.run('render', 'q.vv', '--orbit', '0,10,1.7', '--size', `${SIZE}x${SIZE}`, '--tf', 'ct-bone',
         '-o', 'q.png');
  const qImg = q.status === 200 ? decodePng(q.buf) : null;
  const dbQ = qImg ? psnr(qImg.rgb, decodePng(readFileSync(join(st.dir, 'q.png'))).rgb) : -1;
  check(dbQ >= 40 && shown(qImg) >= 0.01,
        `a frame of the second store equals 'volvault render' of it (${dbQ.toFixed(1)} dB)`);
  // A comparison view, served and from `volvault render`: the same side-by-side image.
  const cmp = await render(base, 'feed0002', view(0, { compare: { view: 'side', left: 'scan', right: 'surface' } }));
  st.run('render', 'p.vv', '--orbit', '0,10,1.7', '--size', `${SIZE}x${SIZE}`, '--tf', 'ct-bone',
         '--compare-view', 'side', '--left', 'scan', '--right', 'surface', '-o', 'cmp.png');
  const cmpImg = cmp.status === 200 ? decodePng(cmp.buf) : null;
  const dbC = cmpImg ? psnr(cmpImg.rgb, decodePng(readFileSync(join(st.dir, 'cmp.png'))).rgb) : -1;
  check(cmpImg && cmpImg.width === 2 * SIZE && dbC >= 40 && shown(cmpImg) >= 0.01,
        `a served side-by-side view equals 'volvault render --compare-view side' (${dbC.toFixed(1)} dB)`);
  const ql = await render(base, 'feed0001', view(0, { store: 1, labels: { mode: 'surface' } }));
  check(ql.status === 400 && /label/.test(ql.buf.toString()),
        `label modes on a store without labels are refused (${ql.status}: ${ql.buf.toString().trim()})`);
  const twice = spawnSync(vv, ['serve', st.store, join(st.dir, '.', 'p.vv'), '--port', '0'], { encoding: 'utf8' });
  check(twice.status === 2 && /same store/.test(twice.stderr), `a store named twice is refused: ${twice.stderr.trim()}`);
  const sl = await fetch(base + 'api/slice', { method: 'POST',
    body: JSON.stringify({ store: 0, axis: 'z', index: 32, level: 1 }) });
  const sg = JSON.parse(sl.headers.get('x-vv-frame') || '{}'), simg = decodePng(Buffer.from(await sl.arrayBuffer()));
  check(sl.status === 200 && simg.width === 32 && simg.height === 32 && sg.pixel === 2 && sg.bricks_read === 4,
        `a slice at level 1 is 32x32 pixels of 2 mm from 4 bricks (${simg.width}x${simg.height}, ${sg.pixel}, ${sg.bricks_read})`);
  let distinct = 0;
  for (let k = 1; k < 8; k++) distinct += psnr(refs[0].rgb, refs[k].rgb) < 30;
  check(distinct === 7, 'the 8 views are different images');

  // 8 clients, each its own view, as fast as they can for 8 s; memory sampled meanwhile.
  const until = Date.now() + 8000;
  const samples = [];
  const sampler = setInterval(() => samples.push(rss(srv.proc.pid)), 100);
  const worst = [], counts = [];
  await Promise.all([...Array(8).keys()].map(async (k) => {
    const id = 'c1e47000' + k;
    let n = 0, low = Infinity;
    while (Date.now() < until) {
      const q = n % 3 === 2 ? 'interactive' : 'final';
      const r = await render(base, id, view(k, { quality: q }));
      if (r.status !== 200) fail(`client ${k}: status ${r.status}: ${r.buf}`);
      const img = decodePng(r.buf);
      if (q === 'final') {
        if (!r.info.converged) continue;
        low = Math.min(low, psnr(img.rgb, refs[k].rgb));
      } else if (img.width !== SIZE / 2) {
        fail(`client ${k}: an interactive frame is ${img.width} wide, not ${SIZE / 2}`);
      }
      n++;
    }
    worst[k] = low;
    counts[k] = n;
  }));
  clearInterval(sampler);
  check(counts.every((n) => n >= 3), `every client got frames (${counts.join(' ')})`);
  check(worst.every((db) => db >= 40),
        `every converged frame is its own client's view (lowest PSNR per client: ${worst.map((d) => d.toFixed(0)).join(' ')} dB)`);
  const half = Math.floor(samples.length / 2);
  const first = Math.max(...samples.slice(0, half)), last = Math.max(...samples.slice(half));
  const MiB = 1 << 20;
  check(last <= first + 48 * MiB && last < 1024 * MiB,
        `memory stays bounded: peak RSS ${(first / MiB).toFixed(0)} MiB in the first half, ` +
        `${(last / MiB).toFixed(0)} MiB in the second`);

  // A newer view supersedes the waiting one: while a big screenshot holds the render
  // thread, one client asks twice; the first answer is 409, the second a frame.
  const shot = render(base, 'abcabc00', view(0, { quality: 'screenshot', size: [1536, 1536] }));
  await new Promise((ok) => setTimeout(ok, 300));
  const older = render(base, 'abcabc01', view(1));
  await new Promise((ok) => setTimeout(ok, 100));
  const newer = render(base, 'abcabc01', view(2));
  const [s0, s1, s2] = await Promise.all([shot, older, newer]);
  check(s0.status === 200 && s1.status === 409 && s2.status === 200,
        `a newer view supersedes the waiting frame (${s0.status} ${s1.status} ${s2.status})`);

  // Bad requests, while a client keeps rendering.
  let watching = true, watched = 0;
  const watcher = (async () => {
    while (watching) {
      const r = await render(base, 'face0000', view(3));
      if (r.status !== 200) fail(`the watching client got ${r.status} during bad requests`);
      watched++;
    }
  })();
  const post = (path, body, headers = {}) => fetch(base + path, { method: 'POST', body, headers })
    .then((r) => r.status);
  const get = (path) => fetch(base + path).then((r) => r.status);
  const cases = [
    ['malformed JSON', 400, () => post('api/render?client=bad00000', '{"orbit": [0, 0')],
    ['unknown field', 400, () => post('api/render?client=bad00000', view(0, { bogus: 1 }))],
    ['huge frame size', 400, () => post('api/render?client=bad00000', view(0, { size: [100000, 64] }))],
    ['store not served', 400, () => post('api/render?client=bad00000', view(0, { store: 4 }))],
    ['degenerate camera', 400, () => post('api/render?client=bad00000', JSON.stringify({ camera: { eye: [0, 0, 0], center: [0, 0, 0], up: [0, 0, 1] } }))],
    ['oversized body', 413, () => post('api/render?client=bad00000', 'x'.repeat(100 * 1024))],
    ['missing client id', 400, () => post('api/render', view(0))],
    ['bad client id', 400, () => post('api/render?client=../../x', view(0))],
    ['wrong method', 405, () => get('api/render')],
    ['unknown path', 404, () => get('etc/passwd')],
    ['slice with a bad axis', 400, () => post('api/slice', JSON.stringify({ store: 0, axis: 'w', index: 1 }))],
    ['slice outside the grid', 400, () => post('api/slice', JSON.stringify({ store: 0, axis: 'z', index: 640 }))],
    ['slice at a level the store lacks', 400, () => post('api/slice', JSON.stringify({ store: 0, axis: 'z', index: 1, level: 7 }))],
    ['probe outside the grid', 400, () => get('api/probe?store=0&voxel=64,0,0')],
    ['traversal', 400, () => raw(srv.host, srv.port, 'GET /../../etc/passwd HTTP/1.1\r\nHost: x\r\n\r\n')],
    ['encoded traversal', 400, () => raw(srv.host, srv.port, 'GET /%2e%2e/%2e%2e/etc/passwd HTTP/1.1\r\nHost: x\r\n\r\n')],
    ['garbage request line', 400, () => raw(srv.host, srv.port, 'HELLO THERE\r\n\r\n')],
  ];
  for (const [name, want, f] of cases) {
    const got = await f();
    check(got === want, `${name}: ${got} (want ${want})`);
  }
  const huge = await raw(srv.host, srv.port, `GET / HTTP/1.1\r\nHost: x\r\nX-Big: ${'y'.repeat(200 * 1024)}\r\n\r\n`);
  check(huge === 431, `a 200 KiB header is refused with 431 (${huge || 'closed'})`);
  const seen = watched;
  while (watched < seen + 2) await new Promise((ok) => setTimeout(ok, 50));
  watching = false;
  await watcher;
  check(watched >= 2, `the watching client kept getting frames throughout (${watched})`);
  check(await get('') === 200 && await get('viewer.js') === 200, 'the server still serves its page');

  // Tokens: every request needs it once one is set.
  const tsrv = await startServer(vv, [st.store, '--token', 's3cret-token', '--gpu-cache', '64M',
                                      '--cpu-cache', '64M'], st.dir);
  servers.push(tsrv);
  const tb = tsrv.url.replace(/\?token=.*/, '');
  const t1 = await fetch(tb + 'api/stores').then((r) => r.status);
  const t2 = await fetch(tb + 'api/stores', { headers: { 'X-VV-Token': 'wrong-token1' } }).then((r) => r.status);
  const t3 = await fetch(tb + 'api/stores', { headers: { 'X-VV-Token': 's3cret-token' } }).then((r) => r.status);
  const page = await fetch(tb + '?token=s3cret-token');
  const cookie = (page.headers.get('set-cookie') || '').split(';')[0];
  const t4 = await fetch(tb + 'viewer.js', { headers: { Cookie: cookie } }).then((r) => r.status);
  const t5 = await fetch(tb).then((r) => r.status);
  check(t1 === 401 && t2 === 401 && t3 === 200 && page.status === 200 && t4 === 200 && t5 === 401,
        `token: none ${t1}, wrong ${t2}, header ${t3}, address ${page.status}, cookie ${t4}, page without ${t5}`);
  const open = spawnSync(vv, ['serve', st.store, '--bind', '0.0.0.0', '--port', '0'], { encoding: 'utf8' });
  check(open.status === 2 && /--token/.test(open.stderr) && open.stderr.trim().split('\n').length === 1,
        `a non-loopback bind without --token is refused: ${open.stderr.trim()}`);
  const missing = spawnSync(vv, ['serve', join(st.dir, 'nope.vv'), '--port', '0'], { encoding: 'utf8' });
  check(missing.status !== 0 && /nope\.vv/.test(missing.stderr) && missing.stderr.trim().split('\n').length === 1,
        `a store that is not there is refused at start: ${missing.stderr.trim()}`);

  // 32-bit ids and a table of 100 000 names: the store lists its first page, /api/labels
  // pages through the rest by id and searches names and ids; probes report ids past 2^31.
  makeWideStore(st);
  const wsrv = await startServer(vv, [join(st.dir, 'w.vv')], st.dir);
  servers.push(wsrv);
  const wl0 = (await (await fetch(wsrv.url + 'api/stores')).json()).stores[0];
  check(wl0.label_total === 100001 && wl0.labels.length === 256 && wl0.label_ids === 32 &&
        wl0.labels[0].id === 7 && wl0.labels[1].id === 3000000000,
        `a table of ${wl0.label_total} labels: the first ${wl0.labels.length} listed with the store, by id`);
  const lp = async (q) => (await fetch(wsrv.url + 'api/labels?store=0&' + q)).json();
  const p2 = await lp('offset=99990&limit=50');
  check(p2.total === 100001 && p2.labels.length === 11 && p2.labels[10].id === 3000099999 &&
        p2.labels[10].name === 'cell_99999', `the last page: ${p2.labels.length} labels from 99990`);
  const sq = await lp('q=CELL_0123');
  check(sq.total === 10 && sq.labels.every((l) => l.name.startsWith('cell_0123')),
        `a name search, case aside: ${sq.total} labels`);
  const si = await lp('q=3000054321');
  check(si.total === 1 && si.labels[0].name === 'cell_54321', 'a search by id');
  const bad = await fetch(wsrv.url + 'api/labels?store=0&limit=100000');
  check(bad.status === 400, `a page too long is refused (${bad.status})`);
  const pr = await (await fetch(wsrv.url + 'api/probe?store=0&voxel=20,3,4')).json();
  const want = 3000000000 + ((4 * 1024 + 3 * 32 + 20) >> 5) % 1000;
  check(pr.label.id === want && pr.label.name === `cell_${String(want - 3000000000).padStart(5, '0')}`,
        `a probe reads the 32-bit id ${pr.label.id} and its name`);
} catch (e) {
  for (const s of servers) console.error(s.stderr());
  fail(e.stack || String(e));
}
let clean = true;
for (const s of servers) {
  const code = await s.stop();
  if (code !== 0) { console.error(s.stderr()); clean = false; }
}
st.cleanup();
check(clean, 'the servers stop cleanly on SIGTERM (exit 0)');
