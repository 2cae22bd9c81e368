// roep's page: no build step, no library; everything the server sends arrives over one
// EventSource and a handful of JSON calls. Text from the server is set with textContent; only
// the server's own SVG drawings are set as markup.
'use strict';

const $ = (id) => document.getElementById(id);
const roep = (window.roep = {
  ready: false,
  lastSeq: 0,
  episode: null,
  eval: null,
  // For each live view, milliseconds from the server publishing it to its event arriving, its
  // PNG being in the page, and its being drawn on the camera's canvas.
  viewTimings: [],
  // Each view of the current episode once decoded: a blob URL (thumbnails) and a bitmap.
  views: {},
  shownView: -1,
  trace: null,
  traceStep: 0,
});

async function api(path, opts) {
  const r = await fetch(path, opts);
  let body = null;
  try { body = await r.json(); } catch (_) { /* not JSON: the status says it */ }
  if (!r.ok) throw new Error((body && body.error) || `${r.status} ${r.statusText}`);
  return body;
}

function post(path, body) {
  return api(path, { method: 'POST', headers: { 'content-type': 'application/json' }, body: JSON.stringify(body || {}) });
}

function say(text, kind) {
  $('message-text').textContent = text;
  $('message').className = kind || '';
  $('message').hidden = false;
}

function unsay() { $('message').hidden = true; }

function el(tag, props, ...children) {
  const e = document.createElement(tag);
  Object.assign(e, props || {});
  for (const c of children) e.append(c);
  return e;
}

// An answer is true or false, or a count.
const yesNo = (b) => (typeof b === 'number' ? String(b) : b ? 'yes' : 'no');

// --- tabs ------------------------------------------------------------------------------
function showTab(name) {
  for (const b of document.querySelectorAll('nav button')) b.classList.toggle('active', b.dataset.tab === name);
  for (const t of document.querySelectorAll('.tab')) t.hidden = t.id !== `tab-${name}`;
  if (name === 'traces') refreshTraceFiles();
}

// --- options and the scene ------------------------------------------------------------
function fill(select, names, chosen) {
  select.replaceChildren(...names.map((n) => el('option', { value: n, textContent: n })));
  if (names.includes(chosen)) select.value = chosen;
}

let questionEdited = false;

function sceneRef() {
  const s = $('scenario').value;
  if (s) return { scenario: s };
  return { seed: Number($('seed').value) || 0, level: $('level').value, index: Number($('index').value) || 0 };
}

async function loadScene(ref) {
  ref = ref || sceneRef();
  $('generated').hidden = !!ref.scenario;
  const q = new URLSearchParams();
  for (const [k, v] of Object.entries(ref)) q.set(k, v);
  try {
    const info = await api(`/api/scene?${q}`);
    unsay();
    if (!roep.episode || roep.episode.status !== 'running') $('topdown').innerHTML = info.topdown;
    $('question').placeholder = info.question;
    if (!questionEdited) $('question').value = info.question;
    return info;
  } catch (e) {
    say(`Scene: ${e.message}`);
    return null;
  }
}

function choice() {
  return {
    policy: $('policy').value,
    backend: $('backend').value,
    chain: $('chain').value,
    detector: $('detector').value,
    motion: $('motion').value,
  };
}

async function ask(ev) {
  if (ev) ev.preventDefault();
  try {
    await post('/api/ask', { scene: sceneRef(), question: $('question').value, choice: choice() });
    unsay();
  } catch (e) {
    say(e.message);
  }
}

// --- the live episode ------------------------------------------------------------------
function colour(label) {
  let h = 0;
  for (const c of label) h = (h * 31 + c.charCodeAt(0)) % 360;
  return `hsl(${h} 90% 55%)`;
}

