// The review page (GET /scenes/{id}/review; docs/REVIEW.md). Plain script, no build step.
// Data comes from the REST API with the reviewer's bearer token, asked once and kept in this
// tab's sessionStorage (never in a URL). State for tests and styling is on <body> data-*.
"use strict";

const TOKEN_KEY = "autolabel.review.token";
const FOLLOW_DELAY_MS = 2500; // the viewer reloads once the reviewer pauses this long
const QUEUE_LIMIT = 500; // the queue API's largest page
const SVG_NS = "http://www.w3.org/2000/svg";
const STATE_COLORS = {
  accepted: "var(--accepted)", rejected: "var(--rejected)", edited: "var(--edited)",
};

const $ = (id) => document.getElementById(id);
const match = location.pathname.match(/\/scenes\/(\d+)\/review\/?$/);
const sceneId = match ? Number(match[1]) : null;
const pinnedVersion = new URLSearchParams(location.search).get("version");

const st = {
  version: null, viewerUrl: null, queue: [], total: 0, elements: [], current: null,
  skipped: new Set(), busy: false, decided: 0, reloads: 0, followTimer: null,
};

class ApiError extends Error {
  constructor(status, message) { super(message); this.status = status; }
}

function token() { return sessionStorage.getItem(TOKEN_KEY); }

async function api(path, options = {}) {
  const headers = { Accept: "application/json", ...(options.headers || {}) };
  const t = token();
  if (t) headers.Authorization = `Bearer ${t}`;
  const r = await fetch(path, { ...options, headers, cache: "no-store" });
  const body = await r.json().catch(() => null);
  if (!r.ok) throw new ApiError(r.status, (body && body.message) || `${r.status} ${r.statusText}`);
  return body;
}

function setState(s) { document.body.dataset.state = s; }

function status(text, isError = false) {
  const el = $("status");
  el.textContent = text;
  el.classList.toggle("error", isError);
}

function askToken(message) {
  sessionStorage.removeItem(TOKEN_KEY);
  $("token-form").hidden = false;
  $("token-error").hidden = !message;
  $("token-error").textContent = message || "";
  document.body.dataset.token = "missing";
  $("token").value = "";
  $("token").focus();
}

$("token-form").addEventListener("submit", (e) => {
  e.preventDefault();
  const t = $("token").value.trim();
  if (!t) return;
  sessionStorage.setItem(TOKEN_KEY, t);
  document.body.dataset.token = "set";
  $("token-form").hidden = true;
  $("token").blur();
  if (st.version === null) start(); else render();
});

$("btn-forget").addEventListener("click", () => askToken(""));

function authFailed(err) {
  if (!(err instanceof ApiError) || (err.status !== 401 && err.status !== 403)) return false;
  if (err.status === 403) askToken(err.message);
  else askToken(token() ? `Token refused: ${err.message}` : "Reads need a token on this service.");
  return true;
}

async function start() {
  if (sceneId === null) { status("not a review page URL: expected /scenes/<id>/review", true); return; }
  setState("loading");
  try {
    const [scene, versions] = await Promise.all([
      api(`/scenes/${sceneId}`), api(`/scenes/${sceneId}/versions`),
    ]);
    const list = versions.versions;
    const v = pinnedVersion ? list.find((x) => String(x.number) === pinnedVersion) : list[list.length - 1];
    $("title").textContent = `Review: ${scene.name}`;
    if (!v) {
      $("subtitle").textContent = pinnedVersion ? `scene ${sceneId} has no version ${pinnedVersion}` : `scene ${sceneId} has no labels yet`;
      $("current-none").textContent = "Nothing to review.";
      setState("done");
      return;
    }
    st.version = v.number;
    st.viewerUrl = v.viewer_url || null;
    $("subtitle").textContent = `scene ${sceneId}, label version ${v.number} of ${list.length}` +
      (v.model_version ? `, model ${v.model_version}` : "");
    loadViewer();
    await refresh();
  } catch (err) {
    if (!authFailed(err)) status(`could not load the scene: ${err.message}`, true);
  }
}

function viewerSrc() {
  // The recording URL gets a counter so each reload fetches the current (reviewed) file.
  const u = new URL(st.viewerUrl);
  const rec = new URL(u.searchParams.get("url"));
  rec.searchParams.set("reload", String(st.reloads));
  u.searchParams.set("url", rec.toString());
  u.searchParams.set("hide_welcome_screen", "");
  return u.toString();
}

function loadViewer() {
  const frame = $("viewer");
  $("viewer-controls").hidden = !st.viewerUrl;
  if (!st.viewerUrl) {
    frame.hidden = true;
    $("viewer-empty").hidden = false;
    $("viewer-empty").textContent = `Version ${st.version} has no Rerun recording; the panel's map shows the elements.`;
    return;
  }
  st.reloads += 1;
  frame.hidden = false;
  frame.src = viewerSrc();
  document.body.dataset.viewerLoads = String(st.reloads);
}

