// The explorer's fixed defects, each checked as a person meets it, in headless
// Chromium. Usage: node defects.mjs URL
// Every check runs (one failing does not hide the others); exits non-zero
// naming each one that failed.
import { attempt, check, finish, launch } from './harness.mjs';
import { readFileSync } from 'node:fs';

const [url] = process.argv.slice(2);
if (!url) {
  console.error('usage: node defects.mjs URL');
  process.exit(2);
}

const browser = await launch();
const ready = (page) => page.waitForFunction(() => typeof ui !== 'undefined' && ui.map && ui.detail);
try {
  const page = await browser.newPage({ viewport: { width: 1280, height: 800 }, acceptDownloads: true });
  const errors = [];
  page.on('pageerror', (e) => errors.push(String(e)));
  page.on('response', (r) => {
    if (r.status() >= 400 && !(r.status() === 422 && r.url().endsWith('/api/levels'))) errors.push(`${r.status()} ${r.url()}`);
  });
  page.setDefaultTimeout(30_000);
  await page.goto(url);
  await ready(page);

  // 1. Two quick world changes: the select, the levels and the map agree, and nothing fails.
  // The first world's answers are held back, so they arrive after the second's (as on a busy server).
  await attempt('quick world changes', async () => {
    await page.route(/world=gridworld/, async (route) => {
      await new Promise((r) => setTimeout(r, 800));
      await route.continue();
    });
    await page.evaluate(async () => {
      const w = document.getElementById('world');
      w.value = 'gridworld';
      w.dispatchEvent(new Event('change'));
      await new Promise((r) => setTimeout(r, 150));
      w.value = 'reacher';
      w.dispatchEvent(new Event('change'));
    });
    await page.waitForFunction(() => ui.world.name === 'reacher' && ui.map && ui.detail && ui.detail.id === document.getElementById('level').value);
    await page.waitForTimeout(2500);
    await page.unroute(/world=gridworld/);
    const s = await page.evaluate(() => ({
      select: document.getElementById('world').value,
      world: ui.world.name,
      mapActions: ui.map && ui.map.action_names.join(','),
      worldActions: ui.world.action_names.join(','),
      levels: [...document.getElementById('level').options].map((o) => o.value),
      mapLevel: ui.map && ui.map.level,
    }));
    check(s.select === s.world && s.mapActions === s.worldActions && s.levels.includes(s.mapLevel),
      `after two quick world changes the select, levels and map are one world's (${JSON.stringify(s).slice(0, 160)})`);
    check(errors.length === 0, `quick world changes raise no errors (${errors.join('; ')})`);
  });

  // 2-6 on the platformer.
  await page.selectOption('#world', 'platformer');
  await page.waitForFunction(() => ui.world.name === 'platformer' && ui.map && ui.map.level === 'mario-1-1');

  await attempt('legend in view', async () => {
    const box = await page.locator('#legend').boundingBox();
    check(box && box.y + box.height <= 800, `at 1280x800 the action legend is above the fold (bottom at ${box && Math.round(box.y + box.height)} px)`);
  });

  await attempt('action legend', async () => {
    const op = await page.$$eval('#legend i', (is) => is.map((i) => getComputedStyle(i).opacity));
    const want = String(+(await page.inputValue('#opacity')) / 100);
    check(op.length > 0 && op.every((o) => o === want), `legend swatches are drawn at the overlay's opacity (${op[0]} vs ${want})`);
  });

  await attempt('placed agent', async () => {
    const view = await page.locator('#view').boundingBox();
    await page.mouse.click(view.x + 0.45 * view.width, view.y + 0.6 * view.height);
    await page.locator('#regions table').waitFor();
    const heads = await page.$$eval('#regions table tr:first-child th', (t) => t.map((c) => c.textContent));
    check(heads[1] === 'sum', `the deciding sum is the table's second column (${heads.slice(0, 3).join(', ')})`);
  });

  // A rollout: Run is refused while planning, a double click plans once.
  let rolloutRequests = 0;
  page.on('request', (r) => { if (r.url().endsWith('/api/rollouts')) rolloutRequests += 1; });
  await attempt('one rollout per click', async () => {
    await page.fill('#steps', '40');
    await page.selectOption('#method2', '');
    await page.dblclick('#run');
    const disabled = await page.$eval('#run', (b) => b.disabled);
    await page.locator('#scrub').waitFor({ state: 'visible' });
    check(disabled, 'Run is disabled while planning');
    check(rolloutRequests === 1, `a double click on Run plans once (${rolloutRequests} requests)`);
  });

  await attempt('rollout legend and way back', async () => {
    const label = await page.textContent('#bar-label');
    const legend = await page.textContent('#legend');
    check(label.includes('rollout') && legend.includes('chosen plan'), `during a rollout the legend says what its lines are (${label}; ${legend.slice(0, 60)})`);
    check((await page.evaluate(() => location.hash)).includes('run=1'), 'the rollout is in the URL');
    await page.selectOption('#layer', '1');
    const back = await page.evaluate(() => ({ hidden: document.getElementById('scrub').hidden, label: document.getElementById('bar-label').textContent }));
    check(back.hidden && back.label.includes('right'), `changing Show after a rollout shows that score map (${back.label})`);
  });

  await attempt('replay from the end', async () => {
    await page.click('#run');
    await page.locator('#scrub').waitFor({ state: 'visible' });
    await page.click('#play');
    await page.$eval('#time', (t) => { t.value = t.max; t.dispatchEvent(new Event('input')); });
    await page.click('#play');
    const t = +(await page.inputValue('#time'));
    const max = +(await page.$eval('#time', (e) => e.max));
    check(t < max, `Play at the last step starts again (${t} of ${max})`);
    check(await page.locator('#speed option[value="4"]').count() === 1, 'playback has a speed control');
    await page.click('#back');
    check(await page.locator('#scrub').isHidden(), 'Back to scores leaves the rollout');
  });

  await attempt('meaning on the page', async () => {
    check((await page.textContent('#score-text')).includes('higher is better'), 'the page says what a score is');
    await page.selectOption('#method', 'mbhp-perfect');
    const text = await page.textContent('#method-text');
    check(text.includes('prior') && text.includes("world's own dynamics"), `each method says what it is (${text})`);
    await page.selectOption('#method', 'sap');
  });

  await attempt('object grid', async () => {
    await page.click('text=Object grid');
    await page.click('#grid-run');
    await page.locator('#grid table').first().waitFor();
    const bg = await page.$$eval('#grid td:not(.object)', (t) => t.map((c) => getComputedStyle(c).backgroundColor));
    check(bg.length === 40 && new Set(bg).size > 8, `the object grid is drawn as coloured 3x3s (${bg.length} cells, ${new Set(bg).size} colours)`);
  });

  // A rollout says how it ended: on a short level of one's own, MBHP reaches the flag.
  await attempt('how a rollout ended', async () => {
    const sky = '-'.repeat(10);
    const text = `${Array(12).fill(sky).join('\n')}\n${'X'.repeat(10)}\n${'X'.repeat(10)}\n`;
    const up = await (await fetch(new URL('/api/levels', url), {
      method: 'POST', headers: { 'content-type': 'application/json' },
      body: JSON.stringify({ world: 'platformer', name: 'short', text }),
    })).json();
    await page.evaluate(async (id) => { await loadLevels(id); await selectLevel(); }, up.id);
    await page.selectOption('#method', 'mbhp-perfect');
    await page.click('#run');
    await page.waitForFunction(() => ui.rollout && ui.rollout.level === 'short');
    const info = await page.textContent('#rollout-info');
    check(info.includes('(flag)'), `a rollout says how it ended (${info.slice(0, 70)})`);
    await page.click('#back');
    await page.selectOption('#method', 'sap');
    await page.evaluate(async () => { await loadLevels('train'); await selectLevel(); });
  });

  await attempt('exports', async () => {
    await page.click('text=Export');
    const [json] = await Promise.all([page.waitForEvent('download'), page.click('#export-json')]);
    check(json.suggestedFilename() !== 'scores.json' && json.suggestedFilename().includes('train'),
      `the JSON export is named by what it shows (${json.suggestedFilename()})`);
    const [png] = await Promise.all([page.waitForEvent('download'), page.click('#export-png')]);
    const bytes = readFileSync(await png.path());
    const height = bytes.readUInt32BE(20);
    const view = await page.$eval('#view', (c) => c.height);
    check(height > view, `the PNG export carries the colour bar and settings below the frame (${height} > ${view} px)`);
  });

  await attempt('keyboard and labels', async () => {
    const name = await page.$eval('#view', (c) => ({ tab: c.tabIndex, label: c.getAttribute('aria-label') }));
    check(name.tab >= 0 && name.label.includes('train'), `the frame is focusable and says what it shows (${name.label})`);
    await page.focus('#view');
    await page.keyboard.press('ArrowRight');
    check(await page.locator('#tooltip').isVisible(), 'arrow keys move a cursor over the frame');
    await page.keyboard.press('Enter');
    await page.waitForFunction(() => ui.regions && ui.cursor && ui.placed[0] === ui.cursor[0]);
    check(true, 'Enter places the agent at the cursor');
    check(await page.getByLabel('Layout file').count() === 1 && await page.getByLabel('Layout text').count() === 1,
      'the upload file input and text area are labelled');
  });

  await attempt('a bad paste', async () => {
    await page.click('text=Upload a layout');
    // One glyph the format lacks, many times: one problem.
    await page.fill('#up-text', '----&&&&&&&&&&&&&&&&&&&&\n--&-&&&&&&&&&&&&&&&&&&&&\n########################');
    await page.click('#up-send');
    await page.locator('#up-errors li').first().waitFor();
    const items = await page.$$eval('#up-errors li', (l) => l.map((i) => i.textContent));
    check(items.length <= 2, `a glyph repeated is one problem, not one per place (${items.length}: ${items[0]})`);
    check(!/Vglc|MarioAi/.test(items.join(' ')), `problems name formats for people (${items[0]})`);
    // Many different glyphs: the first few and a count.
    await page.fill('#up-text', 'abcdefghij\nklmnopqrst\nuvwxyzABCD');
    await page.click('#up-send');
    await page.waitForFunction(() => document.querySelectorAll('#up-errors li').length > 0 &&
      !document.getElementById('up-errors').textContent.includes('&'));
    const many = await page.$$eval('#up-errors li', (l) => l.map((i) => i.textContent));
    check(many.length <= 6 && many[many.length - 1].includes('more'), `a paste with many problems shows the first few and a count (${many.length} lines)`);
  });

  // 5. A shared URL keeps the camera and the opacity.
  await attempt('shared URL', async () => {
    const shared = await browser.newPage({ viewport: { width: 1280, height: 800 } });
    await shared.goto(`${url}#world=platformer&level=caves&camera=120&opacity=30&layer=2`);
    await ready(shared);
    await shared.waitForTimeout(500);
    const s = await shared.evaluate(() => ({ camera: document.getElementById('camera').value, map: ui.map.camera,
      opacity: document.getElementById('opacity').value, hash: location.hash }));
    check(s.camera === '120' && s.map === 120 && s.hash.includes('camera=120') && s.hash.includes('level=caves'), `a shared URL keeps the camera (${JSON.stringify(s)})`);
    check(s.opacity === '30' && s.hash.includes('opacity=30'), 'and the opacity');
    await shared.close();
  });

  // 4 and 3 on the reacher: small scores are not printed as 0.000, no action is drawn black.
  await attempt('reacher table and colours', async () => {
    await page.selectOption('#world', 'reacher');
    await page.waitForFunction(() => ui.world.name === 'reacher' && ui.map && ui.map.level === 'A');
    const view = await page.locator('#view').boundingBox();
    await page.mouse.click(view.x + 0.3 * view.width, view.y + 0.4 * view.height);
    await page.waitForFunction(() => ui.regions && ui.regions.corners.length === 26);
    const cells = await page.$$eval('#regions td', (t) => t.map((c) => c.textContent));
    check(cells.length > 0 && !cells.includes('0.000'), `the reacher's small scores keep their digits (${cells.slice(0, 4).join(', ')})`);
    const swatches = await page.$$eval('#legend i', (is) => is.map((i) => getComputedStyle(i).backgroundColor));
    check(!swatches.includes('rgb(0, 0, 0)'), `no action is black like the arrows (${swatches.length} actions)`);
  });

  // 9. At 1024 px the page does not scroll sideways.
  await attempt('narrow window', async () => {
    await page.setViewportSize({ width: 1024, height: 768 });
    await page.waitForTimeout(300);
    const w = await page.evaluate(() => document.documentElement.scrollWidth);
    check(w <= 1024, `at 1024 px wide the page fits (${w} px)`);
  });

  check(errors.length === 0, `no errors on the way (${errors.join('; ')})`);
} finally {
  await browser.close();
}
finish();
