// MPC rollouts: running them (cancellable), playing and scrubbing, and drawing a step on the frame.
import { api, loadImage } from './api.js';
import { draw, drawOverview } from './draw.js';
import { rangeProblems, writeHash } from './hash.js';
import { PLOT_LEFT, plotSeries } from './plot.js';
import { loadStepMap, refreshScores } from './scores.js';
import { $, SPEEDS, offered, put, ui, view } from './state.js';

// Shows step `t`, paused, with its scores when they are asked for.
export function goToStep(t) {
  stopPlaying();
  put('time', t);
  writeHash();
  draw();
  if (ui.rolloutImg) drawOverview();
  loadStepMap();
}

export async function runRollout(why = 'planning') {
  // One rollout at a time: a second click while planning sends nothing.
  if ($('run').disabled) return;
  const bad = rangeProblems();
  if (bad.length) { $('rollout-info').textContent = `Not run: ${bad.join(', ')}; the defaults are back in place.`; return; }
  stopPlaying();
  const body = (method) => {
    const b = { world: ui.world.name, level: view.level, method, seed: +view.seed, max_steps: +view.steps };
    // Blank: the server's (the paper's) planner.
    for (const k of ['samples', 'horizon']) if (view[k]) b[k] = +view[k];
    return b;
  };
  // Attribution is asked of the first method only (the compared one may not plan over sub-regions).
  const first = { ...body(view.method), ...(offered('attribution') && view.attribution ? { attribution: true } : {}) };
  const t0 = performance.now();
  // What it plans on: an answer for another world or level is not drawn.
  const asked = `${ui.world.name}/${view.level}`;
  const cancel = new AbortController();
  ui.cancelRollout = () => cancel.abort();
  $('run').disabled = true;
  $('cancel').hidden = false;
  const ticker = setInterval(() => {
    $('rollout-info').textContent = `${why}… ${Math.round((performance.now() - t0) / 1000)} s`;
  }, 500);
  $('rollout-info').textContent = `${why}…`;
  try {
    const m2 = view.method2;
    const [a, b] = await Promise.all([api('/api/rollouts', first, undefined, cancel.signal),
      m2 ? api('/api/rollouts', body(m2), undefined, cancel.signal) : Promise.resolve(null)]);
    if (asked !== `${ui.world.name}/${view.level}`) {
      $('rollout-info').textContent = `The rollout on ${asked} is not drawn: the level changed while it planned.`;
      return;
    }
    ui.rollout = a.rollout;
    ui.rollout2 = b && b.rollout;
    // The level's id as the server keeps the rollout under it (`level` is its name).
    ui.rollout.levelId = view.level;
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
  put('time', at === undefined ? 0 : at);
  $('scrub').hidden = false;
  writeHash();
  draw();
  drawOverview();
  if (at === undefined) play();
  else loadStepMap();
}

export function play() {
  stopPlaying();
  const last = +$('time').max;
  // Play at the last step starts again from the first.
  if (+view.time >= last) put('time', 0);
  $('play').innerHTML = '&#10074;&#10074;';
  $('play').setAttribute('aria-label', 'Pause');
  ui.timer = setInterval(() => {
    if (+view.time >= last) { stopPlaying(); writeHash(); loadStepMap(); return; }
    put('time', +view.time + 1);
    draw();
    if (ui.rolloutImg) drawOverview();
  }, SPEEDS[view.speed] || 60);
}

// Back from a rollout to the score map of the frame the controls name.
export function leaveRollout() {
  if ($('scrub').hidden) return;
  stopPlaying();
  $('scrub').hidden = true;
  $('obs-wrap').hidden = true;
  writeHash();
  // The map in hand was a step's: the level frame's comes back.
  if (ui.map && ui.map.step !== undefined) refreshScores();
}

export function stopPlaying() {
  if (ui.timer) clearInterval(ui.timer);
  ui.timer = null;
  $('play').innerHTML = '&#9654;';
  $('play').setAttribute('aria-label', 'Play');
}

// A click on the plot jumps to that step.
export function plotClick(ev) {
  if (!ui.rollout) return;
  const c = $('plot');
  const rect = c.getBoundingClientRect();
  const x = (ev.clientX - rect.left) / rect.width * c.width;
  const n = +$('time').max + 1;
  const t = Math.round((x - PLOT_LEFT) / (c.width - 2 * PLOT_LEFT) * (n - 1));
  goToStep(Math.max(0, Math.min(n - 1, t)));
}
