// The radiant dashboard: plain JavaScript, no build step, no dependencies.
// One EventSource (GET /v1/events) follows every job; the selected job is
// shown through <img src=".../frames"> (multipart/x-mixed-replace). With
// access tokens on, fetch() sends the bearer token (kept in this tab's
// sessionStorage) and <img>/EventSource use read-only share URLs, which
// work the same when tokens are off.
'use strict';

const $ = (id) => document.getElementById(id);
const TOKEN_KEY = 'radiant.token';
const TERMINAL = new Set(['completed', 'failed', 'canceled']);

const state = {
  token: sessionStorage.getItem(TOKEN_KEY),
  jobs: new Map(),      // id -> Job
  selected: null,       // id
  shares: new Map(),    // id -> share response
  total: 0,             // jobs on the server, from the last listing
  events: null,         // EventSource
  retry: null,
};

class ApiError extends Error {
  constructor(status, body) {
    const e = (body && body.error) || {};
    super(e.message || `HTTP ${status}`);
    this.status = status;
    this.code = e.code || 'http_' + status;
    this.path = e.path;
  }
  describe() {
    return `${this.code}: ${this.message}` + (this.path ? ` (at ${this.path})` : '');
  }
}

async function api(method, path, body) {
  const headers = {};
  if (state.token) headers['Authorization'] = 'Bearer ' + state.token;
  if (body !== undefined) headers['Content-Type'] = 'application/json';
  const r = await fetch(path, {
    method, headers, body: body === undefined ? undefined : JSON.stringify(body),
  });
  const ct = r.headers.get('content-type') || '';
  const data = ct.includes('json') ? await r.json().catch(() => null) : null;
  if (!r.ok) {
    const err = new ApiError(r.status, data);
    if (r.status === 401) askToken(err);
    throw err;
  }
  return data;
}

// ---- formatting ----
const fmt = {
  si(x) {
    if (!isFinite(x)) return '–';
    const units = [[1e9, 'G'], [1e6, 'M'], [1e3, 'k']];
    for (const [v, u] of units) if (x >= v) return (x / v).toFixed(x >= 10 * v ? 0 : 1) + ' ' + u;
    return x.toFixed(0);
  },
  secs(s) {
    if (s === null || s === undefined || !isFinite(s)) return '–';
    if (s < 60) return s.toFixed(s < 10 ? 1 : 0) + ' s';
    const m = Math.floor(s / 60);
    return m < 60 ? `${m} min ${Math.round(s % 60)} s` : `${Math.floor(m / 60)} h ${m % 60} min`;
  },
  rmse(e) { return e ? e.rmse.toPrecision(3) : '–'; },
  spp(p) { return p.spp_target ? `${p.spp} / ${p.spp_target}` : `${p.spp}`; },
  // The estimated relative RMSE now → the job's target, and whether it
  // was met; '–' for a job without a target.
  target(p) {
    if (p.target_error === null || p.target_error === undefined) return '–';
    const now = (p.error === null || p.error === undefined) ? '…' : `${(100 * p.error).toPrecision(3)}%`;
    const met = p.target_met ? ' (met)' : '';
    return `${now} → ${(100 * p.target_error).toPrecision(3)}%${met}`;
  },
};

function el(tag, attrs, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (k === 'class') e.className = v; else if (k.startsWith('on')) e.addEventListener(k.slice(2), v);
    else e.setAttribute(k, v);
  }
  for (const c of children) e.append(c);
  return e;
}

// ---- login ----
function askToken(err) {
  stopEvents();
  $('main').hidden = true;
  $('login').hidden = false;
  $('forget').hidden = true;
  setConn('off', 'token needed');
  const msg = $('login-error');
  if (state.token) {
    msg.textContent = 'That token was refused: ' + err.message;
    msg.hidden = false;
  } else {
    msg.hidden = true;
  }
  $('token').focus();
}

$('login-form').addEventListener('submit', (ev) => {
  ev.preventDefault();
  state.token = $('token').value.trim();
  sessionStorage.setItem(TOKEN_KEY, state.token);
  $('token').value = '';
  boot();
});

$('forget').addEventListener('click', () => {
  sessionStorage.removeItem(TOKEN_KEY);
  state.token = null;
  location.reload();
});

// ---- live updates: one stream for every job ----
function setConn(s, text) {
  const c = $('conn');
  c.dataset.state = s;
  c.textContent = text;
}

function stopEvents() {
  if (state.events) state.events.close();
  state.events = null;
  clearTimeout(state.retry);
}

