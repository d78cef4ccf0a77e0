// MPC rollouts: running them (cancellable), playing and scrubbing, and drawing a step on the frame.
import { api, loadImage } from './api.js';
import { draw, drawOverview } from './draw.js';
import { offered, rangeProblems, writeHash } from './hash.js';
import { imaginedVsReal, plotSeries } from './plot.js';
import { loadStepMap, refreshScores } from './scores.js';
import { $, CANDIDATE, CHOSEN, COMPARED, DECIDING, REAL, SPEEDS, TRAIL, put, score, ui, view } from './state.js';

export function currentStep() {
  if (!ui.rollout || $('scrub').hidden) return null;
  return ui.rollout.steps[Math.min(+view.time, ui.rollout.steps.length - 1)];
}

export function drawStep(ctx, step, r) {
  const px = (p) => [(p[0] - r.x) * ui.scale, (p[1] - r.y) * ui.scale];
  const d = step.decision;
  // Where the agent has been so far (in the gridworld: the cells it collected).
  const t0 = +view.time;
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
  const t = +view.time;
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
export function drawAttribution(ctx, d, step, px) {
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
export function restsOn(d, action) {
  if (!d || !d.attribution) return '';
  const k = d.attribution.map((alt, r) => [alt, r]).filter(([alt]) => alt !== action);
  return k.length ? `; rests on region${k.length > 1 ? 's' : ''} ${k.map(([alt, r]) => `${r + 1} (without it: ${ui.world.action_names[alt]})`).join(', ')}`
    : '; no single region changes it';
}

// The agent's own view at step `t`, when the rollout carries one.
export function drawObservation(t) {
  const o = ui.rollout.observations;
  $('obs-wrap').hidden = !ui.obsImg;
  if (!ui.obsImg) return;
  const c = $('obs').getContext('2d');
  c.imageSmoothingEnabled = false;
  const i = Math.min(t, o.count - 1);
  c.drawImage(ui.obsImg, (i % o.columns) * o.side, Math.floor(i / o.columns) * o.side, o.side, o.side,
    0, 0, $('obs').width, $('obs').height);
}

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
