// The page in a real browser: headless Chromium on its SwiftShader WebGPU adapter runs the six
// shipped frames, and the results are compared with the native CLI's JSON on the same frames
// and weights; then a broken weights file and a broken image must show errors on the page.
// Usage: node web/test.mjs URL NATIVE_JSON WORK_DIR [SCREENSHOT.png]  (tools/web_test.sh);
// the page's results go to WORK_DIR/web.json. `node web/test.mjs --compare NATIVE_JSON WEB_JSON`
// compares two saved results without a browser (to check that the comparison can fail).
import { readFileSync, writeFileSync } from 'node:fs';
import puppeteer from 'puppeteer-core';

const [url, nativePath, brokenDir, shot] = process.argv.slice(2);

// Tolerances. The browser runs other kernels (another family, Tint instead of naga + Vulkan)
// in f32, so sums come in another order: scores and gate probabilities within 0.01, box
// corners within 2 px or 1 % of the image's larger side. A detection whose score is within
// 0.01 of the score threshold may be on one side only.
const SCORE_TOL = 0.01;
const boxTol = (w, h) => Math.max(2, 0.01 * Math.max(w, h));

const failures = [];
const fail = (msg) => { failures.push(msg); console.log(`FAIL ${msg}`); };
const t = () => performance.now();

function compareFrames(native, web) {
  const scoreThr = native.score_threshold;
  const gateThr = native.gate_threshold;
  if (web.frames.length !== native.images.length) {
    fail(`${web.frames.length} frames in the page, ${native.images.length} from the CLI`);
    return;
  }
  let boxes = 0; let worstBox = 0; let worstScore = 0; let worstGate = 0;
  native.images.forEach((n, i) => {
    const w = web.frames[i];
    const name = n.path.split('/').pop();
    if (w.error) { fail(`${name}: the page reports ${w.error}`); return; }
    if ((w.gate_prob === null) !== (n.gate_prob === null)) fail(`${name}: the early gate stopped it in one only`);
    const de = Math.abs((w.early_gate_prob ?? 0) - (n.early_gate_prob ?? 0));
    if (de > SCORE_TOL) fail(`${name}: early gate p ${w.early_gate_prob} in the page, ${n.early_gate_prob} native`);
    const dg = Math.abs(w.gate_prob - n.gate_prob);
    worstGate = Math.max(worstGate, dg);
    if (dg > SCORE_TOL) fail(`${name}: gate p ${w.gate_prob} in the page, ${n.gate_prob} native`);
    const nearGate = Math.abs(n.gate_prob - gateThr) <= SCORE_TOL;
    if (w.dispatched !== n.dispatched && !nearGate) fail(`${name}: dispatched ${w.dispatched} in the page, ${n.dispatched} native`);
    const tol = boxTol(n.width, n.height);
    const used = new Set();
    const match = (d, list, taken) => {
      let best = -1; let bestErr = Infinity;
      list.forEach((e, j) => {
        if (taken.has(j) || e.label !== d.label) return;
        const err = Math.max(...d.box.map((v, k) => Math.abs(v - e.box[k])));
        if (err < bestErr) { best = j; bestErr = err; }
      });
      return [best, bestErr];
    };
    for (const d of n.detections) {
      const [j, err] = match(d, w.detections, used);
      const optional = d.score - scoreThr <= SCORE_TOL;
      if (j < 0 || err > tol || Math.abs(w.detections[j].score - d.score) > SCORE_TOL) {
        if (!optional) fail(`${name}: native ${d.label} ${d.score.toFixed(3)} [${d.box.map((v) => v.toFixed(1))}] has no match in the page` +
          (j >= 0 ? ` (closest: ${w.detections[j].score.toFixed(3)} [${w.detections[j].box.map((v) => v.toFixed(1))}])` : ''));
        continue;
      }
      used.add(j); boxes += 1;
      worstBox = Math.max(worstBox, err);
      worstScore = Math.max(worstScore, Math.abs(w.detections[j].score - d.score));
    }
    w.detections.forEach((d, j) => {
      if (!used.has(j) && d.score - scoreThr > SCORE_TOL) fail(`${name}: the page's ${d.label} ${d.score.toFixed(3)} is not in the native output`);
    });
  });
  console.log(`compared ${native.images.length} frames: ${boxes} detections matched; worst |box| ${worstBox.toExponential(2)} px, ` +
    `worst |score| ${worstScore.toExponential(2)}, worst |gate p| ${worstGate.toExponential(2)} (tolerances: ${SCORE_TOL}, max(2 px, 1 %))`);
  const nd = native.images.map((n) => n.dispatched).filter(Boolean).length;
  console.log(`gate: ${nd}/${native.images.length} dispatched natively, ${web.dispatched} in the page; batch default ${web.default_ms.toFixed(0)} ms, gated ${web.gated_ms.toFixed(0)} ms`);
}

