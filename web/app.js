// SAP Explorer page: draws what the JSON API returns, nothing more.
'use strict';

// Canvas pixels per picture pixel: 3, or fewer for a wide frame (the reacher's side view).
const MAX_SCALE = 3;
const MAX_VIEW_WIDTH = 960;
// Viridis stops (perceptually uniform, colour-blind safe), low to high.
const VIRIDIS = [[68, 1, 84], [72, 40, 120], [62, 74, 137], [49, 104, 142], [38, 130, 142],
  [31, 158, 137], [53, 183, 121], [110, 206, 88], [181, 222, 43], [253, 231, 37]];
// Okabe-Ito colours for actions (colour-blind safe; the reacher has eight).
// The eighth (the reacher's) is Tol's wine, not black: the arrows are black.
const ACTION_COLOURS = ['#999999', '#0072B2', '#E69F00', '#009E73', '#CC79A7', '#56B4E9', '#F0E442', '#882255'];
// A rollout's drawing: the trail so far, the chosen plan, the other candidates, the compared method.
const TRAIL = 'rgba(213,94,0,.7)';
const CHOSEN = '#ffff00';
const CANDIDATE = 'rgba(255,255,255,.55)';
const COMPARED = '#56B4E9';
// Where the agent really went along the chosen plan (the dynamics' imagination is CHOSEN).
const REAL = '#ffffff';
// A sub-region the chosen action rested on (attribution).
const DECIDING = '#e7298a';

// What each method is, in a line (a name's `-perfect` and `-hN` are added below).
const METHOD_TEXT = {
  sap: 'SAP: MPC maximising the learned per-region scores, with the learned dynamics',
  'sap-nospatial': 'SAP without the spatial decomposition: one score per action for the whole view',
  mbhp: 'MBHP: the same MPC maximising a hand-written prior (distance travelled, or towards the goal)',
  rudder: 'RUDDER: MPC on the per-step rewards its LSTM redistributes from the return',
  bc: 'behaviour cloning of the exploration data',
  'bc-privileged': 'privileged behaviour cloning: of near-optimal trajectories (MPC with the engine and the true reward)',
  explore: 'the exploration policy that collected the training data',
  random: 'uniformly random actions',
  oracle: 'MPC with the true reward itself, through the world\'s own dynamics (an upper bound)',
};
function describeMethod(name) {
  if (!name) return '';
  let rest = name;
  const extra = [];
  const h = rest.match(/-h(\d+)$/);
  if (h) { rest = rest.slice(0, h.index); extra.push(`horizon ${h[1]}`); }
  if (rest.endsWith('-perfect')) { rest = rest.slice(0, -8); extra.push("with the world's own dynamics instead of the learned model"); }
  const base = METHOD_TEXT[rest] || rest;
  return extra.length ? `${base}; ${extra.join(', ')}` : base;
}

// The difference map's diverging palette (colour-blind safe): blue below zero, orange above.
const DIVERGING = [[33, 102, 172], [247, 247, 247], [230, 97, 1]];

// What a score is, under the colour bar.
const SCORE_TEXT = 'A score is the scorer\'s share of the terminal reward for taking that action with the agent at that ' +
  'position (summed over the sub-regions of its view), in the units of the terminal reward it was fitted to; higher is ' +
  'better and its sign is its direction. The colour bar spans this frame\'s range for the action shown, or a range you fix.';

// Problems of a refused upload listed on the page.
const MAX_PROBLEMS_SHOWN = 5;

// A score map's greedy action where the agent cannot be.
const NO_ACTION = 255;

const $ = (id) => document.getElementById(id);
const ui = {
  world: null, worlds: [], unavailable: [], models: [], levels: [], detail: null, levelImg: null, map: null, rollout: null, rollout2: null,
  // A rollout's own picture of the level (the real game has no other), drawn while it plays.
  rolloutImg: null,
  // A Mario rollout's observations, one frame per state (a sheet of `observations.columns` a row).
  obsImg: null,
  placed: null, regions: null, timer: null, scale: MAX_SCALE,
  // Bumped by every world, level or score request: an answer to an older one is dropped.
  gen: 0,
  // A URL's camera and rollout step, applied once the level's range is known.
  wanted: {},
  // The compared score model's map of the same frame, and the difference.
  map2: null,
  // The per-step plot's series (for the page and its tests).
  plot: null,
  // A loaded evaluation report and where its rows were drawn.
  report: null, reportDrawn: [],
  // The hash this page last wrote (a different one is a link to follow).
  hash: '', hashed: false,
  // Each world and score model's colour scale, and whose the controls show (`keepScale`).
  scales: {}, scaleKey: null,
  // Loaded rollout step screens, by `id/step` (the newest rollout's).
  screens: new Map(),
  // The upload form: whether its name was typed, and for which world.
  nameTyped: false, uploadWorld: null,
  // The death probe's labels of the greedy map shown (`/api/scores/deaths`).
  deaths: null,
};

// Playback speeds: milliseconds per step.
const SPEEDS = { '0.5': 120, '1': 60, '2': 30, '4': 15 };

// Piecewise-linear colour between evenly spaced stops, t in [0, 1].
function ramp(stops, t) {
  const x = Math.min(1, Math.max(0, t)) * (stops.length - 1);
  const i = Math.min(stops.length - 2, Math.floor(x));
  const f = x - i;
  return stops[i].map((v, k) => Math.round(v + f * (stops[i + 1][k] - v)));
}
const viridis = (t) => ramp(VIRIDIS, t);

async function api(path, body, method, signal) {
  const opts = body === undefined ? { method: method || 'GET' } :
    { method: 'POST', headers: { 'content-type': 'application/json' }, body: JSON.stringify(body) };
  const r = await fetch(path, { ...opts, signal });
  if (r.status === 204) return null;
  const data = await r.json();
  if (!r.ok) {
    const e = new Error(data.message || r.statusText);
    e.body = data;
    throw e;
  }
  return data;
}

// A score map, asked for packed (a quarter of the bytes of floats), with its
// scores decoded: NaN where the agent cannot be.
async function scoreMap(body) {
  const map = await api('/api/scores/heatmap', { ...body, encoding: 'q16' });
  // Plain loops: typed-array `from` with a mapping function is several times slower here.
  const bin = atob(map.packed.data);
  const { offset, scale } = map.packed;
  const scores = new Float32Array(bin.length >> 1);
  for (let i = 0; i < scores.length; i++) {
    const code = bin.charCodeAt(2 * i) | (bin.charCodeAt(2 * i + 1) << 8);
    scores[i] = code === 65535 ? NaN : offset + scale * code;
  }
  map.scores = scores;
  map.resolution = scale;
  delete map.packed;
  return map;
}

function status(text) { $('status').textContent = text; }
// What a followed link asked for and could not have; stays until the next link.
function note(text) { $('link-note').textContent = text; $('link-note').hidden = !text; }

function option(sel, value, text) {
  const o = document.createElement('option');
  o.value = value;
  o.textContent = text;
  sel.appendChild(o);
}

// ---- view state in the URL ----
function readHash() {
  const p = new URLSearchParams(location.hash.slice(1));
  return Object.fromEntries(p.entries());
}
// Every control a view depends on; `run` and `t` restore a rollout and its step.
const HASH_KEYS = ['model', 'model2', 'layer', 'scale', 'scale-lo', 'scale-hi', 'camera', 'slice', 'opacity', 'object',
  'method', 'method2', 'seed', 'steps', 'samples', 'horizon', 'speed'];
function writeHash() {
  const p = new URLSearchParams({ world: ui.world.name, level: $('level').value });
  for (const k of HASH_KEYS) {
    if (k === 'slice' && !ui.world.slice) continue;
    if ($(k).value !== '') p.set(k, $(k).value);
  }
  if (ui.placed) p.set('agent', ui.placed.join(','));
  if (currentStep()) {
    p.set('run', '1');
    p.set('t', $('time').value);
    if ($('step-scores').checked) p.set('stepscores', '1');
  }
  for (const k of ['deaths', 'attribution']) if (offered(k) && $(k).checked) p.set(k, '1');
  // A new world, level, layer or rollout is a step Back returns from; other controls refine the step.
  const view = (q) => ['world', 'level', 'layer', 'run'].map((k) => q.get(k)).join('|');
  const step = view(new URLSearchParams(ui.hash)) !== view(p);
  ui.hash = p.toString();
  if (step && ui.hashed) history.pushState(null, '', '#' + ui.hash);
  else history.replaceState(null, '', '#' + ui.hash);
  ui.hashed = true;
}

// Whether this world serves the view `name` (its toggle is shown).
function offered(name) { return !!ui.world && ui.world.views.includes(name); }

// A link pasted into this tab, a link on the page or Back/Forward: show that view.
async function followHash() {
  if (location.hash.slice(1) === ui.hash) return;
  const h = readHash();
  ui.hash = location.hash.slice(1);
  await selectWorld(h.world, h);
}

// The paper's Fig. 3c: greedy actions on 5-1, the real game's where it is served.
function fig3cLink() {
  const nes = ui.worlds.some((w) => w.name === 'nes');
  const view = nes ? { world: 'nes', level: 'smb-5-1' } : { world: 'platformer', level: 'mario-5-1' };
  $('fig3c').href = '#' + new URLSearchParams({ ...view, layer: 'greedy' });
  $('fig3c').title = nes ? "SAP's greedy action at every position of the real 5-1's first screen"
    : "SAP's greedy action at every position of VGLC 5-1 (the real game's needs its ROM)";
}

// ---- level, frame and scores ----
// The world's levels into the Level select; false if a newer request came first.
async function loadLevels(select, gen = ++ui.gen) {
  const levels = await api(`/api/levels?world=${ui.world.name}`);
  if (gen !== ui.gen) return false;
  ui.levels = levels;
  const sel = $('level');
  sel.innerHTML = '';
  // One group per source, in the server's order (the paper's layouts first).
  const groups = new Map();
  for (const l of ui.levels) {
    if (!groups.has(l.source)) {
      const g = document.createElement('optgroup');
      g.label = SOURCE_NAMES[l.source] || l.source;
      groups.set(l.source, g);
      sel.appendChild(g);
    }
    option(groups.get(l.source), l.id, l.name);
  }
  if (select && ui.levels.some((l) => l.id === select)) sel.value = select;
  else if (select) note(`The link's ${ui.world.name} level \`${select}\` is not here (a deleted upload?): showing ${sel.value}.`);
  return true;
}
const SOURCE_NAMES = {
  'vglc-processed': "VGLC Processed (the paper's)", shipped: 'Ours', 'vglc-multi-layer': 'VGLC Multi-layer',
  upload: 'Uploads', game: 'Super Mario Bros',
};

function loadImage(src) {
  return new Promise((ok, fail) => {
    const img = new Image();
    img.onload = () => ok(img);
    img.onerror = () => fail(new Error('a picture failed to load'));
    img.src = src;
  });
}

