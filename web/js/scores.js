// A level and its score maps: loading them (the still frame, a rollout step's own frame, the compared model, the death labels) and the placed agent.
import { api, loadImage, scoreMap } from './api.js';
import { draw, drawOverview } from './draw.js';
import { writeHash } from './hash.js';
import { drawTruth } from './panels.js';
import { $, MAX_SCALE, MAX_VIEW_WIDTH, currentStep, deathsFit, deathsWanted, note, option, pull, put, score, status, ui, view } from './state.js';

// The world's levels into the Level select; false if a newer request came first.
export async function loadLevels(select, gen = ++ui.gen) {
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
  pull('level');
  if (select && ui.levels.some((l) => l.id === select)) put('level', select);
  else if (select) note(`The link's ${ui.world.name} level \`${select}\` is not here (a deleted upload?): showing ${view.level}.`);
  return true;
}
export const SOURCE_NAMES = {
  'vglc-processed': "VGLC Processed (the paper's)", shipped: 'Ours', 'vglc-multi-layer': 'VGLC Multi-layer',
  upload: 'Uploads', game: 'Super Mario Bros',
};

export async function selectLevel() {
  const gen = ++ui.gen;
  drawTruth();
  const id = view.level;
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
  $('camera').max = ui.detail.max_camera;
  pull('camera');
  if (ui.wanted.camera !== undefined) put('camera', ui.wanted.camera);
  delete ui.wanted.camera;
  if (+view.camera > ui.detail.max_camera) put('camera', 0);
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
export function frameBody() {
  const b = { world: ui.world.name, level: view.level, camera: +view.camera, model: view.model };
  if (ui.world.slice) b.slice = +view.slice;
  return b;
}

// The body of a score request for the map shown: the frame the controls
// name, or a rollout step's own frame.
export function scoreBody(map = ui.map) {
  const b = frameBody();
  if (map && map.step !== undefined) {
    b.rollout = { id: ui.rollout.id, step: map.step };
    // The reacher's step is cut at the hand's x.
    delete b.slice;
  }
  return b;
}

export async function refreshScores() {
  $('camera-value').textContent = view.camera;
  $('slice-value').textContent = view.slice;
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

export async function loadDeaths() {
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
export function compared(body) {
  const m2 = view.model2;
  return m2 ? scoreMap({ ...body, model: m2 }) : Promise.resolve(null);
}

// At a paused rollout step, with "Scores of this step" on: that step's own
// frame scored (as the agent saw it), drawn under the rollout.
export async function loadStepMap() {
  if (!currentStep() || !view['step-scores'] || ui.timer || !ui.rollout.id || !ui.world.models.length) return;
  const t = +view.time;
  if (ui.map && ui.map.step === t && ui.map.model === view.model &&
    (ui.map2 ? ui.map2.model : '') === view.model2) { draw(); return; }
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

export async function placeAgent(x, y) {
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

// The colour scale belongs to a world's score model: scores of the platformer
// and the reacher differ by orders of magnitude. Kept per world and model.
export function keepScale() {
  if (ui.scaleKey) ui.scales[ui.scaleKey] = { scale: view.scale, lo: view['scale-lo'], hi: view['scale-hi'] };
}
export function restoreScale() {
  ui.scaleKey = `${ui.world.name}/${view.model}`;
  const sc = ui.scales[ui.scaleKey] || { scale: 'frame', lo: '', hi: '' };
  put('scale', sc.scale);
  put('scale-lo', sc.lo);
  put('scale-hi', sc.hi);
  $('scale-range').hidden = sc.scale !== 'fixed';
}
