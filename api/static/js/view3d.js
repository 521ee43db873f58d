// A dependency-free 3D viewer on a 2D canvas: workspace targets as small squares (one path
// per colour shade, so thousands of points draw in one fill each), obstacles as translucent
// triangles, approach directions as short arrows, the robot's centre lines and joints, the
// base and an axis gizmo. Drag rotates, the wheel zooms, double-click resets;
// orthographic or perspective projection. Redraws on requestAnimationFrame, only on change.

const BG = "#0f1620";
const SHADES = 3; // depth bands per class: far points darker
const REACHED = ["#1f7a45", "#2aa65c", "#3ddc84"];
const MISSED = ["#9c2f31", "#d13e40", "#ff5c5c"];
const PLAIN = ["#2563a8", "#3b82d6", "#60a5fa"]; // targets of a preview: neither yet
const PALETTES = [MISSED, REACHED, PLAIN];
const TANGENT = "#38bdf8";
const POSE_COLORS = ["#ffb020", "#ffd166", "#f59e0b", "#fbbf24", "#fcd34d", "#f97316"];
const HOME = { yaw: -0.75, pitch: 0.5, zoom: 1 };
const OBSTACLE_FILL = "rgba(148,163,184,0.16)";
const OBSTACLE_EDGE = "rgba(203,213,225,0.45)";
const ARROW = "#c084fc";
const MAX_ARROWS = 600; // more oriented targets: every k-th one gets its arrow

