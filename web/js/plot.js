// The per-step plot under the scrubber: its series from a rollout, drawn strip by strip.
import { $, DECIDING, score, ui, view } from './state.js';

// Along step t's chosen plan, where the dynamics model imagined the agent and
// where it really went, for as long as the executed actions were the plan's
// (sticky actions and re-planning part them): [{imagined, real, error}].
export function imaginedVsReal(r, t) {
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
export const METRIC_LABELS = {
  distance: 'distance gained so far, picture px', return: 'return so far (the hidden rewards collected)',
  progress: 'progress towards the goal so far, m',
};

// Per step of a rollout (and of the compared one, `v2`), what the plot shows:
// the executed step's summed score, the chosen plan's value and the spread of
// all candidates' values, the world's metric so far and the predicted
// probability that the episode ends.
export function plotSeries(r, r2) {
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

export const PLOT_STRIP = 46;
export const PLOT_LEFT = 4;
// The plot's lines: the rollout's, and the compared one's.
export const PLOT_FIRST = '#0072B2';
export const PLOT_SECOND = '#CC79A7';

// The plot under the scrubber: a strip per series, the current step marked.
export function drawPlot() {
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
  const t = +view.time;
  ctx.strokeStyle = '#d55e00';
  ctx.lineWidth = 1;
  ctx.beginPath();
  ctx.moveTo(px(t), 0);
  ctx.lineTo(px(t), c.height);
  ctx.stroke();
}

// The attribution strip: a row per sub-region, a column per step, filled
// where leaving that region out changes the step's action.
export function drawGrid(ctx, grid, px, top, h, colWidth) {
  const rows = grid.find(Boolean)?.length || 1;
  const rh = h / rows;
  ctx.fillStyle = DECIDING;
  grid.forEach((g, t) => {
    if (!g) return;
    g.forEach((on, k) => { if (on) ctx.fillRect(px(t) - colWidth / 2, top + k * rh, Math.max(1, colWidth), Math.max(1, rh - 0.5)); });
  });
}
