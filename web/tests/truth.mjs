// The explorer shows the paper's setting and tells the truth about links, in
// headless Chromium. Usage: node truth.mjs URL [SHOTS]
// Every check runs (one failing does not hide the others); exits non-zero
// naming each one that failed.
import { attempt, check, finish, launch } from './harness.mjs';

const [url, shots] = process.argv.slice(2);
if (!url) {
  console.error('usage: node truth.mjs URL [SHOTS]');
  process.exit(2);
}

const browser = await launch();
const settled = (page, world, level) => page.waitForFunction(([w, l]) => typeof ui !== 'undefined'
  && ui.world && ui.world.name === w && ui.map && ui.map.level === l && ui.detail && ui.detail.id === l, [world, level]);
const view = (page) => page.evaluate(() => ({
  world: ui.world.name, level: ui.map && ui.map.level, layer: document.getElementById('layer').value,
  note: document.getElementById('link-note').hidden ? '' : document.getElementById('link-note').textContent,
  hash: location.hash,
}));
try {
  const page = await browser.newPage({ viewport: { width: 1280, height: 800 } });
  const errors = [];
  page.on('pageerror', (e) => errors.push(String(e)));
  page.setDefaultTimeout(60_000);
  await page.goto(url);
  await settled(page, 'platformer', 'mario-1-1');
  const served = await page.evaluate(() => ui.worlds.map((w) => w.name));

  await attempt("the paper's layouts first", async () => {
    const groups = await page.$$eval('#level optgroup', (gs) => gs.map((g) => [g.label, g.children.length]));
    check(groups[0][0].startsWith('VGLC Processed') && groups[0][1] === 15 && groups[1][0] === 'Ours'
      && groups[2][0] === 'VGLC Multi-layer' && groups[2][1] === 13 && groups.slice(3).every(([g]) => g === 'Uploads'),
    `the platformer's levels are grouped by source, the paper's first (${JSON.stringify(groups)})`);
    const first = await page.evaluate(() => ({ level: ui.map.level, trained: ui.detail.id }));
    check(first.level === 'mario-1-1', `the first screen is VGLC 1-1, where the shipped networks were trained (${first.level})`);
  });

  await attempt('Fig. 3c in one click', async () => {
    const nes = served.includes('nes');
    const [world, level] = nes ? ['nes', 'smb-5-1'] : ['platformer', 'mario-5-1'];
    await page.click('#fig3c');
    await settled(page, world, level);
    const v = await view(page);
    check(v.layer === 'greedy', `one click on the header's link shows ${world} ${level} greedy (${JSON.stringify(v)})`);
    const api = await page.evaluate(async ([w, l]) => {
      const r = await fetch('/api/scores/greedy', { method: 'POST', headers: { 'content-type': 'application/json' },
        body: JSON.stringify({ world: w, level: l, model: 'sap' }) });
      return (await r.json()).greedy;
    }, [world, level]);
    const page_ = await page.evaluate(() => Array.from(ui.map.greedy));
    check(api.length > 0 && JSON.stringify(api) === JSON.stringify(page_), `the drawn greedy actions are the API's (${api.length} positions)`);
    if (shots) await page.screenshot({ path: `${shots}/fig3c.png` });
  });

  await attempt('back and forward', async () => {
    await page.goBack();
    await settled(page, 'platformer', 'mario-1-1');
    check((await view(page)).level === 'mario-1-1', 'Back returns to the view before the link');
    await page.goForward();
    await page.waitForFunction(() => ui.map && ui.map.level.endsWith('5-1'));
    check(String((await view(page)).level).endsWith('5-1'), 'Forward goes to it again');
  });

  await attempt('a link pasted into the open tab', async () => {
    await page.evaluate(() => { location.hash = 'world=gridworld&level=train&layer=1'; });
    await settled(page, 'gridworld', 'train');
    const v = await view(page);
    check(v.layer === '1' && v.note === '', `the tab follows a pasted link without a reload (${JSON.stringify(v)})`);
  });

  await attempt('a link to a deleted upload', async () => {
    await page.evaluate(() => { location.hash = 'world=platformer&level=upload-0123456789abcdef'; });
    await settled(page, 'platformer', 'mario-1-1');
    const v = await view(page);
    check(v.note.includes('upload-0123456789abcdef') && v.note.includes('not here'),
      `a link to a level that is gone says so (${v.note})`);
  });

  await attempt('a link to a world not served', async () => {
    await page.evaluate(() => { location.hash = 'world=zzz&level=x'; });
    await page.waitForFunction(() => !document.getElementById('link-note').hidden
      && document.getElementById('link-note').textContent.includes('zzz'));
    const v = await view(page);
    check(v.note.includes('does not exist'), `a link to an unknown world says so (${v.note})`);
    const unavailable = await page.evaluate(() => ui.unavailable.map((u) => u.name));
    if (!served.includes('nes')) {
      check(unavailable.includes('nes'), 'without a ROM the real game is listed as not served, with how to enable it');
      await page.evaluate(() => { location.hash = 'world=nes&level=smb-5-1'; });
      await page.waitForFunction(() => document.getElementById('link-note').textContent.includes('nes'));
      check((await view(page)).note.includes('ROM'), 'a link to the real game without a ROM says what it needs');
    } else {
      check(unavailable.length === 0, 'with a ROM every world is served');
    }
  });

  check(errors.length === 0, `no page errors (${errors.join('; ')})`);
} finally {
  await browser.close();
}
finish();