function drawBoxes(svg, detections, size) {
  svg.setAttribute('viewBox', `0 0 ${size[0]} ${size[1]}`);
  const ns = 'http://www.w3.org/2000/svg';
  svg.replaceChildren();
  for (const d of detections || []) {
    if (!d.bbox) continue;
    const c = colour(d.label);
    const r = document.createElementNS(ns, 'rect');
    r.setAttribute('x', d.bbox.x0); r.setAttribute('y', d.bbox.y0);
    r.setAttribute('width', Math.max(0, d.bbox.x1 - d.bbox.x0)); r.setAttribute('height', Math.max(0, d.bbox.y1 - d.bbox.y0));
    r.setAttribute('stroke', c);
    const t = document.createElementNS(ns, 'text');
    t.setAttribute('x', d.bbox.x0 + 1); t.setAttribute('y', Math.max(8, d.bbox.y0 - 2)); t.setAttribute('fill', c);
    t.textContent = `${d.label} ${d.score.toFixed(2)}`;
    svg.append(r, t);
  }
}

function describe(detections) {
  const names = (detections || []).map((d) => d.label);
  return names.length ? names.join(', ') : 'nothing';
}

// A view's PNG decoded once: a bitmap to draw and a blob URL for its thumbnail.
async function decoded(blob) {
  return { url: URL.createObjectURL(blob), bitmap: await createImageBitmap(blob) };
}

// Fetches a kept view (a tab that joined mid-episode, the benchmark).
async function fetchView(url, marks) {
  const r = await fetch(url);
  if (!r.ok) throw new Error(`view: ${r.status}`);
  const blob = await r.blob();
  if (marks) marks.bytes = Date.now();
  return decoded(blob);
}

// A view sent inside its event.
async function inlineView(png, marks) {
  const bytes = Uint8Array.from(atob(png), (c) => c.charCodeAt(0));
  marks.bytes = Date.now();
  return decoded(new Blob([bytes], { type: 'image/png' }));
}

async function receiveView(view, live, png) {
  if (!view.url) {
    showView(view);
    return;
  }
  try {
    const marks = { received: Date.now() };
    const v = png ? await inlineView(png, marks) : await fetchView(view.url, marks);
    roep.views[`${roep.episode && roep.episode.id}/${view.k}`] = v;
    // A later view may have arrived first; show the newest.
    if (view.k >= roep.shownView) showView(view);
    if (live) {
      // On the page: drawn into the camera's canvas (or a newer view was).
      const now = Date.now();
      roep.viewTimings.push({ inline: !!png, event: marks.received - view.sent_ms, bytes: marks.bytes - view.sent_ms, drawn: now - view.sent_ms });
    }
    renderThumbs();
  } catch (e) {
    say(`Loading view ${view.k}: ${e.message}`);
  }
}

function showView(view) {
  roep.shownView = view.k;
  const v = roep.episode && roep.views[`${roep.episode.id}/${view.k}`];
  const canvas = $('view');
  const g = canvas.getContext('2d');
  g.clearRect(0, 0, canvas.width, canvas.height);
  if (v) {
    canvas.width = v.bitmap.width;
    canvas.height = v.bitmap.height;
    g.drawImage(v.bitmap, 0, 0);
    canvas.dataset.k = String(view.k);
  } else {
    delete canvas.dataset.k;
  }
  canvas.setAttribute('aria-label', `the robot's view ${view.k} from pose ${view.pose}`);
  drawBoxes($('boxes'), view.detections, [canvas.width, canvas.height]);
  $('view-caption').textContent = `View ${view.k} from pose ${view.pose}: ${describe(view.detections)}${view.url ? '' : ' (nothing was rendered)'}`;
  renderThumbs();
}

function clearView(caption) {
  const canvas = $('view');
  canvas.getContext('2d').clearRect(0, 0, canvas.width, canvas.height);
  delete canvas.dataset.k;
  $('boxes').replaceChildren();
  $('view-caption').textContent = caption;
}

function renderThumbs() {
  const e = roep.episode;
  if (!e) { $('thumbs').replaceChildren(); return; }
  $('thumbs').replaceChildren(...e.views.map((v) => {
    const d = roep.views[`${e.id}/${v.k}`];
    const t = el('img', { alt: `view ${v.k}`, title: `view ${v.k}, pose ${v.pose}` });
    if (d) t.src = d.url;
    t.classList.toggle('current', v.k === roep.shownView);
    t.addEventListener('click', () => showView(v));
    return t;
  }));
}

