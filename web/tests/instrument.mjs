// The explorer as a research instrument, each view checked against the API
// in headless Chromium: a rollout step's own score map, the per-step plot,
// two models side by side with their difference, the fixed colour scale,
// evaluation results, and the defects fixed with them (the gray picture
// under an overlay, deleting uploads, packed score maps).
// Usage: node instrument.mjs URL [SCREENSHOT_DIR]
// Every check runs; exits non-zero naming each one that failed.
import { attempt, check, finish, launch } from './harness.mjs';
import { mkdirSync } from 'node:fs';

const [url, shots] = process.argv.slice(2);
if (!url) {
  console.error('usage: node instrument.mjs URL [SCREENSHOT_DIR]');
  process.exit(2);
}
if (shots) mkdirSync(shots, { recursive: true });

async function post(path, body) {
  const r = await fetch(new URL(path, url), {
    method: 'POST', headers: { 'content-type': 'application/json' }, body: JSON.stringify(body),
  });
  const text = await r.text();
  return { status: r.status, bytes: text.length, body: JSON.parse(text) };
}

// The largest gap between the page's (packed) scores and the API's floats;
// Infinity if the page has a score where the API has none (null).
// The packed map's own error: half its step, plus float32 rounding of values as large as `api`'s.
const tolerance = (resolution, api) => resolution / 2 + 2 ** -21 * Math.max(1, ...api.filter((v) => v !== null).map(Math.abs));
const gap = (page, api) => {
  let worst = 0;
  for (let i = 0; i < api.length; i++) {
    if (api[i] === null) { if (!Number.isNaN(page[i])) return Infinity; continue; }
    worst = Math.max(worst, Math.abs(page[i] - api[i]));
  }
  return worst;
};

