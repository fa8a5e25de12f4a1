// `volvault serve` under mpirun (docs/SCALE.md, "serve on MPI"), oversubscribed on this
// machine's cores: rank 0 serves HTTP and every rank draws its region of every frame. On 2
// and 4 ranks, final frames of a store in DVR, label-surface and MIP mode and side by side
// with its label surfaces, and of a world of two overlapping semi-transparent volumes equal
// the single-process server's (PSNR >= 45 dB, not blank), as does a screenshot in two
// tiles; an interactive frame is half size; clients of the store and of the world at once
// each get their own frames (the ranks draw one frame at a time); picks and slices are
// answered by rank 0; the ray tracer is refused with 400 naming the ranks; the frame's
// summary counts the ranks. Then a rank is killed while serving: the server ends (mpirun
// names the rank) instead of hanging.
// Usage: node mpi_serve.mjs VOLVAULT
import { writeFileSync } from 'node:fs';
import { join, resolve } from 'node:path';
import { check, decodePng, fail, makeStore, psnr, shown, startServer } from './lib.mjs';

const vv = process.argv[2] && resolve(process.argv[2]);
if (!vv) fail('usage: mpi_serve.mjs VOLVAULT');
const st = makeStore(vv);
const mpirun = (n) => ['mpirun', '--allow-run-as-root', '--oversubscribe', '--bind-to', 'none',
  '--mca', 'btl', 'self,vader,tcp', '--mca', 'btl_tcp_if_include', 'lo', '-np', String(n)];
const servers = [];

async function render(base, client, body) {
  const r = await fetch(`${base}api/render?client=${client}`, { method: 'POST', body: JSON.stringify(body) });
  const buf = Buffer.from(await r.arrayBuffer());
  return { status: r.status, buf, info: JSON.parse(r.headers.get('x-vv-frame') || '{}') };
}

const views = [
  { name: 'store, DVR', store: 0, orbit: [30, 20, 1.7], tf: { preset: 'ct-bone' } },
  { name: 'store, label surfaces', store: 0, orbit: [120, 10, 1.7], labels: { mode: 'surface' } },
  { name: 'world of two overlapping volumes', store: 1, orbit: [35, 20, 1.5] },
  { name: 'store, MIP', store: 0, orbit: [60, 15, 1.7], tf: { preset: 'ct-bone' }, mode: 'mip' },
  { name: 'store, scan beside label surfaces', store: 0, orbit: [200, 20, 1.7], tf: { preset: 'ct-bone' },
    compare: { view: 'side', left: 'scan', right: 'surface' } },
];
const frame = (v, extra = {}) => Object.assign({ store: v.store, orbit: v.orbit, size: [128, 96],
  format: 'png', quality: 'final' }, v.tf ? { tf: v.tf } : {}, v.labels ? { labels: v.labels } : {},
  v.mode ? { mode: v.mode } : {}, v.compare ? { compare: v.compare } : {}, extra);

async function frames(base) {
  const out = [];
  for (const v of views) {
    const r = await render(base, 'feed0000', frame(v));
    if (r.status !== 200 || !r.info.converged) fail(`${v.name}: ${r.status} ${r.buf}`);
    out.push({ img: decodePng(r.buf), info: r.info });
  }
  const shot = await render(base, 'feed0000', frame(views[0], { size: [600, 200], quality: 'screenshot' }));
  if (shot.status !== 200) fail(`screenshot: ${shot.status} ${shot.buf}`);
  out.push({ img: decodePng(shot.buf), info: shot.info });
  return out;
}

