// /ui: wires the model, the tree panel, the 3D view and the live updates together.

import { ApiError, getJSON, getToken, setToken } from "./api.js";
import { Live } from "./live.js";
import { Model } from "./model.js";
import { FrameView } from "./scene.js";
import { showDetails, TreePanel } from "./tree.js";

const FIXED_KEY = "framegraph.fixed";
const CONSISTENCY_MS = 500;
const MIN_REFRESH_MS = 30; // a fast change stream is read at most ~30 times a second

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

// Read the graph once: edges every time, frames when the edge set changed, loop
// residuals at most every CONSISTENCY_MS. Calls that arrive meanwhile coalesce.
async function refresh({ force = false } = {}) {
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
  lastStart = performance.now();
  busy = true;
  try {
    const now = performance.now();
    const loopsDue = now - lastConsistency > CONSISTENCY_MS;
    if (loopsDue) lastConsistency = now;
    // the edges and (when due) the loops in parallel; frames only when the edges changed
    const [edgesBody, loopsBody] = await Promise.all([
      getJSON("/transforms"), loopsDue ? getJSON("/consistency") : null]);
    const edges = edgesBody.transforms;
    const edgeSet = JSON.stringify(edges.map((e) => [e.parent, e.child]));
    if (edgeSet !== framesTopology || !model.frames.length) {
      const [framesBody, newLoops] = await Promise.all([
        getJSON("/frames"), loopsDue ? null : getJSON("/consistency")]);
      model.setFrames(framesBody.frames);
      if (newLoops) model.setLoops(newLoops.loops);
      framesTopology = edgeSet;
    }
    if (loopsBody) model.setLoops(loopsBody.loops);
    model.setEdges(edges);
    fillFixed();
    tree.update(model);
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
    needsToken = false;
    document.body.dataset.ready = "1";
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
  refresh();
});
$("fit").addEventListener("click", () => {
  needFit = true;
  refresh();
});

const live = new Live(() => refresh(), (mode) => {
  const badge = $("live");
  badge.textContent = mode === "stream" ? "live: stream" : "live: polling 10 Hz";
  badge.className = `badge ${mode}`;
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
  frames: () => [...view.positions.keys()],
  version: () => view.version,
  fixed: () => fixed,
  select,
};

refresh();
live.start();
