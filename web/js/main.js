// The page's start: a world chosen, the controls wired, and the handle tests and the console use.
import { api, loadImage } from './api.js';
import { allActionsRange, draw, drawOverview, mapToCanvas, picture, viewRect } from './draw.js';
import { exportCaption, exportCsv, exportJson, exportPng } from './export.js';
import { HASH_KEYS, fig3cLink, rangeProblems, readHash, writeHash } from './hash.js';
import { drawCards, drawTruth, objectGrid } from './panels.js';
import { hover, keyboard, toObs } from './pointer.js';
import { loadReports, showReport } from './reports.js';
import { goToStep, leaveRollout, play, plotClick, runRollout, stopPlaying } from './rollout.js';
import { keepScale, loadDeaths, loadLevels, loadStepMap, placeAgent, refreshScores, restoreScale, selectLevel } from './scores.js';
import { $, ACTION_COLOURS, SCORE_TEXT, currentStep, describeMethod, fill, hexRgb, mapShown, note, offered, option, put, status, ui, view, watchControls } from './state.js';
import { deleteUpload, upload } from './uploads.js';

// Everything that depends on the world: its models, actions, methods, objects and levels.
// The controls a link that leaves them out resets; the colour scale is
// remembered per world and model instead (`restoreScale`).
const LINK_DEFAULTED = ['seed', 'samples', 'horizon', 'opacity', 'speed'];
function defaultOption(sel) {
  return ([...sel.options].find((o) => o.defaultSelected) || sel.options[0]).value;
}

export async function selectWorld(name, h) {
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
  put('world', ui.world.name);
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
    put(k, offered(k) && h[k] === '1');
  }
  ui.deaths = null;
  $('voxels-hint').hidden = !w.slice;
  if (w.slice) {
    const [lo, hi, at] = w.slice;
    Object.assign($('slice'), { min: lo, max: hi });
    put('slice', at);
  }
  $('up-text').placeholder = `Paste a layout. ${w.layout_help}.`;
  put('steps', Math.min(300, w.episode_steps));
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
  // A link is the whole view: a control it leaves out is at its default, not
  // wherever this tab left it (the world's own controls are filled afresh above).
  for (const k of LINK_DEFAULTED) if (h[k] === undefined) put(k, $(k).defaultValue ?? defaultOption($(k)));
  for (const k of HASH_KEYS) if (h[k] !== undefined && k !== 'camera') put(k, h[k]);
  const bad = rangeProblems();
  if (bad.length) note(`The link's ${bad.join(', ')}: the defaults are used instead.`);
  ui.scaleKey = `${w.name}/${view.model}`;
  if (!view.method && w.methods.length) put('method', w.methods[0]);
  $('method-text').textContent = describeMethod(view.method);
  $('method2-text').textContent = describeMethod(view.method2);
  $('score-text').textContent = w.score_help || SCORE_TEXT;
  if (!view.layer) put('layer', 'greedy');
  if (!view.scale) put('scale', 'frame');
  $('scale-range').hidden = view.scale !== 'fixed';
  put('step-scores', h.stepscores === '1');
  if (h.agent) ui.placed = h.agent.split(',').map(Number);
  await selectLevel();
  // A link's rollout is planned again (seeded, so the same episode), and says so.
  if (h.run && ui.world === w) await runRollout('re-planning the linked rollout (seeded: the same episode)');
}

export async function start() {
  watchControls();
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
  $('world').onchange = () => selectWorld(view.world, {});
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
  const stepScores = () => currentStep() && view['step-scores'];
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
  $('camera').oninput = () => { $('camera-value').textContent = view.camera; };
  $('slice').onchange = () => { leaveRollout(); refreshScores(); };
  $('slice').oninput = () => { $('slice-value').textContent = view.slice; };
  $('layer').onchange = () => { if (!stepScores()) leaveRollout(); writeHash(); loadDeaths().then(draw); };
  $('deaths').onchange = () => { writeHash(); loadDeaths().then(draw); };
  $('attribution').onchange = writeHash;
  $('scale').onchange = () => {
    // Fixing starts from every action's range of the map in view.
    if (view.scale === 'fixed' && ui.map) {
      const [lo, hi] = allActionsRange(ui.map);
      put('scale-lo', lo.toPrecision(4));
      put('scale-hi', hi.toPrecision(4));
    }
    $('scale-range').hidden = view.scale !== 'fixed';
    writeHash();
    draw();
  };
  for (const k of ['scale-lo', 'scale-hi']) $(k).onchange = () => { writeHash(); draw(); };
  $('step-scores').onchange = () => { writeHash(); if (view['step-scores']) loadStepMap(); else draw(); };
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
    $('method-text').textContent = describeMethod(view.method);
    $('method2-text').textContent = describeMethod(view.method2);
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
    put('camera', Math.max(0, Math.min(ui.detail.max_camera, Math.round(x))));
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
  $('time').oninput = () => goToStep(+view.time);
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

// The names the browser tests (and a person at the console) reach the page by.
Object.assign(window, { ui, allActionsRange, currentStep, exportCaption, goToStep, hexRgb, ACTION_COLOURS, loadImage, loadLevels, loadStepMap, mapShown, mapToCanvas, selectLevel, viewRect });

start().catch((e) => status(`error: ${e.message}`));

// A link pasted into this tab, a link on the page or Back/Forward: show that view.
export async function followHash() {
  if (location.hash.slice(1) === ui.hash) return;
  const h = readHash();
  ui.hash = location.hash.slice(1);
  await selectWorld(h.world, h);
}