function followDecisions() {
  clearTimeout(st.followTimer);
  if ($("follow").checked && st.viewerUrl) st.followTimer = setTimeout(loadViewer, FOLLOW_DELAY_MS);
}

async function refresh() {
  const q = `version=${st.version}`;
  const [queue, map] = await Promise.all([
    api(`/scenes/${sceneId}/review-queue?${q}&limit=${QUEUE_LIMIT}`),
    api(`/scenes/${sceneId}/map?${q}`),
  ]);
  st.queue = queue.items;
  st.total = queue.total;
  st.elements = map.elements;
  const ids = new Set(st.queue.map((i) => i.element_id));
  for (const id of [...st.skipped]) if (!ids.has(id)) st.skipped.delete(id);
  if (st.current === null || !ids.has(st.current)) st.current = pickNext();
  render();
}

function pickNext() {
  // Riskiest first; a skipped element comes back once every other one was seen.
  let next = st.queue.find((i) => !st.skipped.has(i.element_id));
  if (!next && st.queue.length) { st.skipped.clear(); next = st.queue[0]; }
  return next ? next.element_id : null;
}

function currentItem() { return st.queue.find((i) => i.element_id === st.current) || null; }

function render() {
  const item = currentItem();
  document.body.dataset.current = item ? String(item.element_id) : "";
  document.body.dataset.total = String(st.total);
  setState(st.busy ? "busy" : item ? "ready" : "done");
  renderCounts();
  renderCurrent(item);
  renderQueue();
  renderLocator(item);
}

function renderCounts() {
  const n = { pending: 0, accepted: 0, rejected: 0, edited: 0 };
  for (const e of st.elements) n[e.review_status] += 1;
  const box = $("counts");
  box.replaceChildren();
  for (const [k, v] of Object.entries(n)) {
    const s = document.createElement("span");
    s.append(`${k} `);
    const b = document.createElement("b");
    b.textContent = String(v);
    s.append(b);
    box.append(s);
  }
}

function renderCurrent(item) {
  const card = $("current-card");
  for (const id of ["btn-accept", "btn-reject", "btn-next"]) $(id).disabled = !item || st.busy;
  if (!item) {
    card.hidden = true;
    $("current-none").hidden = false;
    $("current-none").textContent = st.elements.length
      ? `Queue cleared: all ${st.elements.length} elements of version ${st.version} are decided.`
      : "This version has no elements.";
    return;
  }
  card.hidden = false;
  $("current-none").hidden = true;
  const pos = st.queue.indexOf(item) + 1;
  $("cur-position").textContent = `${pos} of ${st.total} pending` + (st.skipped.has(item.element_id) ? " (skipped before)" : "");
  $("cur-swatch").className = `swatch ${item.class_name}`;
  $("cur-class").textContent = item.class_name;
  $("cur-id").textContent = `element ${item.element_id}` + (item.element_key ? ` (${item.element_key})` : "");
  $("cur-meter").value = item.confidence;
  $("cur-conf").textContent = item.confidence.toFixed(2);
  $("cur-risk").textContent = item.risk.toFixed(2);
  $("cur-reasons").replaceChildren(...item.reasons.map((r) => {
    const li = document.createElement("li");
    li.textContent = r;
    return li;
  }));
}

function renderQueue() {
  $("queue-total").textContent = st.total > st.queue.length ? `(${st.queue.length} of ${st.total} shown)` : `(${st.total})`;
  const ol = $("queue");
  ol.replaceChildren(...st.queue.map((i) => {
    const li = document.createElement("li");
    li.dataset.element = String(i.element_id);
    li.classList.toggle("current", i.element_id === st.current);
    li.classList.toggle("skipped", st.skipped.has(i.element_id));
    const pos = document.createElement("span");
    pos.className = "pos";
    pos.textContent = String(i.position);
    const name = document.createElement("span");
    name.className = "name";
    const sw = document.createElement("span");
    sw.className = `swatch ${i.class_name}`;
    name.append(sw, `${i.class_name} ${i.element_id}`);
    const conf = document.createElement("span");
    conf.className = "conf";
    conf.textContent = i.confidence.toFixed(2);
    const why = document.createElement("span");
    why.className = "why";
    // the flags beyond the confidence (shown beside it)
    why.textContent = i.reasons.filter((r) => !r.startsWith("confidence ")).join("; ");
    why.title = i.reason;
    li.append(pos, name, why, conf);
    li.addEventListener("click", () => select(i.element_id));
    return li;
  }));
  const cur = ol.querySelector("li.current");
  if (cur) cur.scrollIntoView({ block: "nearest" });
}

function coords(geometry) {
  return geometry.type === "Polygon" ? [...geometry.coordinates[0]] : geometry.coordinates;
}

function svgEl(tag, attrs) {
  const el = document.createElementNS(SVG_NS, tag);
  for (const [k, v] of Object.entries(attrs)) el.setAttribute(k, String(v));
  return el;
}

