// /ui: wires the model, the tree panel, the 3D view and the live updates together.

import { ApiError, getJSON, getJSONIfChanged, getToken, setToken } from "./api.js";
import { Live } from "./live.js";
import { edgeKey, Model } from "./model.js";
import { FrameView } from "./scene.js";
import { showDetails, TreePanel } from "./tree.js";

const FIXED_KEY = "framegraph.fixed";
const CONSISTENCY_MS = 500;
const MIN_REFRESH_MS = 30; // the graph is read at most ~30 times a second
const FULL_MS = 1000; // an unconditional read of the edges at least this often
const META_MS = 250; // under a stream: the edges' samples, rates and ages this often
const LONG_POLL_S = 1; // polling: how long the service may hold a read while nothing changes

const $ = (id) => document.getElementById(id);
const model = new Model();
const status = $("status");
const fixedSelect = $("fixed");
let fixed = sessionStorage.getItem(FIXED_KEY);
let selected = null;
let lastConsistency = 0;
let framesTopology = null;
let busy = false;
let again = false;
let needFit = true;
let needsToken = false; // a 401: wait for the token instead of asking 10 times a second
let lastStart = 0;
let timer = null;
let edgesEtag = null;
let lastFull = 0;
let loopsBusy = false;
let metaTimer = null;
const moved = new Map(); // edgeKey -> { rec, at }: moved from the stream at `at`

const view = new FrameView($("view"), { onPick: (name) => select(name) });
const tree = new TreePanel($("tree"), $("filter"), { onSelect: (name) => select(name) });

function setStatus(text) {
  status.textContent = text || "";
}

function fillFixed() {
  const names = model.frames.filter((f) => f.kind !== "image").map((f) => f.name);
  if (!fixed || !names.includes(fixed)) fixed = model.defaultFixed();
  const have = [...fixedSelect.options].map((o) => o.value);
  if (have.join("\n") !== names.join("\n")) {
    fixedSelect.replaceChildren(...names.map((n) => new Option(n, n)));
  }
  if (fixed) fixedSelect.value = fixed;
}

// Read the graph once: edges every time (a conditional read: a 304 when nothing changed,
// but an answer at least every FULL_MS, for ages and staleness; with longPoll the service
// holds it up to LONG_POLL_S until a write lands, and the answer "held" says the next poll
// will be held too), frames when the edge set changed, loop residuals at most every
// CONSISTENCY_MS (not waited for: the triads move without them). Calls that arrive
// meanwhile coalesce.
async function refresh({ force = false, longPoll = false } = {}) {
  if (needsToken && !force) return;
  if (busy) {
    again = true;
    return;
  }
  const wait = lastStart + MIN_REFRESH_MS - performance.now();
  if (wait > 0) {
    if (!timer) timer = setTimeout(() => { timer = null; refresh(); }, wait);
    return;
  }
  const started = performance.now();
  lastStart = started;
  busy = true;
  try {
    const conditional = !force && model.frames.length && edgesEtag && started - lastFull < FULL_MS;
    // polling: the service holds a conditional read until a write lands (a long poll)
    const held = conditional && longPoll;
    const got = await getJSONIfChanged("/transforms", held ? { wait: LONG_POLL_S } : null,
      conditional ? edgesEtag : null);
    if (got.notModified) {
      if (started - lastConsistency > CONSISTENCY_MS && model.redundant.length) readLoops();
    } else {
      await takeEdges(got, started);
    }
    needsToken = false;
  } catch (err) {
    if (err instanceof ApiError && err.status === 401) {
      needsToken = true;
      setStatus(getToken() ? "the service refused this token: type the read token"
        : "this service needs a read token: type it in the token box");
      $("token").focus();
    } else {
      setStatus(`could not read the graph: ${err.message}`);
    }
  } finally {
    busy = false;
    if (again) {
      again = false;
      refresh();
    }
  }
  // the service tags its answers, so the next poll is a long poll it holds: go on at once
  return longPoll && edgesEtag ? "held" : null;
}

// A GET /transforms answer (read from `started`) into the model, and on the page.
async function takeEdges(got, started) {
  edgesEtag = got.etag;
  lastFull = started;
  const edges = got.body.transforms;
  const edgeSet = JSON.stringify(edges.map((e) => [e.parent, e.child]));
  const topologyChanged = edgeSet !== framesTopology || !model.frames.length;
  if (topologyChanged) {
    model.setFrames((await getJSON("/frames")).frames);
    framesTopology = edgeSet;
  }
  model.setEdges(edges);
  // a record from the stream that arrived after this read started may be newer
  for (const [key, { rec, at }] of moved) {
    if (at < started) moved.delete(key);
    else model.applySetEdge(rec);
  }
  if (topologyChanged || started - lastConsistency > CONSISTENCY_MS) readLoops();
  show();
  document.body.dataset.ready = "1";
}

