// The frame tree panel (collapsible, filtered by name) and the selected frame's details.

import { edgeText, fmt } from "./model.js";

function el(tag, cls, text) {
  const e = document.createElement(tag);
  if (cls) e.className = cls;
  if (text != null) e.textContent = text;
  return e;
}

export class TreePanel {
  constructor(container, filterInput, { onSelect } = {}) {
    this.container = container;
    this.filterInput = filterInput;
    this.onSelect = onSelect || (() => {});
    this.topology = null;
    this.nodes = new Map(); // name -> { li, details, nameEl, info, redundant }
    this.collapsed = new Set();
    this.selected = null;
    filterInput.addEventListener("input", () => this.applyFilter());
  }

  update(model) {
    if (model.topology !== this.topology) {
      this._build(model);
      this.topology = model.topology;
      this.applyFilter();
    }
    this._refresh(model);
  }

  _build(model) {
    this.container.replaceChildren();
    this.nodes = new Map();
    const ul = el("ul");
    for (const root of model.roots()) ul.appendChild(this._node(model, root, new Set()));
    this.container.appendChild(ul);
  }

  _node(model, name, seen) {
    seen.add(name);
    const li = el("li");
    li.dataset.frame = name;
    const head = el("span", "head");
    const nameEl = el("span", `frame-name ${model.kinds.get(name) === "image" ? "image" : ""}`, name);
    nameEl.dataset.frame = name;
    nameEl.addEventListener("click", (ev) => {
      ev.preventDefault(); // do not fold the node
      this.onSelect(name);
    });
    const info = el("span", "edge-info");
    head.append(nameEl, info);
    const redundant = el("div", "redundant-list");
    const kids = (model.children.get(name) || []).filter((c) => !seen.has(c));
    let details = null;
    if (kids.length) {
      details = el("details");
      details.open = !this.collapsed.has(name);
      details.addEventListener("toggle", () => {
        if (details.open) this.collapsed.delete(name);
        else if (!this.filterInput.value) this.collapsed.add(name);
      });
      const summary = el("summary");
      summary.appendChild(head);
      const sub = el("ul");
      for (const c of kids) sub.appendChild(this._node(model, c, seen));
      details.append(summary, redundant, sub);
      li.appendChild(details);
    } else {
      const leaf = el("div", "leaf");
      leaf.appendChild(head);
      li.append(leaf, redundant);
    }
    this.nodes.set(name, { li, details, nameEl, info, redundant });
    return li;
  }

  _refresh(model) {
    const redundantBy = new Map();
    for (const e of model.redundant) {
      if (!redundantBy.has(e.child)) redundantBy.set(e.child, []);
      redundantBy.get(e.child).push(e);
    }
    for (const [name, n] of this.nodes) {
      const e = model.images.get(name) || model.treeParent.get(name);
      const text = e ? `← ${e.parent === name ? e.child : e.parent}: ${edgeText(e)}` : "root";
      if (n.info.textContent !== text) n.info.textContent = text;
      n.info.classList.toggle("stale", Boolean(e && e.stale));
      const lines = (redundantBy.get(name) || []).map((r) => `⇢ redundant from ${r.parent}: ${edgeText(r)}`);
      const have = [...n.redundant.children].map((c) => c.textContent);
      if (have.join("\n") !== lines.join("\n")) {
        n.redundant.replaceChildren(...lines.map((t, i) => {
          const d = el("div", "redundant-info", t);
          d.dataset.edge = `${redundantBy.get(name)[i].parent}->${name}`;
          return d;
        }));
      }
      n.nameEl.classList.toggle("selected", name === this.selected);
    }
  }

  applyFilter() {
    const q = this.filterInput.value.trim().toLowerCase();
    const visible = new Map();
    const visit = (li) => {
      const name = li.dataset.frame;
      const n = this.nodes.get(name);
      const match = q !== "" && name.toLowerCase().includes(q);
      let anyChild = false;
      const sub = n.details ? n.details.querySelector(":scope > ul") : null;
      if (sub) for (const c of sub.children) anyChild = visit(c) || anyChild;
      const show = q === "" || match || anyChild;
      li.classList.toggle("hidden", !show);
      n.nameEl.classList.toggle("match", match);
      if (n.details) n.details.open = q ? anyChild || !this.collapsed.has(name) : !this.collapsed.has(name);
      visible.set(name, show);
      return show;
    };
    const top = this.container.querySelector(":scope > ul");
    if (top) for (const li of top.children) visit(li);
    return visible;
  }

  select(name) {
    this.selected = name;
    for (const [n, node] of this.nodes) node.nameEl.classList.toggle("selected", n === name);
  }
}

function row(label, value) {
  const tr = el("tr");
  tr.append(el("td", null, label), el("td", null, value));
  return tr;
}

// The details of the selected frame: T_fixed_frame from GET /lookup and its edges.
export function showDetails(section, name, fixed, lookup, error, edges) {
  section.hidden = false;
  section.querySelector("#details-title").textContent = `${name}: T_${fixed}_${name}`;
  const pose = section.querySelector("#details-pose");
  pose.replaceChildren();
  if (error) {
    pose.appendChild(el("div", "error", error));
  } else if (lookup) {
    const t = el("table");
    t.dataset.frame = name;
    if (lookup.translation) {
      const q = lookup.quaternion;
      const deg = lookup.rpy.map((a) => (a * 180) / Math.PI);
      t.append(
        row("translation", lookup.translation.map((v) => fmt(v, 6)).join(", ")),
        row("quaternion", `x ${fmt(q.x, 6)}, y ${fmt(q.y, 6)}, z ${fmt(q.z, 6)}, w ${fmt(q.w, 6)}`),
        row("rpy (rad)", lookup.rpy.map((v) => fmt(v, 6)).join(", ")),
        row("rpy (deg)", deg.map((v) => fmt(v, 5)).join(", ")),
      );
    } else {
      t.append(row("kind", lookup.kind));
      for (const r of lookup.matrix) t.append(row("", r.map((v) => fmt(v, 5)).join("  ")));
    }
    t.append(row("path", lookup.path.join(" → ")), row("time", lookup.time == null ? "static" : String(lookup.time)));
    pose.appendChild(t);
  }
  const list = section.querySelector("#details-edges");
  list.replaceChildren(...edges.map((e) => el("li", null, `${e.parent} → ${e.child}: ${edgeText(e)}`)));
}
