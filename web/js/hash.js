// The view in the URL: written on every change, followed on `hashchange` and Back/Forward.
import { $, currentStep, offered, put, ui, view } from './state.js';

export function readHash() {
  const p = new URLSearchParams(location.hash.slice(1));
  return Object.fromEntries(p.entries());
}
// Every control a view depends on; `run` and `t` restore a rollout and its step.
export const HASH_KEYS = ['model', 'model2', 'layer', 'scale', 'scale-lo', 'scale-hi', 'camera', 'slice', 'opacity', 'object',
  'method', 'method2', 'seed', 'steps', 'samples', 'horizon', 'speed'];
export function writeHash() {
  const p = new URLSearchParams({ world: ui.world.name, level: view.level });
  for (const k of HASH_KEYS) {
    if (k === 'slice' && !ui.world.slice) continue;
    if (view[k] !== '') p.set(k, view[k]);
  }
  if (ui.placed) p.set('agent', ui.placed.join(','));
  if (currentStep()) {
    p.set('run', '1');
    p.set('t', view.time);
    if (view['step-scores']) p.set('stepscores', '1');
  }
  for (const k of ['deaths', 'attribution']) if (offered(k) && view[k]) p.set(k, '1');
  // A new world, level, layer or rollout is a step Back returns from; other controls refine the step.
  const place = (q) => ['world', 'level', 'layer', 'run'].map((k) => q.get(k)).join('|');
  const step = place(new URLSearchParams(ui.hash)) !== place(p);
  ui.hash = p.toString();
  if (step && ui.hashed) history.pushState(null, '', '#' + ui.hash);
  else history.replaceState(null, '', '#' + ui.hash);
  ui.hashed = true;
}

// The paper's Fig. 3c: greedy actions on 5-1, the real game's where it is served.
export function fig3cLink() {
  const nes = ui.worlds.some((w) => w.name === 'nes');
  const fig = nes ? { world: 'nes', level: 'smb-5-1' } : { world: 'platformer', level: 'mario-5-1' };
  $('fig3c').href = '#' + new URLSearchParams({ ...fig, layer: 'greedy' });
  $('fig3c').title = nes ? "SAP's greedy action at every position of the real 5-1's first screen"
    : "SAP's greedy action at every position of VGLC 5-1 (the real game's needs its ROM)";
}

// The rollout fields a link (or a person) can set, checked against their inputs'
// bounds; an out-of-range value is named and replaced by its default.
export const BOUNDED = { seed: '0', steps: '300', samples: '', horizon: '' };
export function rangeProblems() {
  const bad = [];
  for (const [k, fallback] of Object.entries(BOUNDED)) {
    const el = $(k);
    if (view[k] === '') continue;
    const v = Number(view[k]);
    const lo = el.min === '' ? -Infinity : +el.min;
    const hi = el.max === '' ? Infinity : +el.max;
    if (!Number.isInteger(v) || v < lo || v > hi) {
      bad.push(`${k}=${view[k]} (a whole number from ${el.min || '-∞'} to ${el.max || '∞'})`);
      put(k, k === 'steps' ? String(Math.min(300, ui.world.episode_steps)) : fallback);
    }
  }
  return bad;
}
