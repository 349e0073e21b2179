// The page: loads the wasm module and the weights, runs a batch of up to six images through
// the gated detector on the browser's WebGPU adapter, and draws what it found. Every failure
// (no WebGPU, a broken weights file, an image that does not decode) is shown on the page.
// `window.gatedSsd` exposes the state for tests (tools/web_test.sh).
import init, { WebDetector } from './pkg/gated_ssd.js';

const SHIPPED = [0, 1, 2, 3, 4, 5].map((i) => `pkg/frames/cam${i}.jpg`);
const WEIGHTS = 'pkg/person.safetensors';
const $ = (id) => document.getElementById(id);
const state = { phase: 'loading', error: null, result: null, adapter: null, runs: 0 };
window.gatedSsd = state;

// ?kernels=tiled|blocked|subgroup overrides the kernel family (default: by adapter).
const kernels = new URLSearchParams(location.search).get('kernels') || undefined;
let detector = null;
let busy = false;

function showError(where, err) {
  const msg = `${where}: ${err && err.message ? err.message : String(err)}`;
  state.error = msg;
  $('error').textContent = msg;
  $('error').style.display = 'block';
  console.error(msg);
}

function clearError() {
  state.error = null;
  $('error').style.display = 'none';
}

function setStatus(text) {
  $('status').textContent = text;
}

async function fetchBytes(url) {
  const r = await fetch(url);
  if (!r.ok) throw new Error(`${url}: HTTP ${r.status}`);
  return new Uint8Array(await r.arrayBuffer());
}

// A new detector from weights bytes; the old one stays in use if this one fails.
async function loadWeights(bytes, name) {
  setStatus(`Compiling the detector for ${name} (${(bytes.length / 1e6).toFixed(1)} MB)…`);
  const t0 = performance.now();
  try {
    const next = await WebDetector.create(bytes, name, kernels);
    if (detector) detector.free();
    detector = next;
    state.adapter = JSON.parse(detector.adapter());
    clearError();
    const a = state.adapter;
    setStatus(`Ready: ${name} on ${a.name || 'the browser adapter'} (${a.device_type}, kernels ${a.kernels}, ` +
      `f16 ${a.f16 ? 'yes' : 'no'}, subgroups ${a.subgroups ? 'yes' : 'no'}); ` +
      `loaded in ${((performance.now() - t0) / 1e3).toFixed(1)} s`);
    return true;
  } catch (e) {
    showError(`Weights ${name}`, e);
    setStatus(detector ? 'The previous weights stay loaded.' : 'No detector: load a valid weights file.');
    return false;
  }
}

// Run up to six images ({name, bytes}); frames that fail show their error, the others draw.
async function run(images) {
  if (!detector) { showError('Run', new Error('no detector loaded')); return; }
  if (busy) return;
  busy = true;
  state.phase = 'running';
  setStatus(`Running ${images.length} frame(s)…`);
  try {
    const json = await detector.detect(images.map((i) => i.bytes));
    const result = JSON.parse(json);
    result.names = images.map((i) => i.name);
    await draw(images, result);
    state.result = result;
    state.runs += 1;
    clearError();
    setStatus(`Done: ${images.length} frame(s), ${result.dispatched} dispatched past the gate ` +
      `(threshold ${result.gate_threshold.toFixed(3)}).`);
  } catch (e) {
    showError('Run', e);
  } finally {
    busy = false;
    state.phase = 'idle';
  }
}

async function draw(images, result) {
  const grid = $('frames');
  grid.replaceChildren();
  const t = result;
  $('timing').textContent = `Batch of ${images.length}: default SSD (every frame through the heads) ` +
    `${t.default_ms.toFixed(0)} ms, gated ${t.gated_ms.toFixed(0)} ms ` +
    `(${(t.default_ms / t.gated_ms).toFixed(2)}× faster gated)`;
  for (let i = 0; i < images.length; i++) {
    const f = result.frames[i];
    const box = document.createElement('div');
    box.className = 'frame' + (f.dispatched ? '' : ' skipped');
    box.dataset.index = i;
    const canvas = document.createElement('canvas');
    const caption = document.createElement('div');
    caption.className = 'caption';
    box.append(canvas, caption);
    grid.append(box);
    if (f.error) {
      canvas.width = 300; canvas.height = 40;
      caption.innerHTML = `<b>${esc(images[i].name)}</b>: <span class="err">${esc(f.error)}</span>`;
      continue;
    }
    await drawFrame(canvas, images[i].bytes, f);
    // A frame the early gate stopped has no gate probability: the gate never ran on it.
    const early = f.gate_prob === null;
    const decision = f.dispatched ? '<span class="yes">dispatched</span>'
      : `<span class="no">skipped by the ${early ? 'early ' : ''}gate</span>`;
    const p = early ? `early p(person) ${f.early_gate_prob.toFixed(3)}` : `p(person) ${f.gate_prob.toFixed(3)}`;
    caption.innerHTML = `<b>${esc(images[i].name)}</b> ${f.width}×${f.height}: ${p}, ` +
      `${decision}, ${f.detections.length} detection(s)`;
  }
}