function moveLine(m) {
  const a = m.accuracy;
  const how = a ? `, driven in ${m.seconds.toFixed(1)} s; arc ${a.arc_error_deg.toFixed(2)} deg, radius ${(100 * a.radius_error_m).toFixed(1)} cm, heading ${a.heading_error_deg.toFixed(2)} deg off` : '';
  return `robot: rotate_${m.direction.toLowerCase()} -> pose ${m.pose}${how}`;
}

function renderStory() {
  const e = roep.episode;
  if (!e) return;
  const items = e.steps.map((s, k) => {
    const v = e.views[k];
    const li = el('li');
    if (v) li.append(el('div', { className: 'obs', textContent: `Sees from pose ${v.pose}: ${describe(v.detections)}` }));
    li.append(el('div', { className: 'thought', textContent: s.reasoning }));
    const action = s.answer === null || s.answer === undefined ? s.action : `${s.action} => ${yesNo(s.answer)}`;
    li.append(el('div', { className: 'action', textContent: `Action: ${action}` }));
    if (e.moves[k]) li.append(el('div', { className: 'move', textContent: moveLine(e.moves[k]) }));
    return li;
  });
  $('steps').replaceChildren(...items);
  $('thinking').textContent = e.thinking || '';
  renderAnswer();
}

function renderAnswer() {
  const e = roep.episode;
  const box = $('answer');
  box.replaceChildren();
  if (!e) { box.dataset.answer = ''; box.dataset.status = ''; return; }
  box.dataset.status = e.status;
  if (e.status === 'running') {
    box.dataset.answer = '';
    box.append(`"${e.question}": looking (${e.choice.policy}, ${e.choice.detector}, ${e.choice.motion})`);
  } else if (e.status === 'failed') {
    box.dataset.answer = '';
    box.append(el('span', { className: 'failed', textContent: `Failed: ${e.error}` }));
  } else if (e.answer) {
    const a = e.answer;
    box.dataset.answer = yesNo(a.answer);
    box.append('Answer: ', el('span', { className: yesNo(a.answer), textContent: yesNo(a.answer) }));
    if (a.truth !== null && a.truth !== undefined) {
      box.append(' ', el('span', { className: a.correct ? 'correct' : 'wrong', textContent: `(${a.correct ? 'correct' : 'wrong'}; the truth is ${yesNo(a.truth)})` }));
    }
    const small = el('small', { textContent: `after ${a.moves} move(s): ${a.actions.join(' -> ')}${a.trace_file ? `; trace in ${a.trace_file}` : ''}` });
    box.append(small);
  }
}

function renderEpisode(state) {
  // Views of earlier episodes are let go.
  for (const [key, v] of Object.entries(roep.views)) {
    if (!state || !key.startsWith(`${state.id}/`)) {
      URL.revokeObjectURL(v.url);
      v.bitmap.close();
      delete roep.views[key];
    }
  }
  roep.episode = state;
  roep.shownView = -1;
  if (!state) return;
  $('ask').disabled = state.status === 'running';
  $('topdown').innerHTML = state.topdown;
  renderStory();
  const last = state.views[state.views.length - 1];
  for (const v of state.views) receiveView(v, false);
  if (last && !last.url) showView(last);
  if (!last) { clearView('Looking…'); renderThumbs(); }
}

