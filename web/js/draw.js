// Drawing the frame: the picture, the score or greedy overlay, the compared maps, the colour bar and legend, the overview.
import { PLOT_FIRST, PLOT_SECOND, drawPlot, imaginedVsReal } from './plot.js';
import { $, ACTION_COLOURS, CANDIDATE, CHOSEN, COMPARED, DECIDING, NO_ACTION, REAL, TRAIL, currentStep, deathsFit, deathsWanted, diverging, hexRgb, mapShown, score, ui, view, viridis } from './state.js';

export function frameRect() {
  const d = ui.detail;
  const camera = ui.map ? ui.map.camera : +view.camera;
  return { x: camera, y: d.screen[2], w: d.screen[0], h: d.screen[1] };
}

// The part of the picture in view: a rollout step's screen, else the score frame's.
export function viewRect(step) {
  const d = ui.detail;
  return step ? { x: step.camera, y: d.screen[2], w: d.screen[0], h: d.screen[1] } : frameRect();
}

// The picture the view draws on: the level's, or a playing rollout's own.
export function picture() {
  if (ui.rolloutImg && currentStep()) return { img: ui.rolloutImg, w: ui.rolloutImg.width, h: ui.rolloutImg.height };
  return { img: ui.levelImg, w: ui.detail.pixel_width, h: ui.detail.pixel_height };
}

export const OVERVIEW_H = 60;

export function drawOverview() {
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
export function layerValues(m) {
  const layer = view.layer;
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
export function colourRange(vals, vals2) {
  if (view.scale === 'fixed') return [+view['scale-lo'], +view['scale-hi']];
  if (vals2) return [Math.min(vals.lo, vals2.lo), Math.max(vals.hi, vals2.hi)];
  return [vals.lo, vals.hi];
}

// Every action's range of the map: what "fix the scale" starts from.
export function allActionsRange(m) {
  let lo = Infinity, hi = -Infinity;
  for (const x of m.scores) if (!Number.isNaN(x)) { lo = Math.min(lo, x); hi = Math.max(hi, x); }
  return [lo, hi];
}

// Per cell of two maps, the first's score minus the second's for the action
// shown (greedy: 1 where their best actions differ, else 0).
export function difference(m, m2) {
  const v = new Float32Array(m.width * m.height);
  const layer = view.layer;
  const n = m.action_names.length;
  for (let i = 0; i < v.length; i++) {
    if (m.greedy[i] === NO_ACTION) { v[i] = NaN; continue; }
    v[i] = layer === 'greedy' ? Number(m.greedy[i] !== m2.greedy[i]) : m.scores[i * n + +layer] - m2.scores[i * n + +layer];
  }
  return v;
}

// A map's overlay on `ctx`: `colour(i)` gives cell i's rgb, or null for none.
export function paintMap(ctx, m, frame, scale, colour, alpha = Math.round(2.55 * +view.opacity)) {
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
export const DEATH_COLOURS = { 1: [213, 0, 0], 2: [0, 0, 0] };
export function deathColours(d) { return (i) => DEATH_COLOURS[d.labels[i]] || null; }

// The cell colours of a map: its score on the colour scale, or its greedy action.
export function mapColours(m, vals, range) {
  return (i) => {
    if (m.greedy[i] === NO_ACTION) return null; // transparent: the picture shows why
    if (!vals) return hexRgb(ACTION_COLOURS[m.greedy[i]]);
    return viridis((vals.v[i] - range[0]) / ((range[1] - range[0]) || 1));
  };
}

// The picture under a frame: in gray while scores are drawn on it, so that
// the overlay's colours are the palette's and not a blend with the tiles'.
export function drawPicture(ctx, r, scale, gray) {
  const c = ctx.canvas;
  ctx.imageSmoothingEnabled = false;
  ctx.clearRect(0, 0, c.width, c.height);
  ctx.fillStyle = ui.background;
  ctx.fillRect(0, 0, c.width, c.height);
  ctx.filter = gray ? 'grayscale(1)' : 'none';
  // A rollout step is drawn on its own screen where the world keeps one:
  // the level picture has every creature where it starts, not where it is.
  const screen = currentStep() && stepScreen(+view.time);
  if (screen) ctx.drawImage(screen, 0, 0, screen.width, screen.height, 0, 0, r.w * scale, r.h * scale);
  else ctx.drawImage(picture().img, r.x, r.y, r.w, r.h, 0, 0, r.w * scale, r.h * scale);
  ctx.filter = 'none';
}

// Step `t`'s screen if loaded; else starts loading it (and the next few, for
// playback) and redraws when it arrives, if the view is still at that step.
export function stepScreen(t) {
  const r = ui.rollout;
  if (!r || !r.screens || t >= r.steps.length) return null;
  for (let k = t; k < Math.min(r.steps.length, t + 8); k++) {
    const key = `${r.id}/${k}`;
    if (ui.screens.has(key)) continue;
    const img = new Image();
    ui.screens.set(key, img);
    img.onload = () => { if (ui.rollout === r && +view.time === k) draw(); };
    img.src = `/api/rollouts/${encodeURIComponent(r.id)}/screens/${k}?world=${ui.world.name}&level=${encodeURIComponent(r.levelId)}`;
  }
  const img = ui.screens.get(`${r.id}/${t}`);
  return img.complete && img.naturalWidth ? img : null;
}

export function draw() {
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
export function drawCompare(m, m2, vals2, range, r) {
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
  const greedy = view.layer === 'greedy';
  const differing = greedy ? d.reduce((k, x) => k + (x === 1), 0) : 0;
  $('view2-caption').textContent = `${m2.model}: the same frame, the same colour scale`;
  $('diff-caption').textContent = greedy
    ? `where the best actions differ (orange): ${differing} of ${d.length} positions`
    : `${m.model} − ${m2.model}: blue below zero, orange above (±${score(big)})`;
}

// While a rollout plays, the legend says what its lines and dots are.
export function drawRolloutLegend() {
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
export function viewLabel() {
  if (!ui.detail) return 'Frame';
  const step = currentStep();
  const what = step ? `rollout step ${view.time} of ${ui.rollout.method}`
    : `${$('layer').selectedOptions[0]?.textContent || 'scores'} of ${view.model || 'no model'}`;
  return `${ui.world.name} level ${view.level}: ${what}. Arrow keys move a cursor, Enter places the agent.`;
}

// The score map's rectangle on the canvas: `rect` is in picture pixels.
export function mapRect(frame) {
  const [x, y, w, h] = ui.map.rect;
  return [(x - frame.x) * ui.scale, (y - frame.y) * ui.scale, w * ui.scale, h * ui.scale];
}

// A map position (x, y in map cells, fractional) on the canvas.
export function mapToCanvas(x, y) {
  const [mx, my, mw, mh] = mapRect(frameRect());
  return [mx + x / ui.map.width * mw, my + y / ui.map.height * mh];
}

// Greedy-action arrows: each action's direction from the world (a dot when
// it stays), on every cell of a small map or a coarse grid of a large one.
export function drawArrows(ctx, m) {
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

export function drawColourBar(vals, range) {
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
      swatch.style.opacity = String(+view.opacity / 100);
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
  const scope = view.scale === 'fixed' ? 'fixed scale' : ui.map2 && ui.map2.step === m.step ? 'scale shared by both models' : "this frame's range";
  const when = m.step !== undefined ? ` at step ${m.step}` : '';
  $('bar-label').textContent = `step score of "${m.action_names[+view.layer]}" with the agent at each position${when} (${scope})`;
}

// What the death labels say, as shares of the places the agent can be.
export function deathsLegend(d) {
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

export function drawRegions(ctx) {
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