async function drawFrame(canvas, bytes, f) {
  canvas.width = f.width;
  canvas.height = f.height;
  const ctx = canvas.getContext('2d');
  try {
    const bitmap = await createImageBitmap(new Blob([bytes]));
    ctx.drawImage(bitmap, 0, 0);
  } catch (_) {
    ctx.fillStyle = '#ccc';
    ctx.fillRect(0, 0, f.width, f.height); // the browser cannot show it; the detector read it
  }
  const lw = Math.max(2, Math.round(f.width / 250));
  ctx.lineWidth = lw;
  ctx.font = `${Math.max(12, lw * 7)}px sans-serif`;
  for (const d of f.detections) {
    const [x1, y1, x2, y2] = d.box;
    ctx.strokeStyle = '#ff2a2a';
    ctx.strokeRect(x1, y1, x2 - x1, y2 - y1);
    const label = `${d.label} ${d.score.toFixed(2)}`;
    const h = lw * 8;
    ctx.fillStyle = '#ff2a2a';
    ctx.fillRect(x1, Math.max(0, y1 - h), ctx.measureText(label).width + 2 * lw, h);
    ctx.fillStyle = '#fff';
    ctx.fillText(label, x1 + lw, Math.max(0, y1 - h) + h - 2 * lw);
  }
}

function esc(s) {
  return String(s).replace(/[&<>"]/g, (c) => ({ '&': '&amp;', '<': '&lt;', '>': '&gt;', '"': '&quot;' }[c]));
}

async function filesToImages(files) {
  const list = Array.from(files).slice(0, 6);
  return Promise.all(list.map(async (f) => ({ name: f.name, bytes: new Uint8Array(await f.arrayBuffer()) })));
}

async function runShipped() {
  try {
    const images = await Promise.all(SHIPPED.map(async (u) => ({ name: u.split('/').pop(), bytes: await fetchBytes(u) })));
    await run(images);
  } catch (e) {
    showError('The shipped frames', e);
  }
}

function wire() {
  $('run-shipped').onclick = runShipped;
  $('weights-file').onchange = async (ev) => {
    const f = ev.target.files[0];
    if (f) await loadWeights(new Uint8Array(await f.arrayBuffer()), f.name);
    state.phase = 'idle';
  };
  $('images-file').onchange = async (ev) => run(await filesToImages(ev.target.files));
  const drop = $('drop');
  drop.ondragover = (ev) => { ev.preventDefault(); drop.classList.add('over'); };
  drop.ondragleave = () => drop.classList.remove('over');
  drop.ondrop = async (ev) => {
    ev.preventDefault();
    drop.classList.remove('over');
    if (ev.dataTransfer.files.length > 6) showError('Drop', new Error('at most six images; running the first six'));
    await run(await filesToImages(ev.dataTransfer.files));
  };
}

async function main() {
  wire();
  if (!navigator.gpu) {
    showError('WebGPU', new Error('this browser has no WebGPU (navigator.gpu is missing)'));
    state.phase = 'error';
    setStatus('Not available.');
    return;
  }
  try {
    await init();
  } catch (e) {
    showError('Loading the wasm module', e);
    state.phase = 'error';
    return;
  }
  const params = new URLSearchParams(location.search);
  const url = params.get('weights') || WEIGHTS;
  let ok = false;
  try {
    ok = await loadWeights(await fetchBytes(url), url.split('/').pop());
  } catch (e) {
    showError(`Weights ${url}`, e);
  }
  $('run-shipped').disabled = false;
  if (ok && !params.has('norun')) await runShipped();
  state.phase = 'idle';
}

main();