function handle(ev) {
  if (ev.type === 'snapshot') {
    roep.lastSeq = ev.seq;
    renderEpisode(ev.episode);
    renderEval(ev.eval);
    return;
  }
  if (ev.seq <= roep.lastSeq) return;
  roep.lastSeq = ev.seq;
  const e = roep.episode;
  const mine = e && ev.episode === e.id;
  switch (ev.type) {
    case 'episode':
      renderEpisode(ev.state);
      break;
    case 'view':
      if (!mine) break;
      e.views.push(ev.view);
      $('topdown').innerHTML = ev.topdown;
      receiveView(ev.view, true, ev.png);
      renderStory();
      break;
    case 'thinking':
      if (mine) { e.thinking = ''; $('thinking').textContent = ''; }
      break;
    case 'token':
      if (mine) { e.thinking += ev.text; $('thinking').textContent = e.thinking; }
      break;
    case 'decision':
      if (mine) { e.steps.push(ev.step); e.thinking = ''; renderStory(); }
      break;
    case 'move':
      if (mine) { e.moves.push(ev.report); $('topdown').innerHTML = ev.topdown; renderStory(); }
      break;
    case 'answer':
      if (mine) { e.status = 'answered'; e.answer = ev.answer; $('ask').disabled = false; renderStory(); }
      break;
    case 'failed':
      if (mine) { e.status = 'failed'; e.error = ev.error; $('ask').disabled = false; renderStory(); say(`The episode failed: ${ev.error}`); }
      break;
    case 'eval':
      renderEval(ev.state);
      break;
    default:
      break;
  }
}

function connect() {
  const es = new EventSource('/api/events');
  es.onopen = () => { $('conn').textContent = 'live'; $('conn').className = 'conn live'; };
  es.onmessage = (m) => {
    try { handle(JSON.parse(m.data)); } catch (e) { console.error(e); }
  };
  // The browser reconnects by itself; the server answers with the whole state again.
  es.onerror = () => { $('conn').textContent = 'reconnecting…'; $('conn').className = 'conn'; };
  roep.events = es;
}

// Times `n` fetches and decodes of the latest view: what serving a kept view to a page costs.
roep.benchView = async function (n) {
  const e = roep.episode;
  const v = e && e.views.filter((x) => x.url).pop();
  if (!v) throw new Error('no view to fetch');
  const times = [];
  for (let i = 0; i < n; i++) {
    const t0 = performance.now();
    const d = await fetchView(v.url);
    times.push(performance.now() - t0);
    URL.revokeObjectURL(d.url);
    d.bitmap.close();
  }
  return times;
};

// --- the trace viewer ------------------------------------------------------------------
async function refreshTraceFiles() {
  try {
    const files = await api('/api/traces');
    const keep = $('trace-file').value;
    fill($('trace-file'), files.map((f) => f.name), keep);
    if (!files.length) $('trace-note').textContent = 'No traces files yet: run an evaluation with traces, or ask a question.';
  } catch (e) {
    say(`Traces: ${e.message}`);
  }
}

async function openTrace(name) {
  name = name || $('trace-file').value;
  if (!name) return;
  roep.trace = null;
  $('timeline').hidden = true;
  $('trace-note').textContent = `Opening ${name}…`;
  try {
    const l = await api(`/api/traces/${encodeURIComponent(name)}`);
    unsay();
    roep.traceFile = name;
    const opts = l.episodes.map((s) => el('option', {
      value: s.i,
      textContent: `#${s.i} ${s.label}: ${s.question} -> ${yesNo(s.answer)}${s.correct === null ? '' : s.correct ? ' (correct)' : ' (wrong)'}, ${s.moves} move(s), ${s.policy}`,
    }));
    $('trace-episode').replaceChildren(...opts);
    $('trace-number').max = l.total - 1;
    $('trace-note').textContent = `${name}: ${l.total} episode(s)${l.note ? `; ${l.note}` : ''}`;
    await openEpisode(0);
  } catch (e) {
    $('trace-note').textContent = `${name}: ${e.message}`;
    say(`Traces: ${e.message}`);
  }
}