const browser = await launch();
const ready = (page) => page.waitForFunction(() => typeof ui !== 'undefined' && ui.map && ui.detail && ui.map.step === undefined);
// A fresh page at a view (a hash change alone would not reload it).
const open = async (page, hash) => { await page.goto('about:blank'); await page.goto(`${url}${hash}`); };
const shot = async (page, name) => { if (shots) await page.screenshot({ path: `${shots}/${name}.png`, fullPage: true }); };
try {
  const page = await browser.newPage({ viewport: { width: 1280, height: 900 } });
  const errors = [];
  page.on('pageerror', (e) => errors.push(String(e)));
  page.on('response', (r) => {
    if (r.status() >= 400 && !r.url().includes('/api/reports/report')) errors.push(`${r.status()} ${r.url()}`);
  });
  page.setDefaultTimeout(60_000);
  const worlds = await (await fetch(new URL('/api/worlds', url))).json();

  // A SAP rollout on an unseen level, paused at a step: the view shows that
  // step's own frame scored, equal to the API's scores of that step.
  await attempt('step-linked scores', async () => {
    await open(page, `#world=platformer&level=caves&method=sap&seed=0&steps=60&layer=1`);
    await ready(page);
    await page.click('#run');
    await page.waitForFunction(() => ui.rollout && !document.getElementById('scrub').hidden);
    await page.click('#play');
    await page.check('#step-scores');
    const k = await page.evaluate(() => Math.floor(ui.rollout.steps.length / 2));
    // Scrubbed as a person does: the slider moved to the step.
    await page.evaluate((t) => {
      const time = document.getElementById('time');
      time.value = t;
      time.dispatchEvent(new Event('input'));
    }, k);
    await page.waitForFunction((t) => ui.map && ui.map.step === t, k);
    const seen = await page.evaluate(() => ({
      id: ui.rollout.id, scores: Array.from(ui.map.scores), greedy: Array.from(ui.map.greedy),
      resolution: ui.map.resolution, camera: ui.map.camera, stepCamera: currentStep().camera,
      label: document.getElementById('bar-label').textContent, hash: location.hash,
      plot: ui.plot.map((s) => ({ key: s.key, v: s.v })), steps: ui.rollout.steps.length,
    }));
    const api = (await post('/api/scores/heatmap',
      { world: 'platformer', level: 'caves', model: 'sap', rollout: { id: seen.id, step: k } })).body;
    const g = gap(seen.scores, api.scores);
    check(g <= tolerance(seen.resolution, api.scores) && seen.scores.length === api.scores.length,
      `step ${k}'s map is the API's scores of that step's frame (largest gap ${g.toExponential(2)}, resolution ${seen.resolution.toExponential(2)})`);
    check(JSON.stringify(seen.greedy) === JSON.stringify(api.greedy), 'and its greedy actions are the API\'s');
    check(seen.camera === seen.stepCamera && api.camera === seen.stepCamera, `at the step's own camera (${seen.camera})`);
    check(seen.label.includes(`at step ${k}`), `the colour bar says which step (${seen.label})`);
    check(seen.hash.includes('stepscores=1') && seen.hash.includes(`t=${k}`), 'the step and its scores are in the URL');
    const still = (await post('/api/scores/heatmap', { world: 'platformer', level: 'caves', model: 'sap', camera: seen.camera })).body;
    check(gap(seen.scores, still.scores) > 1e-3, 'the step\'s frame is not the level\'s still scene (Mario and the enemies where they were)');

    // The per-step plot: each series is the API's, the step score the map's value at the agent's cell.
    const again = (await post('/api/rollouts', { world: 'platformer', level: 'caves', method: 'sap', seed: 0, max_steps: 60 })).body.rollout;
    const series = Object.fromEntries(seen.plot.map((s) => [s.key, s.v]));
    const same = (a, b) => a.length === b.length && a.every((x, i) => (Number.isNaN(x) && b[i] === null) || Math.abs(x - b[i]) < 1e-9);
    check(same(series.score, again.scored.scores.slice(0, seen.steps)), 'the plotted step scores are the API\'s');
    check(same(series.value, again.steps.map((s) => s.decision.candidates[0].value)), 'the plotted plan values are the API\'s');
    check(same(series.done, again.steps.map((s) => s.decision.candidates[0].done[0])), 'the plotted end probabilities are the API\'s');
    let sum = 0;
    const sofar = again.steps.map((s) => (sum += s.reward));
    check(same(series.metric, sofar) && Math.abs(sum - again.result) < 1e-3 * Math.max(1, again.result),
      `the plotted distance is the API's, its rewards summed to its result (${sum} of ${again.result})`);
    const [cx, cy] = again.scored.cells[k];
    const a = again.steps[k].action;
    const atCell = api.scores[(cy * api.width + cx) * api.action_names.length + a];
    check(Math.abs(atCell - series.score[k]) < 1e-4,
      `step ${k}'s plotted score ${series.score[k].toFixed(4)} is the step map's value at the agent for its action (${atCell.toFixed(4)})`);
    await shot(page, 'step-scores');
    // A click on the plot goes to that step, and its scores follow.
    const box = await page.locator('#plot').boundingBox();
    await page.mouse.click(box.x + box.width * 0.25, box.y + 20);
    const t = await page.evaluate(() => +document.getElementById('time').value);
    const want = Math.round(((box.width * 0.25) * (420 / box.width) - 4) / (420 - 8) * (seen.steps - 1));
    check(Math.abs(t - want) <= 1, `a click on the plot goes to its step (${t}, wanted ${want})`);
    await page.waitForFunction((s) => ui.map && ui.map.step === s, t);
    check(true, 'and that step\'s scores are drawn');
    // Placing the agent in a step's frame scores that frame.
    const vb = await page.locator('#view').boundingBox();
    await page.mouse.click(vb.x + vb.width / 2, vb.y + vb.height / 2);
    await page.waitForFunction(() => ui.regions && document.getElementById('regions').textContent.includes('frame'));
    const r = await page.evaluate(() => ({ placed: ui.placed, totals: ui.regions.totals, step: ui.map.step }));
    const rapi = (await post('/api/scores/regions', { world: 'platformer', level: 'caves', model: 'sap',
      rollout: { id: seen.id, step: r.step }, x: r.placed[0], y: r.placed[1] })).body;
    check(JSON.stringify(r.totals) === JSON.stringify(rapi.totals), 'the placed agent at a step is scored in that step\'s frame');
  });

  // Two score models side by side on one colour scale, and their difference.
  await attempt('side by side', async () => {
    await open(page, `#world=gridworld&level=test-2&model=sap&model2=sap-nospatial&layer=1`);
    await page.waitForFunction(() => ui.map && ui.map2 && ui.diff);
    const seen = await page.evaluate(() => ({
      diff: Array.from(ui.diff), shown: !document.getElementById('compare').hidden,
      min: document.getElementById('bar-min').textContent, max: document.getElementById('bar-max').textContent,
      caption: document.getElementById('diff-caption').textContent, r1: ui.map.resolution, r2: ui.map2.resolution,
    }));
    const [m1, m2] = await Promise.all(['sap', 'sap-nospatial'].map(async (model) =>
      (await post('/api/scores/heatmap', { world: 'gridworld', level: 'test-2', model })).body));
    const want = Array.from({ length: m1.width * m1.height }, (_, i) => m1.scores[i * 4 + 1] - m2.scores[i * 4 + 1]);
    const g = Math.max(...want.map((w, i) => Math.abs(w - seen.diff[i])));
    check(seen.shown && g <= (seen.r1 + seen.r2) / 2 + 1e-6, `the difference map is the API's sap − sap-nospatial (largest gap ${g.toExponential(2)})`);
    const one = (m) => Array.from({ length: m.width * m.height }, (_, i) => m.scores[i * 4 + 1]);
    const lo = Math.min(...one(m1), ...one(m2));
    const hi = Math.max(...one(m1), ...one(m2));
    const sig = (v) => (Math.abs(v) >= 1000 ? v.toFixed(0) : v.toPrecision(3));
    check(seen.min === sig(lo) && seen.max === sig(hi), `both maps share one colour scale (${seen.min} … ${seen.max}, both models' ${sig(lo)} … ${sig(hi)})`);
    check(seen.caption.includes('sap − sap-nospatial'), `the difference says which way it goes (${seen.caption})`);
    await shot(page, 'side-by-side');
    // The greedy layer: where the two models' best actions differ.
    await page.selectOption('#layer', 'greedy');
    const differ = await page.evaluate(() => Array.from(ui.diff).filter((x) => x === 1).length);
    const wantDiffer = m1.greedy.filter((a, i) => a !== m2.greedy[i]).length;
    check(differ === wantDiffer, `the greedy difference counts the positions whose best actions differ (${differ} = ${wantDiffer})`);
  });

  // A fixed colour scale holds across frames and actions.
  await attempt('fixed colour scale', async () => {
    await open(page, `#world=platformer&level=train&layer=1&camera=0`);
    await ready(page);
    await page.selectOption('#scale', 'fixed');
    const before = await page.evaluate(() => [document.getElementById('bar-min').textContent, document.getElementById('bar-max').textContent,
      ...allActionsRange(ui.map)]);
    await page.selectOption('#layer', '3');
    await page.evaluate(() => { const c = document.getElementById('camera'); c.value = 600; c.dispatchEvent(new Event('change')); });
    await page.waitForFunction(() => ui.map && ui.map.camera === 600);
    const after = await page.evaluate(() => [document.getElementById('bar-min').textContent, document.getElementById('bar-max').textContent,
      document.getElementById('bar-label').textContent, location.hash]);
    check(before[0] === after[0] && before[1] === after[1], `the fixed scale holds across frames and actions (${before[0]} … ${before[1]})`);
    check(Math.abs(+before[0] - before[2]) < Math.abs(before[2]) * 1e-3 + 1e-6, `it starts from every action's range (${before[0]} vs ${before[2]})`);
    check(after[2].includes('fixed scale') && after[3].includes('scale=fixed'), 'and says so, in the URL too');
  });

  // The gridworld's tiles under an overlay are gray: the overlay's colours are the palette's.
  await attempt('gray picture under the overlay', async () => {
    await open(page, `#world=gridworld&level=test-1&layer=greedy&opacity=0`);
    await ready(page);
    const gray = await page.evaluate(() => {
      const c = document.getElementById('view');
      const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
      let off = 0;
      for (let i = 0; i < d.length; i += 4) off = Math.max(off, Math.abs(d[i] - d[i + 1]), Math.abs(d[i + 1] - d[i + 2]));
      return off;
    });
    check(gray <= 2, `under the overlay the gridworld's tiles are gray (largest channel gap ${gray})`);
    await page.evaluate(() => { const o = document.getElementById('opacity'); o.value = 100; o.dispatchEvent(new Event('input')); });
    const exact = await page.evaluate(() => {
      const m = ui.map;
      const c = document.getElementById('view');
      const ctx = c.getContext('2d');
      let worst = 0;
      for (const [x, y] of [[1, 1], [4, 5], [6, 2]]) {
        const [px, py] = mapToCanvas(x + 0.2, y + 0.2);
        const p = ctx.getImageData(Math.round(px), Math.round(py), 1, 1).data;
        const want = hexRgb(ACTION_COLOURS[m.greedy[y * m.width + x]]);
        worst = Math.max(worst, ...want.map((v, k) => Math.abs(v - p[k])));
      }
      return worst;
    });
    check(exact <= 2, `at full opacity each cell is its action's own colour (largest gap ${exact})`);
  });

  // Evaluation results: a served report plotted, mean inside its interval, per level.
  await attempt('evaluation results', async () => {
    const list = await (await fetch(new URL('/api/reports', url))).json();
    check(list.length > 0, `the server lists its run folder's reports (${list.map((r) => r.path).join(', ')})`);
    if (!list.length) return;
    await open(page, `#world=platformer&level=train`);
    await ready(page);
    await page.evaluate(() => { document.getElementById('reports-panel').open = true; });
    await page.selectOption('#report', list[0].path);
    await page.waitForFunction(() => ui.reportDrawn.length > 0);
    const report = await (await fetch(new URL(`/api/reports/report?path=${encodeURIComponent(list[0].path)}`, url))).json();
    const drawn = await page.evaluate(() => ui.reportDrawn);
    check(drawn.length === report.rows.length && drawn.every((d, i) => d.mean === report.rows[i].mean && d.method === report.rows[i].method),
      `every row of the report is plotted (${drawn.length})`);
    check(drawn.every((d) => d.x0 <= d.x && d.x <= d.x1), 'each mean inside its 95% interval');
    const byLevel = {};
    for (const d of drawn) (byLevel[d.level] ||= []).push(d);
    const ordered = Object.values(byLevel).every((g) => g.every((a) => g.every((b) => (a.mean < b.mean) === (a.x < b.x) || a.mean === b.mean)));
    check(ordered, 'within a level, a higher mean is further right');
    await shot(page, 'evaluation-results');
    await page.setInputFiles('#report-file', { name: 'bad.json', mimeType: 'application/json', buffer: Buffer.from('{"rows": [{"mean": 1}]}') });
    await page.waitForFunction(() => document.getElementById('report-info').textContent.startsWith('error'));
    check(true, 'a file that is not a report says so');
  });

  // An upload can be deleted from the page.
  await attempt('delete an upload', async () => {
    await open(page, `#world=gridworld&level=train`);
    await ready(page);
    await page.evaluate(() => { document.getElementById('upload-panel').open = true; });
    await page.fill('#up-name', 'to delete');
    await page.fill('#up-text', '01234567\n.......0\n........\n...7....\n........\n..3.....\n........\n.......1\n');
    await page.click('#up-send');
    await page.waitForFunction(() => ui.detail && ui.detail.source === 'upload');
    const id = await page.evaluate(() => ui.detail.id);
    check(await page.locator('#up-delete').isVisible(), 'an upload has a Delete button');
    page.once('dialog', (d) => d.accept());
    await page.click('#up-delete');
    await page.waitForFunction((i) => ![...document.getElementById('level').options].some((o) => o.value === i), id);
    const gone = await fetch(new URL(`/api/levels/${id}?world=gridworld`, url));
    check(gone.status === 404, `the deleted upload is gone from the list and the server (${gone.status})`);
    // The page moves to another level, a shipped one.
    await page.waitForFunction((i) => ui.detail && ui.detail.id !== i, id);
    check(await page.locator('#up-delete').isHidden(), 'a shipped level has no Delete button');
  });

  // Score maps travel packed: the reacher's in a quarter of the bytes.
  await attempt('packed score maps', async () => {
    await page.goto('about:blank');
    const first = page.waitForResponse((r) => r.url().endsWith('/api/scores/heatmap'));
    await page.goto(`${url}#world=reacher&level=A`);
    const answer = await first;
    const [body, bytes] = [answer.request().postData() || '', (await answer.body()).length];
    await ready(page);
    const floats = await post('/api/scores/heatmap', { world: 'reacher', level: 'A', model: 'sap', slice: 100 });
    check(body.includes('"encoding":"q16"') && bytes * 3 < floats.bytes, `the page asks for packed maps (${bytes} bytes, ${floats.bytes} as floats)`);
  });

  // The real game too: a step's own frame, scored.
  if (worlds.some((w) => w.name === 'nes' && w.models.length)) {
    await attempt('step-linked scores on the real game', async () => {
      await open(page, `#world=nes&level=smb-1-1&method=mbhp-perfect&steps=30&samples=16&horizon=4&stepscores=1&run=1&t=25`);
      await page.waitForFunction(() => ui.map && ui.map.step === 25);
      const seen = await page.evaluate(() => ({ id: ui.rollout.id, scores: Array.from(ui.map.scores), resolution: ui.map.resolution, camera: ui.map.camera }));
      const api = (await post('/api/scores/heatmap', { world: 'nes', level: 'smb-1-1', model: 'sap', rollout: { id: seen.id, step: 25 } })).body;
      check(gap(seen.scores, api.scores) <= tolerance(seen.resolution, api.scores) && seen.camera > 0,
        `on the real game, step 25's map is the API's scores of that step's frame (camera ${seen.camera}, largest gap ${gap(seen.scores, api.scores).toExponential(2)})`);
      await shot(page, 'nes-step-scores');
    });
  } else {
    console.log('NOT RUN: the real game (no NES world with a score model)');
  }
  check(errors.length === 0, `no errors on the way (${errors.join('; ')})`);
} finally {
  await browser.close();
}
finish();
