// The side panels: model cards, the gridworld's truth, the object grid.
import { api } from './api.js';
import { PLOT_FIRST } from './plot.js';
import { $, ACTION_COLOURS, diverging, score, ui, view, viridis } from './state.js';

// Each of the world's networks: what it was trained on, with what budget, and how it fit.
export function drawCards() {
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

export async function drawTruth() {
  const panel = $('truth-panel');
  panel.hidden = ui.world.name !== 'gridworld' || !ui.world.models.length;
  if (panel.hidden) return;
  const [level, model] = [view.level, view.model];
  let t;
  try {
    t = await api(`/api/scores/truth?world=gridworld&level=${encodeURIComponent(level)}&model=${model}`);
  } catch (e) { $('truth-text').textContent = `error: ${e.message}`; return; }
  if (level !== view.level || model !== view.model) return;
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

export async function objectGrid() {
  try {
    const g = await api(`/api/scores/object-grid?world=${ui.world.name}&object=${view.object}&model=${view.model}`);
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
