// The explorer page in real headless Chromium (Debian's), driven by Playwright.
// Usage: node browser.mjs URL LEVEL_FILE SCREENSHOT_DIR
// Checks what a person does: the page loads without console errors, the hover
// tooltip shows the value the API returns, a rollout animates, a bad upload
// shows its error in place, a good upload joins the level list and plans.
// Exits non-zero with a message on the first failure.
import { chromium } from 'playwright-core';
import { readFileSync, mkdirSync } from 'node:fs';
import { join } from 'node:path';

const [url, levelFile, shots] = process.argv.slice(2);
if (!url || !levelFile || !shots) {
  console.error('usage: node browser.mjs URL LEVEL_FILE SCREENSHOT_DIR');
  process.exit(2);
}
mkdirSync(shots, { recursive: true });

// A tooltip's value against the API's float: equal to the packed map's resolution.
const close = (tip, want) => Math.abs(+tip.value - want) <= +tip.resolution / 2 + 2 ** -21 * Math.max(1, Math.abs(want));
const check = (ok, what) => {
  if (!ok) throw new Error(`failed: ${what}`);
  console.log(`ok: ${what}`);
};

const browser = await chromium.launch({
  executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
  args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-background-networking',
    '--disable-component-update', '--disable-sync'],
});
const errors = [];
// The bad upload below is refused with 422 on purpose.
const expected = (r) => r.status() === 422 && r.url().endsWith('/api/levels');
try {
  const page = await browser.newPage({ viewport: { width: 1360, height: 1000 } });
  // Failed loads are checked by their responses below, with their URLs.
  const loadError = (m) => m.text().startsWith('Failed to load resource');
  page.on('console', (m) => { if (m.type() === 'error' && !loadError(m)) errors.push(m.text()); });
  page.on('pageerror', (e) => errors.push(String(e)));
  // Name what failed to load (the console only says that something did).
  page.on('response', (r) => { if (r.status() >= 400 && !expected(r)) errors.push(`${r.status()} ${r.url()}`); });
  page.setDefaultTimeout(60_000);
  // The page from its top, or from where `selector` comes into view.
  const shot = async (name, selector) => {
    if (selector) await page.locator(selector).first().scrollIntoViewIfNeeded();
    else await page.evaluate(() => window.scrollTo(0, 0));
    await page.screenshot({ path: join(shots, `${name}.png`) });
  };

  // 1. The page loads and draws the greedy-action map of the first level.
  await page.goto(url);
  await page.waitForFunction(() => typeof ui !== 'undefined' && ui.map && ui.map.greedy.length > 0);
  check(errors.length === 0, `page loads without console errors (${errors.join('; ')})`);
  await shot('greedy-map');

  // 2. Hovering a pixel shows the value the API returns for it.
  const view = await page.locator('#view').boundingBox();
  const [ox, oy] = [40, 50];
  await page.mouse.move(view.x + (ox + 0.5) / 84 * view.width, view.y + (oy + 0.5) / 84 * view.height);
  const tip = page.locator('#tooltip');
  await tip.waitFor({ state: 'visible' });
  const shown = await tip.evaluate((t) => ({ ...t.dataset }));
  const state = await page.evaluate(() => ({
    level: document.getElementById('level').value,
    camera: +document.getElementById('camera').value,
    model: document.getElementById('model').value,
  }));
  const res = await fetch(new URL('/api/scores/heatmap', url), {
    method: 'POST', headers: { 'content-type': 'application/json' },
    body: JSON.stringify({ world: 'platformer', ...state }),
  });
  const map = await res.json();
  const i = oy * map.width + ox;
  const n = map.action_names.length;
  const want = map.scores[i * n + map.greedy[i]];
  check(+shown.x === ox && +shown.y === oy, `tooltip at the hovered pixel (${shown.x}, ${shown.y})`);
  check(close(shown, want), `tooltip value ${shown.value} equals the API's ${want} (to ${shown.resolution})`);

  // 3. One action's heatmap; then place the agent and see its sub-region scores.
  await page.selectOption('#layer', '1');
  await page.waitForFunction(() => document.getElementById('bar-label').textContent.includes('right'));
  await shot('heatmap-right');
  await page.mouse.click(view.x + 0.45 * view.width, view.y + 0.6 * view.height);
  await page.locator('#regions table').waitFor();
  const rows = await page.locator('#regions table tr').count();
  check(rows === 1 + n, `placed agent shows sub-region scores for every action (${rows - 1} rows)`);
  await shot('placed-agent');

  // 4. A rollout runs and animates: the time slider moves by itself.
  await page.fill('#steps', '60');
  await page.click('#run');
  await page.locator('#scrub').waitFor({ state: 'visible' });
  // No timing assumption (CI runs other tests beside this one): the slider
  // must move on its own, within the default timeout.
  const t0 = +(await page.inputValue('#time'));
  await page.waitForFunction((t) => +document.getElementById('time').value > t + 2, t0);
  const t1 = +(await page.inputValue('#time'));
  check(t1 > t0, `the rollout animates (time ${t0} -> ${t1})`);
  check((await page.textContent('#rollout-info')).includes('distance'), 'the rollout reports its distance');
  check(await page.locator('#obs-wrap').isVisible(), 'the rollout shows what the networks see at each step');
  await shot('rollout');
  await page.click('#play');

  // 5. The object grid.
  await page.click('text=Object grid');
  await page.click('#grid-run');
  await page.locator('#grid table').first().waitFor();
  await shot('object-grid', '#grid');

  // 6. A bad upload shows its problems in place, with line and column.
  await page.click('text=Upload a layout');
  await page.fill('#up-text', '----\n--&-\n####');
  await page.click('#up-send');
  await page.locator('#up-errors li').first().waitFor();
  const bad = await page.textContent('#up-errors');
  check(/line \d+, column \d+/.test(bad), `a bad upload shows its error in place (${bad.trim().slice(0, 80)})`);
  await shot('upload-error');

  // 7. A good upload (a real level the agent never saw) joins the list and plans zero-shot.
  const before = await page.locator('#level option').count();
  await page.fill('#up-name', 'browser test level');
  await page.fill('#up-text', readFileSync(levelFile, 'utf8'));
  await page.click('#up-send');
  await page.locator('#up-errors li.ok').waitFor();
  const after = await page.locator('#level option').count();
  check(after === before + 1, `the upload appears in the level list (${before} -> ${after})`);
  const selected = await page.$eval('#level', (s) => s.options[s.selectedIndex].textContent);
  check(selected.includes('browser test level'), `the upload is selected (${selected})`);
  await page.waitForFunction(() => ui.map && ui.map.level.startsWith('u-'));
  await page.fill('#steps', '40');
  await page.click('#run');
  await page.waitForFunction(() => ui.rollout && ui.rollout.level === 'browser test level');
  await shot('uploaded-level');

  // 8. The gridworld through the same page: its score map per cell, the
  // hover value the API returns, the agent's nine sub-regions, a rollout.
  await page.selectOption('#world', 'gridworld');
  await page.waitForFunction(() => ui.world.name === 'gridworld' && ui.map && ui.map.level === 'train');
  check(await page.locator('#objects-panel').isHidden(), 'the gridworld has no object grid panel');
  check(await page.locator('#camera-label').isHidden(), 'nor a camera');
  const grid = await page.locator('#view').boundingBox();
  const gmap = await page.evaluate(() => ({ rect: ui.map.rect, w: ui.map.width, cw: document.getElementById('view').width, scale: ui.scale }));
  const [gx, gy] = [5, 2];
  // Picture pixels to CSS pixels: the canvas is ui.scale per picture pixel, shown 1:1.
  const at = (x, y) => [grid.x + (gmap.rect[0] + (x + 0.5) / gmap.w * gmap.rect[2]) * gmap.scale * grid.width / gmap.cw,
    grid.y + (gmap.rect[1] + (y + 0.5) / gmap.w * gmap.rect[3]) * gmap.scale * grid.width / gmap.cw];
  await page.mouse.move(...at(gx, gy));
  await page.waitForFunction(([x, y]) => {
    const t = document.getElementById('tooltip');
    return !t.hidden && +t.dataset.x === x && +t.dataset.y === y;
  }, [gx, gy]);
  const gshown = await tip.evaluate((t) => ({ ...t.dataset }));
  const gres = await fetch(new URL('/api/scores/heatmap', url), {
    method: 'POST', headers: { 'content-type': 'application/json' },
    body: JSON.stringify({ world: 'gridworld', level: 'train', model: 'sap' }),
  });
  const gm = await gres.json();
  const gi = gy * gm.width + gx;
  const gwant = gm.scores[gi * 4 + gm.greedy[gi]];
  check(close(gshown, gwant), `gridworld tooltip value ${gshown.value} equals the API's ${gwant}`);
  await shot('gridworld-greedy');
  await page.mouse.click(...at(gx, gy));
  await page.waitForFunction(() => ui.regions && ui.regions.corners.length === 9);
  const grows = await page.locator('#regions table tr').count();
  check(grows === 1 + 4, `the placed agent's nine sub-regions, per action (${grows - 1} rows)`);
  await page.selectOption('#level', 'test-1');
  await page.waitForFunction(() => ui.map && ui.map.level === 'test-1');
  await page.selectOption('#method', 'sap');
  await page.selectOption('#method2', 'random');
  await page.click('#run');
  await page.waitForFunction(() => ui.rollout && ui.rollout.metric === 'return' && ui.rollout2);
  const ginfo = await page.textContent('#rollout-info');
  check(/sap: return -?\d/.test(ginfo) && ginfo.includes('random: return'), `the gridworld rollout reports returns (${ginfo.slice(0, 70)})`);
  await page.waitForFunction(() => +document.getElementById('time').value >= 6);
  await page.click('#play');
  await shot('gridworld-rollout');

  // 9. A gridworld layout of one's own: it joins the list and is scored zero-shot.
  await page.fill('#up-name', 'stripes');
  await page.fill('#up-text', '0123ab\ncdef45\n0123ab\ncdef45\n0123ab\ncdef45\n');
  await page.click('#up-send');
  await page.locator('#up-errors li.ok').waitFor();
  await page.waitForFunction(() => ui.map && ui.map.level.startsWith('u-') && ui.map.width === 6);
  check((await page.$eval('#level', (s) => s.options[s.selectedIndex].textContent)).includes('stripes'),
    'the uploaded gridworld layout is selected and scored');

  // 10. The reacher's side view: a slice control, the hover value the API
  // returns for that slice, the placed hand's 26 named sub-regions, rollouts
  // in metres of progress, and a bad JSON layout's problem by its field.
  await page.selectOption('#world', 'reacher');
  await page.waitForFunction(() => ui.world.name === 'reacher' && ui.map && ui.map.level === 'A');
  check(await page.locator('#slice-label').isVisible(), 'the reacher has an x-slice control');
  await page.$eval('#slice', (s) => { s.value = 120; s.dispatchEvent(new Event('change')); });
  await page.waitForFunction(() => ui.map && location.hash.includes('slice=120'));
  const rview = await page.locator('#view').boundingBox();
  const rmap = await page.evaluate(() => ({ rect: ui.map.rect, w: ui.map.width, h: ui.map.height, cw: document.getElementById('view').width, top: ui.detail.screen[2], scale: ui.scale }));
  const [rx, ry] = [20, 60];
  const css = rview.width / rmap.cw * rmap.scale;
  const rat = [rview.x + (rmap.rect[0] + (rx + 0.5) / rmap.w * rmap.rect[2]) * css,
    rview.y + (rmap.rect[1] - rmap.top + (ry + 0.5) / rmap.h * rmap.rect[3]) * css];
  await page.mouse.move(...rat);
  await page.waitForFunction(([x, y]) => {
    const t = document.getElementById('tooltip');
    return !t.hidden && +t.dataset.x === x && +t.dataset.y === y;
  }, [rx, ry]);
  const rshown = await tip.evaluate((t) => ({ ...t.dataset }));
  const rres = await fetch(new URL('/api/scores/heatmap', url), {
    method: 'POST', headers: { 'content-type': 'application/json' },
    body: JSON.stringify({ world: 'reacher', level: 'A', model: 'sap', slice: 120 }),
  });
  const rm = await rres.json();
  const ri = ry * rm.width + rx;
  const rwant = rm.scores[ri * 8 + rm.greedy[ri]];
  check(close(rshown, rwant), `reacher tooltip value ${rshown.value} equals the API's ${rwant}`);
  await shot('reacher-greedy');
  await page.mouse.click(...rat);
  await page.waitForFunction(() => ui.regions && ui.regions.corners.length === 26);
  const heads = await page.locator('#regions table tr').first().textContent();
  check(heads.includes('-x-y-z') && heads.includes('+x+y+z'), 'the placed hand\'s 26 sub-regions are named');
  await page.selectOption('#level', 'C');
  await page.waitForFunction(() => ui.map && ui.map.level === 'C');
  await page.selectOption('#method', 'sap');
  await page.selectOption('#method2', 'mbhp');
  await page.click('#run');
  await page.waitForFunction(() => ui.rollout && ui.rollout.metric === 'progress' && ui.rollout2, null, { timeout: 180_000 });
  const rinfo = await page.textContent('#rollout-info');
  check(/sap: progress 0\.\d\d m/.test(rinfo) && rinfo.includes('mbhp: progress'), `the reacher rollout reports progress (${rinfo.slice(0, 80)})`);
  await page.waitForFunction(() => +document.getElementById('time').value >= 40);
  await page.click('#play');
  await shot('reacher-rollout');
  await page.fill('#up-name', 'too tall');
  await page.fill('#up-text', '{"name": "tall", "blocks": [{"min": [0, 0.5, 0.4], "max": [2, 0.55, 2.5]}]}');
  await page.click('#up-send');
  await page.locator('#up-errors li').first().waitFor();
  const rerr = await page.textContent('#up-errors');
  check(rerr.includes('blocks[0].max[2]'), `the bad reacher layout's problem names its field (${rerr.slice(0, 60)})`);

  // 11. The real game, when the server has its ROM: fixed stages (no upload
  // panel), the first screen as the level's picture, and a planned rollout
  // drawn on the picture its own screens make, which the overview shows.
  const worlds = await (await fetch(new URL('/api/worlds', url))).json();
  if (worlds.some((w) => w.name === 'nes')) {
    await page.selectOption('#world', 'nes');
    // Its picture loaded: the stage has booted (two rollouts at once need both workers).
    await page.waitForFunction(() => ui.world.name === 'nes' && ui.detail && ui.detail.id === 'smb-1-1' &&
      ui.levelImg && ui.levelImg.src.includes('smb-1-1'));
    check(await page.locator('#upload-panel').isHidden(), 'the real game takes no uploads');
    await page.selectOption('#method', 'mbhp-perfect');
    await page.selectOption('#method2', 'explore');
    await page.fill('#steps', '60');
    await page.fill('#samples', '8');
    await page.fill('#horizon', '3');
    await page.click('#run');
    await page.waitForFunction(() => (ui.rollout && ui.rollout.level === 'smb-1-1' && ui.rolloutImg) ||
      document.getElementById('rollout-info').textContent.startsWith('error'), null, { timeout: 120_000 });
    const wide = await page.evaluate(() => ui.rolloutImg ? ui.rolloutImg.width : document.getElementById('rollout-info').textContent);
    check(wide > 256, `the real-game rollout is drawn on the picture it saw (${wide} px wide)`);
    // Played to its end (MBHP may die on the way).
    await page.waitForFunction(() => +document.getElementById('time').value >= Math.max(10, +document.getElementById('time').max));
    check(await page.locator('#overview-wrap').isVisible(), 'the overview shows the rollout\'s picture');
    // In its own proportions: a short picture is not stretched to the page's width.
    const ratio = await page.evaluate(() => {
      const c = document.getElementById('overview');
      return (c.clientWidth / c.clientHeight) / (ui.rolloutImg.width / ui.rolloutImg.height);
    });
    check(Math.abs(ratio - 1) < 0.02, `the overview keeps the picture's proportions (${ratio.toFixed(3)})`);
    // The agent's view is drawn (a gray frame; an empty canvas sums to 0).
    const obs = await page.evaluate(() => {
      const d = document.getElementById('obs').getContext('2d').getImageData(0, 0, 168, 168).data;
      let sum = 0;
      for (let i = 0; i < d.length; i += 4) sum += d[i];
      return sum;
    });
    check(obs > 0, `the agent's view is drawn (${obs})`);
    await page.click('#play');
    await shot('nes-rollout');
  } else {
    console.log('NOT RUN: the real game (sap serve was given no ROM)');
  }

  check(errors.length === 0, `no console errors at the end (${errors.join('; ')})`);
} finally {
  await browser.close();
}
