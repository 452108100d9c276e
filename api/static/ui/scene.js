// The 3D view: every spatial frame as an axis triad (x red, y green, z blue) with its
// name, in the coordinates of the fixed frame (z up, as in ROS); tree edges as thin grey
// lines; each redundant edge as a dashed line from its parent to where it puts the
// child (a ghost triad), coloured by its loop residual; image frames as camera frustums
// built from their projection matrices.

import * as THREE from "three";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";
import { CSS2DObject, CSS2DRenderer } from "three/addons/renderers/CSS2DRenderer.js";
import { matmul, origin, residualText } from "./model.js";

const AXIS_COLORS = [0xe04040, 0x40c040, 0x4080ff];
const BACKGROUND = 0x16161b;
// residual colour scale: green (agrees) to red at these residuals or beyond
const RESIDUAL_FULL_TRANSLATION = 0.05;
const RESIDUAL_FULL_ROTATION_DEG = 5;

function toMatrix4(m) {
  const out = new THREE.Matrix4();
  out.set(...m[0], ...m[1], ...m[2], ...(m[3] || [0, 0, 0, 1]));
  return out;
}

export function residualColor(r) {
  if (!r) return new THREE.Color(0xb0b0b0);
  const f = Math.min(1, Math.max(r.translation / RESIDUAL_FULL_TRANSLATION,
    r.rotation / RESIDUAL_FULL_ROTATION_DEG));
  return new THREE.Color().setHSL((1 - f) * 0.33, 0.85, 0.55);
}

// Free the GPU buffers of an object and its children, and drop their DOM labels.
function dispose(obj) {
  obj.traverse((c) => {
    if (c.isCSS2DObject) c.element.remove();
    if (c.geometry) c.geometry.dispose();
    if (c.material) c.material.dispose();
  });
}

function label(text, cls) {
  const el = document.createElement("div");
  el.className = `label3d ${cls || ""}`;
  el.textContent = text;
  return new CSS2DObject(el);
}

export class FrameView {
  constructor(container, { onPick } = {}) {
    this.container = container;
    this.onPick = onPick || (() => {});
    this.renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
    this.renderer.setPixelRatio(window.devicePixelRatio || 1);
    this.renderer.setClearColor(BACKGROUND);
    container.appendChild(this.renderer.domElement);
    this.labels = new CSS2DRenderer();
    this.labels.domElement.style.position = "absolute";
    this.labels.domElement.style.top = "0";
    this.labels.domElement.style.left = "0";
    this.labels.domElement.style.pointerEvents = "none";
    container.appendChild(this.labels.domElement);

    this.scene = new THREE.Scene();
    this.camera = new THREE.PerspectiveCamera(50, 1, 0.001, 1e5);
    this.camera.up.set(0, 0, 1);
    this.camera.position.set(3, -4, 3);
    this.controls = new OrbitControls(this.camera, this.renderer.domElement);
    this.controls.enableDamping = true;
    this.grid = new THREE.GridHelper(10, 10, 0x55555f, 0x33333b);
    this.grid.rotation.x = Math.PI / 2; // the XY plane of the fixed frame
    this.scene.add(this.grid);
    this.root = new THREE.Group();
    this.scene.add(this.root);
    this.axisLength = 0.3;
    this.frames = new Map(); // name -> { group, sphere, label }
    this.extras = new Map(); // lines, ghosts, frustums, residual labels (see _keep)
    this.seen = new Set();
    this.positions = new Map();
    this.version = 0;
    this.raycaster = new THREE.Raycaster();
    this.renderer.domElement.addEventListener("click", (ev) => this._click(ev));
    new ResizeObserver(() => this._resize()).observe(container);
    this.dirty = true; // draw at the next animation frame
    this.draws = 0;
    this._resize();
    // Draw on demand: an animation frame draws only when the scene changed or the camera
    // moves (orbit, zoom, damping). A software-GL canvas drawn 60 times a second would
    // keep a core busy and delay the page's own work (a change arriving, its fetch).
    const loop = () => {
      const moved = this.controls.update();
      if (moved || this.dirty) {
        this.dirty = false;
        this.renderer.render(this.scene, this.camera);
        this.labels.render(this.scene, this.camera);
        this.draws += 1;
      }
      requestAnimationFrame(loop);
    };
    requestAnimationFrame(loop);
  }