async function startEvents() {
  stopEvents();
  setConn('connecting', 'connecting…');
  let share;
  try {
    share = await api('POST', '/v1/events/share', {ttl_s: 3600});
  } catch (e) {
    if (e.status !== 401) scheduleEvents();
    return;
  }
  const es = new EventSource(share.url);
  state.events = es;
  es.addEventListener('open', () => setConn('live', 'live'));
  es.addEventListener('snapshot', (m) => {
    for (const j of JSON.parse(m.data).jobs) upsert(j);
    setConn('live', 'live');
  });
  es.addEventListener('status', (m) => upsert(JSON.parse(m.data)));
  es.addEventListener('progress', (m) => {
    const p = JSON.parse(m.data);
    const j = state.jobs.get(p.id);
    if (!j) return;
    Object.assign(j, {status: p.status, progress: p.progress, error_estimate: p.error_estimate, frames: p.frames});
    upsert(j);
  });
  es.addEventListener('lagged', () => loadJobs());
  es.addEventListener('error', () => {
    if (es.readyState === EventSource.CLOSED) {
      // Refused (e.g. the share token expired) or the server went away:
      // mint a new URL and connect again.
      setConn('error', 'reconnecting…');
      scheduleEvents();
    } else {
      setConn('connecting', 'reconnecting…');
    }
  });
}

function scheduleEvents() {
  clearTimeout(state.retry);
  state.retry = setTimeout(() => { loadJobs().catch(() => {}); startEvents(); }, 2000);
}

// ---- the job table ----
function upsert(job) {
  const old = state.jobs.get(job.id);
  state.jobs.set(job.id, job);
  let row = document.querySelector(`#jobs tr[data-id="${job.id}"]`);
  if (!row) {
    row = buildRow(job);
    const body = document.querySelector('#jobs tbody');
    // Newest first.
    const next = [...body.children].find((r) => state.jobs.get(r.dataset.id).created_at < job.created_at);
    body.insertBefore(row, next || null);
  }
  fillRow(row, job);
  $('no-jobs').hidden = state.jobs.size > 0;
  $('job-count').textContent = `(${Math.max(state.total, state.jobs.size)})`;
  if (job.id === state.selected) {
    showFacts(job);
    if (old && !TERMINAL.has(old.status) && TERMINAL.has(job.status)) loadReport(job.id);
  }
}

function buildRow(job) {
  const fill = el('div', {class: 'fill'});
  const bar = el('div', {class: 'bar', role: 'progressbar', 'aria-valuemin': '0', 'aria-valuemax': '100'}, fill);
  const cancel = el('button', {class: 'cancel', type: 'button', title: 'cancel this job'}, 'cancel');
  cancel.addEventListener('click', (ev) => { ev.stopPropagation(); cancelJob(job.id, cancel); });
  const row = el('tr', {'data-id': job.id, class: 'job'},
    el('td', {class: 'id'}, job.id.slice(0, 8)),
    el('td', {class: 'scene'}, job.scene || 'inline'),
    el('td', {class: 'status'}, el('span', {class: 'pill'})),
    el('td', {class: 'bar-col'}, bar),
    el('td', {class: 'spp num'}),
    el('td', {class: 'rate num'}),
    el('td', {class: 'rmse num'}),
    el('td', {class: 'actions'}, cancel));
  row.addEventListener('click', () => select(job.id));
  return row;
}

function fillRow(row, job) {
  const p = job.progress;
  const pct = Math.round(1000 * p.fraction) / 10;
  row.dataset.status = job.status;
  row.classList.toggle('selected', job.id === state.selected);
  const pill = row.querySelector('.pill');
  pill.textContent = job.status;
  pill.dataset.status = job.status;
  const bar = row.querySelector('.bar');
  bar.setAttribute('aria-valuenow', String(pct));
  bar.dataset.fraction = String(p.fraction);
  bar.querySelector('.fill').style.width = pct + '%';
  bar.title = `${pct}%` + (p.eta_s ? `, ${fmt.secs(p.eta_s)} left` : '');
  row.querySelector('.spp').textContent = fmt.spp(p);
  row.querySelector('.rate').textContent = job.status === 'running' ? fmt.si(p.samples_per_s) : '–';
  row.querySelector('.rmse').textContent = fmt.rmse(job.error_estimate);
  row.querySelector('.cancel').hidden = TERMINAL.has(job.status);
}

async function loadJobs() {
  const list = await api('GET', '/v1/jobs?limit=50');
  state.total = list.total;
  for (const j of list.jobs.slice().reverse()) upsert(j);
  return list;
}

async function cancelJob(id, button) {
  button.disabled = true;
  try {
    upsert(await api('DELETE', `/v1/jobs/${id}`));
  } catch (e) {
    alert(e.describe ? e.describe() : String(e));
  } finally {
    button.disabled = false;
  }
}

// ---- the selected job ----
async function share(id) {
  const s = state.shares.get(id);
  if (s && Date.parse(s.expires_at) - Date.now() > 60e3) return s;
  const fresh = await api('POST', `/v1/jobs/${id}/share`, {ttl_s: 3600});
  state.shares.set(id, fresh);
  return fresh;
}