function renderLocator(item) {
  // The scene's elements top-down in map metres (north up), coloured by review state like the
  // recording; the current element drawn last with a halo.
  const svg = $("locator");
  svg.replaceChildren();
  if (!st.elements.length) return;
  let [x0, y0, x1, y1] = [Infinity, Infinity, -Infinity, -Infinity];
  for (const e of st.elements) {
    x0 = Math.min(x0, e.bbox_m[0]); y0 = Math.min(y0, e.bbox_m[1]);
    x1 = Math.max(x1, e.bbox_m[2]); y1 = Math.max(y1, e.bbox_m[3]);
  }
  const pad = Math.max(x1 - x0, y1 - y0, 10) * 0.04;
  svg.setAttribute("viewBox", `${x0 - pad} ${-y1 - pad} ${x1 - x0 + 2 * pad} ${y1 - y0 + 2 * pad}`);
  svg.setAttribute("preserveAspectRatio", "xMidYMid meet");
  const path = (g) => coords(g).map(([x, y], k) => `${k ? "L" : "M"}${x} ${-y}`).join(" ") + (g.type === "Polygon" ? " Z" : "");
  const draw = (e, attrs) => {
    const p = svgEl("path", { d: path(e.geometry), "vector-effect": "non-scaling-stroke", ...attrs });
    if (e.review_status === "pending" || e.review_status === undefined) {
      p.addEventListener("click", () => select(e.id ?? e.element_id));
    }
    svg.append(p);
    return p;
  };
  for (const e of st.elements) {
    const s = e.review_status;
    draw(e, {
      class: "el", stroke: STATE_COLORS[s] || `var(--${e.class_name})`,
      "stroke-width": s === "rejected" ? 1 : 2, "stroke-dasharray": s === "rejected" ? "3 3" : "none",
    });
  }
  if (item) {
    draw(item, { class: "halo", "stroke-width": 10 });
    draw(item, { class: "el", stroke: "var(--current)", "stroke-width": 3 });
  }
}

function select(elementId) {
  if (!st.queue.some((i) => i.element_id === elementId)) return;
  st.current = elementId;
  render();
}

function next() {
  const item = currentItem();
  if (!item || st.busy) return;
  st.skipped.add(item.element_id);
  st.current = pickNext();
  status(`skipped element ${item.element_id}: it stays pending`);
  render();
}

async function decide(decision) {
  const item = currentItem();
  if (!item || st.busy) return;
  if (!token()) { askToken("A decision needs a reviewer token."); return; }
  st.busy = true;
  const t0 = performance.now();
  render();
  try {
    const review = await api(`/elements/${item.element_id}/review`, {
      method: "POST",
      headers: { "Content-Type": "application/json" },
      body: JSON.stringify({ decision }),
    });
    st.decided += 1;
    document.body.dataset.decided = String(st.decided);
    status(`${decision === "accept" ? "accepted" : "rejected"} ${item.class_name} ${item.element_id} (review ${review.id} by ${review.reviewer})`);
    st.skipped.delete(item.element_id);
    st.current = null;
    followDecisions();
  } catch (err) {
    if (!authFailed(err)) status(`${decision} of element ${item.element_id} failed: ${err.message}`, true);
  } finally {
    st.busy = false;
  }
  try {
    await refresh();
  } catch (err) {
    if (!authFailed(err)) status(`could not reload the queue: ${err.message}`, true);
  }
  // key to the refreshed queue on screen (the decision's POST and the two reads)
  document.body.dataset.decisionMs = String(Math.round(performance.now() - t0));
}

$("btn-accept").addEventListener("click", () => decide("accept"));
$("btn-reject").addEventListener("click", () => decide("reject"));
$("btn-next").addEventListener("click", next);
$("btn-reload").addEventListener("click", () => { clearTimeout(st.followTimer); loadViewer(); });

document.addEventListener("keydown", (e) => {
  if (e.ctrlKey || e.metaKey || e.altKey || e.repeat) return;
  const t = e.target;
  if (t instanceof HTMLInputElement || t instanceof HTMLTextAreaElement) return;
  const action = { a: () => decide("accept"), r: () => decide("reject"), n: next, m: loadViewer }[e.key.toLowerCase()];
  if (action) { e.preventDefault(); action(); }
});

// The viewer takes the keyboard focus when it (re)loads. Taken while the pointer is not over it,
// the focus comes back to the panel, so the keys keep deciding; a reviewer who clicked into the
// viewer keeps it there and is told how to come back.
let pointerOnViewer = false;
$("viewer").addEventListener("mouseenter", () => { pointerOnViewer = true; });
$("viewer").addEventListener("mouseleave", () => { pointerOnViewer = false; });
window.addEventListener("blur", () => {
  setTimeout(() => {
    if (document.activeElement !== $("viewer")) return;
    if (pointerOnViewer) $("focus-hint").hidden = false;
    else $("panel").focus();
  }, 0);
});
window.addEventListener("focus", () => { $("focus-hint").hidden = true; });

// Reads may be open: load at once, and ask for the token the decisions need beside it.
if (!token()) askToken("");
start();
