// The explorer shows the paper's setting and tells the truth about links, in
// headless Chromium. Usage: node truth.mjs URL [SHOTS]
// Every check runs (one failing does not hide the others); exits non-zero
// naming each one that failed.
import { attempt, check, finish, launch } from './harness.mjs';
import { readFileSync } from 'node:fs';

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
  const page = await browser.newPage({ viewport: { width: 1280, height: 800 }, acceptDownloads: true });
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

  await attempt('a link is the whole view', async () => {
    await page.fill('#samples', '16');
    await page.fill('#seed', '7');
    await page.evaluate(() => { location.hash = 'world=platformer&level=mario-1-2'; });
    await settled(page, 'platformer', 'mario-1-2');
    const s = await page.evaluate(() => ['samples', 'seed'].map((id) => document.getElementById(id).value));
    check(s[0] === '' && s[1] === '0', `controls a link leaves out are at their defaults, not this tab's (${s})`);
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

  const rollout = async (hash) => {
    await page.evaluate((h) => { location.hash = h; }, hash);
    await page.waitForFunction(() => ui.map && ui.detail && ui.detail.id === document.getElementById('level').value);
    await page.click('#run');
    await page.waitForFunction(() => ui.rollout && !document.getElementById('scrub').hidden && !document.getElementById('run').disabled);
    await page.click('#play');
  };

  // Defect 3: a link's rollout is planned again, and the page says so.
  await attempt('a linked rollout says it is re-planned', async () => {
    await page.evaluate(() => { location.hash = 'world=platformer&level=mario-1-1&method=sap&steps=150&run=1&t=3'; });
    const said = await (await page.waitForFunction(() => {
      const t = document.getElementById('rollout-info').textContent;
      return t.startsWith('re-planning') && t;
    }, undefined, { timeout: 10_000 })).jsonValue();
    await page.waitForFunction(() => ui.rollout && +document.getElementById('time').value === 3);
    check(said.includes('seeded'), `a linked rollout says it is re-planned (${said}), then shows the linked step`);
  });

  // Defect 10: the page says what each network was trained on, as the API's cards do.
  await attempt('model cards', async () => {
    await page.evaluate(() => { location.hash = 'world=platformer&level=mario-1-1'; });
    await settled(page, 'platformer', 'mario-1-1');
    const api = await page.evaluate(async () => (await (await fetch('/api/models')).json())
      .filter((m) => m.world === 'platformer' && m.kind === 'network').map((m) => m.card));
    const text = await page.textContent('#cards');
    const sap = api.find((c) => c.network === 'sap');
    check(sap && text.includes(`sap: trained on ${sap.level}, seed ${sap.seed}`) && text.includes(sap.config_digest)
      && text.includes(`${sap.data.trajectories.toLocaleString('en')} trajectories`) && api.every((c) => text.includes(`${c.network}: trained on`)),
    `the model card panel shows each network's level, seed, data and config digest (${text.slice(0, 160)})`);
    if (shots) {
      await page.evaluate(() => { document.getElementById('cards-panel').open = true; });
      await page.locator('#cards-panel').screenshot({ path: `${shots}/model-cards.png` });
    }
  });

  // Defect 1: a rollout answered after the level changed is not drawn on the new level.
  await attempt('a rollout for another level', async () => {
    await page.evaluate(() => { location.hash = 'world=platformer&level=mario-1-1&method=sap&steps=120'; });
    await settled(page, 'platformer', 'mario-1-1');
    await page.click('#run');
    await page.selectOption('#level', 'mario-2-1');
    await page.waitForFunction(() => !document.getElementById('run').disabled);
    const s = await page.evaluate(() => ({ rollout: !!ui.rollout, scrub: !document.getElementById('scrub').hidden,
      info: document.getElementById('rollout-info').textContent, hash: location.hash, level: ui.detail.id }));
    check(!s.rollout && !s.scrub && s.info.includes('not drawn') && !s.hash.includes('run=1') && s.level === 'mario-2-1',
      `a rollout planned on 1-1 is not drawn on 2-1, and the URL does not claim it (${JSON.stringify(s)})`);
  });

  // Defect 4: a fixed colour scale belongs to its world (and model).
  await attempt('colour scale per world', async () => {
    await page.evaluate(() => { location.hash = 'world=platformer&level=mario-1-1&layer=1&scale=fixed&scale-lo=-3&scale-hi=5'; });
    await settled(page, 'platformer', 'mario-1-1');
    await page.selectOption('#world', 'reacher');
    await page.waitForFunction(() => ui.world.name === 'reacher' && ui.map);
    const there = await page.evaluate(() => [document.getElementById('scale').value, document.getElementById('scale-lo').value]);
    await page.selectOption('#world', 'platformer');
    await page.waitForFunction(() => ui.world.name === 'platformer' && ui.map);
    const back = await page.evaluate(() => [document.getElementById('scale').value, document.getElementById('scale-lo').value, document.getElementById('scale-hi').value]);
    check(there[0] === 'frame' && back.join() === 'fixed,-3,5',
      `the platformer's fixed -3..5 does not follow to the reacher (${there}) and is there on return (${back})`);
  });

  // Defect 5: ticking "Scores of this step" again at the same paused step shows that step's map.
  await attempt('re-ticking step scores', async () => {
    await rollout('world=platformer&level=mario-2-1&method=sap&steps=30&layer=1');
    await page.evaluate(() => goToStep(10));
    await page.check('#step-scores');
    await page.waitForFunction(() => ui.map && ui.map.step === 10);
    await page.uncheck('#step-scores');
    await page.check('#step-scores');
    await page.waitForTimeout(300);
    const label = await page.textContent('#bar-label');
    const shown = await page.evaluate(() => mapShown());
    check(shown && !label.startsWith('rollout'), `re-ticked at the same step the view shows the step's scores (${label})`);
  });

  // Defect 2: a rollout step's big frame shows every creature where it is at that step.
  await attempt('creatures where they are', async () => {
    await rollout('world=platformer&level=mario-1-1&method=sap&steps=80&seed=0');
    const k = await page.evaluate(() => Math.min(60, ui.rollout.steps.length - 1));
    await page.evaluate((t) => goToStep(t), k);
    await page.waitForFunction((t) => ui.screens.get(`${ui.rollout.id}/${t}`)?.complete, k);
    await page.waitForTimeout(200);
    const s = await page.evaluate(async (t) => {
      const view = document.getElementById('view');
      const [w, h] = [view.width, view.height];
      const r = viewRect(currentStep());
      const paint = (img, sx, sy, sw, sh) => {
        const c = document.createElement('canvas');
        c.width = w; c.height = h;
        const ctx = c.getContext('2d');
        ctx.imageSmoothingEnabled = false;
        ctx.drawImage(img, sx, sy, sw, sh, 0, 0, w, h);
        return ctx.getImageData(0, 0, w, h).data;
      };
      const screen = await loadImage(`/api/rollouts/${ui.rollout.id}/screens/${t}?world=platformer&level=mario-1-1`);
      const a = paint(screen, 0, 0, screen.width, screen.height);
      const b = paint(ui.levelImg, r.x, r.y, r.w, r.h);
      const v = view.getContext('2d').getImageData(0, 0, w, h).data;
      let differ = 0, likeScreen = 0, likeStart = 0;
      const same = (p, q, i) => p[i] === q[i] && p[i + 1] === q[i + 1] && p[i + 2] === q[i + 2];
      for (let i = 0; i < a.length; i += 4) {
        if (same(a, b, i)) continue;
        differ++;
        if (same(v, a, i)) likeScreen++;
        if (same(v, b, i)) likeStart++;
      }
      return { differ, likeScreen, likeStart, step: t };
    }, k);
    check(s.differ > 0 && s.likeScreen > 0.8 * s.differ && s.likeStart < 0.2 * s.differ,
      `at step ${s.step} the frame shows the creatures where they are, not where they start (${JSON.stringify(s)})`);
  });

  // Defect 9: exports are of the view: a rollout's steps, a step's own map, both compared models.
  await attempt('exports of the view', async () => {
    const save = async (id) => {
      const [d] = await Promise.all([page.waitForEvent('download'), page.click(id)]);
      return [d.suggestedFilename(), readFileSync(await d.path(), 'utf8')];
    };
    await rollout('world=platformer&level=mario-2-1&method=sap&steps=40&seed=2');
    await page.evaluate(() => { goToStep(12); document.getElementById('export-panel').open = true; });
    const [name, csv] = await save('#export-csv');
    const lines = csv.trim().split('\n');
    const steps = await page.evaluate(() => ui.rollout.steps.length);
    check(lines[0].startsWith('method,step,x,y') && lines.length === steps + 1 && name.includes('step12') && !name.includes('camera0'),
      `during a rollout the CSV is its steps (${lines.length - 1} of ${steps}), named ${name}`);
    await page.check('#step-scores');
    await page.waitForFunction(() => ui.map && ui.map.step === 12);
    const [jname, json] = await save('#export-json');
    const m = JSON.parse(json).map;
    const camera = await page.evaluate(() => currentStep().camera);
    check(m.step === 12 && m.camera === camera && jname.includes('step12'),
      `at a step with its scores the JSON is that step's map (step ${m.step}, camera ${m.camera} of ${camera}), named ${jname}`);
    const caption = await page.evaluate(() => exportCaption());
    check(!caption.includes('Back to scores') && caption.includes('step 12'), `the PNG caption says what is shown, no page hint (${caption})`);
  });
  await attempt('exports when comparing', async () => {
    await page.evaluate(() => { location.hash = 'world=gridworld&level=train&model=sap&model2=sap-nospatial&layer=0'; });
    await settled(page, 'gridworld', 'train');
    await page.waitForFunction(() => ui.map2 && !document.getElementById('compare').hidden);
    const [d] = await Promise.all([page.waitForEvent('download'), page.click('#export-csv')]);
    const head = readFileSync(await d.path(), 'utf8').split('\n')[0];
    check(head.includes('sap-nospatial:') && head.includes('difference:') && d.suggestedFilename().includes('vs-sap-nospatial'),
      `compared, the CSV has both models and their difference (${head.slice(0, 120)}), named ${d.suggestedFilename()}`);
  });

  // Defect 7 and 8: both methods' steps reachable and plotted; each world names its own quantity.
  await attempt('a one-sided comparison', async () => {
    await rollout('world=platformer&level=mario-1-1&method=explore&method2=sap&steps=300&seed=1');
    const s = await page.evaluate(() => ({
      n1: ui.rollout.steps.length, n2: ui.rollout2.steps.length, max: +document.getElementById('time').max,
      second: ui.plot.filter((st) => st.v2 && st.v2.some(Number.isFinite)).map((st) => st.key),
      labels: ui.plot.map((st) => st.label),
    }));
    check(s.n1 !== s.n2 && s.max === Math.max(s.n1, s.n2) - 1,
      `the scrubber reaches the longer rollout's last step (${s.n1} and ${s.n2} steps, max ${s.max})`);
    check(s.second.includes('metric') && s.second.includes('value'), `the plot draws the compared method's series too (${s.second})`);
    check(s.labels.some((l) => l.startsWith('distance gained so far')), `the platformer's plot says distance in px (${s.labels})`);
  });
  for (const [world, level, label] of [['gridworld', 'train', 'return so far'], ['reacher', 'A', 'progress towards the goal so far, m']]) {
    await attempt(`${world}'s plot`, async () => {
      await rollout(`world=${world}&level=${level}&method=sap&steps=40&samples=16`);
      const s = await page.evaluate(() => {
        const m = ui.plot.find((st) => st.key === 'metric');
        return { labels: ui.plot.map((st) => st.label), last: m && m.v[m.v.length - 1], result: ui.rollout.result };
      });
      check(s.labels.some((l) => l.startsWith(label)) && !s.labels.some((l) => l.includes('x travelled')),
        `the ${world}'s plot names its own quantity (${s.labels})`);
      check(Math.abs(s.last - s.result) <= 1e-3 * Math.max(1, Math.abs(s.result)),
        `the ${world}'s metric so far ends at the rollout's result (${s.last} vs ${s.result})`);
    });
  }

  // A long rollout can be cancelled.
  await attempt('cancel', async () => {
    await page.evaluate(() => { location.hash = 'world=reacher&level=C&method=sap&steps=300'; });
    await settled(page, 'reacher', 'C');
    await page.click('#run');
    await page.waitForSelector('#cancel', { state: 'visible' });
    await page.click('#cancel');
    await page.waitForFunction(() => !document.getElementById('run').disabled, undefined, { timeout: 3000 });
    check((await page.textContent('#rollout-info')).startsWith('cancelled'), 'Cancel stops waiting for a long rollout');
  });

  // Defect 6: the layout at 1280x800 and 1024 px.
  await attempt('the frame above the fold', async () => {
    for (const world of served.filter((w) => w === 'platformer' || w === 'nes')) {
      await page.evaluate((w) => { location.hash = `world=${w}`; }, world);
      await page.waitForFunction((w) => ui.world.name === w && ui.map && ui.detail, world);
      await page.evaluate(() => window.scrollTo(0, 0));
      const box = await page.locator('#view').boundingBox();
      check(box.y + box.height <= 800, `at 1280x800 the whole ${world} frame is in view (${Math.round(box.y)} to ${Math.round(box.y + box.height)} px)`);
    }
    const camera = await page.evaluate(() => {
      const label = document.getElementById('camera-label');
      const before = label.getBoundingClientRect().height;
      document.getElementById('camera-value').textContent = '1234';
      return [before, label.getBoundingClientRect().height];
    });
    check(camera[0] === camera[1], `a 4-digit camera value does not wrap its control (${camera})`);
  });
  await attempt('compare at 1024 px', async () => {
    await page.setViewportSize({ width: 1024, height: 768 });
    await rollout('world=gridworld&level=train&model=sap&model2=sap-nospatial&method=sap&method2=random&steps=20');
    await page.evaluate(() => goToStep(5));
    await page.check('#step-scores');
    await page.waitForFunction(() => ui.map && ui.map.step === 5 && ui.map2);
    await page.waitForFunction(() => !document.getElementById('compare').hidden);
    const s = await page.evaluate(() => {
      const frame = document.getElementById('view').getBoundingClientRect();
      const aside = document.querySelector('aside').getBoundingClientRect();
      const plot = document.getElementById('plot');
      return { asideTop: Math.round(aside.top), frameBottom: Math.round(frame.bottom), beside: aside.left >= frame.right - 1,
        plot: [plot.width, Math.round(plot.getBoundingClientRect().width)] };
    });
    check(s.beside && s.asideTop < s.frameBottom, `with Compare at 1024 px the panel stays beside the frame (${JSON.stringify(s)})`);
    check(Math.abs(s.plot[0] - s.plot[1]) <= 1, `the per-step plot is drawn at the width it is shown (${s.plot})`);
    await page.setViewportSize({ width: 1280, height: 800 });
  });

  // View (b): the gridworld's hidden rewards beside SAP's learned ones.
  await attempt('truth beside the scores', async () => {
    await page.evaluate(() => { location.hash = 'world=gridworld&level=test-1&model=sap'; });
    await settled(page, 'gridworld', 'test-1');
    await page.waitForFunction(() => ui.truth && ui.truth.level === 'test-1');
    const s = await page.evaluate(async () => {
      const api = await (await fetch('/api/scores/truth?world=gridworld&level=test-1&model=sap')).json();
      const card = ui.models.find((m) => m.world === 'gridworld' && m.kind === 'network' && m.name === 'sap').card;
      return { api, text: document.getElementById('truth-text').textContent, visible: !document.getElementById('truth-panel').hidden,
        trained: card.measured.category_spearman_train };
    });
    const rho = s.api.spearman;
    check(s.visible && s.text.includes(rho.toFixed(3)) && s.api.hidden.length === s.api.learned.length && Math.abs(rho - s.trained) < 1e-9,
      `the gridworld shows its hidden rewards beside SAP's (Spearman ${rho.toFixed(3)}, the training run's ${s.trained})`);
  });
  await attempt('view (c): imagination against the real path', async () => {
    await rollout('world=platformer&level=mario-2-1&method=sap&steps=40&seed=3');
    const s = await page.evaluate(() => {
      const r = ui.rollout;
      const strip = ui.plot.find((st) => st.key === 'imagined');
      // The first step whose executed action was the chosen plan's first, from the API's numbers.
      const t = r.steps.findIndex((st) => st.decision && st.decision.candidates[0].actions[0] === st.action);
      const c = r.steps[t].decision.candidates[0];
      const next = r.steps[t + 1] || { x: r.end[0], y: r.end[1] };
      return { t, plotted: strip && strip.v[t], want: Math.hypot(c.path[0][0] - next.x, c.path[0][1] - next.y) };
    });
    check(s.t >= 0 && Math.abs(s.plotted - s.want) < 1e-9,
      `the plot's imagination error at step ${s.t} is the chosen plan's imagined position minus the real one (${s.plotted} vs ${s.want})`);
  });

  // View (a): which sub-regions each chosen action rested on, against the API's choices.
  await attempt('view (a): attribution over time', async () => {
    await rollout('world=platformer&level=mario-1-1&method=sap&steps=40&seed=2&attribution=1');
    await page.click('#play');
    const s = await page.evaluate(() => {
      const r = ui.rollout;
      const strip = ui.plot.find((st) => st.key === 'attribution');
      const want = r.steps.map((st) => st.decision.attribution.map((alt) => alt !== st.action));
      const t = want.findIndex((g) => g.some(Boolean));
      return { steps: r.steps.length, every: r.steps.every((st) => st.decision.attribution.length === 8 && st.decision.regions.length === 8),
        same: strip && JSON.stringify(strip.grid) === JSON.stringify(want), t, k: t >= 0 ? want[t].indexOf(true) : -1 };
    });
    check(s.every && s.same, `every decision carries 8 drop-one choices and the strip draws the API's (${JSON.stringify(s)})`);
    check(s.t >= 0, `some step's action rests on a sub-region (${JSON.stringify(s)})`);
    if (s.t >= 0) {
      await page.evaluate((t) => goToStep(t), s.t);
      const f = await page.evaluate(([t, k]) => {
        const d = ui.rollout.steps[t].decision;
        const vr = viewRect(ui.rollout.steps[t]);
        const [x, y, , h] = d.regions[k];
        const px = document.getElementById('view').getContext('2d')
          .getImageData(Math.round((x - vr.x) * ui.scale), Math.round((y - vr.y + h / 2) * ui.scale), 1, 1).data;
        return { text: document.getElementById('time-value').textContent, px: Array.from(px) };
      }, [s.t, s.k]);
      check(f.text.includes(`${s.k + 1} (without it:`),
        `the step names the region its action rested on (${f.text})`);
      check(f.px[0] > 180 && f.px[1] < 90 && f.px[2] > 90, `that region is outlined on the frame (${f.px})`);
      if (shots) await page.screenshot({ path: `${shots}/attribution.png` });
    }
    const refused = await page.evaluate(async () => {
      const r = await fetch('/api/rollouts', { method: 'POST', headers: { 'content-type': 'application/json' },
        body: JSON.stringify({ world: 'gridworld', level: 'train', method: 'sap', attribution: true }) });
      return [r.status, (await r.json()).message];
    });
    check(refused[0] === 422 && refused[1].includes('sub-region'), `a world without sub-regions refuses attribution (${refused})`);
  });

  // View (d): the death probe's labels on the greedy map.
  await attempt("view (d): where the greedy map's action dies", async () => {
    await page.evaluate(() => { location.hash = 'world=platformer&level=mario-1-1&layer=greedy&camera=2560&deaths=1'; });
    await page.waitForFunction(() => ui.map && ui.map.level === 'mario-1-1' && ui.deaths && ui.deaths.camera === ui.map.camera);
    const s = await page.evaluate(async () => {
      const m = ui.map;
      const api = await (await fetch('/api/scores/deaths', { method: 'POST', headers: { 'content-type': 'application/json' },
        body: JSON.stringify({ world: 'platformer', level: 'mario-1-1', model: 'sap', camera: m.camera }) })).json();
      const i = api.labels.indexOf(1);
      let px = [];
      if (i >= 0) {
        const [cx, cy] = mapToCanvas(i % m.width + 0.5, Math.floor(i / m.width) + 0.5);
        px = Array.from(document.getElementById('view').getContext('2d').getImageData(Math.round(cx), Math.round(cy), 1, 1).data);
      }
      return { same: JSON.stringify(api.labels) === JSON.stringify(Array.from(ui.deaths.labels)), counts: api.counts, i, px,
        legend: document.getElementById('deaths-summary')?.textContent || '', shown: !document.getElementById('deaths-label').hidden };
    });
    check(s.shown && s.same, `the page draws the API's death labels (${JSON.stringify(s.counts)})`);
    check(s.i >= 0 && s.px[0] > 150 && s.px[1] < 70 && s.px[2] < 70, `a place where the map's action dies is red (${s.i}: ${s.px})`);
    const n = s.counts[0] + s.counts[1] + s.counts[2];
    check(s.legend.includes(`${(100 * s.counts[1] / n).toFixed(1)}%`), `the legend gives the share where it dies (${s.legend})`);
    if (shots) await page.screenshot({ path: `${shots}/deaths.png` });
    await page.evaluate(() => { location.hash = 'world=gridworld&level=train&layer=greedy'; });
    await settled(page, 'gridworld', 'train');
    check(await page.locator('#deaths-label').isHidden(), 'a world without death labels does not offer them');
  });

  // The smaller defects.
  await attempt('link values out of range', async () => {
    await page.evaluate(() => { location.hash = 'world=platformer&level=mario-1-1&steps=-5&seed=-1'; });
    await settled(page, 'platformer', 'mario-1-1');
    const s = await page.evaluate(() => ({ note: document.getElementById('link-note').textContent,
      steps: document.getElementById('steps').value, seed: document.getElementById('seed').value }));
    check(s.note.includes('steps=-5') && s.note.includes('seed=-1') && +s.steps > 0 && s.seed === '0',
      `a link's negative steps and seed are named and replaced (${JSON.stringify(s)})`);
    const api = await page.evaluate(async () => (await (await fetch('/api/rollouts', { method: 'POST',
      headers: { 'content-type': 'application/json' }, body: JSON.stringify({ world: 'platformer', level: 'mario-1-1', method: 'explore', seed: -1 }) })).json()).message);
    check(api.startsWith('`seed`:') && api.includes('whole number >= 0'), `the API names the field of a negative seed (${api})`);
  });

  await attempt('placeholders', async () => {
    const fits = await page.evaluate(() => ['samples', 'horizon'].map((id) => {
      const el = document.getElementById(id);
      const ctx = document.createElement('canvas').getContext('2d');
      ctx.font = getComputedStyle(el).font;
      return ctx.measureText(el.placeholder).width <= el.clientWidth - 4;
    }));
    check(fits.every(Boolean), `the Samples and Horizon placeholders fit their boxes (${fits})`);
  });

  await attempt('the upload name', async () => {
    await page.click('#upload-panel summary');
    await page.fill('#up-name', 'my castle');
    await page.setInputFiles('#up-file', { name: 'other-name.txt', mimeType: 'text/plain', buffer: Buffer.from('----\n----\n') });
    await page.waitForFunction(() => document.getElementById('up-text').value.length > 0);
    const kept = await page.inputValue('#up-name');
    await page.selectOption('#world', 'gridworld');
    await page.waitForFunction(() => ui.world.name === 'gridworld' && ui.map);
    const there = await page.inputValue('#up-name');
    check(kept === 'my castle' && there === 'my level', `a typed name survives choosing a file (${kept}) and stays in its world (${there})`);
  });

  await attempt('Delete asks first', async () => {
    const layout = await page.evaluate(async () => (await (await fetch('/api/levels/train?world=gridworld')).json()).rows.join('\n'));
    const up = await page.evaluate(async (text) => (await (await fetch('/api/levels', { method: 'POST',
      headers: { 'content-type': 'application/json' }, body: JSON.stringify({ world: 'gridworld', name: 'to keep', text: text.replace('.', '0') }) })).json()).id, layout);
    await page.evaluate((id) => { location.hash = `world=gridworld&level=${id}`; }, up);
    await settled(page, 'gridworld', up);
    let asked = '';
    page.once('dialog', (d) => { asked = d.message(); d.dismiss(); });
    await page.click('#up-delete');
    await page.waitForTimeout(500);
    const still = await page.evaluate(async (id) => (await fetch(`/api/levels/${id}?world=gridworld`)).status, up);
    check(asked.includes('to keep') && still === 200, `Delete asks before deleting, and a No keeps the level (${asked}, ${still})`);
  });

  await attempt('Escape', async () => {
    await page.evaluate(() => { location.hash = 'world=platformer&level=mario-1-1&layer=1'; });
    await settled(page, 'platformer', 'mario-1-1');
    const box = await page.locator('#view').boundingBox();
    await page.mouse.move(box.x + box.width / 2, box.y + box.height / 2);
    await page.waitForFunction(() => !document.getElementById('tooltip').hidden);
    await page.keyboard.press('Escape');
    check(await page.locator('#tooltip').isHidden(), 'Escape closes the tooltip');
  });

  check(errors.length === 0, `no page errors (${errors.join('; ')})`);
} finally {
  await browser.close();
}
finish();
