// Exports of what the view shows: CSV, JSON and a captioned PNG.
import { $, currentStep, mapShown, ui, view } from './state.js';

export function download(name, blob) {
  const a = document.createElement('a');
  a.href = URL.createObjectURL(blob);
  a.download = name;
  a.click();
  setTimeout(() => URL.revokeObjectURL(a.href), 1000);
}

// What the view shows, for export: the score map in view (a rollout step's own
// when its scores are shown, with the compared model's), or the rollout.
export function shownExport() {
  if (currentStep() && !mapShown()) return { rollout: ui.rollout, rollout2: ui.rollout2 };
  if (!mapShown()) return null;
  const m2 = ui.map2 && ui.map2.step === ui.map.step ? ui.map2 : null;
  return { map: ui.map, map2: m2 };
}

export function exportCsv() {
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

export function exportJson() {
  const shown = shownExport();
  if (!shown) return;
  // Scores as the API's floats: null where the agent cannot be.
  const plain = (m) => m && { ...m, scores: Array.from(m.scores, (v) => (Number.isNaN(v) ? null : v)) };
  const body = shown.rollout ? shown : { map: plain(shown.map), map2: plain(shown.map2) };
  download(`${exportName()}.json`, new Blob([JSON.stringify(body)], { type: 'application/json' }));
}

// Export files are named by what they show: the map's own camera (or a
// rollout step), the compared model, the slice.
export function exportName() {
  const parts = ['sap', ui.world.name, view.level];
  if (currentStep()) {
    parts.push(ui.rollout.method, ...(ui.rollout2 ? ['vs', ui.rollout2.method] : []), `seed${ui.rollout.seed}`, `step${view.time}`);
    if (mapShown()) parts.push(view.model);
  } else {
    parts.push(view.model);
    if (ui.map2) parts.push('vs', ui.map2.model);
    parts.push(`camera${ui.map ? ui.map.camera : view.camera}`);
  }
  if (ui.world.slice) parts.push(`x${view.slice}`);
  return parts.join('-').replace(/[^A-Za-z0-9._-]+/g, '_');
}

// What the PNG's caption says: the view's settings, no page hints.
export function exportCaption() {
  const show = $('layer').selectedOptions[0]?.textContent || '';
  const what = currentStep() && !mapShown()
    ? `rollout of ${ui.rollout.method}${ui.rollout2 ? ` vs ${ui.rollout2.method}` : ''}, seed ${ui.rollout.seed}, step ${view.time}`
    : `${view.model}${ui.map2 ? ` vs ${ui.map2.model}` : ''}: ${show}${currentStep() ? `, rollout step ${view.time}` : `, camera ${ui.map ? ui.map.camera : 0}`}`;
  return `SAP Explorer: ${ui.world.name} ${view.level}, ${what}`;
}

// The view as a PNG with what reads it: the colour bar or legend, the
// compared maps, and the settings (wrapped to the picture's width).
export function exportPng() {
  const canvas = $('view');
  const pad = 8;
  const legend = [...$('legend').children].map((s) => [s.firstChild.style.background, s.textContent]);
  const side = $('compare').hidden ? [] : [$('view2'), $('diff')];
  const sideW = side.reduce((w, c) => Math.max(w, c.width), 0);
  const out = document.createElement('canvas');
  out.width = Math.max(canvas.width + (sideW ? sideW + pad : 0), 480);
  const measure = out.getContext('2d');
  measure.font = '12px system-ui, sans-serif';
  const words = exportCaption().split(' ');
  const lines = [''];
  for (const w of words) {
    const next = lines[lines.length - 1] ? `${lines[lines.length - 1]} ${w}` : w;
    if (measure.measureText(next).width > out.width - 2 * pad && lines[lines.length - 1]) lines.push(w);
    else lines[lines.length - 1] = next;
  }
  const body = Math.max(canvas.height, side.reduce((h, c) => h + c.height + pad, 0));
  out.height = body + 56 + 16 * lines.length;
  const ctx = out.getContext('2d');
  ctx.fillStyle = '#fff';
  ctx.fillRect(0, 0, out.width, out.height);
  ctx.drawImage(canvas, 0, 0);
  let sy = 0;
  for (const c of side) { ctx.drawImage(c, canvas.width + pad, sy); sy += c.height + pad; }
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