try {
  writeFileSync(join(st.dir, 'ov.world.json'), JSON.stringify({ volumes: [
    { store: 'p.vv', tf: { points: [[0, 0, 0, 0, 0], [900, 0, 0, 0, 0], [1100, 0.9, 0.5, 0.3, 0.03],
      [2200, 1, 1, 0.9, 0.06], [65535, 1, 1, 0.9, 0.06]] } },
    { store: 'p.vv', transform: { translate: [30, 10, 5] },
      tf: { points: [[0, 0, 0, 0, 0], [900, 0, 0, 0, 0], [1100, 0.3, 0.5, 0.9, 0.03],
        [2200, 0.6, 0.9, 1, 0.06], [65535, 0.6, 0.9, 1, 0.06]] } }] }));
  const args = [st.store, join(st.dir, 'ov.world.json'), '--max-wait', '30'];
  const alone = await startServer(vv, args, st.dir);
  servers.push(alone);
  const refs = await frames(alone.url);
  await alone.stop();
  servers.pop();

  for (const n of [2, 4]) {
    const srv = await startServer(vv, args, st.dir, mpirun(n));
    servers.push(srv);
    const got = await frames(srv.url);
    for (let k = 0; k < views.length; k++) {
      const db = psnr(refs[k].img.rgb, got[k].img.rgb);
      check(db >= 45 && shown(got[k].img) >= 0.01 && got[k].info.ranks === n,
            `${n} ranks, ${views[k].name}: ${db === Infinity ? 'identical' : db.toFixed(1) + ' dB'} ` +
            `against one process, ${(100 * shown(got[k].img)).toFixed(1)} % shown`);
    }
    const s = got[views.length], sdb = psnr(refs[views.length].img.rgb, s.img.rgb);
    check(s.img.width === 600 && s.img.height === 200 && sdb >= 45 && shown(s.img) >= 0.01,
          `${n} ranks, a 600x200 screenshot in two tiles: ${sdb === Infinity ? 'identical' : sdb.toFixed(1) + ' dB'}`);
    if (n === 2) {
      const q = await render(srv.url, 'feed0000', frame(views[0], { quality: 'interactive' }));
      check(q.status === 200 && q.info.width === 64 && q.info.height === 48,
            `an interactive frame at half size (${q.info.width}x${q.info.height})`);
      // Clients of the store and of the world at once.
      const both = await Promise.all([0, 1, 2, 3].map((c) =>
        render(srv.url, `cafe000${c}`, frame(views[c % 2 ? 2 : 0]))));
      const dbs = both.map((r, c) => (r.status === 200 ? psnr(refs[c % 2 ? 2 : 0].img.rgb, decodePng(r.buf).rgb) : 0));
      check(dbs.every((d) => d >= 45), `4 clients of the store and the world at once: ` +
            dbs.map((d) => (d === Infinity ? 'identical' : d.toFixed(1))).join(', '));
      const tr = await render(srv.url, 'feed0000', frame(views[0], { trace: true }));
      check(tr.status === 400 && /on 2 ranks/.test(tr.buf.toString()),
            `the ray tracer refused: ${tr.status} ${tr.buf.toString().trim()}`);
      const pk = await fetch(`${srv.url}api/pick?client=feed0000&x=64&y=48`,
                             { method: 'POST', body: JSON.stringify(frame(views[0])) });
      const pj = await pk.json();
      check(pk.status === 200 && pj.hit === 'volume', `a pick answered by rank 0: ${JSON.stringify(pj)}`);
      const sl = await fetch(`${srv.url}api/slice`, { method: 'POST',
                             body: JSON.stringify({ store: 0, axis: 'z', index: 32 }) });
      check(sl.status === 200 && decodePng(Buffer.from(await sl.arrayBuffer())).width === 64,
            'a slice answered by rank 0');
    }
    if (n === 4) {
      // A rank dies while serving: the whole server ends, named by mpirun, not a hang.
      const { execSync } = await import('node:child_process');
      const pids = execSync('pgrep -f "volvault serve"').toString().trim().split('\n');
      let victim = 0;
      for (const pid of pids) {
        try {
          const env = execSync(`tr '\\0' '\\n' 2>/dev/null < /proc/${pid}/environ`).toString();
          if (/^OMPI_COMM_WORLD_RANK=2$/m.test(env)) victim = Number(pid);
        } catch (e) { /* gone */ }
      }
      if (!victim) fail('rank 2 of the server was not found');
      const t0 = Date.now();
      const ended = new Promise((ok) => srv.proc.once('exit', (code) => ok(code)));
      process.kill(victim, 'SIGKILL');
      const code = await Promise.race([ended, new Promise((ok) => setTimeout(() => ok('timeout'), 60000))]);
      const said = srv.stdout() + srv.stderr();
      check(code !== 'timeout' && code !== 0 && /rank 2/.test(said),
            `rank 2 killed: the server ended in ${((Date.now() - t0) / 1000).toFixed(1)} s, exit ${code}: ` +
            (said.match(/.*rank 2.*/) || [''])[0].trim());
      servers.pop();
    } else {
      await srv.stop();
      servers.pop();
    }
  }
  console.log('PASS');
} catch (e) {
  console.error(e);
  process.exitCode = 1;
} finally {
  for (const s of servers) await s.stop();
  st.cleanup();
}
