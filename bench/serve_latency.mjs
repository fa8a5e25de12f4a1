// Interaction latency of `volvault serve` (issue: interactive inspection): a client drives a
// scripted orbit of STORE at WxH as the page does while the mouse moves (an interactive frame
// per move, the next move sent when the frame arrived), then asks for refined frames, as
// the page does when the mouse stops, until one is complete. Measured: request-to-frame
// latency of every move (median, 95th percentile), and the time from the last move's frame
// to the complete refined frame. Baseline in the same run: the same orbit with a full-quality
// frame per move (no interactive frames). Usage: node serve_latency.mjs VOLVAULT STORE TF
//   [--size 512] [--steps 48] [--cache 256M]
import { startServer, rss } from '../tests/browser/lib.mjs';

const [vv, store, tf] = process.argv.slice(2, 5);
const opt = (name, def) => { const i = process.argv.indexOf(name); return i > 0 ? process.argv[i + 1] : def; };
const size = Number(opt('--size', 512)), steps = Number(opt('--steps', 48)), cache = opt('--cache', '256M');
if (!vv || !store || !tf) {
  console.error('usage: node serve_latency.mjs VOLVAULT STORE TF.json [--size N] [--steps N] [--cache B]');
  process.exit(2);
}
const tfDoc = JSON.parse((await import('node:fs')).readFileSync(tf, 'utf8'));
const srv = await startServer(vv, [store, '--cpu-cache', cache, '--gpu-cache', cache, '--max-wait', '60'], '.');
const pct = (a, p) => { const s = a.slice().sort((x, y) => x - y); return s[Math.min(s.length - 1, Math.floor(p * s.length))]; };

async function frame(client, az, quality) {
  const body = JSON.stringify({ orbit: [az, 20, 1.6], size: [size, size], tf: tfDoc, quality });
  const t0 = performance.now();
  const r = await fetch(`${srv.url}api/render?client=${client}`, { method: 'POST', body });
  const body2 = Buffer.from(await r.arrayBuffer());
  if (r.status !== 200) throw new Error(`status ${r.status}: ${body2}`);
  return { ms: performance.now() - t0, info: JSON.parse(r.headers.get('x-vv-frame')) };
}

async function run(client, quality, az0) {
  // Warm start: the first view converged, as after opening the store and looking at it.
  let f = await frame(client, az0, 'final');
  while (!f.info.converged) f = await frame(client, az0, 'final');
  const lat = [], levels = [];
  for (let i = 1; i <= steps; i++) {
    const r = await frame(client, az0 + i * 3, quality);
    lat.push(r.ms);
    levels.push(r.info.finest_level);
  }
  const t0 = performance.now();
  let refines = 0;
  for (;;) {
    const r = await frame(client, az0 + steps * 3, 'final');
    refines++;
    if (r.info.converged) break;
  }
  return { med: pct(lat, 0.5), p95: pct(lat, 0.95), max: Math.max(...lat),
           refine: performance.now() - t0, refines, level: pct(levels, 0.5) };
}

try {
  console.log(`VolVault serve latency, ${new Date().toISOString().slice(0, 10)}, ${size}x${size}, ` +
              `${steps} moves of 3 degrees, caches ${cache}`);
  const a = await run('be0c0001', 'interactive', 0);
  const b = await run('be0c0002', 'final', 180); // another side: its bricks are not resident yet
  console.log(`\n${'way'.padEnd(34)} ${'median ms'.padStart(10)} ${'p95 ms'.padStart(9)} ` +
              `${'max ms'.padStart(9)} ${'level'.padStart(6)} ${'refined after ms'.padStart(17)}`);
  for (const [name, r] of [['interactive frames (half size)', a], ['baseline: a full frame per move', b]])
    console.log(`${name.padEnd(34)} ${r.med.toFixed(1).padStart(10)} ${r.p95.toFixed(1).padStart(9)} ` +
                `${r.max.toFixed(1).padStart(9)} ${String(r.level).padStart(6)} ` +
                `${r.refine.toFixed(1).padStart(12)} (${r.refines})`);
  const stats = await (await fetch(srv.url + 'api/stats')).json();
  console.log(`\nserver RSS ${(rss(srv.proc.pid) / 1048576).toFixed(0)} MiB at the end, peak ` +
              `${(stats.peak_rss / 1048576).toFixed(0)} MiB; ` +
              `"refined after" counts from the last move's frame to the complete one (requests).`);
} finally {
  await srv.stop();
}
