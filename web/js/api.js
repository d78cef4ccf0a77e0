// The JSON API: one call, its errors as exceptions, score maps unpacked, images loaded.

export async function api(path, body, method, signal) {
  const opts = body === undefined ? { method: method || 'GET' } :
    { method: 'POST', headers: { 'content-type': 'application/json' }, body: JSON.stringify(body) };
  const r = await fetch(path, { ...opts, signal });
  if (r.status === 204) return null;
  const data = await r.json();
  if (!r.ok) {
    const e = new Error(data.message || r.statusText);
    e.body = data;
    throw e;
  }
  return data;
}

// A score map, asked for packed (a quarter of the bytes of floats), with its
// scores decoded: NaN where the agent cannot be.
export async function scoreMap(body) {
  const map = await api('/api/scores/heatmap', { ...body, encoding: 'q16' });
  // Plain loops: typed-array `from` with a mapping function is several times slower here.
  const bin = atob(map.packed.data);
  const { offset, scale } = map.packed;
  const scores = new Float32Array(bin.length >> 1);
  for (let i = 0; i < scores.length; i++) {
    const code = bin.charCodeAt(2 * i) | (bin.charCodeAt(2 * i + 1) << 8);
    scores[i] = code === 65535 ? NaN : offset + scale * code;
  }
  map.scores = scores;
  map.resolution = scale;
  delete map.packed;
  return map;
}

export function loadImage(src) {
  return new Promise((ok, fail) => {
    const img = new Image();
    img.onload = () => ok(img);
    img.onerror = () => fail(new Error('a picture failed to load'));
    img.src = src;
  });
}