async function selectLevel() {
  const gen = ++ui.gen;
  drawTruth();
  const id = $('level').value;
  const detail = await api(`/api/levels/${encodeURIComponent(id)}?world=${ui.world.name}`);
  const img = await loadImage(detail.png);
  if (gen !== ui.gen) return;
  ui.detail = detail;
  ui.levelImg = img;
  $('up-delete').hidden = detail.source !== 'upload';
  // Above a level's top the frame shows the level's own background (its top-left pixel).
  const probe = document.createElement('canvas').getContext('2d');
  probe.drawImage(ui.levelImg, 0, 0);
  ui.background = `rgb(${probe.getImageData(0, 0, 1, 1).data.slice(0, 3).join(',')})`;
  const cam = $('camera');
  cam.max = ui.detail.max_camera;
  if (ui.wanted.camera !== undefined) cam.value = ui.wanted.camera;
  delete ui.wanted.camera;
  if (+cam.value > ui.detail.max_camera) cam.value = 0;
  // Worlds without a camera show the whole level in the view.
  $('camera-label').hidden = ui.detail.max_camera <= 0;
  const c = $('view');
  // As large as fits the width and, down to twice the picture, the window's
  // height below the controls: the agent, the ground and the status in view.
  const top = $('frame').getBoundingClientRect().top + window.scrollY;
  const fitHeight = Math.max(2, Math.floor((window.innerHeight - top - 8) / ui.detail.screen[1]));
  ui.scale = Math.max(1, Math.min(MAX_SCALE, fitHeight, Math.floor(MAX_VIEW_WIDTH / ui.detail.screen[0])));
  c.width = ui.detail.screen[0] * ui.scale;
  c.height = ui.detail.screen[1] * ui.scale;
  c.style.width = `${c.width}px`;
  c.style.height = `${c.height}px`;
  // The frame's column is the frame's width: side-by-side maps fit under it, beside the panel.
  $('view-wrap').style.maxWidth = `${Math.max(c.width, 420)}px`;
  drawOverview();
  await refreshScores();
}

// The frame a score request is about (the reacher's side view adds its x slice).
function frameBody() {
  const b = { world: ui.world.name, level: $('level').value, camera: +$('camera').value, model: $('model').value };
  if (ui.world.slice) b.slice = +$('slice').value;
  return b;
}

// The body of a score request for the map shown: the frame the controls
// name, or a rollout step's own frame.
function scoreBody(map = ui.map) {
  const b = frameBody();
  if (map && map.step !== undefined) {
    b.rollout = { id: ui.rollout.id, step: map.step };
    // The reacher's step is cut at the hand's x.
    delete b.slice;
  }
  return b;
}

async function refreshScores() {
  $('camera-value').textContent = $('camera').value;
  $('slice-value').textContent = $('slice').value;
  writeHash();
  if (!ui.world.models.length) {
    ui.map = null;
    ui.map2 = null;
    status(`No score model is loaded: train one with \`sap train --env ${ui.world.name}\`.`);
    draw();
    return;
  }
  status('scoring…');
  const t0 = performance.now();
  const gen = ++ui.gen;
  try {
    const [map, map2] = await Promise.all([scoreMap(frameBody()), compared(frameBody())]);
    if (gen !== ui.gen) return;
    ui.map = map;
    ui.map2 = map2;
    status(`scored ${ui.map.width}×${ui.map.height} positions × ${ui.map.action_names.length} actions in ${Math.round(performance.now() - t0)} ms`);
    await loadDeaths();
  } catch (e) {
    if (gen !== ui.gen) return;
    ui.map = null;
    ui.map2 = null;
    status(`error: ${e.message}`);
  }
  if (ui.placed) await placeAgent(...ui.placed);
  draw();
}

// The death labels of the still map shown, when asked for on the greedy layer.
function deathsWanted() {
  const m = ui.map;
  return offered('deaths') && $('deaths').checked && $('layer').value === 'greedy' && m && m.step === undefined;
}
function deathsFit(d, m) {
  return d && m && d.level === m.level && d.model === m.model && d.camera === m.camera && m.step === undefined;
}
async function loadDeaths() {
  if (!deathsWanted() || deathsFit(ui.deaths, ui.map)) return;
  const m = ui.map;
  try {
    const d = await api('/api/scores/deaths', { ...frameBody(), camera: m.camera });
    if (ui.map === m) ui.deaths = d;
  } catch (e) {
    status(`error: ${e.message}`);
  }
}

// The compared model's map of the same frame, if one is chosen.
function compared(body) {
  const m2 = $('model2').value;
  return m2 ? scoreMap({ ...body, model: m2 }) : Promise.resolve(null);
}

// At a paused rollout step, with "Scores of this step" on: that step's own
// frame scored (as the agent saw it), drawn under the rollout.
async function loadStepMap() {
  if (!currentStep() || !$('step-scores').checked || ui.timer || !ui.rollout.id || !ui.world.models.length) return;
  const t = +$('time').value;
  if (ui.map && ui.map.step === t && ui.map.model === $('model').value &&
    (ui.map2 ? ui.map2.model : '') === $('model2').value) { draw(); return; }
  const gen = ++ui.gen;
  const body = scoreBody({ step: t });
  try {
    const [map, map2] = await Promise.all([scoreMap(body), compared(body)]);
    if (gen !== ui.gen) return;
    map.step = t;
    if (map2) map2.step = t;
    ui.map = map;
    ui.map2 = map2;
  } catch (e) {
    if (gen !== ui.gen) return;
    status(`error: ${e.message}`);
    return;
  }
  if (ui.placed) await placeAgent(...ui.placed);
  draw();
}

// Whether the map in hand is the one the view shows: the level frame's when
// no rollout plays, the step's own when its scores are asked for.
function mapShown() {
  const m = ui.map;
  if (!m) return false;
  if (!currentStep()) return m.step === undefined;
  return $('step-scores').checked && m.step === +$('time').value;
}

function frameRect() {
  const d = ui.detail;
  const camera = ui.map ? ui.map.camera : +$('camera').value;
  return { x: camera, y: d.screen[2], w: d.screen[0], h: d.screen[1] };
}

// The part of the picture in view: a rollout step's screen, else the score frame's.
function viewRect(step) {
  const d = ui.detail;
  return step ? { x: step.camera, y: d.screen[2], w: d.screen[0], h: d.screen[1] } : frameRect();
}

// The picture the view draws on: the level's, or a playing rollout's own.
function picture() {
  if (ui.rolloutImg && currentStep()) return { img: ui.rolloutImg, w: ui.rolloutImg.width, h: ui.rolloutImg.height };
  return { img: ui.levelImg, w: ui.detail.pixel_width, h: ui.detail.pixel_height };
}

const OVERVIEW_H = 60;

function drawOverview() {
  const c = $('overview');
  const p = picture();
  $('overview-wrap').hidden = !(ui.detail.max_camera > 0 || p.img === ui.rolloutImg);
  c.width = Math.min(4096, p.w);
  const ctx = c.getContext('2d');
  ctx.imageSmoothingEnabled = false;
  const s = c.width / p.w;
  c.height = Math.round(p.h * s);
  ctx.drawImage(p.img, 0, 0, c.width, c.height);
  // Shown at most 60 px tall and never wider than the page, in the picture's
  // own proportions (a short picture is not stretched to the page width).
  const shown = Math.min($('overview-wrap').clientWidth || c.width, OVERVIEW_H * p.w / p.h);
  c.style.width = `${shown}px`;
  c.style.height = `${shown * p.h / p.w}px`;
  // The window the view shows: shaded, with a border 2 CSS pixels wide at any zoom.
  const r = viewRect(currentStep());
  ctx.fillStyle = 'rgba(255,255,0,.25)';
  ctx.fillRect(r.x * s, r.y * s, r.w * s, r.h * s);
  ctx.strokeStyle = '#ff0';
  ctx.lineWidth = 2 * c.width / shown;
  ctx.strokeRect(r.x * s, r.y * s, r.w * s, r.h * s);
}

// One action's scores of a map (NaN where the agent cannot be) and their range.
function layerValues(m) {
  const layer = $('layer').value;
  if (!m || layer === 'greedy') return null;
  const a = +layer;
  const n = m.action_names.length;
  const v = new Float32Array(m.width * m.height);
  let lo = Infinity, hi = -Infinity;
  for (let i = 0; i < v.length; i++) {
    const x = m.scores[i * n + a];
    v[i] = x;
    if (Number.isNaN(x)) continue;
    lo = Math.min(lo, x);
    hi = Math.max(hi, x);
  }
  return { v, lo, hi };
}

// The colour scale's ends: fixed by the person, else shared by the two
// compared maps, else this frame's for the action shown.
function colourRange(vals, vals2) {
  if ($('scale').value === 'fixed') return [+$('scale-lo').value, +$('scale-hi').value];
  if (vals2) return [Math.min(vals.lo, vals2.lo), Math.max(vals.hi, vals2.hi)];
  return [vals.lo, vals.hi];
}

// Every action's range of the map: what "fix the scale" starts from.
function allActionsRange(m) {
  let lo = Infinity, hi = -Infinity;
  for (const x of m.scores) if (!Number.isNaN(x)) { lo = Math.min(lo, x); hi = Math.max(hi, x); }
  return [lo, hi];
}

// Per cell of two maps, the first's score minus the second's for the action
// shown (greedy: 1 where their best actions differ, else 0).
function difference(m, m2) {
  const v = new Float32Array(m.width * m.height);
  const layer = $('layer').value;
  const n = m.action_names.length;
  for (let i = 0; i < v.length; i++) {
    if (m.greedy[i] === NO_ACTION) { v[i] = NaN; continue; }
    v[i] = layer === 'greedy' ? Number(m.greedy[i] !== m2.greedy[i]) : m.scores[i * n + +layer] - m2.scores[i * n + +layer];
  }
  return v;
}

const diverging = (t) => ramp(DIVERGING, t);

// A map's overlay on `ctx`: `colour(i)` gives cell i's rgb, or null for none.
function paintMap(ctx, m, frame, scale, colour, alpha = Math.round(2.55 * +$('opacity').value)) {
  const off = document.createElement('canvas');
  off.width = m.width;
  off.height = m.height;
  const octx = off.getContext('2d');
  const img = octx.createImageData(m.width, m.height);
  for (let i = 0; i < m.width * m.height; i++) {
    const rgb = colour(i);
    if (rgb) img.data.set([rgb[0], rgb[1], rgb[2], alpha], i * 4);
  }
  octx.putImageData(img, 0, 0);
  const [x, y, w, h] = m.rect;
  ctx.drawImage(off, (x - frame.x) * scale, (y - frame.y) * scale, w * scale, h * scale);
}

// The death labels' colours: red where the map's action dies and another
// would live, black where every action dies, nothing elsewhere.
const DEATH_COLOURS = { 1: [213, 0, 0], 2: [0, 0, 0] };
function deathColours(d) { return (i) => DEATH_COLOURS[d.labels[i]] || null; }

// The cell colours of a map: its score on the colour scale, or its greedy action.
function mapColours(m, vals, range) {
  return (i) => {
    if (m.greedy[i] === NO_ACTION) return null; // transparent: the picture shows why
    if (!vals) return hexRgb(ACTION_COLOURS[m.greedy[i]]);
    return viridis((vals.v[i] - range[0]) / ((range[1] - range[0]) || 1));
  };
}

// The picture under a frame: in gray while scores are drawn on it, so that
// the overlay's colours are the palette's and not a blend with the tiles'.
function drawPicture(ctx, r, scale, gray) {
  const c = ctx.canvas;
  ctx.imageSmoothingEnabled = false;
  ctx.clearRect(0, 0, c.width, c.height);
  ctx.fillStyle = ui.background;
  ctx.fillRect(0, 0, c.width, c.height);
  ctx.filter = gray ? 'grayscale(1)' : 'none';
  // A rollout step is drawn on its own screen where the world keeps one:
  // the level picture has every creature where it starts, not where it is.
  const screen = currentStep() && stepScreen(+$('time').value);
  if (screen) ctx.drawImage(screen, 0, 0, screen.width, screen.height, 0, 0, r.w * scale, r.h * scale);
  else ctx.drawImage(picture().img, r.x, r.y, r.w, r.h, 0, 0, r.w * scale, r.h * scale);
  ctx.filter = 'none';
}

