// The frame graph as the page sees it: frames, edges and their roles, the spatial tree,
// each frame's pose in a fixed frame, redundant edges and their loop residuals.
// Pure functions over the JSON of GET /frames, GET /transforms and GET /consistency.

// ---------------------------------------------------------------- 4x4 matrices (row-major)
export function identity() {
  return [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]];
}

export function matmul(a, b) {
  const out = [];
  for (let i = 0; i < 4; i++) {
    const row = [];
    for (let j = 0; j < 4; j++) {
      let s = 0;
      for (let k = 0; k < 4; k++) s += a[i][k] * b[k][j];
      row.push(s);
    }
    out.push(row);
  }
  return out;
}

// General inverse by Gauss-Jordan with partial pivoting; null when singular.
export function inverse(m) {
  const a = m.map((row, i) => [...row, ...identity()[i]]);
  for (let c = 0; c < 4; c++) {
    let p = c;
    for (let r = c + 1; r < 4; r++) if (Math.abs(a[r][c]) > Math.abs(a[p][c])) p = r;
    if (Math.abs(a[p][c]) < 1e-12) return null;
    [a[c], a[p]] = [a[p], a[c]];
    const d = a[c][c];
    for (let j = 0; j < 8; j++) a[c][j] /= d;
    for (let r = 0; r < 4; r++) {
      if (r === c) continue;
      const f = a[r][c];
      if (f !== 0) for (let j = 0; j < 8; j++) a[r][j] -= f * a[c][j];
    }
  }
  return a.map((row) => row.slice(4));
}

export function origin(m) {
  const w = m[3][3] || 1;
  return [m[0][3] / w, m[1][3] / w, m[2][3] / w];
}

// ---------------------------------------------------------------- edges
export function edgeKey(e) {
  return `${e.parent}\u0000${e.child}`;
}

// Update rate in Hz from the stamps of the edge's buffer (null when static or unknown).
export function edgeRate(e) {
  if (e.static || !(e.samples > 1) || e.first_stamp == null || e.last_stamp == null) return null;
  const span = e.last_stamp - e.first_stamp;
  return span > 0 ? (e.samples - 1) / span : null;
}

// "tree" or "redundant": the edge's own role; for a service from before edges had
// roles, a frame's first spatial parent (by name) is its tree parent.
export function edgeRole(e, kinds, spatialParents) {
  if (e.role) return e.role;
  if (kinds.get(e.parent) === "image") return "tree";
  const parents = spatialParents.get(e.child) || [];
  return parents.length === 0 || parents[0] === e.parent ? "tree" : "redundant";
}

// The frame pairs a loop's residual belongs to: its redundant edge when the report names
// it (parent, child), else every consecutive pair of its frames.
function loopPairs(loop) {
  if (loop.parent && loop.child) return [[loop.parent, loop.child]];
  if (loop.edge) {
    const e = loop.edge;
    return [Array.isArray(e) ? [e[0], e[1]] : [e.parent, e.child]];
  }
  const f = loop.frames || [];
  return f.map((a, i) => [a, f[(i + 1) % f.length]]);
}

// ---------------------------------------------------------------- the model
export class Model {
  constructor() {
    this.frames = [];            // GET /frames items
    this.edges = [];             // GET /transforms items, each with .role, .rate
    this.loops = [];             // GET /consistency loops
    this.kinds = new Map();      // name -> "spatial" | "image"
    this.treeParent = new Map(); // spatial child -> its tree edge
    this.children = new Map();   // name -> [child names] in the displayed tree
    this.redundant = [];         // redundant edges, each with .residual
    this.images = new Map();     // image frame -> its projection edge (image -> camera)
    this.topology = "";
    this.byKey = new Map();      // edgeKey -> edge
  }

  setFrames(frames) {
    this.frames = frames;
    this.kinds = new Map(frames.map((f) => [f.name, f.kind]));
  }

  setLoops(loops) {
    this.loops = loops || [];
    this._residuals();
  }

  setEdges(edges) {
    const spatialParents = new Map();
    for (const f of this.frames) {
      spatialParents.set(f.name, (f.parents || []).filter((p) => this.kinds.get(p) !== "image").sort());
    }
    this.edges = edges.map((e) => ({ ...e, role: edgeRole(e, this.kinds, spatialParents), rate: edgeRate(e) }));
    this.byKey = new Map(this.edges.map((e) => [edgeKey(e), e]));
    this.treeParent = new Map();
    this.children = new Map();
    this.redundant = [];
    this.images = new Map();
    const addChild = (p, c) => {
      if (!this.children.has(p)) this.children.set(p, []);
      this.children.get(p).push(c);
    };
    for (const e of this.edges) {
      if (e.role === "redundant") {
        this.redundant.push(e);
      } else if (this.kinds.get(e.parent) === "image" || e.kind === "projection") {
        // T_image_camera: the image hangs under its camera in the tree
        this.images.set(e.parent, e);
        addChild(e.child, e.parent);
      } else if (!this.treeParent.has(e.child)) {
        this.treeParent.set(e.child, e);
        addChild(e.parent, e.child);
      }
    }
    for (const list of this.children.values()) list.sort();
    this._residuals();
    this.topology = JSON.stringify([
      this.frames.map((f) => [f.name, f.kind]),
      this.edges.map((e) => [e.parent, e.child, e.role, e.kind]),
    ]);
  }

