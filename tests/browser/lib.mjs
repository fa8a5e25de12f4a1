// Shared by the server and browser tests of `volvault serve`: a test store, a server
// process, PNG decoding and image comparison.
import { spawn, execFileSync } from 'node:child_process';
import { mkdtempSync, readFileSync, rmSync, writeFileSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join } from 'node:path';
import { inflateSync } from 'node:zlib';

export function fail(msg) {
  console.error('FAIL: ' + msg);
  process.exit(1);
}

export function check(cond, msg) {
  if (!cond) fail(msg);
  console.log('ok: ' + msg);
}

// A folder with the 64^3 phantom and its labels ingested in bricks of 16.
export function makeStore(vv, size = 64) {
  const dir = mkdtempSync(join(process.env.TMPDIR || tmpdir(), 'vvserve-'));
  const run = (...args) => execFileSync(vv, args, { cwd: dir, stdio: ['ignore', 'pipe', 'pipe'] });
  run('phantom', '--size', String(size), '-o', 'p', '--quiet');
  run('ingest', 'p.nhdr', '--labels', 'p-labels.nhdr', '--label-names', 'p-labels.txt',
      '--brick', '16', '-o', 'p.vv', '--quiet');
  return { dir, store: join(dir, 'p.vv'), run, cleanup: () => rmSync(dir, { recursive: true, force: true }) };
}

// In a makeStore folder, w.vv: a 32^3 phantom whose labels are 32-bit ids from 3000000000
// (one per 32-voxel run, every other run background) under a table of 100 000 names
// cell_00000.. beside '7 Hippocampus_L'.
export function makeWideStore(st) {
  const n = 32 ** 3, lab = Buffer.alloc(4 * n);
  for (let i = 0; i < n; i++) lab.writeUInt32LE(i % 32 < 16 ? 0 : 3000000000 + (i >> 5) % 1000, 4 * i);
  writeFileSync(join(st.dir, 'wlab.raw'), lab);
  writeFileSync(join(st.dir, 'wl.nhdr'), 'NRRD0004\ntype: uint32\ndimension: 3\nsizes: 32 32 32\n' +
                'encoding: raw\nendian: little\ndata file: wlab.raw\n\n');
  const names = [];
  for (let k = 0; k < 100000; k++) names.push(`${3000000000 + k} cell_${String(k).padStart(5, '0')}`);
  names.push('7 Hippocampus_L');
  writeFileSync(join(st.dir, 'w.txt'), names.join('\n') + '\n');
  st.run('phantom', '--size', '32', '-o', 'w', '--quiet');
  st.run('ingest', 'w.nhdr', '--labels', 'wl.nhdr', '--label-names', 'w.txt', '-o', 'w.vv',
         '--quiet');
  return join(st.dir, 'w.vv');
}

// Servers still running when the test exits (a failure) are killed with it.
const running = new Set();
process.on('exit', () => { for (const p of running) p.kill('SIGKILL'); });