async function openEpisode(i) {
  try {
    const d = await api(`/api/traces/${encodeURIComponent(roep.traceFile)}/${i}`);
    roep.trace = d;
    $('trace-episode').value = String(i);
    $('trace-number').value = i;
    $('step-buttons').replaceChildren(...d.steps.map((s, k) => {
      const b = el('button', { type: 'button', textContent: `${k + 1} ${s.action}`, title: `decision ${k + 1} at pose ${s.pose}` });
      b.addEventListener('click', () => showStep(k));
      return b;
    }));
    $('timeline').hidden = false;
    showStep(0);
  } catch (e) {
    say(`Traces: ${e.message}`);
  }
}

function showStep(k) {
  const d = roep.trace;
  if (!d || !d.steps.length) return;
  k = Math.max(0, Math.min(d.steps.length - 1, k));
  roep.traceStep = k;
  const s = d.steps[k];
  [...$('step-buttons').children].forEach((b, j) => b.classList.toggle('current', j === k));
  if (s.view_url) $('trace-view').src = s.view_url; else $('trace-view').removeAttribute('src');
  drawBoxes($('trace-boxes'), s.detections, [256, 256]);
  $('trace-view-note').textContent = `Pose ${s.pose}: ${describe(s.detections)}${s.view_note ? `. ${s.view_note}` : ''}`;
  $('trace-topdown').innerHTML = s.topdown;
  const box = $('trace-decision');
  box.dataset.step = String(k + 1);
  box.dataset.action = s.action;
  const action = s.answer === null || s.answer === undefined ? s.action : `${s.action} => ${yesNo(s.answer)}`;
  box.replaceChildren(
    el('div', { textContent: `Decision ${k + 1} of ${d.steps.length}, at pose ${s.pose} (${d.summary.policy}; question: ${d.summary.question})` }),
    el('p', { className: 'thought', textContent: s.reasoning }),
    el('div', { className: 'action', textContent: `Action: ${action}` }),
  );
  $('trace-calls').replaceChildren(...s.calls.map((c, j) => el('details', { open: j === 0 },
    el('summary', { textContent: `model call ${j + 1}: ${c.kind}, ${c.ms.toFixed(0)} ms${c.cached ? ' (cached)' : ''}` }),
    el('h4', { textContent: 'Prompt' }), el('pre', { textContent: c.prompt }),
    el('h4', { textContent: 'Reply' }), el('pre', { textContent: c.reply }),
  )));
  if (!s.calls.length) $('trace-calls').append(el('p', { className: 'caption', textContent: 'No model calls: a rule decided.' }));
}

// --- evaluations -----------------------------------------------------------------------
async function startEval(ev) {
  if (ev) ev.preventDefault();
  const c = choice();
  c.policy = $('eval-policy').value;
  c.detector = $('eval-detector').value;
  c.motion = $('eval-motion').value;
  try {
    await post('/api/eval', {
      choice: c,
      level: $('eval-level').value,
      episodes: Number($('eval-episodes').value) || 1,
      seed: Number($('eval-seed').value) || 0,
      scenarios: $('eval-scenarios').checked,
      traces: $('eval-traces').checked,
    });
    unsay();
  } catch (e) {
    say(`Evaluation: ${e.message}`);
  }
}

function pct(x) { return `${(100 * x).toFixed(1)}%`; }