async function waitIdle(page, runsBefore, what, timeoutMs) {
  await page.waitForFunction(
    (n) => window.gatedSsd && window.gatedSsd.phase === 'idle' && (window.gatedSsd.runs > n || window.gatedSsd.error),
    { timeout: timeoutMs, polling: 250 }, runsBefore,
  ).catch(() => fail(`${what}: the page did not finish within ${timeoutMs / 1e3} s`));
  return page.evaluate(() => JSON.parse(JSON.stringify(window.gatedSsd)));
}

function finish() {
  console.log(`${failures.length === 0 ? 1 : 0} passed, ${failures.length === 0 ? 0 : 1} failed`);
  process.exit(failures.length === 0 ? 0 : 1);
}

if (url === '--compare') {
  compareFrames(JSON.parse(readFileSync(nativePath, 'utf8')), JSON.parse(readFileSync(brokenDir, 'utf8')));
  finish();
}

const t0 = t();
const browser = await puppeteer.launch({
  executablePath: '/usr/bin/chromium',
  headless: true,
  args: ['--headless=new', '--no-sandbox', '--enable-unsafe-webgpu', '--enable-features=Vulkan',
    '--use-webgpu-adapter=swiftshader', '--disable-background-networking', '--disable-component-update',
    '--disable-default-apps', '--disable-extensions', '--disable-sync', '--no-first-run', '--mute-audio'],
  defaultViewport: { width: 1280, height: 900 },
  protocolTimeout: 600_000,
});
try {
  const page = await browser.newPage();
  page.on('console', (m) => console.log(`page: ${m.text()}`));
  page.on('pageerror', (e) => fail(`uncaught in the page: ${e.message}`));
  await page.goto(url, { waitUntil: 'load' });
  let s = await waitIdle(page, 0, 'the six shipped frames', 480_000);
  console.log(`browser: page loaded, detector built and six frames run in ${((t() - t0) / 1e3).toFixed(1)} s`);
  console.log(`adapter: ${JSON.stringify(s.adapter)}`);
  if (s.error) fail(`the page shows an error: ${s.error}`);
  if (s.result) {
    writeFileSync(`${brokenDir}/web.json`, JSON.stringify(s.result, null, 1));
    compareFrames(JSON.parse(readFileSync(nativePath, 'utf8')), s.result);
  }
  if (shot) {
    await page.screenshot({ path: shot, fullPage: true });
    console.log(`screenshot: ${shot}`);
  }

  // A broken image among good ones: its frame shows its error, the other keeps its result.
  const t1 = t();
  const images = await page.$('#images-file');
  await images.uploadFile(`${brokenDir}/cam0.jpg`, `${brokenDir}/broken.jpg`);
  s = await waitIdle(page, s.runs, 'a broken image', 240_000);
  const frames = s.result && s.result.frames;
  if (!frames || frames.length !== 2) fail(`broken image: expected two frames, got ${JSON.stringify(frames && frames.length)}`);
  else {
    if (!frames[1].error) fail('broken image: no error for broken.jpg');
    if (frames[0].error) fail(`broken image: cam0.jpg failed too: ${frames[0].error}`);
    const caption = await page.$eval('.frame[data-index="1"] .err', (e) => e.textContent).catch(() => '');
    if (!caption) fail('broken image: the page shows no error under broken.jpg');
    else console.log(`broken image: the page shows "${caption}"`);
  }
  console.log(`browser: broken image run in ${((t() - t1) / 1e3).toFixed(1)} s`);

  // A broken weights file: a clear error on the page, and the page keeps working.
  const t2 = t();
  const weights = await page.$('#weights-file');
  await weights.uploadFile(`${brokenDir}/broken.safetensors`);
  await page.waitForFunction(() => window.gatedSsd.error && window.gatedSsd.error.includes('broken.safetensors'),
    { timeout: 60_000, polling: 100 }).catch(() => fail('broken weights: no error naming broken.safetensors'));
  const shown = await page.$eval('#error', (e) => (getComputedStyle(e).display !== 'none' ? e.textContent : ''));
  if (!shown.includes('broken.safetensors')) fail(`broken weights: the error box shows "${shown}"`);
  else console.log(`broken weights: the page shows "${shown}"`);
  console.log(`browser: broken weights in ${((t() - t2) / 1e3).toFixed(1)} s`);
} finally {
  await browser.close();
}
finish();