// Step `t`'s screen if loaded; else starts loading it (and the next few, for
// playback) and redraws when it arrives, if the view is still at that step.
function stepScreen(t) {
  const r = ui.rollout;
  if (!r || !r.screens || t >= r.steps.length) return null;
  for (let k = t; k < Math.min(r.steps.length, t + 8); k++) {
    const key = `${r.id}/${k}`;
    if (ui.screens.has(key)) continue;
    const img = new Image();
    ui.screens.set(key, img);
    img.onload = () => { if (ui.rollout === r && +$('time').value === k) draw(); };
    img.src = `/api/rollouts/${encodeURIComponent(r.id)}/screens/${k}?world=${ui.world.name}&level=${encodeURIComponent(r.levelId)}`;
  }
  const img = ui.screens.get(`${r.id}/${t}`);
  return img.complete && img.naturalWidth ? img : null;
}

function draw() {
  const c = $('view');
  c.setAttribute('aria-label', viewLabel());
  const ctx = c.getContext('2d');
  ctx.clearRect(0, 0, c.width, c.height);
  if (!ui.detail) return;
  const step = currentStep();
  const r = viewRect(step);
  const m = mapShown() ? ui.map : null;
  drawPicture(ctx, r, ui.scale, !!m);
  const vals = m && layerValues(m);
  const m2 = m && ui.map2 && ui.map2.step === m.step ? ui.map2 : null;
  const vals2 = m2 && layerValues(m2);
  const range = vals && colourRange(vals, vals2);
  if (m) {
    paintMap(ctx, m, r, ui.scale, mapColours(m, vals, range));
    if (!vals) drawArrows(ctx, m);
    if (!vals && deathsWanted() && deathsFit(ui.deaths, m)) paintMap(ctx, m, r, ui.scale, deathColours(ui.deaths), 220);
  }
  drawCompare(m, m2, vals2, range, r);
  if (step && !m) drawRolloutLegend();
  else drawColourBar(vals, range);
  if (ui.placed && ui.regions && m) drawRegions(ctx);
  if (step) {
    drawStep(ctx, step, r);
    drawPlot();
  }
}

// Beside the view: the compared model's map on the same colour scale, and
// the difference of the two (first minus second) on a diverging scale.
function drawCompare(m, m2, vals2, range, r) {
  $('compare').hidden = !m2;
  ui.diff = null;
  if (!m2) return;
  // Two maps side by side under the frame, each at most half its width.
  const scale = Math.max(1, Math.min(Math.round(ui.scale / 2), Math.floor(($('view').width / 2 - 8) / r.w)));
  for (const id of ['view2', 'diff']) {
    const c = $(id);
    c.width = r.w * scale;
    c.height = r.h * scale;
  }
  const ctx2 = $('view2').getContext('2d');
  drawPicture(ctx2, r, scale, true);
  paintMap(ctx2, m2, r, scale, mapColours(m2, vals2, range));
  const d = difference(m, m2);
  ui.diff = d;
  let big = 0;
  for (const x of d) if (!Number.isNaN(x)) big = Math.max(big, Math.abs(x));
  const ctxd = $('diff').getContext('2d');
  drawPicture(ctxd, r, scale, true);
  // Opaque: a difference is read by its colour alone.
  paintMap(ctxd, m, r, scale, (i) => (Number.isNaN(d[i]) ? null : diverging(0.5 + d[i] / (2 * (big || 1)))), 255);
  const greedy = $('layer').value === 'greedy';
  const differing = greedy ? d.reduce((k, x) => k + (x === 1), 0) : 0;
  $('view2-caption').textContent = `${m2.model}: the same frame, the same colour scale`;
  $('diff-caption').textContent = greedy
    ? `where the best actions differ (orange): ${differing} of ${d.length} positions`
    : `${m.model} − ${m2.model}: blue below zero, orange above (±${score(big)})`;
}

// While a rollout plays, the legend says what its lines and dots are.
function drawRolloutLegend() {
  const bar = $('bar');
  bar.getContext('2d').clearRect(0, 0, bar.width, bar.height);
  $('bar-min').textContent = '';
  $('bar-max').textContent = '';
  $('bar-label').textContent = 'rollout (Back to scores shows the score map again)';
  const legend = $('legend');
  legend.innerHTML = '';
  const items = [[TRAIL, `${ui.rollout.method}: path so far`], [CHOSEN, 'chosen plan, as the dynamics imagined it'],
    [REAL, 'where it really went (dashed)'], [CANDIDATE, 'other candidates']];
  if (ui.rollout.steps.some((s) => s.decision && s.decision.attribution)) {
    items.push([DECIDING, 'sub-region the action rested on (attribution)']);
  }
  if (ui.rollout2) {
    items.push([COMPARED, `${ui.rollout2.method} (compared)`]);
    items.push([PLOT_FIRST, `plot: ${ui.rollout.method}`], [PLOT_SECOND, `plot: ${ui.rollout2.method}`]);
  }
  for (const [colour, text] of items) {
    const s = document.createElement('span');
    const swatch = document.createElement('i');
    swatch.style.background = colour;
    s.append(swatch, text);
    legend.appendChild(s);
  }
}

// What the view shows, for a screen reader.
function viewLabel() {
  if (!ui.detail) return 'Frame';
  const step = currentStep();
  const what = step ? `rollout step ${$('time').value} of ${ui.rollout.method}`
    : `${$('layer').selectedOptions[0]?.textContent || 'scores'} of ${$('model').value || 'no model'}`;
  return `${ui.world.name} level ${$('level').value}: ${what}. Arrow keys move a cursor, Enter places the agent.`;
}

// The score map's rectangle on the canvas: `rect` is in picture pixels.
function mapRect(frame) {
  const [x, y, w, h] = ui.map.rect;
  return [(x - frame.x) * ui.scale, (y - frame.y) * ui.scale, w * ui.scale, h * ui.scale];
}

// A map position (x, y in map cells, fractional) on the canvas.
function mapToCanvas(x, y) {
  const [mx, my, mw, mh] = mapRect(frameRect());
  return [mx + x / ui.map.width * mw, my + y / ui.map.height * mh];
}

function hexRgb(h) {
  return [1, 3, 5].map((i) => parseInt(h.slice(i, i + 2), 16));
}

// Greedy-action arrows: each action's direction from the world (a dot when
// it stays), on every cell of a small map or a coarse grid of a large one.
function drawArrows(ctx, m) {
  const stride = m.width > 24 ? 7 : 1;
  const cell = mapRect(frameRect())[2] / m.width;
  const base = Math.max(8, cell * 0.4);
  ctx.lineWidth = stride > 1 ? 1.5 : 3;
  ctx.strokeStyle = '#000';
  ctx.fillStyle = '#000';
  for (let y = Math.floor(stride / 2); y < m.height; y += stride) {
    for (let x = Math.floor(stride / 2); x < m.width; x += stride) {
      if (m.greedy[y * m.width + x] === NO_ACTION) continue;
      const [dx0, dy0] = ui.world.arrows[m.greedy[y * m.width + x]];
      const [cx, cy] = mapToCanvas(x + 0.5, y + 0.5);
      if (dx0 === 0 && dy0 === 0) { ctx.fillRect(cx - 1.5, cy - 1.5, 3, 3); continue; }
      const dx = dx0 * base, dy = dy0 * base;
      ctx.beginPath();
      ctx.moveTo(cx - dx / 2, cy - dy / 2);
      ctx.lineTo(cx + dx / 2, cy + dy / 2);
      ctx.stroke();
      ctx.beginPath();
      ctx.arc(cx + dx / 2, cy + dy / 2, stride > 1 ? 2 : 4, 0, 2 * Math.PI);
      ctx.fill();
    }
  }
}

function drawColourBar(vals, range) {
  const bar = $('bar');
  const ctx = bar.getContext('2d');
  const legend = $('legend');
  legend.innerHTML = '';
  const m = mapShown() ? ui.map : null;
  if (!vals) {
    ctx.clearRect(0, 0, bar.width, bar.height);
    $('bar-min').textContent = '';
    $('bar-max').textContent = '';
    $('bar-label').textContent = m ? `greedy action per position${m.step !== undefined ? ` at step ${m.step}` : ''}` : '';
    (m ? m.action_names : []).forEach((n, a) => {
      const s = document.createElement('span');
      const swatch = document.createElement('i');
      swatch.style.background = ACTION_COLOURS[a];
      // As the overlay draws it: at the chosen opacity.
      swatch.style.opacity = String(+$('opacity').value / 100);
      s.append(swatch, n);
      legend.appendChild(s);
    });
    if (m && deathsWanted() && deathsFit(ui.deaths, m)) legend.appendChild(deathsLegend(ui.deaths));
    return;
  }
  for (let i = 0; i < bar.width; i++) {
    const [r, g, b] = viridis(i / (bar.width - 1));
    ctx.fillStyle = `rgb(${r},${g},${b})`;
    ctx.fillRect(i, 0, 1, bar.height);
  }
  $('bar-min').textContent = score(range[0]);
  $('bar-max').textContent = score(range[1]);
  const scope = $('scale').value === 'fixed' ? 'fixed scale' : ui.map2 && ui.map2.step === m.step ? 'scale shared by both models' : "this frame's range";
  const when = m.step !== undefined ? ` at step ${m.step}` : '';
  $('bar-label').textContent = `step score of "${m.action_names[+$('layer').value]}" with the agent at each position${when} (${scope})`;
}

// What the death labels say, as shares of the places the agent can be.
function deathsLegend(d) {
  const [lives, dies, all] = d.counts;
  const n = lives + dies + all || 1;
  const pct = (k) => `${(100 * k / n).toFixed(1)}%`;
  const s = document.createElement('span');
  s.id = 'deaths-summary';
  const swatch = (rgb) => { const i = document.createElement('i'); i.style.background = `rgb(${rgb})`; return i; };
  s.append(swatch(DEATH_COLOURS[1]), `its action dies within ${d.hold} steps where another lives: ${pct(dies)}; `,
    swatch(DEATH_COLOURS[2]), `every action dies: ${pct(all)} (of ${n} places)`);
  return s;
}

// The map position under the mouse, or null outside the map.
function toObs(ev) {
  const c = $('view');
  const rect = c.getBoundingClientRect();
  if (!ui.map) return null;
  const [mx, my, mw, mh] = mapRect(frameRect());
  const cx = (ev.clientX - rect.left) / rect.width * c.width;
  const cy = (ev.clientY - rect.top) / rect.height * c.height;
  const x = Math.floor((cx - mx) / mw * ui.map.width);
  const y = Math.floor((cy - my) / mh * ui.map.height);
  if (x < 0 || y < 0 || x >= ui.map.width || y >= ui.map.height) return null;
  return [x, y];
}

function hover(ev) {
  const at = mapShown() && toObs(ev);
  if (!at) { $('tooltip').hidden = true; return; }
  showTip(at[0], at[1], ev.offsetX, ev.offsetY);
}