export class View3D {
  constructor(canvas) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.perspective = true;
    Object.assign(this, HOME);
    this.view = null;
    this.pending = false;
    this.onDraw = null;
    this._bind();
  }

  _bind() {
    const c = this.canvas;
    let drag = null;
    c.addEventListener("pointerdown", (e) => {
      if (e.button !== 0) return;
      drag = { x: e.clientX, y: e.clientY, yaw: this.yaw, pitch: this.pitch };
      c.setPointerCapture(e.pointerId);
      c.classList.add("dragging");
    });
    c.addEventListener("pointermove", (e) => {
      if (!drag) return;
      this.yaw = drag.yaw + (e.clientX - drag.x) * 0.01;
      this.pitch = Math.max(-1.55, Math.min(1.55, drag.pitch + (e.clientY - drag.y) * 0.01));
      this.request();
    });
    const end = (e) => {
      if (!drag) return;
      drag = null;
      c.classList.remove("dragging");
      if (c.hasPointerCapture(e.pointerId)) c.releasePointerCapture(e.pointerId);
    };
    c.addEventListener("pointerup", end);
    c.addEventListener("pointercancel", end);
    c.addEventListener(
      "wheel",
      (e) => {
        e.preventDefault();
        const k = Math.exp(-e.deltaY * (e.deltaMode === 1 ? 0.05 : 0.0015));
        this.zoom = Math.max(0.1, Math.min(40, this.zoom * k));
        this.request();
      },
      { passive: false },
    );
    c.addEventListener("dblclick", () => this.reset());
    this.drawnSize = "";
    new ResizeObserver(() => {
      if (`${c.clientWidth}x${c.clientHeight}` !== this.drawnSize) this.request();
    }).observe(c);
  }

  reset() {
    Object.assign(this, HOME);
    this.request();
  }

  setPerspective(on) {
    this.perspective = on;
    this.request();
  }

  /** view: the result's "view" {targets, reached, base, base_tangent, poses, ...}; without
   * reached (a preview) the targets are drawn in one plain colour. null clears. The
   * canvas's data-bounds and data-centroid say where the targets are (JSON, cm). */
  setView(view) {
    this.view = null;
    delete this.canvas.dataset.bounds;
    delete this.canvas.dataset.centroid;
    delete this.canvas.dataset.targets;
    delete this.canvas.dataset.reached;
    delete this.canvas.dataset.poses;
    delete this.canvas.dataset.obstacles;
    delete this.canvas.dataset.arrows;
    if (!view) {
      this.request();
      return;
    }
    const targets = view.targets || [];
    const n = targets.length;
    const pts = new Float64Array(3 * n);
    const reached = new Uint8Array(n);
    const lo = [Infinity, Infinity, Infinity];
    const hi = [-Infinity, -Infinity, -Infinity];
    const grow = (p) => {
      for (let k = 0; k < 3; k++) {
        if (p[k] < lo[k]) lo[k] = p[k];
        if (p[k] > hi[k]) hi[k] = p[k];
      }
    };
    let nReached = 0;
    const sum = [0, 0, 0];
    const plain = !view.reached;
    for (let i = 0; i < n; i++) {
      const p = targets[i];
      pts[3 * i] = p[0];
      pts[3 * i + 1] = p[1];
      pts[3 * i + 2] = p[2];
      grow(p);
      for (let k = 0; k < 3; k++) sum[k] += p[k];
      reached[i] = plain ? 2 : view.reached[i] ? 1 : 0;
      nReached += reached[i] === 1 ? 1 : 0;
    }
    if (n) {
      this.canvas.dataset.bounds = JSON.stringify([lo.slice(), hi.slice()]);
      this.canvas.dataset.centroid = JSON.stringify(sum.map((x) => x / n));
    }
    const poses = (view.poses || []).map((pose) => ({
      points: pose.points || [],
      joints: pose.joints || [],
    }));
    for (const pose of poses) pose.points.forEach(grow);
    const base = view.base || null;
    if (base) grow(base);
    const tangent = base && view.base_tangent ? view.base_tangent : null;
    if (!Number.isFinite(lo[0])) {
      lo.splice(0, 3, -1, -1, -1);
      hi.splice(0, 3, 1, 1, 1);
    }
    const center = [0, 1, 2].map((k) => (lo[k] + hi[k]) / 2);
    const radius = Math.max(1e-6, Math.hypot(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]) / 2);
    // typical spacing of the targets: how big one square should be
    const vol = Math.max(1e-9, (hi[0] - lo[0]) * (hi[1] - lo[1]) * (hi[2] - lo[2]));
    const spacing = n > 1 ? Math.cbrt(vol / n) : radius / 20;
    // obstacles: one list of triangles [a, b, c] (world points); not part of the bounds, so
    // a large wall does not shrink the targets out of sight
    const triangles = [];
    for (const ob of view.obstacles || []) {
      const v = ob.vertices || [];
      for (const f of ob.faces || []) triangles.push([v[f[0]], v[f[1]], v[f[2]]]);
    }
    const dirs = view.directions || null;
    const step = dirs ? Math.max(1, Math.ceil(n / MAX_ARROWS)) : 0;
    const arrows = [];
    for (let i = 0; dirs && i < n; i += step) arrows.push(i);
    this.view = { n, pts, reached, nReached, poses, base, tangent, center, radius, spacing,
                  triangles, dirs, arrows };
    this.request();
  }

  request() {
    if (this.pending) return;
    this.pending = true;
    requestAnimationFrame(() => {
      this.pending = false;
      this.draw();
    });
  }

  /** A projector: world point -> [screen x, screen y, depth] in CSS pixels. */
  _projector(w, h) {
    const v = this.view;
    const [cx, cy, cz] = v.center;
    const cyaw = Math.cos(this.yaw);
    const syaw = Math.sin(this.yaw);
    const cp = Math.cos(this.pitch);
    const sp = Math.sin(this.pitch);
    const scale = ((this.zoom * Math.min(w, h)) / 2 / v.radius) * 0.92;
    const dist = 3.2 * v.radius; // camera distance for the perspective projection
    const persp = this.perspective;
    const ox = w / 2;
    const oy = h / 2;
    return (x, y, z, out) => {
      const dx = x - cx;
      const dy = y - cy;
      const dz = z - cz;
      const x1 = dx * cyaw - dy * syaw; // yaw about +z
      const y1 = dx * syaw + dy * cyaw;
      const depth = y1 * cp - dz * sp; // camera raised by pitch, looking at the centre
      const up = y1 * sp + dz * cp;
      const f = persp ? dist / Math.max(dist * 0.05, dist + depth) : 1;
      out[0] = ox + scale * f * x1;
      out[1] = oy - scale * f * up;
      out[2] = depth;
      out[3] = f;
      return out;
    };
  }

  draw() {
    const c = this.canvas;
    const dpr = window.devicePixelRatio || 1;
    const w = c.clientWidth;
    const h = c.clientHeight;
    this.drawnSize = `${w}x${h}`;
    if (!w || !h) return; // hidden: drawn when shown (ResizeObserver)
    const W = Math.round(w * dpr);
    const H = Math.round(h * dpr);
    if (c.width !== W || c.height !== H) {
      c.width = W;
      c.height = H;
    }
    const ctx = this.ctx;
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.fillStyle = BG;
    ctx.fillRect(0, 0, w, h);
    const v = this.view;
    if (!v) return;
    const project = this._projector(w, h);
    const tmp = [0, 0, 0, 0];
    const scale = ((this.zoom * Math.min(w, h)) / 2 / v.radius) * 0.92;
    const side = Math.max(1.5, Math.min(6, v.spacing * scale * 0.45));

    // targets: project once, bin by class and depth, one path + fill per bin
    const n = v.n;
    const sx = new Float32Array(n);
    const sy = new Float32Array(n);
    const sd = new Float32Array(n);
    const sf = new Float32Array(n);
    for (let i = 0; i < n; i++) {
      project(v.pts[3 * i], v.pts[3 * i + 1], v.pts[3 * i + 2], tmp);
      sx[i] = tmp[0];
      sy[i] = tmp[1];
      sd[i] = tmp[2];
      sf[i] = tmp[3];
    }
    const r = v.radius;
    const band = (d) => Math.max(0, Math.min(SHADES - 1, Math.floor(((r - d) / (2 * r)) * SHADES)));
    // far to near; per band, reached first and missed on top so misses stay visible
    for (let b = 0; b < SHADES; b++) {
      for (const cls of [2, 1, 0]) {
        ctx.beginPath();
        let any = false;
        for (let i = 0; i < n; i++) {
          if (v.reached[i] !== cls || band(sd[i]) !== b) continue;
          const s = this.perspective ? side * sf[i] : side;
          ctx.rect(sx[i] - s / 2, sy[i] - s / 2, s, s);
          any = true;
        }
        if (any) {
          ctx.fillStyle = PALETTES[cls][b];
          ctx.fill();
        }
      }
    }

    this._obstacles(project, tmp);
    this._arrows(project, Math.max(2.5 * v.spacing, v.radius / 12));

    // robot centre lines and joints
    ctx.lineJoin = "round";
    ctx.lineCap = "round";
    v.poses.forEach((pose, k) => {
      const color = POSE_COLORS[k % POSE_COLORS.length];
      ctx.strokeStyle = "rgba(0,0,0,0.55)";
      ctx.lineWidth = 5;
      this._polyline(pose.points, project, tmp);
      ctx.stroke();
      ctx.strokeStyle = color;
      ctx.lineWidth = 2.5;
      this._polyline(pose.points, project, tmp);
      ctx.stroke();
      ctx.beginPath();
      for (const p of pose.joints) {
        project(p[0], p[1], p[2], tmp);
        ctx.moveTo(tmp[0] + 3.5, tmp[1]);
        ctx.arc(tmp[0], tmp[1], 3.5, 0, 2 * Math.PI);
      }
      ctx.fillStyle = "#ffffff";
      ctx.fill();
      const tip = pose.points[pose.points.length - 1];
      if (tip) {
        project(tip[0], tip[1], tip[2], tmp);
        ctx.beginPath();
        ctx.arc(tmp[0], tmp[1], 4, 0, 2 * Math.PI);
        ctx.fillStyle = color;
        ctx.fill();
      }
    });
    if (v.base && v.tangent) {
      // the base's direction: where the first joint leaves it
      const len = v.radius / 3;
      const t = v.tangent;
      project(v.base[0], v.base[1], v.base[2], tmp);
      const [x0, y0] = tmp;
      project(v.base[0] + len * t[0], v.base[1] + len * t[1], v.base[2] + len * t[2], tmp);
      ctx.strokeStyle = TANGENT;
      ctx.lineWidth = 2.5;
      ctx.beginPath();
      ctx.moveTo(x0, y0);
      ctx.lineTo(tmp[0], tmp[1]);
      ctx.stroke();
      const a = Math.atan2(tmp[1] - y0, tmp[0] - x0);
      ctx.beginPath();
      ctx.moveTo(tmp[0], tmp[1]);
      ctx.lineTo(tmp[0] - 9 * Math.cos(a - 0.4), tmp[1] - 9 * Math.sin(a - 0.4));
      ctx.lineTo(tmp[0] - 9 * Math.cos(a + 0.4), tmp[1] - 9 * Math.sin(a + 0.4));
      ctx.closePath();
      ctx.fillStyle = TANGENT;
      ctx.fill();
    }
    if (v.base) {
      project(v.base[0], v.base[1], v.base[2], tmp);
      ctx.fillStyle = "#38bdf8";
      ctx.fillRect(tmp[0] - 5, tmp[1] - 5, 10, 10);
      ctx.strokeStyle = "#0c4a6e";
      ctx.lineWidth = 1;
      ctx.strokeRect(tmp[0] - 5, tmp[1] - 5, 10, 10);
    }

    this._gizmo(ctx, h);
    ctx.fillStyle = "#c7d2e0";
    ctx.font = "12px system-ui, sans-serif";
    ctx.textAlign = "right";
    ctx.textBaseline = "top";
    ctx.fillText(this.perspective ? "perspective" : "orthographic", w - 8, 8);

    c.dataset.targets = String(n);
    c.dataset.reached = String(v.nReached);
    c.dataset.poses = String(v.poses.length);
    c.dataset.obstacles = String(v.triangles.length);
    c.dataset.arrows = String(v.arrows.length);
    this.onDraw?.();
  }

  /** Obstacle triangles far to near, translucent, so targets and robot show through. */
  _obstacles(project, tmp) {
    const v = this.view;
    if (!v.triangles.length) return;
    const ctx = this.ctx;
    const screen = v.triangles.map((tri) => {
      let depth = 0;
      const xy = tri.map((p) => {
        project(p[0], p[1], p[2], tmp);
        depth += tmp[2];
        return [tmp[0], tmp[1]];
      });
      return { xy, depth };
    });
    screen.sort((a, b) => b.depth - a.depth);
    ctx.lineWidth = 0.6;
    ctx.strokeStyle = OBSTACLE_EDGE;
    ctx.fillStyle = OBSTACLE_FILL;
    for (const { xy } of screen) {
      ctx.beginPath();
      ctx.moveTo(xy[0][0], xy[0][1]);
      ctx.lineTo(xy[1][0], xy[1][1]);
      ctx.lineTo(xy[2][0], xy[2][1]);
      ctx.closePath();
      ctx.fill();
      ctx.stroke();
    }
  }

  /** A short arrow along each oriented target's approach direction, ending at the target. */
  _arrows(project, length) {
    const v = this.view;
    if (!v.arrows.length) return;
    const ctx = this.ctx;
    const a = [0, 0, 0, 0];
    const b = [0, 0, 0, 0];
    ctx.strokeStyle = ARROW;
    ctx.lineWidth = 1.4;
    ctx.beginPath();
    for (const i of v.arrows) {
      const d = v.dirs[i];
      const x = v.pts[3 * i];
      const y = v.pts[3 * i + 1];
      const z = v.pts[3 * i + 2];
      project(x - length * d[0], y - length * d[1], z - length * d[2], a);
      project(x, y, z, b);
      ctx.moveTo(a[0], a[1]);
      ctx.lineTo(b[0], b[1]);
      // the head: two short strokes back from the tip, in screen space
      const dx = b[0] - a[0];
      const dy = b[1] - a[1];
      const len = Math.hypot(dx, dy) || 1;
      const ux = dx / len;
      const uy = dy / len;
      const h = Math.min(6, 0.35 * len);
      ctx.moveTo(b[0], b[1]);
      ctx.lineTo(b[0] - h * (ux + 0.5 * uy), b[1] - h * (uy - 0.5 * ux));
      ctx.moveTo(b[0], b[1]);
      ctx.lineTo(b[0] - h * (ux - 0.5 * uy), b[1] - h * (uy + 0.5 * ux));
    }
    ctx.stroke();
  }

  _polyline(points, project, tmp) {
    const ctx = this.ctx;
    ctx.beginPath();
    points.forEach((p, i) => {
      project(p[0], p[1], p[2], tmp);
      if (i === 0) ctx.moveTo(tmp[0], tmp[1]);
      else ctx.lineTo(tmp[0], tmp[1]);
    });
  }

  _gizmo(ctx, h) {
    const cyaw = Math.cos(this.yaw);
    const syaw = Math.sin(this.yaw);
    const cp = Math.cos(this.pitch);
    const sp = Math.sin(this.pitch);
    const ox = 34;
    const oy = h - 34;
    const L = 22;
    const axes = [
      ["x", [1, 0, 0], "#f87171"],
      ["y", [0, 1, 0], "#4ade80"],
      ["z", [0, 0, 1], "#60a5fa"],
    ];
    ctx.font = "11px system-ui, sans-serif";
    ctx.textAlign = "center";
    ctx.textBaseline = "middle";
    for (const [name, [x, y, z], color] of axes) {
      const x1 = x * cyaw - y * syaw;
      const y1 = x * syaw + y * cyaw;
      const up = y1 * sp + z * cp;
      const ex = ox + L * x1;
      const ey = oy - L * up;
      ctx.strokeStyle = color;
      ctx.lineWidth = 2;
      ctx.beginPath();
      ctx.moveTo(ox, oy);
      ctx.lineTo(ex, ey);
      ctx.stroke();
      ctx.fillStyle = color;
      ctx.fillText(name, ox + (L + 8) * x1, oy - (L + 8) * up);
    }
  }
}
