// How fast the page answers, measured in headless Chromium: a hover's
// tooltip, a score map after a camera change, a 300-step SAP + MBHP
// rollout, and (where the page has them) a rollout step's own map and two
// models side by side. Medians of REPEATS; the same script runs against an
// older server for a before/after. Usage: node timings.mjs URL [REPEATS]
import { chromium } from 'playwright-core';

const [url, repeats = '5'] = process.argv.slice(2);
if (!url) {
  console.error('usage: node timings.mjs URL [REPEATS]');
  process.exit(2);
}
const n = +repeats;
const median = (xs) => [...xs].sort((a, b) => a - b)[Math.floor(xs.length / 2)];

const browser = await chromium.launch({
  executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
  args: ['--headless', '--no-sandbox', '--disable-gpu'],
});
const out = {};
try {
  const page = await browser.newPage({ viewport: { width: 1280, height: 800 } });
  page.setDefaultTimeout(120_000);
  await page.goto(`${url}#world=platformer&level=train&layer=1`);
  await page.waitForFunction(() => typeof ui !== 'undefined' && ui.map && ui.detail);

  // Hover: from the mouse event to the tooltip's text, in the page.
  const hover = [];
  for (let k = 0; k < n; k++) {
    hover.push(await page.evaluate((k) => {
      const c = document.getElementById('view');
      const r = c.getBoundingClientRect();
      const t0 = performance.now();
      c.dispatchEvent(new MouseEvent('mousemove', { clientX: r.left + 100 + 7 * k, clientY: r.top + 200, bubbles: true }));
      return document.getElementById('tooltip').hidden ? NaN : performance.now() - t0;
    }, k));
  }
  out.hover_ms = median(hover);

  // A score map: from a camera change to the new map drawn.
  const maps = [];
  for (let k = 0; k < n; k++) {
    maps.push(await page.evaluate(async (camera) => {
      const c = document.getElementById('camera');
      const t0 = performance.now();
      c.value = camera;
      c.dispatchEvent(new Event('change'));
      while (!(ui.map && ui.map.camera === camera)) await new Promise((r) => setTimeout(r, 2));
      return performance.now() - t0;
    }, 100 + 40 * k));
  }
  out.score_map_ms = median(maps);

  // A 300-step SAP rollout compared with MBHP: from Run to its result shown.
  const rollouts = [];
  for (let k = 0; k < Math.min(n, 3); k++) {
    rollouts.push(await page.evaluate(async (seed) => {
      const set = (id, v) => { const el = document.getElementById(id); el.value = v; el.dispatchEvent(new Event('change')); };
      set('method', 'sap'); set('method2', 'mbhp'); set('steps', 300); set('seed', seed);
      const before = ui.rollout;
      const t0 = performance.now();
      document.getElementById('run').click();
      while (ui.rollout === before || document.getElementById('run').disabled) await new Promise((r) => setTimeout(r, 5));
      return performance.now() - t0;
    }, k));
  }
  out.rollout_300_sap_mbhp_ms = median(rollouts);

  // What only the new page has: a step's own map, and two models side by side.
  if (await page.evaluate(() => typeof loadStepMap === 'function')) {
    const steps = [];
    for (let k = 0; k < n; k++) {
      steps.push(await page.evaluate(async (k) => {
        const box = document.getElementById('step-scores');
        box.checked = true;
        box.dispatchEvent(new Event('input'));
        const t = Math.min(ui.rollout.steps.length - 1, 3 + 2 * k);
        const t0 = performance.now();
        goToStep(t);
        while (!(ui.map && ui.map.step === t)) await new Promise((r) => setTimeout(r, 2));
        return performance.now() - t0;
      }, k));
    }
    out.step_map_ms = median(steps);
    await page.goto('about:blank');
    await page.goto(`${url}#world=gridworld&level=test-1&layer=1&model2=sap-nospatial`);
    await page.waitForFunction(() => typeof ui !== 'undefined' && ui.map && ui.map2);
    const pairs = [];
    for (let k = 0; k < n; k++) {
      pairs.push(await page.evaluate(async (k) => {
        const level = document.getElementById('level');
        const t0 = performance.now();
        level.value = `test-${1 + ((k + 1) % 5)}`;
        level.dispatchEvent(new Event('change'));
        while (!(ui.map && ui.map2 && ui.map.level === level.value && ui.diff)) await new Promise((r) => setTimeout(r, 2));
        return performance.now() - t0;
      }, k));
    }
    out.side_by_side_level_ms = median(pairs);
  }
  console.log(JSON.stringify(out));
} finally {
  await browser.close();
}