// The tooltip of map cell (x, y), near (left, top) in CSS pixels of the view.
function showTip(x, y, left, top) {
  const tip = $('tooltip');
  const m = ui.map;
  const n = m.action_names.length;
  const i = y * m.width + x;
  const best = m.greedy[i];
  if (best === NO_ACTION) {
    tip.textContent = `(${x}, ${y})  inside a solid: the agent cannot be here`;
    tip.dataset.value = '';
    tip.hidden = false;
    tip.style.left = `${left + 14}px`;
    tip.style.top = `${top + 14}px`;
    return;
  }
  const layer = $('layer').value;
  const a = layer === 'greedy' ? best : +layer;
  const value = m.scores[i * n + a];
  let text = `(${x}, ${y})  ${m.action_names[a]}: ${value.toFixed(4)}\nbest: ${m.action_names[best]}`;
  const m2 = ui.map2 && ui.map2.step === m.step ? ui.map2 : null;
  if (m2) {
    const v2 = m2.scores[i * n + a];
    text += `\n${m2.model}: ${v2.toFixed(4)}, best ${m.action_names[m2.greedy[i]]}\ndifference: ${(value - v2).toFixed(4)}`;
  }
  tip.textContent = text;
  // Exact, for what reads the page: the packed map's value, good to `resolution / 2`.
  tip.dataset.value = String(value);
  tip.dataset.resolution = String(m.resolution || 0);
  tip.dataset.x = x;
  tip.dataset.y = y;
  tip.hidden = false;
  tip.style.left = `${left + 14}px`;
  tip.style.top = `${top + 14}px`;
}

// The frame by keyboard: arrows move a cursor over the map (with Shift, ten
// cells), Enter or Space places the agent there.
function keyboard(ev) {
  const m = ui.map;
  if (!mapShown()) return;
  if ((ev.key === 'Enter' || ev.key === ' ') && ui.cursor) {
    ev.preventDefault();
    placeAgent(...ui.cursor);
    return;
  }
  const d = { ArrowLeft: [-1, 0], ArrowRight: [1, 0], ArrowUp: [0, -1], ArrowDown: [0, 1] }[ev.key];
  if (!d) return;
  ev.preventDefault();
  const k = ev.shiftKey ? 10 : 1;
  const [x0, y0] = ui.cursor || [Math.floor(m.width / 2), Math.floor(m.height / 2)];
  const clamp = (v, n) => Math.max(0, Math.min(n - 1, v));
  ui.cursor = [clamp(x0 + d[0] * k, m.width), clamp(y0 + d[1] * k, m.height)];
  const c = $('view');
  const css = c.getBoundingClientRect().width / c.width;
  const [cx, cy] = mapToCanvas(ui.cursor[0] + 0.5, ui.cursor[1] + 0.5);
  showTip(ui.cursor[0], ui.cursor[1], cx * css, cy * css);
}

async function placeAgent(x, y) {
  ui.placed = [x, y];
  writeHash();
  try {
    ui.regions = await api('/api/scores/regions', { ...scoreBody(), x, y });
  } catch (e) {
    ui.regions = null;
    $('regions').textContent = `error: ${e.message}`;
    return;
  }
  const r = ui.regions;
  const best = r.totals.indexOf(Math.max(...r.totals));
  // The deciding sum first (a wide table scrolls, the sum stays in view); the
  // columns are numbered as the frame numbers the sub-regions.
  const when = ui.map && ui.map.step !== undefined ? ` in step ${ui.map.step}'s frame` : '';
  let html = `<p>Agent at (${x}, ${y})${when}. Score per sub-region (numbered on the frame, row by row around the agent):</p><table><tr><th>action</th><th>sum</th>`;
  for (let k = 0; k < r.corners.length; k++) html += `<th>${k + 1}${r.names ? `<br><small>${r.names[k]}</small>` : ''}</th>`;
  html += '</tr>';
  r.scores.forEach((row, a) => {
    html += `<tr><th>${r.action_names[a]}</th><td class="${a === best ? 'best' : ''}">${score(r.totals[a])}</td>` +
      `${row.map((v) => `<td>${score(v)}</td>`).join('')}</tr>`;
  });
  $('regions').innerHTML = html + '</table>';
  draw();
}

// Three significant digits: the reacher's scores are thousandths, the platformer's hundreds.
function score(v) {
  if (v === 0 || !Number.isFinite(v)) return String(v);
  return Math.abs(v) >= 1000 ? v.toFixed(0) : v.toPrecision(3);
}

function drawRegions(ctx) {
  const r = ui.regions;
  const [, , mw] = mapRect(frameRect());
  const side = r.side * mw / ui.map.width;
  ctx.strokeStyle = '#fff';
  ctx.lineWidth = 1;
  ctx.font = '11px system-ui, sans-serif';
  r.corners.forEach(([x, y], k) => {
    const [cx, cy] = mapToCanvas(x, y);
    ctx.strokeRect(cx, cy, side, side);
    // The table's column number, in the corner.
    ctx.fillStyle = 'rgba(0,0,0,.6)';
    ctx.fillRect(cx + 1, cy + 1, 16, 13);
    ctx.fillStyle = '#fff';
    ctx.fillText(String(k + 1), cx + 3, cy + 11);
  });
  const [x, y] = ui.placed;
  ctx.fillStyle = '#d55e00';
  ctx.beginPath();
  ctx.arc(...mapToCanvas(x + 0.5, y + 0.5), 5, 0, 2 * Math.PI);
  ctx.fill();
}

// ---- rollouts ----
function currentStep() {
  if (!ui.rollout || $('scrub').hidden) return null;
  return ui.rollout.steps[Math.min(+$('time').value, ui.rollout.steps.length - 1)];
}

function drawStep(ctx, step, r) {
  const px = (p) => [(p[0] - r.x) * ui.scale, (p[1] - r.y) * ui.scale];
  const d = step.decision;
  // Where the agent has been so far (in the gridworld: the cells it collected).
  const t0 = +$('time').value;
  ctx.strokeStyle = TRAIL;
  ctx.lineWidth = 4;
  ctx.beginPath();
  ui.rollout.steps.slice(0, t0 + 1).forEach((s, i) => ctx[i ? 'lineTo' : 'moveTo'](...px([s.x, s.y])));
  ctx.stroke();
  if (d) {
    d.candidates.forEach((c, k) => {
      ctx.strokeStyle = k === 0 ? CHOSEN : CANDIDATE;
      ctx.lineWidth = k === 0 ? 3 : 1;
      ctx.beginPath();
      ctx.moveTo(...px([step.x, step.y]));
      c.path.forEach((p) => ctx.lineTo(...px(p)));
      ctx.stroke();
    });
    // Where the agent really went while it followed the chosen plan.
    const real = imaginedVsReal(ui.rollout, Math.min(t0, ui.rollout.steps.length - 1));
    if (real.length) {
      ctx.strokeStyle = REAL;
      ctx.lineWidth = 2;
      ctx.setLineDash([4, 3]);
      ctx.beginPath();
      ctx.moveTo(...px([step.x, step.y]));
      real.forEach((p) => ctx.lineTo(...px(p.real)));
      ctx.stroke();
      ctx.setLineDash([]);
    }
  }
  const agent = (s, colour) => {
    ctx.fillStyle = colour;
    ctx.beginPath();
    ctx.arc(...px([s.x, s.y]), 7, 0, 2 * Math.PI);
    ctx.fill();
  };
  const t = +$('time').value;
  if (ui.rollout2) {
    const s2 = ui.rollout2.steps[Math.min(t, ui.rollout2.steps.length - 1)];
    if (s2) {
      const [x, y] = px([s2.x, s2.y]);
      const c = ctx.canvas;
      if (x >= 0 && x <= c.width && y >= 0 && y <= c.height) agent(s2, COMPARED);
      else {
        // Out of this screen: a marker at the edge, pointing where it is.
        const [ex, ey] = [Math.max(10, Math.min(c.width - 10, x)), Math.max(10, Math.min(c.height - 10, y))];
        ctx.fillStyle = COMPARED;
        ctx.beginPath();
        const dir = x > c.width ? 1 : x < 0 ? -1 : 0;
        ctx.moveTo(ex + 8 * dir, ey);
        ctx.lineTo(ex - 8 * dir, ey - 8);
        ctx.lineTo(ex - 8 * dir, ey + 8);
        ctx.fill();
        ctx.font = '12px system-ui, sans-serif';
        ctx.textAlign = dir > 0 ? 'right' : 'left';
        const where = dir > 0 ? `${Math.round((x - ex) / ui.scale)} px ahead`
          : dir < 0 ? `${Math.round((ex - x) / ui.scale)} px behind` : 'out of view';
        ctx.fillText(`${ui.rollout2.method} ${where}`, ex - 12 * dir, ey + 22);
        ctx.textAlign = 'left';
      }
    }
  }
  if (d && d.attribution && d.regions) drawAttribution(ctx, d, step, px);
  agent(step, '#d55e00');
  drawObservation(t);
  const action = ui.world.action_names[step.action];
  const t1 = Math.min(t, ui.rollout.steps.length - 1);
  const sc = ui.rollout.scored;
  const scored = sc ? `, step score ${score(sc.scores[t1])} (${sc.model})` : '';
  const after = t > t1 ? ` (${ui.rollout.method} ended at step ${t1}; ${ui.rollout2.method} goes on)` : '';
  $('time-value').textContent = `step ${t}${after}: ${action}${scored}${d ? `, plan value ${d.candidates[0].value.toFixed(2)} (of ${d.samples}: ${d.value_min.toFixed(2)} … ${d.value_max.toFixed(2)})` : ''}${restsOn(d, step.action)}`;
}

// A step's sub-regions on the frame: the ones its action rested on outlined
// boldly with the action taken without them, the others faintly.
function drawAttribution(ctx, d, step, px) {
  ctx.font = '11px system-ui, sans-serif';
  d.regions.forEach(([x, y, w, h], k) => {
    const [cx, cy] = px([x, y]);
    const decided = d.attribution[k] !== step.action;
    ctx.strokeStyle = decided ? DECIDING : 'rgba(255,255,255,.45)';
    ctx.lineWidth = decided ? 3 : 1;
    ctx.strokeRect(cx, cy, w * ui.scale, h * ui.scale);
    if (decided) {
      ctx.fillStyle = DECIDING;
      ctx.fillText(`${k + 1}: ${ui.world.action_names[d.attribution[k]]}`, cx + 3, cy + 12);
    }
  });
}

// Which sub-regions step `d`'s action rested on, in words.
function restsOn(d, action) {
  if (!d || !d.attribution) return '';
  const k = d.attribution.map((alt, r) => [alt, r]).filter(([alt]) => alt !== action);
  return k.length ? `; rests on region${k.length > 1 ? 's' : ''} ${k.map(([alt, r]) => `${r + 1} (without it: ${ui.world.action_names[alt]})`).join(', ')}`
    : '; no single region changes it';
}

// The agent's own view at step `t`, when the rollout carries one.
function drawObservation(t) {
  const o = ui.rollout.observations;
  $('obs-wrap').hidden = !ui.obsImg;
  if (!ui.obsImg) return;
  const c = $('obs').getContext('2d');
  c.imageSmoothingEnabled = false;
  const i = Math.min(t, o.count - 1);
  c.drawImage(ui.obsImg, (i % o.columns) * o.side, Math.floor(i / o.columns) * o.side, o.side, o.side,
    0, 0, $('obs').width, $('obs').height);
}

