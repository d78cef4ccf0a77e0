// The mouse and the keyboard on the frame: the tooltip, the keyboard cursor.
import { frameRect, mapRect, mapToCanvas } from './draw.js';
import { placeAgent } from './scores.js';
import { $, NO_ACTION, mapShown, ui, view } from './state.js';

// The map position under the mouse, or null outside the map.
export function toObs(ev) {
  const c = $('view');
  const rect = c.getBoundingClientRect();
  if (!ui.map) return null;
  const [mx, my, mw, mh] = mapRect(frameRect());
  const cx = (ev.clientX - rect.left) / rect.width * c.width;
  const cy = (ev.clientY - rect.top) / rect.height * c.height;
  const x = Math.floor((cx - mx) / mw * ui.map.width);
  const y = Math.floor((cy - my) / mh * ui.map.height);
  if (x < 0 || y < 0 || x >= ui.map.width || y >= ui.map.height) return null;
  return [x, y];
}

export function hover(ev) {
  const at = mapShown() && toObs(ev);
  if (!at) { $('tooltip').hidden = true; return; }
  showTip(at[0], at[1], ev.offsetX, ev.offsetY);
}

// The tooltip of map cell (x, y), near (left, top) in CSS pixels of the view.
export function showTip(x, y, left, top) {
  const tip = $('tooltip');
  const m = ui.map;
  const n = m.action_names.length;
  const i = y * m.width + x;
  const best = m.greedy[i];
  if (best === NO_ACTION) {
    tip.textContent = `(${x}, ${y})  inside a solid: the agent cannot be here`;
    tip.dataset.value = '';
    tip.hidden = false;
    tip.style.left = `${left + 14}px`;
    tip.style.top = `${top + 14}px`;
    return;
  }
  const layer = view.layer;
  const a = layer === 'greedy' ? best : +layer;
  const value = m.scores[i * n + a];
  let text = `(${x}, ${y})  ${m.action_names[a]}: ${value.toFixed(4)}\nbest: ${m.action_names[best]}`;
  const m2 = ui.map2 && ui.map2.step === m.step ? ui.map2 : null;
  if (m2) {
    const v2 = m2.scores[i * n + a];
    text += `\n${m2.model}: ${v2.toFixed(4)}, best ${m.action_names[m2.greedy[i]]}\ndifference: ${(value - v2).toFixed(4)}`;
  }
  tip.textContent = text;
  // Exact, for what reads the page: the packed map's value, good to `resolution / 2`.
  tip.dataset.value = String(value);
  tip.dataset.resolution = String(m.resolution || 0);
  tip.dataset.x = x;
  tip.dataset.y = y;
  tip.hidden = false;
  tip.style.left = `${left + 14}px`;
  tip.style.top = `${top + 14}px`;
}

// The frame by keyboard: arrows move a cursor over the map (with Shift, ten
// cells), Enter or Space places the agent there.
export function keyboard(ev) {
  const m = ui.map;
  if (!mapShown()) return;
  if ((ev.key === 'Enter' || ev.key === ' ') && ui.cursor) {
    ev.preventDefault();
    placeAgent(...ui.cursor);
    return;
  }
  const d = { ArrowLeft: [-1, 0], ArrowRight: [1, 0], ArrowUp: [0, -1], ArrowDown: [0, 1] }[ev.key];
  if (!d) return;
  ev.preventDefault();
  const k = ev.shiftKey ? 10 : 1;
  const [x0, y0] = ui.cursor || [Math.floor(m.width / 2), Math.floor(m.height / 2)];
  const clamp = (v, n) => Math.max(0, Math.min(n - 1, v));
  ui.cursor = [clamp(x0 + d[0] * k, m.width), clamp(y0 + d[1] * k, m.height)];
  const c = $('view');
  const css = c.getBoundingClientRect().width / c.width;
  const [cx, cy] = mapToCanvas(ui.cursor[0] + 0.5, ui.cursor[1] + 0.5);
  showTip(ui.cursor[0], ui.cursor[1], cx * css, cy * css);
}
