/* clfarm dashboard: jobs, a job's live preview and tile map (a sequence's: per frame, with a frame strip), workers.
 *
 * Plain JavaScript, no build step, no library. Every piece of data comes from the
 * /v1 API. Auth: the client token, entered once, stays in sessionStorage (this
 * tab only) and goes out as an Authorization header on fetch(); POST /v1/session
 * trades it for an HttpOnly cookie that the EventSource and the EXR download link
 * carry, since those cannot send a header (the token never appears in a URL).
 * Each token is a user (the cookie carries the user): a client sees its own jobs, an
 * admin everyone's; the top bar says who is signed in and whose jobs are listed.
 * Everything the farm says is put in the page as text (textContent), never as HTML.
 */
'use strict';

(() => {
  const TOKEN_KEY = 'clfarm.token';
  const JOB_STATES = ['queued', 'running', 'assembling', 'done', 'failed', 'cancelled'];
  const TILE_STATES = ['waiting', 'queued', 'rendering', 'done', 'failed', 'cancelled'];
  const TERMINAL = new Set(['done', 'failed', 'cancelled']);
  const ACTIVE = new Set(['queued', 'running']);
  const RETRYABLE = new Set(['failed', 'cancelled']);
  const POLL_MS = 2000;

  // -- DOM helpers ------------------------------------------------------------------------
  const $ = (sel, root = document) => root.querySelector(sel);

  function h(tag, attrs, ...kids) {
    const el = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs || {})) {
      if (v == null || v === false) continue;
      if (k === 'class') el.className = v;
      else if (k.startsWith('on')) el.addEventListener(k.slice(2), v);
      else if (v === true) el.setAttribute(k, '');
      else el.setAttribute(k, String(v));
    }
    for (const kid of kids.flat()) {
      if (kid == null || kid === false) continue;
      el.append(kid instanceof Node ? kid : document.createTextNode(String(kid)));
    }
    return el;
  }

  function setText(el, text) {
    const s = text == null ? '' : String(text);
    if (el.textContent !== s) el.textContent = s;
  }

  function badge(state, label) {
    return h('span', { class: `badge s-${state}`, 'data-state': state }, label || state);
  }

  function setBadge(el, state, label) {
    el.className = `badge s-${state}`;
    el.dataset.state = state;
    setText(el, label || state);
  }

  // -- formatting -------------------------------------------------------------------------
  const now = () => Date.now() / 1000;

  function fmtDuration(s) {
    if (s == null || !isFinite(s)) return '—';
    s = Math.max(0, s);
    if (s < 10) return `${s.toFixed(1)} s`;
    if (s < 60) return `${Math.round(s)} s`;
    if (s < 3600) return `${Math.floor(s / 60)} m ${String(Math.floor(s % 60)).padStart(2, '0')} s`;
    return `${Math.floor(s / 3600)} h ${String(Math.floor((s % 3600) / 60)).padStart(2, '0')} m`;
  }

  function fmtAgo(t) {
    if (!t) return '—';
    return `${fmtDuration(now() - t)} ago`;
  }

  function fmtClock(t) {
    if (!t) return '—';
    const d = new Date(t * 1000);
    const same = new Date().toDateString() === d.toDateString();
    return same ? d.toLocaleTimeString() : d.toLocaleString();
  }

  function elapsed(job) {
    const start = job.running_at && (!job.queued_at || job.running_at >= job.queued_at) ? job.running_at : null;
    if (!start) return null;
    const end = TERMINAL.has(job.state) ? job[`${job.state}_at`] : null;
    return (end || now()) - start;
  }

  function pct(n, total) {
    return total ? Math.floor((100 * n) / total) : 0;
  }

  // -- toasts and the live indicator --------------------------------------------------------
  let toastTimer = null;
  function toast(message, kind = 'error') {
    const el = $('#toast');
    el.className = `toast ${kind}`;
    setText(el, message);
    el.hidden = false;
    clearTimeout(toastTimer);
    toastTimer = setTimeout(() => { el.hidden = true; }, kind === 'error' ? 6000 : 2500);
  }

  function setLive(ok, text) {
    const el = $('#live');
    el.classList.toggle('ok', ok);
    el.classList.toggle('bad', !ok);
    setText($('.live-text', el), text || (ok ? 'live' : 'unreachable'));
  }

  // -- auth and the API -------------------------------------------------------------------
  class ApiError extends Error {
    constructor(status, message) {
      super(message);
      this.status = status;
    }
  }

  const auth = { token: sessionStorage.getItem(TOKEN_KEY), required: false, timer: null, waiting: null, user: null, role: null };

  /** Whose jobs the farm lists to this user: everyone's for an admin (or an open farm), else their own. */
  const seesAll = () => !auth.required || auth.role === 'admin';

  /** "signed in as alice (client): your jobs", "signed in as ops (admin): all jobs", "open farm: all jobs". */
  function showWho() {
    const el = $('#whoami');
    el.hidden = !auth.user;
    if (!auth.user) return;
    const scope = seesAll() ? 'all jobs' : 'your jobs';
    if (!auth.required) el.replaceChildren('open farm: ', scope);
    else el.replaceChildren('signed in as ', h('b', null, auth.user), ` (${auth.role}): ${scope}`);
    el.dataset.user = auth.user;
    el.dataset.role = auth.role || '';
  }

  const authHeader = () => (auth.token ? { Authorization: `Bearer ${auth.token}` } : {});

  async function detail(r) {
    try {
      const body = await r.json();
      return body.detail || `HTTP ${r.status}`;
    } catch (_) {
      return `HTTP ${r.status}`;
    }
  }

  /** POST /v1/session: the session object, or null if the token is refused. */
  async function openSession(token) {
    const r = await fetch('/v1/session', {
      method: 'POST', credentials: 'same-origin', cache: 'no-store',
      headers: token ? { Authorization: `Bearer ${token}` } : {},
    });
    if (r.status === 401 || r.status === 403) return null;
    if (!r.ok) throw new ApiError(r.status, await detail(r));
    const s = await r.json();
    auth.required = s.auth;
    auth.user = s.user || null;
    auth.role = s.role || null;
    showWho();
    $('#signout').hidden = !s.auth;
    clearTimeout(auth.timer);
    if (s.auth && s.expires_at) {
      // Renew the cookie well before it lapses (EventSource reconnects need it).
      const ms = Math.max(30000, (s.expires_at - now()) * 500);
      auth.timer = setTimeout(() => openSession(auth.token).catch(() => {}), ms);
    }
    return s;
  }

  function forgetToken() {
    auth.token = null;
    sessionStorage.removeItem(TOKEN_KEY);
  }

  /** Show the sign-in dialog; resolves once a token has been accepted. */
  function askToken(message) {
    if (auth.waiting) return auth.waiting;
    const dlg = $('#login');
    const form = $('#login-form');
    const input = $('#login-token');
    const err = $('#login-error');
    const submit = $('#login-submit');
    setText(err, message || '');
    err.hidden = !message;
    input.value = '';
    auth.waiting = new Promise((resolve) => {
      form.onsubmit = async (e) => {
        e.preventDefault();
        const token = input.value.trim();
        if (!token) return;
        submit.disabled = true;
        try {
          const s = await openSession(token);
          if (!s) {
            setText(err, 'The farm refused this token: it needs the client token.');
            err.hidden = false;
            input.select();
            return;
          }
          auth.token = token;
          sessionStorage.setItem(TOKEN_KEY, token);
          auth.waiting = null;
          dlg.close();
          resolve();
        } catch (x) {
          setText(err, x.message);
          err.hidden = false;
        } finally {
          submit.disabled = false;
        }
      };
    });
    if (!dlg.open) dlg.showModal();
    input.focus();
    return auth.waiting;
  }

  /** fetch() with the token; a 401 asks for the token and tries again. */
  async function request(path, opts = {}) {
    for (;;) {
      let r;
      try {
        r = await fetch(path, {
          ...opts, credentials: 'same-origin', cache: 'no-store',
          headers: { ...authHeader(), ...(opts.headers || {}) },
        });
      } catch (_) {
        setLive(false);
        throw new ApiError(0, 'The farm is unreachable.');
      }
      setLive(r.status < 500 || r.status === 409, r.status === 503 ? 'farm unavailable' : null);
      if (r.status === 401) {
        const had = !!auth.token;
        forgetToken();
        await askToken(had ? 'The farm no longer accepts the token; enter it again.' : null);
        continue;
      }
      if (!r.ok) throw new ApiError(r.status, await detail(r));
      return r;
    }
  }

  async function api(path, opts) {
    const r = await request(path, opts);
    return r.status === 204 ? null : r.json();
  }

  // -- polling ------------------------------------------------------------------------------
  /** Call fn now and every ms while the tab is visible; stop() ends it. */
  function poller(fn, ms) {
    let timer = null;
    let stopped = false;
    let busy = false;
    const tick = async () => {
      if (stopped) return;
      if (!document.hidden && !busy) {
        busy = true;
        try {
          await fn();
        } catch (e) {
          if (!stopped && e.status !== 0) toast(e.message);
        } finally {
          busy = false;
        }
      }
      if (!stopped) timer = setTimeout(tick, ms);
    };
    tick();
    return {
      stop() { stopped = true; clearTimeout(timer); },
      kick() { clearTimeout(timer); tick(); },
    };
  }

  // The farm's workers, shared by every view (the nav count, the jobs' worker counts).
  const farm = { workers: [], listeners: new Set() };
  function onWorkers(fn) {
    farm.listeners.add(fn);
    return () => farm.listeners.delete(fn);
  }
  async function pollWorkers() {
    farm.workers = await api('/v1/workers');
    const alive = farm.workers.filter((w) => w.alive).length;
    setText($('#nav-workers'), farm.workers.length ? String(alive) : '');
    for (const fn of farm.listeners) fn(farm.workers);
  }

  async function jobAction(job, verb) {
    const updated = await api(`/v1/jobs/${job.id}/${verb}`, { method: 'POST' });
    toast(verb === 'cancel' ? `Cancelled ${updated.name || updated.id}` : `Requeued ${updated.name || updated.id}`, 'info');
    return updated;
  }

  function progressBar(counts) {
    const total = counts.total || 0;
    const bar = h('span', { class: 'bar', role: 'progressbar', 'aria-valuemin': 0, 'aria-valuemax': total });
    const done = h('span', { class: 'done' });
    const rendering = h('span', { class: 'rendering' });
    const failed = h('span', { class: 'failed' });
    bar.append(done, rendering, failed);
    const label = h('span', { class: 'pct' });
    const el = h('div', { class: 'progress' }, bar, label);
    el.update = (c) => {
      const t = c.total || 0;
      done.style.width = `${t ? (100 * c.done) / t : 0}%`;
      rendering.style.width = `${t ? (100 * c.rendering) / t : 0}%`;
      failed.style.width = `${t ? (100 * c.failed) / t : 0}%`;
      bar.setAttribute('aria-valuenow', c.done);
      setText(label, `${pct(c.done, t)}%`);
    };
    el.update(counts);
    return el;
  }

  // -- jobs view ----------------------------------------------------------------------------
  function jobsView(root, filter) {
    const chips = h('div', { class: 'chips', role: 'group', 'aria-label': 'filter by state' });
    for (const s of [null, ...JOB_STATES]) {
      chips.append(h('button', {
        class: `chip${s === filter ? ' active' : ''}`, 'data-filter': s || 'all', 'aria-pressed': String(s === filter),
        onclick: () => { location.hash = s ? `#/?state=${s}` : '#/'; },
      }, s || 'all'));
    }
    const sub = h('span', { class: 'sub' });
    const tbody = h('tbody');
    const th = (label, cls) => h('th', { class: cls, scope: 'col' }, label);
    const table = h('table', { class: 'cards', id: 'jobs-table' },
      h('thead', null, h('tr', null, th('Job'), th('State'), th('Priority', 'num'), th('Progress'),
        th('Tiles', 'num'), th('Elapsed', 'num'), th('Workers', 'num'), th('', 'num'))),
      tbody);
    const empty = h('div', { class: 'empty', hidden: true },
      filter ? `No ${filter} jobs.` : 'No jobs yet. Submit one with ', filter ? null : h('code', null, 'clfarm submit scene.json'));
    root.append(
      h('div', { class: 'page-head' }, h('h1', { id: 'jobs-title' }, seesAll() ? 'All jobs' : 'Your jobs'), sub, h('div', { class: 'actions' }, chips)),
      h('section', { class: 'panel' }, h('div', { class: 'table-wrap' }, table), empty),
    );

    const rows = new Map();
    let jobs = [];
    let loaded = false;

    function makeRow(job) {
      const name = h('a', { class: 'job-name', href: `#/jobs/${job.id}` });
      const id = h('span', { class: 'job-id' }, job.id);
      const state = badge(job.state);
      const prio = h('td', { class: 'num', 'data-label': 'Priority' });
      const progress = progressBar(job.counts);
      const tiles = h('td', { class: 'num', 'data-label': 'Tiles' });
      const time = h('td', { class: 'num', 'data-label': 'Elapsed' });
      const workers = h('td', { class: 'num', 'data-label': 'Workers' });
      const row = { job };
      const cancel = h('button', { class: 'small danger', 'data-action': 'cancel', onclick: () => act(row, 'cancel', cancel) }, 'Cancel');
      const retry = h('button', { class: 'small', 'data-action': 'retry', onclick: () => act(row, 'retry', retry) }, 'Retry');
      const tr = h('tr', { 'data-job': job.id },
        h('td', { class: 'primary-cell' }, name, id),
        h('td', { 'data-label': 'State' }, state),
        prio,
        h('td', { 'data-label': 'Progress' }, progress),
        tiles, time, workers,
        h('td', { class: 'actions' }, cancel, retry));
      Object.assign(row, { tr, name, state, prio, progress, tiles, time, workers, cancel, retry });
      return row;
    }

    async function act(row, verb, btn) {
      btn.disabled = true;
      try {
        const updated = await jobAction(row.job, verb);
        const i = jobs.findIndex((j) => j.id === updated.id);
        if (i >= 0) jobs[i] = updated;
        render();
        poll.kick();
      } catch (e) {
        toast(e.message);
      } finally {
        btn.disabled = false;
      }
    }

    function render() {
      const perJob = new Map();
      for (const w of farm.workers) if (w.alive && w.job) perJob.set(w.job, (perJob.get(w.job) || 0) + 1);
      const seen = new Set();
      let prev = null;
      for (const job of jobs) {
        seen.add(job.id);
        let row = rows.get(job.id);
        if (!row) rows.set(job.id, (row = makeRow(job)));
        row.job = job;
        row.tr.dataset.state = job.state;
        setText(row.name, job.name || '(unnamed)');
        setBadge(row.state, job.state);
        row.state.title = job.error || '';
        setText(row.prio, job.priority);
        row.progress.update(job.counts);
        const pc = job.photon_counts;
        setText(row.tiles, job.stage === 'photons' && pc ? `photons ${pc.done} / ${pc.total}` : `${job.counts.done} / ${job.counts.total}`);
        const e = elapsed(job);
        setText(row.time, e == null ? (job.state === 'queued' ? 'waiting' : '—') : fmtDuration(e));
        setText(row.workers, perJob.get(job.id) || (ACTIVE.has(job.state) ? 0 : '—'));
        row.cancel.hidden = !ACTIVE.has(job.state);
        row.retry.hidden = !RETRYABLE.has(job.state);
        // Keep the DOM in the API's order without re-creating rows (a click is never lost).
        const want = prev ? prev.nextSibling : tbody.firstChild;
        if (want !== row.tr) tbody.insertBefore(row.tr, want);
        prev = row.tr;
      }
      for (const [id, row] of rows) {
        if (!seen.has(id)) { row.tr.remove(); rows.delete(id); }
      }
      empty.hidden = !loaded || jobs.length > 0;
      table.hidden = loaded && jobs.length === 0;
      const running = jobs.filter((j) => ACTIVE.has(j.state)).length;
      setText(sub, loaded ? `${jobs.length} shown · ${running} queued or running` : 'loading…');
    }

    const poll = poller(async () => {
      const q = new URLSearchParams({ limit: '200' });
      if (filter) q.set('status', filter);
      jobs = (await api(`/v1/jobs?${q}`)).jobs;
      loaded = true;
      render();
    }, POLL_MS);
    const unsubscribe = onWorkers(render);
    render();
    return { stop() { poll.stop(); unsubscribe(); } };
  }

  // -- job view -----------------------------------------------------------------------------
  function tileRects(film, total) {
    const ts = film.tile_size || 32;
    const c = film.crop;
    const [x0, y0, x1, y1] = c ? [c.x0, c.y0, c.x1, c.y1] : [0, 0, film.width, film.height];
    const cols = Math.ceil((x1 - x0) / ts);
    const rects = [];
    for (let n = 0; n < total; n++) {
      const tx = x0 + (n % cols) * ts;
      const ty = y0 + Math.floor(n / cols) * ts;
      rects.push({ x: tx, y: ty, w: Math.min(ts, x1 - tx), h: Math.min(ts, y1 - ty) });
    }
    return rects;
  }

  function placeRect(el, r, film) {
    el.style.left = `${(100 * r.x) / film.width}%`;
    el.style.top = `${(100 * r.y) / film.height}%`;
    el.style.width = `${(100 * r.w) / film.width}%`;
    el.style.height = `${(100 * r.h) / film.height}%`;
  }

  function sceneSummary(scene, job) {
    const items = [];
    const add = (k, v) => { if (v != null && v !== '') items.push(h('dt', null, k), h('dd', null, v)); };
    const f = scene.film || {};
    add('Resolution', `${f.width} × ${f.height} px` + (f.crop ? ` (crop ${f.crop.x0},${f.crop.y0} – ${f.crop.x1},${f.crop.y1})` : ''));
    const seq = job.frames > 1;
    add('Tiles', `${seq ? job.frame_tiles : job.counts.total} of ${f.tile_size} px` + (seq ? ' per frame' : '')
      + (f.filter && f.filter.type ? ` · ${f.filter.type} filter` : ''));
    if (seq) {
      const last = job.frame_start + (job.frames - 1) * job.frame_step;
      add('Frames', `${job.frames}: ${job.frame_start}–${last}${job.frame_step !== 1 ? ` every ${job.frame_step}` : ''}`);
    }
    const it = scene.integrator || {};
    add('Integrator', [it.type, it.spp != null ? `${it.spp} spp` : null, it.max_depth != null ? `depth ${it.max_depth}` : null]
      .filter(Boolean).join(' · '));
    const cam = scene.camera || {};
    const vec = (v) => (Array.isArray(v) ? `(${v.map((x) => +Number(x).toFixed(3)).join(', ')})` : '');
    add('Camera', [cam.fov != null ? `${cam.fov}° fov` : null, cam.eye ? `${vec(cam.eye)} → ${vec(cam.target)}` : null]
      .filter(Boolean).join(' · '));
    const tally = (list, key) => {
      const m = new Map();
      for (const x of list || []) m.set(x[key] || '?', (m.get(x[key] || '?') || 0) + 1);
      return [...m].map(([k, n]) => `${n} ${k}`).join(', ');
    };
    const shapes = scene.shapes || [];
    add('Shapes', shapes.length ? `${shapes.length} (${tally(shapes, 'type')})` : '0');
    const assets = shapes.filter((s) => s.asset).map((s) => s.asset.slice(0, 10));
    if (assets.length) add('Mesh assets', assets.join(', '));
    const materials = scene.materials ? Object.keys(scene.materials).length : 0;
    add('Materials', String(materials));
    // textures: a reflectance / kd that is an object, in named materials and inline ones
    const mats = [...Object.values(scene.materials || {}), ...shapes.map((s) => s.material).filter((m) => m && typeof m === 'object')];
    const textures = mats.flatMap((m) => [m.reflectance, m.kd]).filter((t) => t && !Array.isArray(t) && typeof t === 'object');
    if (textures.length) add('Textures', `${textures.length} (${tally(textures, 'type')})`);
    const lights = scene.lights || [];
    add('Lights', lights.length ? `${lights.length} (${tally(lights, 'type')})` : 'emitters only');
    if (scene.volume) add('Volume', scene.volume.asset ? `grid ${scene.volume.asset.slice(0, 10)}` : 'inline');
    add('Priority', String(job.priority));
    add('Submitted', fmtClock(job.created_at));
    add('Scene sha256', h('span', { class: 'mono', title: job.scene_sha256 }, (job.scene_sha256 || '').slice(0, 16)));
    return h('dl', { class: 'kv' }, items);
  }

  // A sequence's frame strip: each frame's state and, once done, its preview as a thumbnail;
  // a click shows that frame's tile map and preview, Play steps through the finished previews.
  function frameStrip(id, onPick, onPlay) {
    const items = [];
    const urls = [];
    let timer = 0;
    let fps = 24;
    const list = h('div', { class: 'frame-strip', id: 'frame-strip', role: 'list', 'aria-label': 'frames' });
    const play = h('button', { class: 'small', id: 'frame-play', onclick: () => toggle() }, 'Play');
    const count = h('span', { class: 'right muted', id: 'frames-count' });
    const el = h('section', { class: 'panel wide', id: 'frames-panel', hidden: true },
      h('h2', null, 'Frames ', play, count), h('div', { class: 'panel-body' }, list));

    function item(f) {
      const img = h('img', { alt: `frame ${f.frame}` });
      const label = h('span', { class: 'frame-no mono' }, String(f.frame));
      const b = badge(f.state);
      const btn = h('button', { class: 'frame-thumb', role: 'listitem', 'data-frame': f.frame, 'data-index': f.index,
        title: `frame ${f.frame}`, onclick: () => { stop(); onPick(f.index, true); } }, img, label, b);
      list.append(btn);
      return { btn, img, b, loading: false };
    }

    async function thumb(f, it) {
      it.loading = true;
      try {
        const blob = await (await request(`/v1/jobs/${id}/frames/${f.frame}/preview.png`)).blob();
        if (urls[f.index]) URL.revokeObjectURL(urls[f.index]);
        urls[f.index] = URL.createObjectURL(blob);
        it.img.src = urls[f.index];
        it.btn.dataset.thumb = '1';
      } catch (_) {
        it.loading = false; // the next update tries again
      }
    }

    function update(listing, shown, rate) {
      el.hidden = false;
      if (rate) fps = rate;
      setText(count, `${listing.done} of ${listing.total} done`);
      for (const f of listing.frames) {
        const it = items[f.index] || (items[f.index] = item(f));
        it.btn.dataset.state = f.state;
        setBadge(it.b, f.state);
        it.btn.classList.toggle('sel', f.index === shown);
        if (f.state !== 'done' && it.btn.dataset.thumb) { // rendered again: its old preview goes
          delete it.btn.dataset.thumb;
          it.img.removeAttribute('src');
          it.loading = false;
        }
        if (f.state === 'done' && !it.loading) thumb(f, it);
      }
    }

    function finished() { return urls.map((u, i) => (u ? i : -1)).filter((i) => i >= 0); }

    function toggle() {
      if (timer) { stop(); return; }
      const order = finished();
      if (!order.length) return;
      let k = 0;
      setText(play, 'Pause');
      play.dataset.playing = '1';
      const step = () => { onPlay(order[k % order.length], urls[order[k % order.length]]); k += 1; };
      step();
      timer = setInterval(step, Math.max(40, 1000 / fps));
    }

    function stop() {
      if (timer) clearInterval(timer);
      timer = 0;
      setText(play, 'Play');
      delete play.dataset.playing;
    }

    return { el, update, stop, close() { stop(); for (const u of urls) if (u) URL.revokeObjectURL(u); } };
  }

  function jobView(root, id) {
    let job = null;
    let scene = null;
    let stopped = false;
    let es = null;
    let selected = null;
    let frame = 0;

    const title = h('h1', null, id);
    const state = badge('queued', '…');
    const sub = h('span', { class: 'sub mono' }, id);
    const stage = h('span', { class: 'sub', hidden: true });
    const waiting = h('span', { class: 'sub', id: 'job-waiting', hidden: true });
    const cancel = h('button', { class: 'danger', 'data-action': 'cancel', hidden: true, onclick: () => act('cancel', cancel) }, 'Cancel');
    const retry = h('button', { 'data-action': 'retry', hidden: true, onclick: () => act('retry', retry) }, 'Retry');
    const del = h('button', { class: 'danger', 'data-action': 'delete', hidden: true, onclick: () => remove() }, 'Delete');
    const exr = h('a', { class: 'btn-link disabled', id: 'exr-link', href: `/v1/jobs/${id}/image.exr`, download: `${id}.exr` }, 'Download EXR');
    const errorBox = h('pre', { class: 'job-error', hidden: true });

    const img = h('img', { id: 'preview', alt: 'preview of the frame as rendered so far' });
    const overlay = h('div', { class: 'overlay' });
    const previewFrame = h('div', { class: 'frame' }, img, overlay);
    const map = h('div', { class: 'tilemap', id: 'tilemap', role: 'grid', 'aria-label': 'tiles by state' });
    const gridToggle = h('input', { type: 'checkbox', checked: true, onchange: () => { overlay.hidden = !gridToggle.checked; } });
    const detailLine = h('div', { class: 'tile-detail' }, 'Select a tile for its details.');
    const legend = h('div', { class: 'legend' },
      TILE_STATES.filter((s) => s !== 'waiting').map((s) => h('span', null, h('i', { class: `tile-swatch ${s}` }), s)));
    for (const i of legend.querySelectorAll('i')) i.style.background = `var(--s-${i.classList[1]})`;
    const previewInfo = h('span', null, 'preview');
    const liveLabel = h('span', null, 'live');
    const stats = h('div', { class: 'stats' });
    const statEls = {};
    for (const [k, label] of [['done', 'Tiles done'], ['rendering', 'Rendering'], ['failed', 'Failed'],
      ['elapsed', 'Elapsed'], ['workers', 'Workers'], ['spp', 'Samples / px'], ['photons', 'Photon tasks'], ['frames', 'Frames done']]) {
      statEls[k] = h('div', { class: 'v' });
      stats.append(h('div', { class: 'stat', 'data-stat': k }, h('div', { class: 'k' }, label), statEls[k]));
    }
    const bar = progressBar({ total: 0, done: 0, rendering: 0, failed: 0 });
    const sceneBody = h('div', { class: 'panel-body' }, h('span', { class: 'muted' }, 'loading…'));
    const tilesBody = h('tbody');
    const tilesCount = h('span', { class: 'right muted' });
    const logPanel = h('section', { class: 'panel wide', hidden: true },
      h('h2', null, 'Worker log'), h('pre', { class: 'log' }));
    // A sequence (job.frames > 1): the preview and tile map show one frame, `shown`; they follow
    // the frame rendering now until a frame is picked in the strip.
    let frames = null;
    let shown = 0;
    let pinned = false;
    const isSeq = () => !!job && job.frames > 1;
    const frameNo = (i) => job.frame_start + i * job.frame_step;
    const perFrame = () => (isSeq() ? job.frame_tiles : job.counts.total);
    // A sequence's tile map is the shown frame's tiles, from its frame route (a page of the job's tiles
    // would not hold a big shot's frame); a still's are the job's, read page by page (tiles_next).
    let frameTiles = null;
    const shownTiles = () => (!job ? null : isSeq() ? frameTiles : job.tiles);
    const strip = frameStrip(id, (i, pick) => showFrame(i, pick), (i, url) => {
      shown = i;
      img.src = url;
      setText(previewInfo, `frame ${frameNo(i)} · playing`);
      strip.update(frames, shown);
      schedule();
    });

    root.append(
      h('div', { class: 'crumb' }, h('a', { href: '#/' }, 'Jobs'), ' / '),
      h('div', { class: 'page-head' }, title, state, stage, waiting, sub,
        h('div', { class: 'actions' }, cancel, retry, del, exr)),
      errorBox,
      h('div', { class: 'job-grid' },
        h('section', { class: 'panel' },
          h('h2', null, 'Preview', h('label', { class: 'right' }, gridToggle, ' tile grid')),
          h('div', { class: 'panel-body' },
            h('div', { class: 'viewer' },
              h('div', null, previewFrame, h('div', { class: 'frame-caption' }, previewInfo, liveLabel)),
              h('div', null, map, h('div', { class: 'frame-caption' }, h('span', null, 'tile map'), tilesCount))),
            legend, detailLine)),
        h('div', { class: 'side' },
          h('section', { class: 'panel' }, h('h2', null, 'Progress'), stats, h('div', { class: 'panel-body' }, bar)),
          h('section', { class: 'panel' }, h('h2', null, 'Scene'), sceneBody)),
        strip.el,
        h('section', { class: 'panel wide' }, h('h2', null, 'Tiles'),
          h('div', { class: 'table-wrap tiles-scroll' },
            h('table', { class: 'cards', id: 'tiles-table' },
              h('thead', null, h('tr', null, ['Tile', 'State', 'Worker', 'Attempts', 'Time', 'Error']
                .map((x, i) => h('th', { class: i === 3 || i === 4 ? 'num' : null }, x)))),
              tilesBody))),
        logPanel));

    let cells = [];
    let marks = [];
    let tileRows = [];

    function buildTiles() {
      const film = scene.film;
      const total = perFrame();
      const rects = tileRects(film, total);
      for (const el of [previewFrame, map]) el.style.aspectRatio = `${film.width} / ${film.height}`;
      map.replaceChildren();
      overlay.replaceChildren();
      tilesBody.replaceChildren();
      cells = rects.map((r, n) => {
        const cell = h('div', { class: 'tile queued', 'data-tile': n, role: 'gridcell', tabindex: -1, onclick: () => select(n) }, h('span'));
        placeRect(cell, r, film);
        map.append(cell);
        return cell;
      });
      marks = rects.map((r) => {
        const m = h('div', { class: 'ot queued' });
        placeRect(m, r, film);
        overlay.append(m);
        return m;
      });
      tileRows = rects.map((_, n) => {
        const tds = ['Tile', 'State', 'Worker', 'Attempts', 'Time', 'Error'].map((label, i) =>
          h('td', { 'data-label': label, class: i === 3 || i === 4 ? 'num' : i === 5 ? 'cell-error' : null }));
        const tr = h('tr', { 'data-tile': n, onclick: () => select(n) }, tds);
        tilesBody.append(tr);
        return { tr, tds, badge: null };
      });
    }

    function select(n) {
      if (selected != null && cells[selected]) cells[selected].classList.remove('sel');
      selected = n;
      if (cells[n]) cells[n].classList.add('sel');
      renderDetail();
    }

    function renderDetail() {
      const t = (shownTiles() || [])[selected];
      if (!t) return;
      const parts = [h('b', null, isSeq() ? `Frame ${frameNo(shown)} · tile ${selected}` : `Tile ${t.index}`), ` · ${t.state}`];
      if (t.worker) parts.push(` · ${t.worker}`);
      parts.push(` · ${t.attempts} attempt${t.attempts === 1 ? '' : 's'}`);
      if (t.seconds != null) parts.push(` · ${fmtDuration(t.seconds)}`);
      if (t.state === 'rendering' && t.progress != null) parts.push(` · ${Math.round(100 * t.progress)}%`);
      if (t.error) parts.push(h('div', { class: 'cell-error' }, t.error));
      detailLine.replaceChildren(...parts);
    }

    function recount() {
      if (isSeq()) return; // the job's counts come with the progress events: only the shown frame's tiles are here
      const c = { total: job.tiles.length };
      for (const s of TILE_STATES) c[s] = 0;
      for (const t of job.tiles) c[t.state] = (c[t.state] || 0) + 1;
      job.counts = { ...job.counts, ...c };
    }

    function schedule() {
      if (frame) return;
      frame = requestAnimationFrame(() => { frame = 0; render(); });
    }

    function render() {
      if (!job || stopped) return;
      setText(title, job.name || '(unnamed)');
      document.title = `${job.name || job.id} · clfarm`;
      setBadge(state, job.state);
      setText(liveLabel, job.state === 'done' ? 'final' : TERMINAL.has(job.state) ? job.state : es ? 'live' : 'updating');
      cancel.hidden = !ACTIVE.has(job.state);
      retry.hidden = !RETRYABLE.has(job.state);
      del.hidden = job.state === 'assembling';
      waiting.hidden = !job.waiting_for;
      setText(waiting, job.waiting_for ? `waiting: ${job.waiting_for}` : '');
      const exrReady = isSeq() ? !!(frames && frames.frames[shown] && frames.frames[shown].state === 'done') : job.state === 'done';
      if (isSeq()) {
        exr.href = `/v1/jobs/${id}/frames/${frameNo(shown)}/image.exr`;
        exr.download = `${job.name || id}.${String(frameNo(shown)).padStart(4, '0')}.exr`;
        setText(exr, `Download frame ${frameNo(shown)}`);
      }
      exr.classList.toggle('disabled', !exrReady);
      exr.setAttribute('aria-disabled', String(!exrReady));

      errorBox.hidden = !job.error;
      setText(errorBox, job.error || '');
      const c = job.counts;
      setText(statEls.done, `${c.done} / ${c.total}`);
      setText(statEls.rendering, c.rendering);
      setText(statEls.failed, c.failed);
      statEls.failed.classList.toggle('stale', c.failed > 0);
      setText(statEls.elapsed, fmtDuration(elapsed(job)));
      const busy = new Set(farm.workers.filter((w) => w.alive && w.job === job.id).map((w) => w.id));
      for (const t of shownTiles() || []) if (t.state === 'rendering' && t.worker) busy.add(t.worker);
      setText(statEls.workers, busy.size);
      setText(statEls.spp, job.spp);
      const pc = job.photon_counts;
      statEls.photons.parentElement.hidden = !pc;
      if (pc) setText(statEls.photons, `${pc.done} / ${pc.total}`);
      stage.hidden = !job.stage || job.stage === 'tiles';
      const preparing = (shownTiles() || []).find((t) => t.phase && t.phase.startsWith('preparing:'));
      setText(stage, job.stage === 'photons' ? 'photon pass · gather tiles wait'
        : job.stage === 'gather' ? 'gather'
        : job.stage === 'preparing' ? `preparing the scene${preparing ? ` · ${preparing.phase.slice(10)}` : ''}` : '');
      bar.update(c);
      const st = shownTiles() || [];
      setText(tilesCount, isSeq() ? `frame ${frameNo(shown)}: ${st.filter((t) => t.state === 'done').length} of ${st.length} done`
        : `${c.done} of ${c.total} done`);
      statEls.frames.parentElement.hidden = !isSeq();
      if (isSeq()) setText(statEls.frames, `${job.frames_done} / ${job.frames}`);
      if (job.log && job.log.length) {
        logPanel.hidden = false;
        setText($('.log', logPanel), job.log.join('\n'));
      }
      if (!shownTiles() || !cells.length) return;
      shownTiles().forEach((t, n) => {
        const cell = cells[n];
        if (!cell) return;
        const sel = n === selected ? ' sel' : '';
        if (cell.className !== `tile ${t.state}${sel}`) cell.className = `tile ${t.state}${sel}`;
        cell.dataset.state = t.state;
        const label = t.state === 'rendering' ? (t.worker || '') : t.state === 'failed' ? '!' : t.state === 'done' ? '' : String(n);
        setText(cell.firstChild, label);
        cell.title = `tile ${n}: ${t.state}${t.worker ? ` on ${t.worker}` : ''}, ${t.attempts} attempt(s)${t.error ? `\n${t.error}` : ''}`;
        marks[n].className = `ot ${t.state}`;
        const row = tileRows[n];
        row.tr.dataset.state = t.state;
        row.tr.classList.toggle('error-row', t.state === 'failed');
        const [idx, st, wk, at, tm, er] = row.tds;
        setText(idx, n);
        if (!row.badge) st.append((row.badge = badge(t.state)));
        else setBadge(row.badge, t.state);
        setText(wk, t.worker || '—');
        setText(at, t.attempts);
        setText(tm, t.seconds != null ? fmtDuration(t.seconds) : t.state === 'rendering' && t.progress != null ? `${Math.round(100 * t.progress)}%` : '—');
        setText(er, t.error || '');
      });
      renderDetail();
    }

    // The preview: fetched with the token (no cookie needed), shown from a blob URL,
    // at most one request in flight and a few per second, so it fills in as tiles land.
    let preview = { busy: false, again: false, last: 0, url: null, version: 0 };
    function refreshPreview() {
      if (stopped) return;
      if (preview.busy) { preview.again = true; return; }
      preview.busy = true;
      preview.again = false;
      const wait = Math.max(0, 300 - (Date.now() - preview.last));
      setTimeout(async () => {
        try {
          const path = isSeq() ? `/v1/jobs/${id}/frames/${frameNo(shown)}/preview.png` : `/v1/jobs/${id}/preview.png`;
          const blob = await (await request(path)).blob();
          if (stopped) return;
          const url = URL.createObjectURL(blob);
          img.onload = () => { if (preview.url && preview.url !== url) URL.revokeObjectURL(preview.url); preview.url = url; };
          img.src = url;
          preview.version += 1;
          img.dataset.version = String(preview.version);
          const st = shownTiles() || [];
          setText(previewInfo, isSeq() ? `frame ${frameNo(shown)} · ${st.filter((t) => t.state === 'done').length}/${st.length} tiles`
            : `preview · ${job.counts.done}/${job.counts.total} tiles`);
        } catch (e) {
          if (e.status !== 404) toast(e.message);
        } finally {
          preview.busy = false;
          preview.last = Date.now();
          if (preview.again) refreshPreview();
        }
      }, wait);
    }

    function applyTileEvent(d) {
      const tiles = shownTiles();
      const n = d.tile == null ? -1 : isSeq() ? d.tile - shown * job.frame_tiles : d.tile;
      if (!tiles || !tiles[n]) return isSeq() && d.tile != null; // a sequence's tile of a frame not shown
      const t = tiles[n];
      if (d.state) t.state = d.state;
      if (d.worker !== undefined && d.state !== 'queued') t.worker = d.worker;
      if (d.state === 'queued') t.worker = null;
      if (d.attempt != null) t.attempts = d.attempt;
      if (d.seconds != null) t.seconds = d.seconds;
      if (d.message) t.error = d.message;
      if (d.state === 'rendering') t.progress = 0;
      recount();
      schedule();
      return true;
    }

    function openEvents() {
      if (es || stopped || TERMINAL.has(job.state)) return;
      es = new EventSource(`/v1/jobs/${id}/events`, { withCredentials: true });
      const on = (type, fn) => es.addEventListener(type, (e) => {
        let d = {};
        try { d = JSON.parse(e.data || '{}'); } catch (_) { /* not ours */ }
        fn(d, e);
      });
      on('snapshot', (d) => { job.state = d.state; schedule(); setLive(true); });
      on('tile', (d) => {
        applyTileEvent(d);
        if (d.state === 'done' && (!isSeq() || Math.floor(d.tile / job.frame_tiles) === shown)) refreshPreview();
      });
      on('frame', (d) => {
        if (!frames || !frames.frames[d.index]) return;
        frames.frames[d.index].state = d.state;
        frames.done = frames.frames.filter((f) => f.state === 'done').length;
        if (d.state === 'done') job.frames_done = frames.done;
        follow();
      });
      on('progress', (d) => {
        if (!isSeq() || d.total == null) return;
        job.counts = { ...job.counts, done: d.done, total: d.total };
        schedule();
      });
      on('takeover', (d) => { applyTileEvent({ ...d, state: 'rendering' }); });
      on('retry', () => refetch());
      on('stage', () => refetch());
      on('preparing', () => refetch());
      on('blocklisted', () => refetch());
      on('state', (d) => {
        job.state = d.state;
        job[`${d.state}_at`] = now(); // until the next fetch brings the farm's own time
        schedule();
        if (TERMINAL.has(d.state)) {
          closeEvents();
          refetch().then(refreshPreview);
        }
      });
      on('error', (d, e) => {
        if (e.data) { // the farm's own "error" event: a tile failed, or the job did
          if (!applyTileEvent(d) && d.message) { job.error = d.message; schedule(); }
          return;
        }
        // The connection dropped: EventSource reconnects by itself unless the server refused
        // it (the cookie lapsed, say); then renew the session and open a new one.
        if (es && es.readyState === EventSource.CLOSED) {
          closeEvents();
          setLive(false, 'reconnecting');
          setTimeout(async () => {
            try { await openSession(auth.token); } catch (_) { /* the poll shows the error */ }
            openEvents();
          }, 1500);
        }
      });
    }

    function closeEvents() {
      if (es) { es.close(); es = null; }
    }

    // The frame the preview and tile map show: the one picked, or the first not done yet.
    function follow() {
      if (!frames) return;
      if (!pinned) {
        const next = frames.frames.findIndex((f) => f.state !== 'done');
        const target = next < 0 ? frames.frames.length - 1 : next;
        if (target !== shown) { showFrame(target, false); return; }
      }
      strip.update(frames, shown, scene && scene.animation && scene.animation.fps);
      schedule();
    }

    function showFrame(i, pick) {
      if (pick) pinned = true;
      shown = i;
      selected = null;
      if (frames) strip.update(frames, shown);
      detailLine.replaceChildren('Select a tile for its details.');
      schedule();
      refreshPreview();
      if (isSeq()) loadFrameTiles().then(schedule);
    }

    // The shown frame's tiles (indexed within the frame); a response for a frame no longer shown is dropped.
    async function loadFrameTiles() {
      const want = shown;
      const info = await api(`/v1/jobs/${id}/frames/${frameNo(want)}`);
      if (!stopped && want === shown) frameTiles = info.tiles;
    }

    // The job: a sequence's without tiles (and its frames listing, page by page), a still's with every tile.
    async function fetchJob() {
      const head = await api(`/v1/jobs/${id}?tiles=false`);
      if (head.frames > 1) return head;
      let page = await api(`/v1/jobs/${id}`);
      const tiles = page.tiles || [];
      while (page.tiles_next != null && !stopped) {
        page = await api(`/v1/jobs/${id}?tiles_from=${page.tiles_next}`);
        tiles.push(...(page.tiles || []));
      }
      return { ...page, tiles };
    }

    async function fetchFrames() {
      let page = await api(`/v1/jobs/${id}/frames`);
      const all = page.frames;
      while (page.next != null && !stopped) {
        page = await api(`/v1/jobs/${id}/frames?from=${page.next}`);
        all.push(...page.frames);
      }
      return { ...page, frames: all, next: null };
    }

    async function refetch() {
      const fresh = await fetchJob();
      if (stopped) return;
      const first = !job;
      job = fresh;
      if (isSeq()) {
        frames = await fetchFrames();
        if (stopped) return;
        await loadFrameTiles();
        if (stopped) return;
      }
      if (first || cells.length !== perFrame()) {
        if (!scene) {
          scene = await api(`/v1/jobs/${id}/scene`);
          sceneBody.replaceChildren(sceneSummary(scene, job));
        }
        buildTiles();
        refreshPreview();
      }
      if (isSeq()) follow();
      render();
      openEvents();
    }

    // Delete, once confirmed: the job, its tiles and its image go; back to the jobs list.
    async function remove() {
      const what = job ? `${job.name || job.id} (${job.state})` : id;
      if (!window.confirm(`Delete job ${what}? Its tiles and image are deleted too.`)) return;
      del.disabled = true;
      try {
        await api(`/v1/jobs/${id}`, { method: 'DELETE' });
        toast(`Deleted ${job ? job.name || job.id : id}`, 'info');
        location.hash = '#/';
      } catch (e) {
        toast(e.message);
      } finally {
        del.disabled = false;
      }
    }

    async function act(verb, btn) {
      btn.disabled = true;
      try {
        const updated = await jobAction(job, verb);
        Object.assign(job, updated, { tiles: job.tiles });
        schedule();
        await refetch();
      } catch (e) {
        toast(e.message);
      } finally {
        btn.disabled = false;
      }
    }

    // The event stream carries every change; a slow poll adds what events do not
    // (per-tile progress, log lines) and heals a missed event.
    const poll = poller(async () => {
      if (job && TERMINAL.has(job.state) && !es) {
        render(); // keeps elapsed honest; nothing else changes
        return;
      }
      try {
        await refetch();
      } catch (e) {
        if (e.status === 404) {
          root.replaceChildren(h('div', { class: 'empty' }, `Job ${id} not found. `, h('a', { href: '#/' }, 'All jobs')));
          poll.stop();
          return;
        }
        throw e;
      }
    }, POLL_MS + 500);
    const unsubscribe = onWorkers(schedule);
    return {
      stop() {
        stopped = true;
        poll.stop();
        unsubscribe();
        closeEvents();
        strip.close();
        if (preview.url) URL.revokeObjectURL(preview.url);
      },
    };
  }

  // -- workers view -------------------------------------------------------------------------
  function deviceCell(device) {
    if (!device) return '—';
    const at = device.indexOf(' on ');
    if (at < 0) return device;
    return h('span', null, h('span', { class: 'device' }, device.slice(0, at)),
      h('span', { class: 'device-platform' }, device.slice(at + 4)));
  }

  function workersView(root) {
    const sub = h('span', { class: 'sub' });
    const tbody = h('tbody');
    const th = (label, cls) => h('th', { class: cls, scope: 'col' }, label);
    const table = h('table', { class: 'cards', id: 'workers-table' },
      h('thead', null, h('tr', null, th('Worker'), th('Device'), th('State'), th('Last heartbeat', 'num'),
        th('Tiles rendered', 'num'), th('Failures', 'num'), th('Scenes built', 'num'))),
      tbody);
    const empty = h('div', { class: 'empty', hidden: true }, 'No workers are registered. Start one with ', h('code', null, 'clfarm worker'), '.');
    root.append(
      h('div', { class: 'page-head' }, h('h1', null, 'Workers'), sub),
      h('section', { class: 'panel' }, h('div', { class: 'table-wrap' }, table), empty),
    );
    let loaded = false;

    function render(workers) {
      tbody.replaceChildren(...workers.map((w) => {
        const state = !w.alive
          ? badge('offline')
          : w.state === 'draining' || w.state === 'disabled'
            ? badge(w.state)
          : w.job
            ? h('span', null, badge('rendering'), ' ', h('a', { href: `#/jobs/${w.job}`, class: 'mono' }, w.job), w.tile != null ? ` · tile ${w.tile}` : w.photon_task != null ? ` · photons ${w.photon_task}` : '')
            : badge('idle');
        const ago = w.seen_ago ?? (now() - w.last_seen);  // the farm's clock: a browser's may be off by hours
        const shown = !w.alive ? 'offline' : w.state === 'draining' || w.state === 'disabled' ? w.state : w.job ? 'rendering' : 'idle';
        return h('tr', { 'data-worker': w.id, 'data-state': shown },
          h('td', { class: 'primary-cell' }, h('span', { class: `alive-dot${w.alive ? '' : ' off'}` }),
            h('span', { class: 'job-name' }, w.host || w.id),
            h('span', { class: 'job-id' }, w.id + (w.pid ? ` · pid ${w.pid}` : '') + (w.tags && w.tags.length ? ` · tags ${w.tags.join(',')}` : ''))),
          h('td', { 'data-label': 'Device', title: w.device || '' }, deviceCell(w.device)),
          h('td', { 'data-label': 'State' }, state),
          h('td', { class: `num${ago > 10 ? ' stale' : ''}`, 'data-label': 'Last heartbeat', title: fmtClock(w.last_seen) }, w.last_seen ? `${fmtDuration(ago)} ago` : '—'),
          h('td', { class: 'num', 'data-label': 'Tiles rendered' }, w.tiles_done),
          h('td', { class: `num${w.tiles_failed ? ' stale' : ''}`, 'data-label': 'Failures' }, w.tiles_failed),
          h('td', { class: 'num', 'data-label': 'Scenes built' }, w.scenes_built));
      }));
      const alive = workers.filter((w) => w.alive);
      setText(sub, loaded ? `${alive.length} alive · ${alive.filter((w) => w.job).length} rendering` : 'loading…');
      empty.hidden = !loaded || workers.length > 0;
      table.hidden = loaded && workers.length === 0;
    }

    const unsubscribe = onWorkers((ws) => { loaded = true; render(ws); });
    render(farm.workers);
    const ticker = setInterval(() => { if (loaded) render(farm.workers); }, 1000); // heartbeat ages
    return { stop() { unsubscribe(); clearInterval(ticker); } };
  }

  // -- routing and start-up ------------------------------------------------------------------
  let current = null;
  function route() {
    if (current) current.stop();
    const [path, query] = (location.hash.slice(1) || '/').split('?');
    const root = $('#view');
    root.replaceChildren();
    let m;
    let tab = 'jobs';
    document.title = 'clfarm';
    if ((m = path.match(/^\/jobs\/([0-9a-z]{6,32})$/))) current = jobView(root, m[1]);
    else if (path === '/workers') { tab = 'workers'; current = workersView(root); }
    else {
      const state = new URLSearchParams(query || '').get('state');
      current = jobsView(root, JOB_STATES.includes(state) ? state : null);
    }
    for (const a of document.querySelectorAll('.tabs a')) a.classList.toggle('active', a.dataset.view === tab);
    window.scrollTo(0, 0);
  }

  async function start() {
    $('#login').addEventListener('cancel', (e) => e.preventDefault()); // no way around the token
    $('#signout').addEventListener('click', async () => {
      try { await fetch('/v1/session', { method: 'DELETE', headers: authHeader(), credentials: 'same-origin' }); } catch (_) { /* offline */ }
      forgetToken();
      location.reload();
    });
    for (;;) {
      try {
        if (await openSession(auth.token)) break;
        forgetToken();
        await askToken();
        break;
      } catch (e) {
        setLive(false);
        await new Promise((r) => setTimeout(r, 2000));
      }
    }
    setLive(true);
    window.addEventListener('hashchange', route);
    route();
    poller(pollWorkers, POLL_MS);
  }

  if (document.readyState === 'loading') document.addEventListener('DOMContentLoaded', start);
  else start();
})();