// Per step of a rollout, what the plot shows: the executed step's summed
// score, the chosen plan's value and the spread of all candidates' values,
// the distance travelled and the predicted probability that the episode ends.
// Along step t's chosen plan, where the dynamics model imagined the agent and
// where it really went, for as long as the executed actions were the plan's
// (sticky actions and re-planning part them): [{imagined, real, error}].
function imaginedVsReal(r, t) {
  const d = r.steps[t].decision;
  if (!d) return [];
  const c = d.candidates[0];
  const out = [];
  for (let k = 0; k < c.path.length; k++) {
    if (r.steps[t + k]?.action !== c.actions[k]) break;
    const next = t + k + 1 < r.steps.length ? r.steps[t + k + 1] : { x: r.end[0], y: r.end[1] };
    const [ix, iy] = c.path[k];
    out.push({ imagined: [ix, iy], real: [next.x, next.y], error: Math.hypot(ix - next.x, iy - next.y) });
  }
  return out;
}

// What a rollout's metric is, as the plot names its running sum.
const METRIC_LABELS = {
  distance: 'distance gained so far, picture px', return: 'return so far (the hidden rewards collected)',
  progress: 'progress towards the goal so far, m',
};

// Per step of a rollout (and of the compared one, `v2`), what the plot shows:
// the executed step's summed score, the chosen plan's value and the spread of
// all candidates' values, the world's metric so far and the predicted
// probability that the episode ends.
function plotSeries(r, r2) {
  const d = (s, f) => (s.decision ? f(s.decision) : NaN);
  const sofar = (q) => { let sum = 0; return q.steps.map((s) => (sum += s.reward)); };
  const series = (q) => ({
    score: q.scored ? q.scored.scores.slice(0, q.steps.length) : q.steps.map(() => NaN),
    value: q.steps.map((s) => d(s, (x) => x.candidates[0].value)),
    metric: sofar(q),
    done: q.steps.map((s) => d(s, (x) => (x.candidates[0].done.length ? x.candidates[0].done[0] : NaN))),
    imagined: q.steps.map((s, t) => {
      const real = imaginedVsReal(q, t);
      return real.length ? real[0].error : NaN;
    }),
  });
  const [a, b] = [series(r), r2 && series(r2)];
  const strips = [
    { key: 'score', label: `step score${r.scored ? ` (${r.scored.model})` : ''}` },
    { key: 'value', label: 'plan value: chosen (line), all candidates (band)',
      lo: r.steps.map((s) => d(s, (x) => x.value_min)), hi: r.steps.map((s) => d(s, (x) => x.value_max)) },
    { key: 'metric', label: METRIC_LABELS[r.metric] || `${r.metric} so far` },
    { key: 'done', label: 'predicted P(episode ends) next step' },
    { key: 'imagined', label: "dynamics' error: imagined minus real position after the step, px" },
  ].map((st) => ({ ...st, v: a[st.key], v2: b ? b[st.key] : null }));
  if (r.steps.some((s) => s.decision && s.decision.attribution)) {
    const grid = r.steps.map((s) => (s.decision && s.decision.attribution
      ? s.decision.attribution.map((alt) => alt !== s.action) : null));
    strips.push({ key: 'attribution', grid, label: `${r.method}: sub-regions the choice rested on (rows 1-${grid.find(Boolean)?.length}; filled: without it, another action)`,
      v: grid.map((g) => (g ? g.filter(Boolean).length : NaN)) });
  }
  return strips.filter((st) => [...st.v, ...(st.v2 || [])].some((x) => Number.isFinite(x)));
}

const PLOT_STRIP = 46;
const PLOT_LEFT = 4;
// The plot's lines: the rollout's, and the compared one's.
const PLOT_FIRST = '#0072B2';
const PLOT_SECOND = '#CC79A7';

// The plot under the scrubber: a strip per series, the current step marked.
function drawPlot() {
  const c = $('plot');
  // Drawn at the width it is shown at, so it is never stretched.
  c.width = Math.max(200, Math.round(c.clientWidth || 420));
  const strips = ui.plot || [];
  c.height = strips.length * PLOT_STRIP;
  const ctx = c.getContext('2d');
  ctx.clearRect(0, 0, c.width, c.height);
  const n = Math.max(...[ui.rollout, ui.rollout2].filter(Boolean).map((r) => r.steps.length));
  const w = c.width - PLOT_LEFT * 2;
  const px = (t) => PLOT_LEFT + (n > 1 ? t / (n - 1) : 0.5) * w;
  ctx.font = '10px system-ui, sans-serif';
  strips.forEach((st, k) => {
    const top = k * PLOT_STRIP + 12;
    const h = PLOT_STRIP - 16;
    const all = [...st.v, ...(st.v2 || []), ...(st.lo || []), ...(st.hi || [])].filter(Number.isFinite);
    const [lo, hi] = [Math.min(...all), Math.max(...all)];
    const py = (v) => top + h - ((v - lo) / ((hi - lo) || 1)) * h;
    ctx.fillStyle = '#666';
    const flat = lo === hi ? ', the same at every step' : '';
    ctx.fillText(`${st.label}  [${score(lo)} … ${score(hi)}${flat}]`, PLOT_LEFT, top - 2);
    ctx.strokeStyle = '#ddd';
    ctx.strokeRect(PLOT_LEFT, top, w, h);
    if (st.grid) {
      drawGrid(ctx, st.grid, px, top, h, w / Math.max(1, n));
      return;
    }
    if (st.lo) {
      ctx.fillStyle = 'rgba(86,180,233,.3)';
      st.lo.forEach((v, t) => {
        if (!Number.isFinite(v)) return;
        ctx.fillRect(px(t) - 0.5, py(st.hi[t]), 1.5, Math.max(1, py(v) - py(st.hi[t])));
      });
    }
    const line = (vs, colour) => {
      ctx.strokeStyle = colour;
      ctx.lineWidth = 1.5;
      ctx.beginPath();
      let on = false;
      vs.forEach((v, t) => {
        if (!Number.isFinite(v)) { on = false; return; }
        ctx[on ? 'lineTo' : 'moveTo'](px(t), py(v));
        on = true;
      });
      ctx.stroke();
    };
    line(st.v, PLOT_FIRST);
    if (st.v2) line(st.v2, PLOT_SECOND);
  });
  const t = +$('time').value;
  ctx.strokeStyle = '#d55e00';
  ctx.lineWidth = 1;
  ctx.beginPath();
  ctx.moveTo(px(t), 0);
  ctx.lineTo(px(t), c.height);
  ctx.stroke();
}

// The attribution strip: a row per sub-region, a column per step, filled
// where leaving that region out changes the step's action.
function drawGrid(ctx, grid, px, top, h, colWidth) {
  const rows = grid.find(Boolean)?.length || 1;
  const rh = h / rows;
  ctx.fillStyle = DECIDING;
  grid.forEach((g, t) => {
    if (!g) return;
    g.forEach((on, k) => { if (on) ctx.fillRect(px(t) - colWidth / 2, top + k * rh, Math.max(1, colWidth), Math.max(1, rh - 0.5)); });
  });
}

// A click on the plot jumps to that step.
function plotClick(ev) {
  if (!ui.rollout) return;
  const c = $('plot');
  const rect = c.getBoundingClientRect();
  const x = (ev.clientX - rect.left) / rect.width * c.width;
  const n = +$('time').max + 1;
  const t = Math.round((x - PLOT_LEFT) / (c.width - 2 * PLOT_LEFT) * (n - 1));
  goToStep(Math.max(0, Math.min(n - 1, t)));
}

// Shows step `t`, paused, with its scores when they are asked for.
function goToStep(t) {
  stopPlaying();
  $('time').value = t;
  writeHash();
  draw();
  if (ui.rolloutImg) drawOverview();
  loadStepMap();
}

async function runRollout(why = 'planning') {
  // One rollout at a time: a second click while planning sends nothing.
  if ($('run').disabled) return;
  const bad = rangeProblems();
  if (bad.length) { $('rollout-info').textContent = `Not run: ${bad.join(', ')}; the defaults are back in place.`; return; }
  stopPlaying();
  const body = (method) => {
    const b = { world: ui.world.name, level: $('level').value, method, seed: +$('seed').value, max_steps: +$('steps').value };
    // Blank: the server's (the paper's) planner.
    for (const k of ['samples', 'horizon']) if ($(k).value) b[k] = +$(k).value;
    return b;
  };
  // Attribution is asked of the first method only (the compared one may not plan over sub-regions).
  const first = { ...body($('method').value), ...(offered('attribution') && $('attribution').checked ? { attribution: true } : {}) };
  const t0 = performance.now();
  // What it plans on: an answer for another world or level is not drawn.
  const asked = `${ui.world.name}/${$('level').value}`;
  const cancel = new AbortController();
  ui.cancelRollout = () => cancel.abort();
  $('run').disabled = true;
  $('cancel').hidden = false;
  const ticker = setInterval(() => {
    $('rollout-info').textContent = `${why}… ${Math.round((performance.now() - t0) / 1000)} s`;
  }, 500);
  $('rollout-info').textContent = `${why}…`;
  try {
    const m2 = $('method2').value;
    const [a, b] = await Promise.all([api('/api/rollouts', first, undefined, cancel.signal),
      m2 ? api('/api/rollouts', body(m2), undefined, cancel.signal) : Promise.resolve(null)]);
    if (asked !== `${ui.world.name}/${$('level').value}`) {
      $('rollout-info').textContent = `The rollout on ${asked} is not drawn: the level changed while it planned.`;
      return;
    }
    ui.rollout = a.rollout;
    ui.rollout2 = b && b.rollout;
    // The level's id as the server keeps the rollout under it (`level` is its name).
    ui.rollout.levelId = $('level').value;
    ui.screens.clear();
    // Of two rollouts' pictures, the one that saw further.
    const pics = [ui.rollout, ui.rollout2].filter((r) => r && r.picture).map((r) => r.picture);
    pics.sort((p, q) => q.width - p.width);
    ui.rolloutImg = pics.length ? await loadImage(pics[0].png) : null;
    ui.obsImg = ui.rollout.observations ? await loadImage(ui.rollout.observations.png) : null;
  } catch (e) {
    $('rollout-info').textContent = e.name === 'AbortError' ? 'cancelled (the server finishes the plan it started)' : `error: ${e.message}`;
    return;
  } finally {
    clearInterval(ticker);
    $('run').disabled = false;
    $('cancel').hidden = true;
    ui.cancelRollout = null;
  }
  const result = (r) => (r.metric === 'distance' ? `${r.result.toFixed(0)} px`
    : r.metric === 'progress' ? `${r.result.toFixed(2)} m` : r.result.toFixed(3));
  const ending = (r) => r.ending || (r.terminated ? 'ended in the level' : 'time limit');
  const line = (r) => `${r.method}: ${r.metric} ${result(r)} in ${r.steps.length} steps (${ending(r)})`;
  $('rollout-info').innerHTML = [ui.rollout, ui.rollout2].filter(Boolean).map(line).join('<br>') +
    `<br><small>${Math.round(performance.now() - t0)} ms</small>`;
  // The scrubber reaches the end of the longer of the two; the shorter one stays at its last step.
  $('time').max = Math.max(...[ui.rollout, ui.rollout2].filter(Boolean).map((r) => r.steps.length)) - 1;
  ui.plot = plotSeries(ui.rollout, ui.rollout2);
  const at = ui.wanted.t;
  delete ui.wanted.t;
  $('time').value = at === undefined ? 0 : at;
  $('scrub').hidden = false;
  writeHash();
  draw();
  drawOverview();
  if (at === undefined) play();
  else loadStepMap();
}