  // Ask for a drawing at the next animation frame.
  redraw() {
    this.dirty = true;
  }

  _resize() {
    const w = Math.max(1, this.container.clientWidth);
    const h = Math.max(1, this.container.clientHeight);
    this.renderer.setSize(w, h);
    this.labels.setSize(w, h);
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
    this.dirty = true;
  }

  _triad(length, opacity = 1) {
    const g = new THREE.Group();
    const radius = length / 16;
    const transparent = opacity < 1;
    for (let i = 0; i < 3; i++) {
      const mat = new THREE.MeshBasicMaterial({ color: AXIS_COLORS[i], transparent, opacity });
      const cyl = new THREE.Mesh(new THREE.CylinderGeometry(radius, radius, length, 10), mat);
      // a cylinder runs along +y: move it to [0, length] and turn it onto axis i
      cyl.position.y = length / 2;
      const holder = new THREE.Group();
      holder.add(cyl);
      if (i === 0) holder.rotation.z = -Math.PI / 2;
      if (i === 2) holder.rotation.x = Math.PI / 2;
      g.add(holder);
    }
    return g;
  }

  _frame(name) {
    let f = this.frames.get(name);
    if (f) return f;
    const group = new THREE.Group();
    group.matrixAutoUpdate = false;
    const triad = this._triad(this.axisLength);
    group.add(triad);
    const sphere = new THREE.Mesh(new THREE.SphereGeometry(this.axisLength / 9, 16, 12),
      new THREE.MeshBasicMaterial({ color: 0xf0f0f0 }));
    sphere.userData.frame = name;
    group.add(sphere);
    const lab = label(name);
    lab.position.set(0, 0, this.axisLength * 0.35);
    group.add(lab);
    this.root.add(group);
    f = { group, triad, sphere, label: lab };
    this.frames.set(name, f);
    return f;
  }

  _dropFrame(name) {
    const f = this.frames.get(name);
    if (!f) return;
    dispose(f.group);
    this.root.remove(f.group);
    this.frames.delete(name);
  }

  // Objects kept across updates, keyed by what they show ("line:parent->child", ...);
  // an update moves them in place and drops the keys it did not see, so labels stay in
  // the page between updates.
  _keep(key, make) {
    let o = this.extras.get(key);
    if (!o) {
      o = make();
      this.root.add(o);
      this.extras.set(key, o);
    }
    this.seen.add(key);
    return o;
  }

  _sweep() {
    for (const [key, o] of this.extras) {
      if (this.seen.has(key)) continue;
      dispose(o);
      this.root.remove(o);
      this.extras.delete(key);
    }
  }

  _segment(key, a, b, material) {
    const line = this._keep(key, () => {
      const geo = new THREE.BufferGeometry().setFromPoints([new THREE.Vector3(), new THREE.Vector3()]);
      return new THREE.Line(geo, material());
    });
    const pos = line.geometry.attributes.position;
    pos.setXYZ(0, ...a);
    pos.setXYZ(1, ...b);
    pos.needsUpdate = true;
    line.geometry.computeBoundingSphere();
    if (line.material.isLineDashedMaterial) line.computeLineDistances();
    return line;
  }