  // Move an edge the page knows from a change record (SetEdge of the change stream):
  // true when its matrix is now the record's; false when the record needs a full read
  // (a new edge, another kind) or is older than the edge's newest sample (ignored).
  applySetEdge(rec) {
    const e = this.byKey.get(edgeKey(rec));
    if (!e || !Array.isArray(rec.matrix) || (e.kind && rec.kind !== e.kind)) return false;
    const ns = rec.stamp_ns;
    if (ns != null && e.last_stamp_ns != null && ns < e.last_stamp_ns) return true; // older
    e.matrix = rec.matrix;
    e.kind = rec.kind;
    if (ns != null) {
      e.last_stamp_ns = ns;
      e.last_stamp = ns / 1e9;
    }
    return true;
  }

  _residuals() {
    const worst = new Map();
    for (const loop of this.loops) {
      if (loop.translation_error == null || loop.rotation_error_deg == null) continue;
      for (const [a, b] of loopPairs(loop)) {
        const key = [a, b].sort().join("\u0000");
        const old = worst.get(key);
        if (!old || loop.translation_error > old.translation) {
          worst.set(key, { translation: loop.translation_error, rotation: loop.rotation_error_deg });
        }
      }
    }
    for (const e of this.redundant) {
      e.residual = worst.get([e.parent, e.child].sort().join("\u0000")) || null;
    }
  }

  // The tree parent of a frame in the displayed tree (images under their camera).
  displayParent(name) {
    if (this.images.has(name)) return this.images.get(name).child;
    const e = this.treeParent.get(name);
    return e ? e.parent : null;
  }

  roots() {
    return this.frames.map((f) => f.name).filter((n) => this.displayParent(n) === null).sort();
  }

  // T_root_frame of a spatial frame along tree edges, and its root.
  _toRoot(name, memo) {
    if (memo.has(name)) return memo.get(name);
    memo.set(name, null); // a cycle (should not happen) gives no pose
    const e = this.treeParent.get(name);
    let out;
    if (!e) {
      out = { root: name, T: identity() };
    } else {
      // an edge whose history was cleared has no value: its subtree has no pose now
      const up = e.matrix ? this._toRoot(e.parent, memo) : null;
      out = up ? { root: up.root, T: matmul(up.T, e.matrix) } : null;
    }
    memo.set(name, out);
    return out;
  }

  // Map spatial frame -> T_fixed_frame (4x4) for the frames in the fixed frame's tree.
  poses(fixed) {
    const memo = new Map();
    const out = new Map();
    const f = this._toRoot(fixed, memo);
    if (!f) return out;
    const inv = inverse(f.T);
    if (!inv) return out;
    for (const fr of this.frames) {
      if (fr.kind === "image") continue;
      const r = this._toRoot(fr.name, memo);
      if (r && r.root === f.root) out.set(fr.name, matmul(inv, r.T));
    }
    return out;
  }

  // The fixed frame to start from: "world" or "map" if present, else the root of the
  // largest spatial tree.
  defaultFixed() {
    const names = new Set(this.frames.map((f) => f.name));
    for (const n of ["world", "map", "odom"]) if (names.has(n)) return n;
    const memo = new Map();
    const counts = new Map();
    for (const fr of this.frames) {
      if (fr.kind === "image") continue;
      const r = this._toRoot(fr.name, memo);
      if (r) counts.set(r.root, (counts.get(r.root) || 0) + 1);
    }
    let best = null;
    for (const [root, n] of [...counts].sort()) if (best === null || n > counts.get(best)) best = root;
    return best;
  }

  edgesOf(name) {
    return this.edges.filter((e) => e.parent === name || e.child === name);
  }
}

// ---------------------------------------------------------------- text
export function fmt(x, digits = 4) {
  if (x == null || !Number.isFinite(x)) return "n/a";
  if (Math.abs(x) < 1e-12) return "0"; // rounding noise of a rotation (cos 90 deg)
  return Number(x.toPrecision(digits)).toString();
}

export function residualText(r) {
  if (!r) return "residual n/a";
  return `residual ${fmt(r.translation, 3)} / ${fmt(r.rotation, 3)} deg`;
}

export function edgeText(e) {
  const parts = [e.kind || "cleared", e.role, e.static ? "static" : "dynamic"];
  if (!e.static) {
    parts.push(e.rate == null ? "rate n/a" : `${fmt(e.rate, 3)} Hz`);
    parts.push(e.age == null ? "age n/a" : `age ${fmt(e.age, 3)} s`);
    parts.push(`buffer ${e.samples}`);
    if (e.stale) parts.push("STALE");
  }
  if (e.role === "redundant") parts.push(residualText(e.residual));
  return parts.join(" · ");
}