function play() {
  stopPlaying();
  const t = $('time');
  // Play at the last step starts again from the first.
  if (+t.value >= +t.max) t.value = 0;
  $('play').innerHTML = '&#10074;&#10074;';
  $('play').setAttribute('aria-label', 'Pause');
  ui.timer = setInterval(() => {
    if (+t.value >= +t.max) { stopPlaying(); writeHash(); loadStepMap(); return; }
    t.value = +t.value + 1;
    draw();
    if (ui.rolloutImg) drawOverview();
  }, SPEEDS[$('speed').value] || 60);
}

// Back from a rollout to the score map of the frame the controls name.
function leaveRollout() {
  if ($('scrub').hidden) return;
  stopPlaying();
  $('scrub').hidden = true;
  $('obs-wrap').hidden = true;
  writeHash();
  // The map in hand was a step's: the level frame's comes back.
  if (ui.map && ui.map.step !== undefined) refreshScores();
}

function stopPlaying() {
  if (ui.timer) clearInterval(ui.timer);
  ui.timer = null;
  $('play').innerHTML = '&#9654;';
  $('play').setAttribute('aria-label', 'Play');
}

// ---- model cards ----
// Each of the world's networks: what it was trained on, with what budget, and how it fit.
function drawCards() {
  const box = $('cards');
  box.innerHTML = '';
  const cards = ui.models.filter((m) => m.kind === 'network' && m.world === ui.world.name).map((m) => m.card);
  if (!cards.length) { box.textContent = 'No networks are loaded in this world.'; return; }
  const n = (x, d = 1) => (typeof x === 'number' ? x.toLocaleString('en', { maximumFractionDigits: d }) : '?');
  for (const c of cards) {
    const fig = document.createElement('figure');
    fig.className = 'card';
    const data = c.data || {};
    const policy = data.policy ? Object.entries(data.policy).filter(([k]) => k !== 'trajectories')
      .map(([k, v]) => `${k} ${JSON.stringify(v)}`).join(', ') : 'not recorded';
    const fit = c.fit || {};
    const measured = c.measured || {};
    const rmse = fit.fit_rmse ?? measured.fit_rmse;
    const holdout = fit.holdout || measured.holdout;
    const lines = [
      `<b>${c.network}</b>: trained on ${c.level || 'a level its checkpoint does not name'}, seed ${c.seed ?? '?'}`,
      `data: ${n(data.trajectories, 0)} trajectories${data.mean_distance ? `, mean distance ${n(data.mean_distance)} px` : ''}; policy: ${policy}`,
      `budget: ${n(c.budget && c.budget.iterations, 0)} iterations × batch ${n(c.budget && c.budget.batch, 0)}, lr ${c.budget && c.budget.lr}`,
      `fit: final loss ${n(fit.final_loss, 4)}${rmse !== undefined ? `, fit RMSE ${n(rmse, 3)}` : ''}${holdout ? `, hold-out ${Object.entries(holdout).map(([k, v]) => `${k} ${n(v, 3)}`).join(', ')}` : ''}`,
      ...Object.entries(measured).filter(([k]) => k.startsWith('category_spearman')).map(([k, v]) => `${k.replace('category_spearman_', 'rank correlation with the hidden rewards, ')}: ${n(v, 3)}`),
      `revision ${(c.revision || 'not recorded').slice(0, 12)}, config digest ${c.config_digest || 'not recorded'}; from ${c.source}`,
    ];
    fig.innerHTML = lines.map((l) => `<div>${l}</div>`).join('');
    const curve = (fit.holdout_curve || fit.curve || []).filter((p) => Number.isFinite(p[1]));
    if (curve.length > 1) {
      const cv = document.createElement('canvas');
      cv.width = 280; cv.height = 48;
      cv.setAttribute('aria-label', `${c.network}: ${fit.holdout_curve ? 'hold-out' : 'training'} loss per iteration`);
      const ctx = cv.getContext('2d');
      const ys = curve.map((p) => p[1]);
      const [lo, hi] = [Math.min(...ys), Math.max(...ys)];
      const [x0, x1] = [curve[0][0], curve[curve.length - 1][0]];
      ctx.strokeStyle = PLOT_FIRST;
      ctx.beginPath();
      curve.forEach(([x, y], i) => ctx[i ? 'lineTo' : 'moveTo'](2 + (x - x0) / ((x1 - x0) || 1) * 276, 44 - (y - lo) / ((hi - lo) || 1) * 40));
      ctx.stroke();
      const cap = document.createElement('figcaption');
      cap.textContent = `${fit.holdout_curve ? 'hold-out' : 'training'} loss, iterations ${x0}–${x1}: ${n(ys[0], 4)} → ${n(ys[ys.length - 1], 4)}`;
      fig.append(cv, cap);
    }
    box.appendChild(fig);
  }
}

// ---- truth beside the scores (the gridworld) ----
async function drawTruth() {
  const panel = $('truth-panel');
  panel.hidden = ui.world.name !== 'gridworld' || !ui.world.models.length;
  if (panel.hidden) return;
  const [level, model] = [$('level').value, $('model').value];
  let t;
  try {
    t = await api(`/api/scores/truth?world=gridworld&level=${encodeURIComponent(level)}&model=${model}`);
  } catch (e) { $('truth-text').textContent = `error: ${e.message}`; return; }
  if (level !== $('level').value || model !== $('model').value) return;
  ui.truth = t;
  const sc = $('truth-scatter');
  const ctx = sc.getContext('2d');
  ctx.clearRect(0, 0, sc.width, sc.height);
  const span = (v) => [Math.min(...v), Math.max(...v)];
  const [hx, hy] = [span(t.hidden), span(t.learned)];
  const X = (v) => 30 + (v - hx[0]) / ((hx[1] - hx[0]) || 1) * (sc.width - 40);
  const Y = (v) => sc.height - 24 - (v - hy[0]) / ((hy[1] - hy[0]) || 1) * (sc.height - 34);
  ctx.strokeStyle = '#ccc';
  ctx.strokeRect(30, 10, sc.width - 40, sc.height - 34);
  ctx.fillStyle = '#666';
  ctx.font = '10px system-ui, sans-serif';
  ctx.fillText(`hidden reward ${score(hx[0])} … ${score(hx[1])}`, 30, sc.height - 8);
  ctx.save(); ctx.translate(10, sc.height - 24); ctx.rotate(-Math.PI / 2);
  ctx.fillText(`learned ${score(hy[0])} … ${score(hy[1])}`, 0, 0); ctx.restore();
  t.hidden.forEach((h, c) => {
    ctx.fillStyle = ACTION_COLOURS[c % ACTION_COLOURS.length];
    ctx.beginPath(); ctx.arc(X(h), Y(t.learned[c]), 4, 0, 2 * Math.PI); ctx.fill();
    ctx.fillStyle = '#333'; ctx.fillText(c.toString(16), X(h) + 5, Y(t.learned[c]) - 3);
  });
  // The cells, coloured by each value on its own diverging scale (zero white).
  const cellMap = (id, values) => {
    const c = $(id);
    const k = Math.max(4, Math.floor(120 / t.width));
    c.width = t.width * k; c.height = t.height * k;
    const g = c.getContext('2d');
    const big = Math.max(...values.map(Math.abs)) || 1;
    t.cells.forEach((cat, i) => {
      g.fillStyle = cat === null ? '#eee' : `rgb(${diverging(0.5 + values[cat] / (2 * big)).join(',')})`;
      g.fillRect((i % t.width) * k, Math.floor(i / t.width) * k, k, k);
    });
  };
  cellMap('truth-hidden', t.hidden);
  cellMap('truth-learned', t.learned);
  $('truth-text').textContent = `${t.model}: Spearman's rank correlation of learned and hidden rewards over the ${t.hidden.length} categories, ${t.spearman.toFixed(3)} (each category scored alone and noise-free, so the same in every layout; the cells are ${t.level}'s).`;
}

// ---- object grid ----
async function objectGrid() {
  try {
    const g = await api(`/api/scores/object-grid?world=${ui.world.name}&object=${$('object').value}&model=${$('model').value}`);
    // One colour scale for every action, so the grids compare.
    const all = g.scores.flat();
    const [lo, hi] = [Math.min(...all), Math.max(...all)];
    let html = '<div class="grids">';
    g.scores.forEach((row, a) => {
      html += `<figure><figcaption>${g.action_names[a]}</figcaption><table class="grid3">`;
      for (let dy = -1; dy <= 1; dy++) {
        html += '<tr>';
        for (let dx = -1; dx <= 1; dx++) {
          const k = g.offsets.findIndex(([x, y]) => x === dx && y === dy);
          if (k < 0) { html += `<td class="object">${g.object}</td>`; continue; }
          html += `<td class="${g.lowest[a] === k ? 'low' : ''}" data-t="${(row[k] - lo) / ((hi - lo) || 1)}">${score(row[k])}</td>`;
        }
        html += '</tr>';
      }
      html += '</table></figure>';
    });
    $('grid').innerHTML = `${html}</div><p class="hint">The agent in the 8 positions around the object, per action, on one colour scale (${score(lo)} … ${score(hi)}); outlined: each action's lowest.</p>`;
    // Colours through the DOM: the page's CSP refuses inline style attributes.
    for (const td of $('grid').querySelectorAll('td[data-t]')) {
      const t = +td.dataset.t;
      td.style.background = `rgb(${viridis(t).join(',')})`;
      // Dark text on the light end of viridis, light text on the dark end.
      td.style.color = t > 0.6 ? '#000' : '#fff';
    }
  } catch (e) {
    $('grid').textContent = `error: ${e.message}`;
  }
}

// ---- uploads ----
async function upload() {
  const list = $('up-errors');
  list.innerHTML = '';
  try {
    const s = await api('/api/levels', { world: ui.world.name, name: $('up-name').value, text: $('up-text').value });
    await loadLevels(s.id);
    const li = document.createElement('li');
    li.className = 'ok';
    li.textContent = `uploaded as ${s.id} (${s.width}×${s.height} tiles)`;
    list.appendChild(li);
    await selectLevel();
  } catch (e) {
    const problems = (e.body && e.body.problems) || [];
    if (!problems.length) {
      const li = document.createElement('li');
      li.textContent = e.message;
      list.appendChild(li);
    }
    // The first few, then how many more: a long list hides the first, which matters most.
    for (const p of problems.slice(0, MAX_PROBLEMS_SHOWN)) {
      const li = document.createElement('li');
      li.textContent = p.field ? `${p.field}: ${p.message}` : `line ${p.line}, column ${p.col}: ${p.message}`;
      list.appendChild(li);
    }
    if (problems.length > MAX_PROBLEMS_SHOWN) {
      const li = document.createElement('li');
      li.textContent = `… and ${problems.length - MAX_PROBLEMS_SHOWN} more`;
      list.appendChild(li);
    }
  }
}

// ---- evaluation results ----
// The reports under the server's run folder, into the Report select.
async function loadReports() {
  const sel = $('report');
  fill(sel, [], [['', '(choose a report)']]);
  try {
    const list = await api('/api/reports');
    for (const r of list) option(sel, r.path, r.path || '(the run folder)');
    $('report-hint').textContent = list.length ? '' :
      'No report.json under the run folder (sap serve --runs DIR); load one from a file.';
  } catch (e) {
    $('report-hint').textContent = `error: ${e.message}`;
  }
}

const REPORT_FIELDS = ['method', 'level', 'split', 'metric', 'mean', 'ci95_low', 'ci95_high'];