// The loop residuals (GET /consistency), one read at a time; the view follows when they come.
function readLoops() {
  if (loopsBusy) return;
  loopsBusy = true;
  lastConsistency = performance.now();
  getJSON("/consistency").then((body) => {
    model.setLoops(body.loops);
    show();
  }).catch(() => {}).finally(() => { loopsBusy = false; });
}

// Show the model: the fixed-frame list, the tree, the 3D view, the selected frame.
function show({ treeToo = true } = {}) {
  if (!model.frames.length) return;
  fillFixed();
  if (treeToo) tree.update(model);
  if (fixed) {
    view.update(model, fixed);
    if (needFit) {
      needFit = false;
      if (view.fit()) view.update(model, fixed);
      view.fit();
    }
  }
  if (selected) details(); // its lookup does not hold up the next refresh
  const away = model.frames.filter((f) => f.kind !== "image" && !view.positions.has(f.name));
  setStatus(away.length ? `not connected to ${fixed}: ${away.map((f) => f.name).join(", ")}` : "");
}

// Change records from the stream: a known edge moves at once (no read); anything else
// (a new edge or frame, a removal, a robot) reads the graph. The edges' other fields
// (samples, rate, age) follow in a read at most every META_MS.
function applyChanges(records) {
  if (!model.frames.length || needsToken) return refresh();
  const at = performance.now();
  let full = false;
  let any = false;
  for (const rec of records) {
    if (rec && rec.type === "SetEdge" && model.applySetEdge(rec)) {
      moved.set(edgeKey(rec), { rec, at });
      any = true;
    } else {
      full = true;
    }
  }
  if (any && !full) show({ treeToo: false });
  if (full) {
    refresh();
  } else if (!metaTimer) {
    metaTimer = setTimeout(() => { metaTimer = null; refresh(); }, META_MS);
  }
  return null;
}

let detailsBusy = false;
let detailsSeq = 0;

// The selected frame's T_fixed_frame (one lookup in flight at a time; a newer selection's
// answer is never overwritten by an older one).
async function details({ force = false } = {}) {
  if (detailsBusy && !force) return;
  detailsBusy = true;
  const seq = ++detailsSeq;
  try {
    await showSelected(seq);
  } finally {
    if (seq === detailsSeq) detailsBusy = false;
  }
}

async function showSelected(seq) {
  const name = selected;
  let lookup = null;
  let error = null;
  if (model.kinds.get(name) === "image") {
    error = `${name} is an image frame (2D pixels): it has no 3D pose; see its projection edge`;
  } else {
    try {
      lookup = await getJSON("/lookup", { target: fixed, source: name });
    } catch (err) {
      error = `${err.code || "error"}: ${err.message}`;
    }
  }
  if (seq === detailsSeq && name === selected) {
    showDetails($("details"), name, fixed, lookup, error, model.edgesOf(name));
  }
}

function select(name) {
  selected = name;
  tree.select(name);
  view.select(name);
  details({ force: true });
}

fixedSelect.addEventListener("change", () => {
  fixed = fixedSelect.value;
  sessionStorage.setItem(FIXED_KEY, fixed);
  needFit = true;
  show(); // from the data at hand: a read may be held by the service for a while
  refresh();
});
$("fit").addEventListener("click", () => {
  needFit = true;
  show();
});

// ?live=polling: no stream (as behind a proxy that buffers server-sent events)
const streamAllowed = new URLSearchParams(location.search).get("live") !== "polling";
const live = new Live({
  onTick: (longPoll) => refresh({ longPoll }),
  onChanges: (records) => applyChanges(records),
  onMode: (mode) => {
    const badge = $("live");
    badge.textContent = mode === "stream" ? "live: stream" : "live: polling";
    badge.className = `badge ${mode}`;
  },
  streamAllowed,
});

$("token").value = getToken();
$("token-form").addEventListener("submit", (ev) => {
  ev.preventDefault();
  setToken($("token").value.trim());
  live.restart();
  refresh({ force: true });
});
$("token-clear").addEventListener("click", () => {
  setToken("");
  $("token").value = "";
  live.restart();
  refresh({ force: true });
});

// for tests and the curious: the canvas position of a frame, what the view shows
window.framegraphView = {
  screenPosition: (name) => view.screenPosition(name),
  project: (xyz) => view.project(xyz),
  frames: () => [...view.positions.keys()],
  version: () => view.version,
  draws: () => view.draws,
  mode: () => live.mode,
  fixed: () => fixed,
  select,
};

refresh();
live.start();