  _frustumLines(P) {
    // P = [M | p4] maps camera coordinates to pixels; the centre is -M^-1 p4, the ray of
    // pixel (u, v) is M^-1 [u v 1]; the image is taken as 2 cx by 2 cy pixels
    const M = new THREE.Matrix3().set(...P[0].slice(0, 3), ...P[1].slice(0, 3), ...P[2].slice(0, 3));
    if (Math.abs(M.determinant()) < 1e-12) return null;
    const Minv = M.clone().invert();
    const p4 = new THREE.Vector3(P[0][3], P[1][3], P[2][3]);
    const C = p4.clone().applyMatrix3(Minv).negate();
    const axis = new THREE.Vector3(P[2][0], P[2][1], P[2][2]).normalize();
    const pp = C.clone().add(axis);
    const h = [0, 1, 2].map((i) => P[i][0] * pp.x + P[i][1] * pp.y + P[i][2] * pp.z + P[i][3]);
    const cx = h[0] / h[2];
    const cy = h[1] / h[2];
    const depth = this.axisLength * 1.6;
    const corners = [[0, 0], [2 * cx, 0], [2 * cx, 2 * cy], [0, 2 * cy]].map(([u, v]) => {
      const r = new THREE.Vector3(u, v, 1).applyMatrix3(Minv);
      const along = r.dot(axis);
      return C.clone().add(r.multiplyScalar(depth / (along || 1)));
    });
    const pts = [];
    for (const c of corners) pts.push(C, c);
    for (let i = 0; i < 4; i++) pts.push(corners[i], corners[(i + 1) % 4]);
    return { pts, top: corners[0].clone().add(corners[1]).multiplyScalar(0.5) };
  }

  _frustum(image, P, T_fixed_camera) {
    const shape = JSON.stringify([P, this.axisLength]);
    const group = this._keep(`frustum:${image}`, () => {
      const g = new THREE.Group();
      g.matrixAutoUpdate = false;
      g.userData.label = label(image, "image");
      g.add(g.userData.label);
      return g;
    });
    if (group.userData.shape !== shape) {
      group.userData.shape = shape;
      if (group.userData.lines) {
        dispose(group.userData.lines);
        group.remove(group.userData.lines);
        group.userData.lines = null;
      }
      const f = this._frustumLines(P);
      if (f) {
        group.userData.lines = new THREE.LineSegments(new THREE.BufferGeometry().setFromPoints(f.pts),
          new THREE.LineBasicMaterial({ color: 0xc8a0f0 }));
        group.add(group.userData.lines);
        group.userData.label.position.copy(f.top);
      }
    }
    group.matrix.copy(toMatrix4(T_fixed_camera));
    group.matrixWorldNeedsUpdate = true;
  }

  // Show the model as seen from `fixed`.
  update(model, fixed) {
    const poses = model.poses(fixed);
    for (const name of [...this.frames.keys()]) if (!poses.has(name)) this._dropFrame(name);
    this.positions = new Map();
    for (const [name, T] of poses) {
      const f = this._frame(name);
      const up = model.treeParent.get(name);
      f.stale = Boolean(up && up.stale);
      f.sphere.material.color.set(name === this.selected ? 0xffd24a : f.stale ? 0xf0a040 : 0xf0f0f0);
      f.group.matrix.copy(toMatrix4(T));
      f.group.matrixWorldNeedsUpdate = true;
      this.positions.set(name, origin(T));
    }
    this.seen = new Set();
    for (const [child, e] of model.treeParent) {
      if (poses.has(child) && poses.has(e.parent)) {
        this._segment(`tree:${e.parent}->${child}`, this.positions.get(e.parent),
          this.positions.get(child), () => new THREE.LineBasicMaterial({ color: 0x777785 }));
      }
    }
    for (const e of model.redundant) {
      if (!poses.has(e.parent) || !poses.has(e.child) || !e.matrix || e.matrix.length !== 4) continue;
      const key = `${e.parent}->${e.child}`;
      const color = residualColor(e.residual);
      const dashed = () => new THREE.LineDashedMaterial({ color, dashSize: this.axisLength / 6,
        gapSize: this.axisLength / 8 });
      const ghostT = matmul(poses.get(e.parent), e.matrix); // where this edge puts the child
      const ghost = origin(ghostT);
      const a = this.positions.get(e.parent);
      this._segment(`red1:${key}`, a, ghost, dashed).material.color.copy(color);
      this._segment(`red2:${key}`, ghost, this.positions.get(e.child), dashed).material.color.copy(color);
      const g = this._keep(`ghost:${key}`, () => {
        const t = this._triad(this.axisLength * 0.7, 0.45);
        t.matrixAutoUpdate = false;
        return t;
      });
      g.matrix.copy(toMatrix4(ghostT));
      g.matrixWorldNeedsUpdate = true;
      const lab = this._keep(`label:${key}`, () => {
        const l = label("", "residual");
        l.element.dataset.edge = key;
        return l;
      });
      const text = `${e.parent} → ${e.child}: ${residualText(e.residual)}`;
      if (lab.element.textContent !== text) lab.element.textContent = text;
      lab.position.set((a[0] + ghost[0]) / 2, (a[1] + ghost[1]) / 2, (a[2] + ghost[2]) / 2);
    }
    for (const [image, e] of model.images) {
      if (poses.has(e.child) && e.matrix) this._frustum(image, e.matrix, poses.get(e.child));
    }
    this._sweep();
    this.version += 1;
    this.dirty = true;
  }