// A report (a promise of one), checked and plotted.
async function showReport(pending) {
  try {
    const report = await pending;
    const rows = report && report.rows;
    if (!Array.isArray(rows) || !rows.length || rows.some((r) => REPORT_FIELDS.some((k) => r[k] === undefined))) {
      throw new Error(`not a report: it needs "rows", each with ${REPORT_FIELDS.join(', ')}`);
    }
    ui.report = report;
    drawReport();
  } catch (e) {
    ui.report = null;
    ui.reportDrawn = [];
    $('report-info').textContent = `error: ${e.message}`;
    $('report-plot').height = 0;
  }
}

const REPORT_ROW = 16;
const REPORT_LABEL = 120;

// Per level (and split), each method's mean (dot) and 95% interval (line),
// on that level's own scale: levels differ in what a good result is.
function drawReport() {
  const c = $('report-plot');
  const groups = [];
  for (const r of ui.report.rows) {
    const key = `${r.level} (${r.split}), ${r.metric}`;
    let g = groups.find((x) => x.key === key);
    if (!g) groups.push(g = { key, rows: [] });
    g.rows.push(r);
  }
  c.height = groups.reduce((h, g) => h + 18 + g.rows.length * REPORT_ROW, 4);
  const ctx = c.getContext('2d');
  ctx.clearRect(0, 0, c.width, c.height);
  ctx.font = '11px system-ui, sans-serif';
  const w = c.width - REPORT_LABEL - 8;
  ui.reportDrawn = [];
  let y = 4;
  for (const g of groups) {
    const lo = Math.min(...g.rows.map((r) => r.ci95_low));
    const hi = Math.max(...g.rows.map((r) => r.ci95_high));
    ctx.fillStyle = '#1d1d1f';
    ctx.fillText(g.key, 2, y + 11);
    ctx.fillStyle = '#666';
    ctx.textAlign = 'right';
    ctx.fillText(`scale ${score(lo)} … ${score(hi)}`, c.width - 4, y + 11);
    ctx.textAlign = 'left';
    y += 18;
    const px = (v) => REPORT_LABEL + ((v - lo) / ((hi - lo) || 1)) * w;
    for (const r of g.rows) {
      const cy = y + REPORT_ROW / 2;
      ctx.fillStyle = '#666';
      ctx.fillText(`${r.method} ${score(r.mean)}`, 2, cy + 4);
      ctx.strokeStyle = '#0072B2';
      ctx.lineWidth = 2;
      ctx.beginPath();
      ctx.moveTo(px(r.ci95_low), cy);
      ctx.lineTo(px(r.ci95_high), cy);
      ctx.stroke();
      ctx.fillStyle = '#d55e00';
      ctx.beginPath();
      ctx.arc(px(r.mean), cy, 3.5, 0, 2 * Math.PI);
      ctx.fill();
      ui.reportDrawn.push({ level: r.level, split: r.split, method: r.method, mean: r.mean, x: px(r.mean), x0: px(r.ci95_low), x1: px(r.ci95_high) });
      y += REPORT_ROW;
    }
  }
  $('report-info').textContent = `${ui.report.rows.length} rows: mean (dot) and 95% interval (line) per method; each level on its own scale.`;
}

// ---- export ----
function download(name, blob) {
  const a = document.createElement('a');
  a.href = URL.createObjectURL(blob);
  a.download = name;
  a.click();
  setTimeout(() => URL.revokeObjectURL(a.href), 1000);
}

// The current level, if it is an upload, deleted (its stored text too).
async function deleteUpload() {
  const id = $('level').value;
  const name = $('level').selectedOptions[0]?.textContent || id;
  if (!window.confirm(`Delete the upload "${name}" from the server? Links to it stop working.`)) return;
  const list = $('up-errors');
  list.innerHTML = '';
  const li = document.createElement('li');
  try {
    await api(`/api/levels/${encodeURIComponent(id)}?world=${ui.world.name}`, undefined, 'DELETE');
    li.className = 'ok';
    li.textContent = `deleted ${id}`;
    await loadLevels();
    $('level').dispatchEvent(new Event('change'));
  } catch (e) {
    li.textContent = e.message;
  }
  list.appendChild(li);
}

// What the view shows, for export: the score map in view (a rollout step's own
// when its scores are shown, with the compared model's), or the rollout.
function shownExport() {
  if (currentStep() && !mapShown()) return { rollout: ui.rollout, rollout2: ui.rollout2 };
  if (!mapShown()) return null;
  const m2 = ui.map2 && ui.map2.step === ui.map.step ? ui.map2 : null;
  return { map: ui.map, map2: m2 };
}

function exportCsv() {
  const shown = shownExport();
  if (!shown) return;
  let rows;
  if (shown.rollout) {
    // One row per step of each rollout: where the agent was, what it did, what it was paid.
    rows = [['method', 'step', 'x', 'y', 'camera', 'action', 'reward', `${shown.rollout.metric}_so_far`, 'plan_value'].join(',')];
    for (const r of [shown.rollout, shown.rollout2].filter(Boolean)) {
      let sum = 0;
      r.steps.forEach((st, t) => {
        sum += st.reward;
        rows.push([r.method, t, st.x, st.y, st.camera, ui.world.action_names[st.action], st.reward, sum,
          st.decision ? st.decision.candidates[0].value : ''].join(','));
      });
    }
  } else {
    const { map: m, map2: m2 } = shown;
    const n = m.action_names.length;
    const cell = (x) => (Number.isNaN(x) ? '' : x);
    const head = ['x', 'y', ...m.action_names, 'greedy'];
    // Compared: the second model's scores and the first minus the second, per action.
    if (m2) head.push(...m.action_names.map((a) => `${m2.model}:${a}`), `${m2.model}:greedy`, ...m.action_names.map((a) => `difference:${a}`));
    rows = [head.join(',')];
    for (let y = 0; y < m.height; y++) {
      for (let x = 0; x < m.width; x++) {
        const i = y * m.width + x;
        const v = Array.from(m.scores.slice(i * n, i * n + n), cell);
        const row = [x, y, ...v, m.action_names[m.greedy[i]] || ''];
        if (m2) {
          const v2 = Array.from(m2.scores.slice(i * n, i * n + n), cell);
          row.push(...v2, m2.action_names[m2.greedy[i]] || '', ...v.map((a, k) => (a === '' || v2[k] === '' ? '' : a - v2[k])));
        }
        rows.push(row.join(','));
      }
    }
  }
  download(`${exportName()}.csv`, new Blob([rows.join('\n')], { type: 'text/csv' }));
}

function exportJson() {
  const shown = shownExport();
  if (!shown) return;
  // Scores as the API's floats: null where the agent cannot be.
  const plain = (m) => m && { ...m, scores: Array.from(m.scores, (v) => (Number.isNaN(v) ? null : v)) };
  const body = shown.rollout ? shown : { map: plain(shown.map), map2: plain(shown.map2) };
  download(`${exportName()}.json`, new Blob([JSON.stringify(body)], { type: 'application/json' }));
}

// Export files are named by what they show: the map's own camera (or a
// rollout step), the compared model, the slice.
function exportName() {
  const parts = ['sap', ui.world.name, $('level').value];
  if (currentStep()) {
    parts.push(ui.rollout.method, ...(ui.rollout2 ? ['vs', ui.rollout2.method] : []), `seed${ui.rollout.seed}`, `step${$('time').value}`);
    if (mapShown()) parts.push($('model').value);
  } else {
    parts.push($('model').value);
    if (ui.map2) parts.push('vs', ui.map2.model);
    parts.push(`camera${ui.map ? ui.map.camera : $('camera').value}`);
  }
  if (ui.world.slice) parts.push(`x${$('slice').value}`);
  return parts.join('-').replace(/[^A-Za-z0-9._-]+/g, '_');
}

// What the PNG's caption says: the view's settings, no page hints.
function exportCaption() {
  const show = $('layer').selectedOptions[0]?.textContent || '';
  const what = currentStep() && !mapShown()
    ? `rollout of ${ui.rollout.method}${ui.rollout2 ? ` vs ${ui.rollout2.method}` : ''}, seed ${ui.rollout.seed}, step ${$('time').value}`
    : `${$('model').value}${ui.map2 ? ` vs ${ui.map2.model}` : ''}: ${show}${currentStep() ? `, rollout step ${$('time').value}` : `, camera ${ui.map ? ui.map.camera : 0}`}`;
  return `SAP Explorer: ${ui.world.name} ${$('level').value}, ${what}`;
}

// The view as a PNG with what reads it: the colour bar or legend, the
// compared maps, and the settings (wrapped to the picture's width).
function exportPng() {
  const view = $('view');
  const pad = 8;
  const legend = [...$('legend').children].map((s) => [s.firstChild.style.background, s.textContent]);
  const side = $('compare').hidden ? [] : [$('view2'), $('diff')];
  const sideW = side.reduce((w, c) => Math.max(w, c.width), 0);
  const out = document.createElement('canvas');
  out.width = Math.max(view.width + (sideW ? sideW + pad : 0), 480);
  const measure = out.getContext('2d');
  measure.font = '12px system-ui, sans-serif';
  const words = exportCaption().split(' ');
  const lines = [''];
  for (const w of words) {
    const next = lines[lines.length - 1] ? `${lines[lines.length - 1]} ${w}` : w;
    if (measure.measureText(next).width > out.width - 2 * pad && lines[lines.length - 1]) lines.push(w);
    else lines[lines.length - 1] = next;
  }
  const body = Math.max(view.height, side.reduce((h, c) => h + c.height + pad, 0));
  out.height = body + 56 + 16 * lines.length;
  const ctx = out.getContext('2d');
  ctx.fillStyle = '#fff';
  ctx.fillRect(0, 0, out.width, out.height);
  ctx.drawImage(view, 0, 0);
  let sy = 0;
  for (const c of side) { ctx.drawImage(c, view.width + pad, sy); sy += c.height + pad; }
  ctx.fillStyle = '#1d1d1f';
  ctx.font = '12px system-ui, sans-serif';
  let y = body + 16;
  if ($('bar-min').textContent) {
    ctx.fillText($('bar-min').textContent, pad, y + 10);
    ctx.drawImage($('bar'), pad + 48, y);
    ctx.fillText($('bar-max').textContent, pad + 48 + $('bar').width + 6, y + 10);
    y += 28;
  }
  let x = pad;
  for (const [colour, text] of legend) {
    ctx.fillStyle = colour;
    ctx.fillRect(x, y, 10, 10);
    ctx.fillStyle = '#1d1d1f';
    ctx.fillText(text, x + 14, y + 10);
    x += 24 + ctx.measureText(text).width;
  }
  ctx.fillStyle = '#666';
  lines.forEach((l, k) => ctx.fillText(l, pad, out.height - 10 - 16 * (lines.length - 1 - k)));
  out.toBlob((b) => download(`${exportName()}.png`, b));
}

// ---- start ----
function fill(sel, values, keep) {
  sel.innerHTML = '';
  for (const [v, t] of keep || []) option(sel, v, t);
  for (const [v, t] of values) option(sel, v, t);
}

// The rollout fields a link (or a person) can set, checked against their inputs'
// bounds; an out-of-range value is named and replaced by its default.
const BOUNDED = { seed: '0', steps: '300', samples: '', horizon: '' };
function rangeProblems() {
  const bad = [];
  for (const [k, fallback] of Object.entries(BOUNDED)) {
    const el = $(k);
    if (el.value === '') continue;
    const v = Number(el.value);
    const lo = el.min === '' ? -Infinity : +el.min;
    const hi = el.max === '' ? Infinity : +el.max;
    if (!Number.isInteger(v) || v < lo || v > hi) {
      bad.push(`${k}=${el.value} (a whole number from ${el.min || '-∞'} to ${el.max || '∞'})`);
      el.value = k === 'steps' ? String(Math.min(300, ui.world.episode_steps)) : fallback;
    }
  }
  return bad;
}