function renderEval(s) {
  roep.eval = s;
  if (!s) return;
  $('eval-progress').max = Math.max(1, s.total);
  $('eval-progress').value = s.done;
  const status = $('eval-status');
  status.dataset.status = s.status;
  const rate = s.elapsed_s > 0 ? ` (${(s.done / s.elapsed_s).toFixed(0)} episodes/s)` : '';
  status.textContent = `${s.status}: ${s.done}/${s.total} episodes${s.set ? `, ${s.set}` : ''}, ${s.elapsed_s.toFixed(1)} s${rate}${s.error ? `. ${s.error}` : ''}${s.trace_file ? `; traces in ${s.trace_file}` : ''}`;
  $('eval-start').disabled = s.status === 'running';
  $('eval-stop').disabled = s.status !== 'running';
  const levels = [...new Set(s.tables.flatMap((t) => t.levels.map((l) => l.level)))];
  const head = el('tr', {}, el('th', { textContent: 'Test data' }), ...s.tables.map((t) => el('th', { textContent: t.policy })));
  const rows = levels.map((lv) => el('tr', {}, el('td', { textContent: levelName(lv) }), ...s.tables.map((t) => {
    const r = t.levels.find((l) => l.level === lv);
    return el('td', { textContent: r ? `${pct(r.accuracy)} [${pct(r.ci95[0])}, ${pct(r.ci95[1])}] ${r.mean_moves.toFixed(2)} mv (${r.episodes})` : '' });
  })));
  $('eval-table').replaceChildren(levels.length ? el('table', { className: 'results' }, head, ...rows) : el('p', { className: 'caption', textContent: 'No level finished yet.' }));
  const scen = s.tables.flatMap((t) => t.scenarios.map((r) => el('tr', {},
    el('td', { textContent: `${t.policy}: ${r.file}` }), el('td', { textContent: r.question }),
    el('td', { textContent: `${yesNo(r.answer)} (truth ${yesNo(r.truth)}) ${r.correct ? 'ok' : 'MISS'}` }), el('td', { textContent: `${r.moves} mv` }))));
  $('eval-scenarios-table').replaceChildren(...(scen.length ? [el('h2', { textContent: 'Scenarios' }), el('table', { className: 'results' }, ...scen)] : []));
  $('eval-chart').innerHTML = chart(s.tables, levels);
}

// Levels arrive by the thesis's names already (`L3-2-occ`); short ones are spelt out.
function levelName(lv) {
  return ({ L1: 'L1-1-vis', L2: 'L2-2-vis', L3: 'L3-2-occ', L4: 'L4-overall' })[lv] || lv;
}

// Grouped bars: accuracy per level and policy (left axis), mean moves as dots (right axis).
function chart(tables, levels) {
  if (!levels.length) return '';
  const W = 640, H = 300, L = 48, R = 48, T = 16, B = 58;
  const pw = W - L - R, ph = H - T - B, gw = pw / levels.length;
  const bw = Math.min(36, (gw - 16) / Math.max(1, tables.length));
  const col = (i) => `hsl(${(i * 67 + 200) % 360} 60% 50%)`;
  const esc = (t) => String(t).replace(/&/g, '&amp;').replace(/</g, '&lt;');
  let s = `<svg xmlns="http://www.w3.org/2000/svg" width="${W}" height="${H}" viewBox="0 0 ${W} ${H}" font-family="sans-serif" font-size="11">`;
  for (let a = 0; a <= 100; a += 25) {
    const y = T + ph * (1 - a / 100);
    s += `<line x1="${L}" x2="${L + pw}" y1="${y}" y2="${y}" stroke="#e1e4e8"/><text x="${L - 6}" y="${y + 4}" text-anchor="end">${a}%</text>`;
    s += `<text x="${L + pw + 6}" y="${y + 4}">${(6 * a / 100).toFixed(1)}</text>`;
  }
  s += `<text x="12" y="${T + ph / 2}" transform="rotate(-90 12 ${T + ph / 2})" text-anchor="middle">accuracy</text>`;
  s += `<text x="${W - 8}" y="${T + ph / 2}" transform="rotate(90 ${W - 8} ${T + ph / 2})" text-anchor="middle">mean moves</text>`;
  levels.forEach((lv, li) => {
    const x0 = L + gw * li + (gw - bw * tables.length) / 2;
    tables.forEach((t, pi) => {
      const r = t.levels.find((l) => l.level === lv);
      if (!r) return;
      const x = x0 + pi * bw, h = ph * r.accuracy, y = T + ph - h;
      s += `<rect class="bar" x="${x + 2}" y="${y}" width="${bw - 4}" height="${h}" fill="${col(pi)}"><title>${esc(t.policy)} ${esc(levelName(lv))}: ${pct(r.accuracy)}</title></rect>`;
      const [lo, hi] = r.ci95;
      s += `<line x1="${x + bw / 2}" x2="${x + bw / 2}" y1="${T + ph * (1 - lo)}" y2="${T + ph * (1 - hi)}" stroke="#222"/>`;
      const my = T + ph * (1 - r.mean_moves / 6);
      s += `<circle cx="${x + bw / 2}" cy="${my}" r="4" fill="#fff" stroke="#222" stroke-width="1.5"><title>${r.mean_moves.toFixed(2)} moves</title></circle>`;
    });
    s += `<text x="${L + gw * li + gw / 2}" y="${T + ph + 16}" text-anchor="middle">${esc(levelName(lv))}</text>`;
  });
  tables.forEach((t, pi) => {
    const x = L + pi * 130;
    s += `<rect x="${x}" y="${H - 22}" width="12" height="12" fill="${col(pi)}"/><text x="${x + 16}" y="${H - 12}">${esc(t.policy)}</text>`;
  });
  s += `<circle cx="${L + tables.length * 130 + 6}" cy="${H - 16}" r="4" fill="#fff" stroke="#222" stroke-width="1.5"/><text x="${L + tables.length * 130 + 14}" y="${H - 12}">moves</text>`;
  return `${s}</svg>`;
}