async function select(id) {
  if (state.selected === id) return;
  state.selected = id;
  for (const r of document.querySelectorAll('#jobs tr.job')) r.classList.toggle('selected', r.dataset.id === id);
  const job = state.jobs.get(id);
  $('view-empty').hidden = true;
  $('view-body').hidden = false;
  $('share-out').hidden = true;
  $('view-title').textContent = `${job.scene || 'inline scene'} · ${id.slice(0, 8)}`;
  showFacts(job);
  let s;
  try {
    s = await share(id);
  } catch (e) {
    return;
  }
  if (state.selected !== id) return;
  const live = $('live');
  live.classList.remove('broken');
  live.src = s.urls.frames;
  $('l-png').href = s.urls.image_png;
  $('l-exr').href = s.urls.image_exr;
  $('l-exr').setAttribute('download', `${id}.exr`);
  loadReport(id);
}

function loadReport(id) {
  const s = state.shares.get(id);
  if (!s || state.selected !== id) return;
  const img = $('report');
  img.hidden = true;
  $('report-none').hidden = false;
  img.removeAttribute('src');
  img.src = s.urls.report_svg;
}

$('report').addEventListener('load', () => { $('report').hidden = false; $('report-none').hidden = true; });
// A 404 (no report for this job, or a server without reports) is normal.
$('report').addEventListener('error', () => { $('report').hidden = true; $('report-none').hidden = false; });
$('live').addEventListener('error', () => $('live').classList.add('broken'));

function showFacts(job) {
  const p = job.progress, s = job.settings;
  $('v-status').textContent = job.status + (job.error ? ` — ${job.error.message}` : '');
  $('v-spp').textContent = fmt.spp(p);
  $('v-elapsed').textContent = fmt.secs(p.elapsed_s);
  $('v-eta').textContent = TERMINAL.has(job.status) ? '–' : fmt.secs(p.eta_s);
  $('v-rmse').textContent = fmt.rmse(job.error_estimate);
  $('v-target').textContent = fmt.target(p);
  const cv = s.control_variate && s.control_variate !== 'none' ? ` · ${s.control_variate} control variate` : '';
  $('v-settings').textContent = `${s.strategy} · ${s.sampler}${cv} · ${job.resolution[0]}×${job.resolution[1]} · depth ${s.max_depth}`;
}

$('l-share').addEventListener('click', async (ev) => {
  ev.preventDefault();
  const id = state.selected;
  if (!id) return;
  const s = await share(id);
  const base = location.origin;
  $('share-out').textContent =
    `<img src="${base}${s.urls.frames}">\n` +
    `new EventSource("${base}${s.urls.events}")\n` +
    `expires ${s.expires_at}`;
  $('share-out').hidden = false;
});

// ---- submitting ----
async function loadScenes() {
  const {scenes} = await api('GET', '/v1/scenes');
  const sel = $('scene');
  sel.replaceChildren(...scenes.map((s) =>
    el('option', {value: s.name, 'data-w': s.resolution[0], 'data-h': s.resolution[1]},
      `${s.name} (${s.resolution[0]}×${s.resolution[1]})`)));
  if (scenes.some((s) => s.name === 'cornell-box')) sel.value = 'cornell-box';
}

$('submit-form').addEventListener('submit', async (ev) => {
  ev.preventDefault();
  const err = $('submit-error');
  err.hidden = true;
  const settings = {
    spp: Number($('spp').value),
    strategy: $('strategy').value,
    sampler: $('sampler').value,
  };
  if ($('control-variate').value !== 'none') settings.control_variate = $('control-variate').value;
  const target = Number($('target-error').value);
  if ($('target-error').value !== '' && target > 0) settings.target_error = target;
  if ($('adaptive').checked) settings.adaptive = true;
  const size = Number($('size').value);
  if (size > 0) {
    const o = $('scene').selectedOptions[0];
    const w = Number(o.dataset.w), h = Number(o.dataset.h);
    settings.resolution = [size, Math.max(1, Math.round(size * h / w))];
  }
  $('submit').disabled = true;
  try {
    const job = await api('POST', '/v1/jobs', {scene: $('scene').value, settings});
    upsert(job);
    select(job.id);
  } catch (e) {
    err.textContent = e.describe ? e.describe() : String(e);
    err.hidden = false;
  } finally {
    $('submit').disabled = false;
  }
});

// ---- start ----
async function boot() {
  try {
    await loadJobs();
  } catch (e) {
    if (e.status !== 401) setConn('error', 'cannot reach the server: ' + e.message);
    return;
  }
  $('login').hidden = true;
  $('main').hidden = false;
  $('forget').hidden = !state.token;
  await loadScenes().catch((e) => console.error(e));
  startEvents();
  const first = [...state.jobs.values()].sort((a, b) => (a.created_at < b.created_at ? 1 : -1))[0];
  if (first && !state.selected) select(first.id);
}

boot();