// The colour scale belongs to a world's score model: scores of the platformer
// and the reacher differ by orders of magnitude. Kept per world and model.
function keepScale() {
  if (ui.scaleKey) ui.scales[ui.scaleKey] = { scale: $('scale').value, lo: $('scale-lo').value, hi: $('scale-hi').value };
}
function restoreScale() {
  ui.scaleKey = `${ui.world.name}/${$('model').value}`;
  const sc = ui.scales[ui.scaleKey] || { scale: 'frame', lo: '', hi: '' };
  $('scale').value = sc.scale;
  $('scale-lo').value = sc.lo;
  $('scale-hi').value = sc.hi;
  $('scale-range').hidden = sc.scale !== 'fixed';
}

// Everything that depends on the world: its models, actions, methods, objects and levels.
async function selectWorld(name, h) {
  const gen = ++ui.gen;
  stopPlaying();
  keepScale();
  ui.world = ui.worlds.find((w) => w.name === name) || ui.worlds[0];
  note('');
  // A link's level and view belong to its world: another world starts afresh.
  if (name && ui.world.name !== name) {
    h = {};
    const u = ui.unavailable.find((w) => w.name === name);
    note(u ? `The link's world ${name} is not served here: ${u.why}. Showing ${ui.world.name}.`
      : `The link's world ${name} does not exist: showing ${ui.world.name}.`);
  }
  $('world').value = ui.world.name;
  const w = ui.world;
  fill($('model'), w.models.map((m) => [m, m]));
  fill($('model2'), w.models.map((m) => [m, m]), [['', '(none)']]);
  // Side by side needs a second score model (the gridworld ships SAP's no-spatial ablation).
  $('model2-label').hidden = w.models.length < 2;
  fill($('layer'), w.action_names.map((n, a) => [a, `score: ${n}`]), [['greedy', 'greedy action (Fig. 3c)']]);
  fill($('method'), w.methods.map((m) => [m, m]));
  fill($('method2'), w.methods.map((m) => [m, m]), [['', '(none)']]);
  fill($('object'), w.objects.map((o) => [o, o]));
  $('objects-panel').hidden = !w.objects.length;
  $('upload-panel').hidden = !w.uploads;
  $('slice-label').hidden = !w.slice;
  for (const k of ['deaths', 'attribution']) {
    $(`${k}-label`).hidden = !offered(k);
    $(k).checked = offered(k) && h[k] === '1';
  }
  ui.deaths = null;
  $('voxels-hint').hidden = !w.slice;
  if (w.slice) {
    const [lo, hi, at] = w.slice;
    Object.assign($('slice'), { min: lo, max: hi, value: at });
  }
  $('up-text').placeholder = `Paste a layout. ${w.layout_help}.`;
  $('steps').value = Math.min(300, w.episode_steps);
  ui.rollout = null; ui.rollout2 = null; ui.rolloutImg = null; ui.obsImg = null; ui.placed = null; ui.regions = null; ui.map = null;
  ui.map2 = null; ui.plot = null;
  $('obs-wrap').hidden = true;
  $('scrub').hidden = true;
  $('regions').textContent = '';
  $('grid').textContent = '';
  $('rollout-info').textContent = '';
  $('up-text').value = '';
  $('up-errors').innerHTML = '';
  // A level's name belongs to the world it was typed for.
  if (ui.world !== ui.uploadWorld) { $('up-name').value = 'my level'; ui.nameTyped = false; ui.uploadWorld = ui.world; }
  restoreScale();
  drawCards();
  $('truth-panel').hidden = true;
  if (!(await loadLevels(h.level, gen))) return;
  // The camera's range is the level's: it is set once the level is loaded.
  if (h.camera !== undefined) ui.wanted.camera = h.camera;
  if (h.t !== undefined) ui.wanted.t = h.t;
  for (const k of HASH_KEYS) if (h[k] !== undefined && k !== 'camera') $(k).value = h[k];
  const bad = rangeProblems();
  if (bad.length) note(`The link's ${bad.join(', ')}: the defaults are used instead.`);
  ui.scaleKey = `${w.name}/${$('model').value}`;
  if (!$('method').value && w.methods.length) $('method').value = w.methods[0];
  $('method-text').textContent = describeMethod($('method').value);
  $('method2-text').textContent = describeMethod($('method2').value);
  $('score-text').textContent = w.score_help || SCORE_TEXT;
  if (!$('layer').value) $('layer').value = 'greedy';
  if (!$('scale').value) $('scale').value = 'frame';
  $('scale-range').hidden = $('scale').value !== 'fixed';
  $('step-scores').checked = h.stepscores === '1';
  if (h.agent) ui.placed = h.agent.split(',').map(Number);
  await selectLevel();
  // A link's rollout is planned again (seeded, so the same episode), and says so.
  if (h.run && ui.world === w) await runRollout('re-planning the linked rollout (seeded: the same episode)');
}

async function start() {
  [ui.worlds, ui.unavailable, ui.models] = await Promise.all([api('/api/worlds'), api('/api/worlds/unavailable'), api('/api/models')]);
  ui.worlds.forEach((w) => option($('world'), w.name, w.name));
  for (const u of ui.unavailable) {
    option($('world'), u.name, `${u.name} (not served here)`);
    $('world').lastChild.disabled = true;
    $('world').lastChild.title = u.why;
  }
  $('world-note').textContent = ui.unavailable.map((u) => `World ${u.name} is not served here: ${u.why}.`).join(' ');
  $('world-note').hidden = !ui.unavailable.length;
  fig3cLink();
  window.addEventListener('hashchange', followHash);
  window.addEventListener('popstate', followHash);
  $('world').onchange = () => selectWorld($('world').value, {});
  $('level').onchange = () => {
    ui.rollout = null; ui.rollout2 = null; ui.rolloutImg = null; ui.obsImg = null; ui.placed = null; ui.regions = null;
    ui.plot = null;
    $('obs-wrap').hidden = true;
    $('scrub').hidden = true;
    $('regions').textContent = '';
    $('rollout-info').textContent = '';
    selectLevel();
  };
  // At a step whose scores are shown, a model or Show change scores that
  // step again; otherwise it goes back to the level's frame.
  const stepScores = () => currentStep() && $('step-scores').checked;
  const rescore = () => {
    writeHash();
    drawTruth();
    if (stepScores()) loadStepMap();
    else { leaveRollout(); refreshScores(); }
  };
  $('model').onchange = () => {
    // Leaving a model keeps its scale; the new one gets its own.
    keepScale();
    restoreScale();
    rescore();
  };
  $('model2').onchange = rescore;
  $('camera').onchange = () => { leaveRollout(); refreshScores().then(drawOverview); };
  $('camera').oninput = () => { $('camera-value').textContent = $('camera').value; };
  $('slice').onchange = () => { leaveRollout(); refreshScores(); };
  $('slice').oninput = () => { $('slice-value').textContent = $('slice').value; };
  $('layer').onchange = () => { if (!stepScores()) leaveRollout(); writeHash(); loadDeaths().then(draw); };
  $('deaths').onchange = () => { writeHash(); loadDeaths().then(draw); };
  $('attribution').onchange = writeHash;
  $('scale').onchange = () => {
    // Fixing starts from every action's range of the map in view.
    if ($('scale').value === 'fixed' && ui.map) {
      const [lo, hi] = allActionsRange(ui.map);
      $('scale-lo').value = lo.toPrecision(4);
      $('scale-hi').value = hi.toPrecision(4);
    }
    $('scale-range').hidden = $('scale').value !== 'fixed';
    writeHash();
    draw();
  };
  for (const k of ['scale-lo', 'scale-hi']) $(k).onchange = () => { writeHash(); draw(); };
  $('step-scores').onchange = () => { writeHash(); if ($('step-scores').checked) loadStepMap(); else draw(); };
  $('plot').onclick = plotClick;
  $('opacity').oninput = draw;
  $('opacity').onchange = writeHash;
  $('object').onchange = writeHash;
  for (const k of ['method', 'method2', 'seed', 'steps', 'samples', 'horizon']) $(k).onchange = writeHash;
  $('speed').onchange = () => { writeHash(); if (ui.timer) play(); };
  $('back').onclick = () => { leaveRollout(); draw(); drawOverview(); };
  $('view').onmousemove = hover;
  $('view').onmouseleave = () => { $('tooltip').hidden = true; };
  $('view').onclick = (ev) => {
    // During a rollout a click on the frame places the agent in the step's
    // frame when its scores are shown, else goes back to the level's map.
    if (currentStep() && !mapShown()) { leaveRollout(); draw(); drawOverview(); return; }
    const at = toObs(ev);
    if (at) placeAgent(...at);
  };
  $('view').onkeydown = keyboard;
  const explain = () => {
    $('method-text').textContent = describeMethod($('method').value);
    $('method2-text').textContent = describeMethod($('method2').value);
  };
  $('method').addEventListener('change', explain);
  $('method2').addEventListener('change', explain);
  $('view').onblur = () => { $('tooltip').hidden = true; };
  document.addEventListener('keydown', (ev) => { if (ev.key === 'Escape') $('tooltip').hidden = true; });
  $('overview').onclick = (ev) => {
    const rect = $('overview').getBoundingClientRect();
    const p = picture();
    if (p.img === ui.rolloutImg) {
      // On a rollout's own picture: the first step whose screen is centred past the click.
      const at = (ev.clientX - rect.left) / rect.width * p.w - ui.detail.screen[0] / 2;
      const t = ui.rollout.steps.findIndex((s) => s.camera >= at);
      goToStep(t < 0 ? ui.rollout.steps.length - 1 : t);
      return;
    }
    const x = (ev.clientX - rect.left) / rect.width * ui.detail.pixel_width - ui.detail.screen[0] / 2;
    $('camera').value = Math.max(0, Math.min(ui.detail.max_camera, Math.round(x)));
    $('scrub').hidden = true;
    $('obs-wrap').hidden = true;
    refreshScores().then(drawOverview);
  };
  $('run').onclick = () => runRollout();
  $('cancel').onclick = () => ui.cancelRollout && ui.cancelRollout();
  $('play').onclick = () => {
    if (!ui.timer) { play(); return; }
    stopPlaying();
    loadStepMap();
  };
  $('time').oninput = () => goToStep(+$('time').value);
  $('time').onchange = writeHash;
  $('grid-run').onclick = objectGrid;
  $('up-send').onclick = upload;
  $('up-name').oninput = () => { ui.nameTyped = true; };
  $('up-file').onchange = async () => {
    const f = $('up-file').files[0];
    if (!f) return;
    $('up-text').value = await f.text();
    // The file names the level unless the person already has.
    if (!ui.nameTyped) $('up-name').value = f.name.replace(/\.[^.]*$/, '');
  };
  $('export-png').onclick = exportPng;
  $('export-csv').onclick = exportCsv;
  $('export-json').onclick = exportJson;
  $('up-delete').onclick = deleteUpload;
  $('report').onchange = () => $('report').value && showReport(api(`/api/reports/report?path=${encodeURIComponent($('report').value)}`));
  $('report-file').onchange = async () => {
    const f = $('report-file').files[0];
    if (f) showReport(f.text().then((t) => JSON.parse(t)));
  };
  loadReports();
  const h = readHash();
  await selectWorld(h.world, h);
}

start().catch((e) => status(`error: ${e.message}`));