// --- start -----------------------------------------------------------------------------
async function init() {
  for (const b of document.querySelectorAll('nav button')) b.addEventListener('click', () => showTab(b.dataset.tab));
  $('message-close').addEventListener('click', unsay);
  $('ask-form').addEventListener('submit', ask);
  $('question').addEventListener('input', () => { questionEdited = $('question').value !== ''; });
  for (const id of ['scenario', 'seed', 'level', 'index']) $(id).addEventListener('change', () => { questionEdited = false; loadScene(); });
  $('trace-open').addEventListener('click', () => openTrace());
  $('trace-refresh').addEventListener('click', refreshTraceFiles);
  $('trace-episode').addEventListener('change', () => openEpisode(Number($('trace-episode').value)));
  $('trace-number').addEventListener('change', () => openEpisode(Number($('trace-number').value) || 0));
  $('step-prev').addEventListener('click', () => showStep(roep.traceStep - 1));
  $('step-next').addEventListener('click', () => showStep(roep.traceStep + 1));
  document.addEventListener('keydown', (e) => {
    if ($('tab-traces').hidden || e.target.tagName === 'INPUT') return;
    if (e.key === 'ArrowRight') showStep(roep.traceStep + 1);
    if (e.key === 'ArrowLeft') showStep(roep.traceStep - 1);
  });
  $('eval-form').addEventListener('submit', startEval);
  $('eval-stop').addEventListener('click', async () => { try { await post('/api/eval/stop'); } catch (e) { say(e.message); } });
  try {
    const o = await api('/api/options');
    roep.options = o;
    fill($('policy'), o.names.policies, o.defaults.policy);
    fill($('backend'), o.names.backends, o.defaults.backend);
    fill($('chain'), o.names.chains, o.defaults.chain);
    const detectors = o.names.detectors.includes(o.defaults.detector) ? o.names.detectors : [...o.names.detectors, o.defaults.detector];
    fill($('detector'), detectors, o.defaults.detector);
    fill($('eval-detector'), detectors, o.defaults.detector);
    $('motion').value = o.defaults.motion;
    fill($('level'), o.levels, 'L4-overall');
    $('scenario').replaceChildren(...o.scenarios.map((n) => el('option', { value: n, textContent: n })), el('option', { value: '', textContent: 'a generated scene…' }));
    $('eval-episodes').max = o.max_eval_episodes;
    const wanted = new URLSearchParams(location.search).get('scenario');
    if (wanted !== null) {
      if (o.scenarios.includes(wanted)) $('scenario').value = wanted;
      else await loadScene({ scenario: wanted });
    }
    if (wanted === null || o.scenarios.includes(wanted)) await loadScene();
    fill($('trace-file'), o.traces.map((f) => f.name), '');
  } catch (e) {
    say(`Starting: ${e.message}`);
  }
  connect();
  roep.ready = true;
}

init();