  select(name) {
    this.selected = name;
    for (const [n, f] of this.frames) {
      f.sphere.material.color.set(n === name ? 0xffd24a : f.stale ? 0xf0a040 : 0xf0f0f0);
    }
    this.dirty = true;
  }

  // Look at every frame; triads are sized to the scene once here (not on updates, so
  // that frames moving do not move the camera).
  fit() {
    const pts = [...this.positions.values()];
    const box = new THREE.Box3();
    box.expandByPoint(new THREE.Vector3(0, 0, 0));
    for (const p of pts) box.expandByPoint(new THREE.Vector3(...p));
    const sphere = box.getBoundingSphere(new THREE.Sphere());
    const r = Math.max(sphere.radius, 0.5);
    const length = Math.max(0.05, r * 0.18);
    if (Math.abs(length - this.axisLength) > 1e-9) {
      this.axisLength = length;
      for (const name of [...this.frames.keys()]) this._dropFrame(name);
      this.seen = new Set();
      this._sweep();
      this.dirty = true;
      return true; // the caller updates again to rebuild the triads at the new size
    }
    this.controls.target.copy(sphere.center);
    const dir = new THREE.Vector3(1, -1.4, 0.9).normalize();
    this.camera.position.copy(sphere.center).add(dir.multiplyScalar(r * 4));
    this.camera.near = r / 1000;
    this.camera.far = r * 1000;
    this.camera.updateProjectionMatrix();
    this.controls.update();
    this.grid.scale.setScalar(Math.max(1, Math.ceil(r)) / 5 * 2);
    this.dirty = true;
    return false;
  }

  // Canvas pixel (CSS pixels from the canvas' top left) of a frame's origin, or null.
  screenPosition(name) {
    const p = this.positions.get(name);
    return p ? this.project(p) : null;
  }

  // Canvas pixel of a point [x, y, z] in the fixed frame.
  project(p) {
    this.camera.updateMatrixWorld();
    const v = new THREE.Vector3(...p).project(this.camera);
    const w = this.renderer.domElement.clientWidth;
    const h = this.renderer.domElement.clientHeight;
    return { x: (v.x + 1) / 2 * w, y: (1 - v.y) / 2 * h, visible: v.z > -1 && v.z < 1 };
  }

  _click(ev) {
    const rect = this.renderer.domElement.getBoundingClientRect();
    const ndc = new THREE.Vector2((ev.clientX - rect.left) / rect.width * 2 - 1,
      -((ev.clientY - rect.top) / rect.height) * 2 + 1);
    this.raycaster.setFromCamera(ndc, this.camera);
    const spheres = [...this.frames.values()].map((f) => f.sphere);
    const hit = this.raycaster.intersectObjects(spheres, false)[0];
    if (hit) this.onPick(hit.object.userData.frame);
  }
}
