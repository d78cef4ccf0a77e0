// Evaluation reports: listed, loaded and drawn as intervals.
import { api } from './api.js';
import { $, fill, option, score, ui } from './state.js';

// The reports under the server's run folder, into the Report select.
export async function loadReports() {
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

export const REPORT_FIELDS = ['method', 'level', 'split', 'metric', 'mean', 'ci95_low', 'ci95_high'];

// A report (a promise of one), checked and plotted.
export async function showReport(pending) {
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

export const REPORT_ROW = 16;
export const REPORT_LABEL = 120;

// Per level (and split), each method's mean (dot) and 95% interval (line),
// on that level's own scale: levels differ in what a good result is.
export function drawReport() {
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