// Starts `volvault serve` on a free port; resolves with its address once it listens.
// launch: a command line the server runs under (mpirun and its options), or none.
export function startServer(vv, args, cwd, launch = []) {
  return new Promise((resolve, reject) => {
    // Under AddressSanitizer a small quarantine, so that RSS tracks what the server holds.
    const env = Object.assign({}, process.env);
    if (env.ASAN_OPTIONS !== undefined)
      env.ASAN_OPTIONS += ':quarantine_size_mb=4:thread_local_quarantine_size_kb=64';
    const cmd = launch.length ? launch[0] : vv;
    const argv = [...launch.slice(1), ...(launch.length ? [vv] : []), 'serve', ...args, '--port', '0'];
    const p = spawn(cmd, argv, { cwd, env, stdio: ['ignore', 'pipe', 'pipe'] });
    running.add(p);
    p.once('exit', () => running.delete(p));
    let out = '', err = '';
    const timer = setTimeout(() => reject(new Error('serve did not start: ' + err)), 60000);
    p.stdout.on('data', (d) => {
      out += d;
      const m = out.match(/http:\/\/([0-9.]+):(\d+)\//);
      if (m) {
        clearTimeout(timer);
        resolve({ proc: p, host: m[1], port: Number(m[2]), url: m[0], stderr: () => err, stdout: () => out,
                  stop: () => new Promise((ok) => {
                    if (p.exitCode !== null) return ok(p.exitCode);
                    p.once('exit', (code) => ok(code));
                    p.kill('SIGTERM');
                  }) });
      }
    });
    p.stderr.on('data', (d) => { err += d; });
    p.once('exit', (code) => { clearTimeout(timer); reject(new Error(`serve exited ${code}: ${err}`)); });
  });
}

// Resident memory of a process in bytes.
export function rss(pid) {
  const m = readFileSync(`/proc/${pid}/status`, 'utf8').match(/VmRSS:\s+(\d+) kB/);
  return m ? Number(m[1]) * 1024 : 0;
}

// 8-bit RGB or RGBA PNG (what the server writes) to {width, height, rgb}.
export function decodePng(buf) {
  const sig = '89504e470d0a1a0a';
  if (buf.subarray(0, 8).toString('hex') !== sig) throw new Error('not a PNG');
  let off = 8, width = 0, height = 0, type = 0;
  const idat = [];
  while (off < buf.length) {
    const n = buf.readUInt32BE(off), t = buf.toString('ascii', off + 4, off + 8);
    const data = buf.subarray(off + 8, off + 8 + n);
    if (t === 'IHDR') {
      width = data.readUInt32BE(0); height = data.readUInt32BE(4); type = data[9];
      if (data[8] !== 8 || (type !== 2 && type !== 6)) throw new Error('unsupported PNG');
    } else if (t === 'IDAT') idat.push(data);
    off += 12 + n;
  }
  const bpp = type === 6 ? 4 : 3, stride = width * bpp, raw = inflateSync(Buffer.concat(idat));
  const px = Buffer.alloc(height * stride);
  for (let y = 0; y < height; y++) {
    const f = raw[y * (stride + 1)], src = raw.subarray(y * (stride + 1) + 1, (y + 1) * (stride + 1));
    for (let x = 0; x < stride; x++) {
      const a = x >= bpp ? px[y * stride + x - bpp] : 0, b = y ? px[(y - 1) * stride + x] : 0;
      const c = x >= bpp && y ? px[(y - 1) * stride + x - bpp] : 0;
      let v = src[x];
      if (f === 1) v += a;
      else if (f === 2) v += b;
      else if (f === 3) v += (a + b) >> 1;
      else if (f === 4) {
        const p = a + b - c, pa = Math.abs(p - a), pb = Math.abs(p - b), pc = Math.abs(p - c);
        v += pa <= pb && pa <= pc ? a : pb <= pc ? b : c;
      }
      px[y * stride + x] = v & 255;
    }
  }
  const rgb = Buffer.alloc(width * height * 3);
  for (let i = 0; i < width * height; i++)
    for (let k = 0; k < 3; k++) rgb[i * 3 + k] = px[i * bpp + k];
  return { width, height, rgb };
}

// The share of an RGB image's pixels that differ from its top-left pixel (the background)
// by more than 2 in some channel: an image comparison also asserts that the images show
// something, so that two blank images never pass.
export function shown(img) {
  const { rgb } = img, n = rgb.length / 3;
  let k = 0;
  for (let i = 0; i < rgb.length; i += 3)
    k += Math.abs(rgb[i] - rgb[0]) > 2 || Math.abs(rgb[i + 1] - rgb[1]) > 2 ||
         Math.abs(rgb[i + 2] - rgb[2]) > 2;
  return n ? k / n : 0;
}

// PSNR in dB of two byte arrays of equal length (Infinity when equal); stride picks the
// channels compared (3 for RGB, 4 for RGBA where alpha is skipped).
export function psnr(a, b, stride = 3) {
  if (a.length !== b.length) return -1;
  let se = 0, n = 0;
  for (let i = 0; i < a.length; i += stride)
    for (let k = 0; k < 3; k++) { const d = a[i + k] - b[i + k]; se += d * d; n++; }
  return se === 0 ? Infinity : 10 * Math.log10((255 * 255) / (se / n));
}
