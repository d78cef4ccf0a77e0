// The page's state (`ui`, mirrored in the URL by `hash.js`), its constants, and small DOM helpers.

// Canvas pixels per picture pixel: 3, or fewer for a wide frame (the reacher's side view).
export const MAX_SCALE = 3;
export const MAX_VIEW_WIDTH = 960;
// Viridis stops (perceptually uniform, colour-blind safe), low to high.
export const VIRIDIS = [[68, 1, 84], [72, 40, 120], [62, 74, 137], [49, 104, 142], [38, 130, 142],
  [31, 158, 137], [53, 183, 121], [110, 206, 88], [181, 222, 43], [253, 231, 37]];
// Okabe-Ito colours for actions (colour-blind safe; the reacher has eight).
// The eighth (the reacher's) is Tol's wine, not black: the arrows are black.
export const ACTION_COLOURS = ['#999999', '#0072B2', '#E69F00', '#009E73', '#CC79A7', '#56B4E9', '#F0E442', '#882255'];
// A rollout's drawing: the trail so far, the chosen plan, the other candidates, the compared method.
export const TRAIL = 'rgba(213,94,0,.7)';
export const CHOSEN = '#ffff00';
export const CANDIDATE = 'rgba(255,255,255,.55)';
export const COMPARED = '#56B4E9';
// Where the agent really went along the chosen plan (the dynamics' imagination is CHOSEN).
export const REAL = '#ffffff';
// A sub-region the chosen action rested on (attribution).
export const DECIDING = '#e7298a';

// What each method is, in a line (a name's `-perfect` and `-hN` are added below).
export const METHOD_TEXT = {
  sap: 'SAP: MPC maximising the learned per-region scores, with the learned dynamics',
  'sap-nospatial': 'SAP without the spatial decomposition: one score per action for the whole view',
  mbhp: 'MBHP: the same MPC maximising a hand-written prior (distance travelled, or towards the goal)',
  rudder: 'RUDDER: MPC on the per-step rewards its LSTM redistributes from the return',
  bc: 'behaviour cloning of the exploration data',
  'bc-privileged': 'privileged behaviour cloning: of near-optimal trajectories (MPC with the engine and the true reward)',
  explore: 'the exploration policy that collected the training data',
  random: 'uniformly random actions',
  oracle: 'MPC with the true reward itself, through the world\'s own dynamics (an upper bound)',
};
export function describeMethod(name) {
  if (!name) return '';
  let rest = name;
  const extra = [];
  const h = rest.match(/-h(\d+)$/);
  if (h) { rest = rest.slice(0, h.index); extra.push(`horizon ${h[1]}`); }
  if (rest.endsWith('-perfect')) { rest = rest.slice(0, -8); extra.push("with the world's own dynamics instead of the learned model"); }
  const base = METHOD_TEXT[rest] || rest;
  return extra.length ? `${base}; ${extra.join(', ')}` : base;
}

// The difference map's diverging palette (colour-blind safe): blue below zero, orange above.
export const DIVERGING = [[33, 102, 172], [247, 247, 247], [230, 97, 1]];

// What a score is, under the colour bar.
export const SCORE_TEXT = 'A score is the scorer\'s share of the terminal reward for taking that action with the agent at that ' +
  'position (summed over the sub-regions of its view), in the units of the terminal reward it was fitted to; higher is ' +
  'better and its sign is its direction. The colour bar spans this frame\'s range for the action shown, or a range you fix.';

// Problems of a refused upload listed on the page.
export const MAX_PROBLEMS_SHOWN = 5;

// A score map's greedy action where the agent cannot be.
export const NO_ACTION = 255;

export const $ = (id) => document.getElementById(id);
export const ui = {
  world: null, worlds: [], unavailable: [], models: [], levels: [], detail: null, levelImg: null, map: null, rollout: null, rollout2: null,
  // A rollout's own picture of the level (the real game has no other), drawn while it plays.
  rolloutImg: null,
  // A Mario rollout's observations, one frame per state (a sheet of `observations.columns` a row).
  obsImg: null,
  placed: null, regions: null, timer: null, scale: MAX_SCALE,
  // Bumped by every world, level or score request: an answer to an older one is dropped.
  gen: 0,
  // A URL's camera and rollout step, applied once the level's range is known.
  wanted: {},
  // The compared score model's map of the same frame, and the difference.
  map2: null,
  // The per-step plot's series (for the page and its tests).
  plot: null,
  // A loaded evaluation report and where its rows were drawn.
  report: null, reportDrawn: [],
  // The hash this page last wrote (a different one is a link to follow).
  hash: '', hashed: false,
  // Each world and score model's colour scale, and whose the controls show (`keepScale`).
  scales: {}, scaleKey: null,
  // Loaded rollout step screens, by `id/step` (the newest rollout's).
  screens: new Map(),
  // The upload form: whether its name was typed, and for which world.
  nameTyped: false, uploadWorld: null,
  // The death probe's labels of the greedy map shown (`/api/scores/deaths`).
  deaths: null,
};

