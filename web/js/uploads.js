// Uploads: a layout sent to the server, its problems shown in place; an upload deleted.
import { api } from './api.js';
import { loadLevels, selectLevel } from './scores.js';
import { $, MAX_PROBLEMS_SHOWN, ui, view } from './state.js';

export async function upload() {
  const list = $('up-errors');
  list.innerHTML = '';
  try {
    const s = await api('/api/levels', { world: ui.world.name, name: $('up-name').value, text: $('up-text').value });
    await loadLevels(s.id);
    const li = document.createElement('li');
    li.className = 'ok';
    li.textContent = `uploaded as ${s.id} (${s.width}×${s.height} tiles)`;
    list.appendChild(li);
    await selectLevel();
  } catch (e) {
    const problems = (e.body && e.body.problems) || [];
    if (!problems.length) {
      const li = document.createElement('li');
      li.textContent = e.message;
      list.appendChild(li);
    }
    // The first few, then how many more: a long list hides the first, which matters most.
    for (const p of problems.slice(0, MAX_PROBLEMS_SHOWN)) {
      const li = document.createElement('li');
      li.textContent = p.field ? `${p.field}: ${p.message}` : `line ${p.line}, column ${p.col}: ${p.message}`;
      list.appendChild(li);
    }
    if (problems.length > MAX_PROBLEMS_SHOWN) {
      const li = document.createElement('li');
      li.textContent = `… and ${problems.length - MAX_PROBLEMS_SHOWN} more`;
      list.appendChild(li);
    }
  }
}

// The current level, if it is an upload, deleted (its stored text too).
export async function deleteUpload() {
  const id = view.level;
  const name = $('level').selectedOptions[0]?.textContent || id;
  if (!window.confirm(`Delete the upload "${name}" from the server? Links to it stop working.`)) return;
  const list = $('up-errors');
  list.innerHTML = '';
  const li = document.createElement('li');
  try {
    await api(`/api/levels/${encodeURIComponent(id)}?world=${ui.world.name}`, undefined, 'DELETE');
    li.className = 'ok';
    li.textContent = `deleted ${id}`;
    await loadLevels();
    $('level').dispatchEvent(new Event('change'));
  } catch (e) {
    li.textContent = e.message;
  }
  list.appendChild(li);
}