// Playback speeds: milliseconds per step.
export const SPEEDS = { '0.5': 120, '1': 60, '2': 30, '4': 15 };

// Piecewise-linear colour between evenly spaced stops, t in [0, 1].
export function ramp(stops, t) {
  const x = Math.min(1, Math.max(0, t)) * (stops.length - 1);
  const i = Math.min(stops.length - 2, Math.floor(x));
  const f = x - i;
  return stops[i].map((v, k) => Math.round(v + f * (stops[i + 1][k] - v)));
}
export const viridis = (t) => ramp(VIRIDIS, t);

export function status(text) { $('status').textContent = text; }
// What a followed link asked for and could not have; stays until the next link.
export function note(text) { $('link-note').textContent = text; $('link-note').hidden = !text; }

export function option(sel, value, text) {
  const o = document.createElement('option');
  o.value = value;
  o.textContent = text;
  sel.appendChild(o);
}

export const diverging = (t) => ramp(DIVERGING, t);

export function hexRgb(h) {
  return [1, 3, 5].map((i) => parseInt(h.slice(i, i + 2), 16));
}

// Three significant digits: the reacher's scores are thousandths, the platformer's hundreds.
export function score(v) {
  if (v === 0 || !Number.isFinite(v)) return String(v);
  return Math.abs(v) >= 1000 ? v.toFixed(0) : v.toPrecision(3);
}

export function fill(sel, values, keep) {
  sel.innerHTML = '';
  for (const [v, t] of keep || []) option(sel, v, t);
  for (const [v, t] of values) option(sel, v, t);
  if (sel.id in view) pull(sel.id);
}

// The view: every control's value, by the control's id. The page reads its
// controls here and writes them through `put`; `hash.js` writes the URL
// from it and a followed link back into it. Each control's own rules (a
// range's bounds, a select's options) decide the value kept.
export const VIEW_CONTROLS = ['world', 'level', 'model', 'model2', 'layer', 'scale', 'scale-lo', 'scale-hi', 'opacity',
  'camera', 'slice', 'object', 'method', 'method2', 'seed', 'steps', 'samples', 'horizon', 'speed', 'time', 'step-scores',
  'deaths', 'attribution'];
export const view = {};
// Control `id`'s value into the view (after a person or the page changed it).
export function pull(id) {
  const el = $(id);
  view[id] = el.type === 'checkbox' ? el.checked : el.value;
}
// Sets control `id` and the view.
export function put(id, value) {
  const el = $(id);
  if (el.type === 'checkbox') el.checked = !!value;
  else el.value = value;
  pull(id);
}
// Keeps the view in step with the controls: before any other listener, so
// every handler reads the value just chosen.
export function watchControls() {
  for (const id of VIEW_CONTROLS) {
    pull(id);
    for (const ev of ['input', 'change']) $(id).addEventListener(ev, () => pull(id));
  }
}

export function currentStep() {
  if (!ui.rollout || $('scrub').hidden) return null;
  return ui.rollout.steps[Math.min(+view.time, ui.rollout.steps.length - 1)];
}

// Whether the map in hand is the one the view shows: the level frame's when
// no rollout plays, the step's own when its scores are asked for.
export function mapShown() {
  const m = ui.map;
  if (!m) return false;
  if (!currentStep()) return m.step === undefined;
  return view['step-scores'] && m.step === +view.time;
}

// The death labels of the still map shown, when asked for on the greedy layer.
export function deathsWanted() {
  const m = ui.map;
  return offered('deaths') && view.deaths && view.layer === 'greedy' && m && m.step === undefined;
}

export function deathsFit(d, m) {
  return d && m && d.level === m.level && d.model === m.model && d.camera === m.camera && m.step === undefined;
}

// Whether this world serves the view `name` (its toggle is shown).
export function offered(name) { return !!ui.world && ui.world.views.includes(name); }
