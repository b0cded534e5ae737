// usvd shore dashboard: the fleet's map, then one section per boat, fed by the bridge's
// WebSocket (/ws).
// Plain DOM and canvas, no library. The chart is the boat's own map (cells | revealed << 2,
// zlib, from /api/vessels/<v>/chart), then map deltas; x east, y north in metres, row 0 south.
// Every action is a POST to /api/vessels/<v>/rpc/<verb>, answered with the boat's reply.
"use strict";

const FREE = 0, OBSTACLE = 1, UNKNOWN = 2, REVEALED = 4;
const CELL_RGB = {
  [FREE]: [207, 232, 247], [OBSTACLE]: [107, 91, 75], [UNKNOWN]: [185, 185, 185],
  [FREE | REVEALED]: [159, 224, 208], [OBSTACLE | REVEALED]: [217, 69, 59],
  [UNKNOWN | REVEALED]: [185, 185, 185],
};
const TASK_COLOUR = {
  queued: "#1f6fd1", active: "#f39c12", done: "#2e9d4a", failed: "#c0392b", cancelled: "#8a949c",
};
const GPS_FIX = ["no GPS", "no fix", "2D", "3D", "DGPS", "RTK float", "RTK fixed", "static", "PPP"];
const EVENTS_SHOWN = 100; // rows (folded groups) in the events list
const EVENTS_KEPT = 1000; // events kept per boat for folding and filtering
const SEVERITY_RANK = { info: 0, warning: 1, error: 2 };
const WGS84_A = 6378137.0, WGS84_E2 = 6.69437999014e-3;
const ORDERED = new Set(["queued", "active"]); // stations still to visit, in rpc/tasks order
// the page's token (usvd.dashboard.guard): sent with every action, beside its cookie
let TOKEN = document.querySelector('meta[name="usvd-token"]').content;
const TRACK_STEP_M = 0.5;

const vessels = new Map();
// for tests and benchmarks: what the page did, and where a chart point is on screen
const dashboard = (window.usvdDashboard = {
  vessels,
  statusLatency: [], // seconds from a status's own time to the frame that shows it
  chartDrawnMs: {}, // vessel -> performance.now() when its chart was first drawn
  waterDraws: {}, // vessel -> the water track's last render: readings, renderMs, readyMs
  toCanvasOffset(id, x, y) {
    const v = vessels.get(id);
    return v ? v.chart.offsetFromCentre(x, y) : null;
  },
});

// --- small helpers ------------------------------------------------------------------------
function el(tag, text, cls) {
  const e = document.createElement(tag);
  if (text !== undefined && text !== null) e.textContent = String(text);
  if (cls) e.className = cls;
  return e;
}
const fmt = (v, digits = 1, unit = "") =>
  v === null || v === undefined || Number.isNaN(v) ? "-" : `${Number(v).toFixed(digits)}${unit}`;
const clock = (t) => (t ? new Date(t * 1000).toLocaleTimeString() : "-");

// chart metres (east, north of the boat's datum) <-> degrees: the local tangent plane with
// WGS84's radii of curvature at the datum (sub-metre over a lake; the boat converts exactly)
function radii(m) {
  const phi = (m.datum_lat * Math.PI) / 180, s = Math.sin(phi);
  const w = 1 - WGS84_E2 * s * s;
  const meridian = (WGS84_A * (1 - WGS84_E2)) / Math.pow(w, 1.5), normal = WGS84_A / Math.sqrt(w);
  return [meridian / (180 / Math.PI), (normal * Math.cos(phi)) / (180 / Math.PI)]; // metres a degree
}
function toLatLon(m, x, y) {
  const [north, east] = radii(m);
  return [m.datum_lat + y / north, m.datum_lon + x / east];
}
function fromLatLon(m, lat, lon) {
  const [north, east] = radii(m);
  return [(lon - m.datum_lon) * east, (lat - m.datum_lat) * north];
}
const hemi = (v, pos, neg) => `${Math.abs(v).toFixed(6)}° ${v >= 0 ? pos : neg}`;

// the longest 1, 2 or 5 x 10^k metres that fits in `maxM`
function niceLength(maxM) {
  const p = Math.pow(10, Math.floor(Math.log10(maxM)));
  return [5, 2, 1].map((k) => k * p).find((l) => l <= maxM) || p;
}

async function inflate(b64) {
  const raw = Uint8Array.from(atob(b64), (c) => c.charCodeAt(0));
  const stream = new Blob([raw]).stream().pipeThrough(new DecompressionStream("deflate"));
  return new Uint8Array(await new Response(stream).arrayBuffer());
}

// --- the chart ----------------------------------------------------------------------------
class Chart {
  constructor(vessel, canvas) {
    this.v = vessel;
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.map = null; // header + cells (Uint8Array) + image (offscreen canvas)
    this.view = null; // {s: px per metre, tx, ty}
    this.pending = null; // a clicked point not yet sent
    this.deltas = []; // deltas that came while the map was being fetched
    this.loading = false;
    this.wanted = null;
    this.dirty = true;
    this.layer = null; // a WaterLayer, or none
    this.resize();
    this.bindMouse();
  }

  setLayer(choice) {
    // "track:<quantity>", "surface:<quantity>" or "" (none)
    if (this.layer) this.layer.close();
    const at = choice.indexOf(":");
    this.layer = at < 0 ? null : new WaterLayer(this, choice.slice(0, at), choice.slice(at + 1));
    this.v.showColourBar();
    this.v.requestDraw();
  }

  resize() {
    const r = this.canvas.getBoundingClientRect();
    const dpr = window.devicePixelRatio || 1;
    this.w = r.width || 600;
    this.h = r.height || 520;
    this.canvas.width = Math.round(this.w * dpr);
    this.canvas.height = Math.round(this.h * dpr);
    this.ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  }

  async want(version) {
    // the bridge has (a new) map: fetch it unless we have that version or newer
    if (this.map && this.map.version >= version) return;
    this.wanted = Math.max(this.wanted || 0, version);
    if (this.loading) return;
    this.loading = true;
    try {
      while (this.wanted !== null && !(this.map && this.map.version >= this.wanted)) {
        this.wanted = null;
        const res = await fetch(`/api/vessels/${encodeURIComponent(this.v.id)}/chart`);
        if (!res.ok) break;
        const m = await res.json();
        m.cells = await inflate(m.layers);
        delete m.layers;
        this.install(m);
      }
    } catch (err) {
      this.v.note(`chart: ${err}`);
    } finally {
      this.loading = false;
    }
  }

  install(m) {
    const img = document.createElement("canvas");
    img.width = m.cols;
    img.height = m.rows;
    const ictx = img.getContext("2d");
    const data = ictx.createImageData(m.cols, m.rows);
    const px = new Uint32Array(data.data.buffer);
    const lut = new Uint32Array(256).fill(0xff808080);
    for (const [k, [r, g, b]] of Object.entries(CELL_RGB)) lut[k] = 0xff000000 | (b << 16) | (g << 8) | r;
    const { rows, cols, cells } = m;
    for (let r = 0; r < rows; r++) {
      const src = r * cols, dst = (rows - 1 - r) * cols; // row 0 is the south edge
      for (let c = 0; c < cols; c++) px[dst + c] = lut[cells[src + c]];
    }
    ictx.putImageData(data, 0, 0);
    m.image = img;
    m.ictx = ictx;
    m.lut = lut;
    const first = !this.map;
    this.map = m;
    const later = this.deltas.filter((d) => d.version > m.version);
    this.deltas = [];
    later.forEach((d) => this.delta(d));
    if (first || !this.view) this.fit();
    this.dirty = true;
    this.v.requestDraw();
    requestAnimationFrame(() => {
      if (!(this.v.id in dashboard.chartDrawnMs)) dashboard.chartDrawnMs[this.v.id] = performance.now();
    });
  }

  delta(d) {
    const m = this.map;
    if (!m || this.loading) {
      this.deltas.push(d);
      return;
    }
    if (d.version <= m.version) return;
    const one = m.ictx.createImageData(1, 1);
    const px = new Uint32Array(one.data.buffer);
    for (let i = 0; i < d.rows.length; i++) {
      const r = d.rows[i], c = d.cols[i], value = d.values[i] | REVEALED;
      m.cells[r * m.cols + c] = value;
      px[0] = m.lut[value];
      m.ictx.putImageData(one, c, m.rows - 1 - r);
    }
    m.version = d.version;
    this.v.requestDraw();
  }

  extent() {
    const m = this.map, res = m.resolution_m;
    return {
      x0: m.origin_x_m - res / 2, y0: m.origin_y_m - res / 2,
      x1: m.origin_x_m + (m.cols - 0.5) * res, y1: m.origin_y_m + (m.rows - 0.5) * res,
    };
  }

  fit() {
    if (!this.map) return;
    const e = this.extent();
    const s = 0.98 * Math.min(this.w / (e.x1 - e.x0), this.h / (e.y1 - e.y0));
    this.view = {
      s, tx: this.w / 2 - s * (e.x0 + e.x1) / 2, ty: this.h / 2 + s * (e.y0 + e.y1) / 2,
    };
    this.v.requestDraw();
  }

  toScreen(x, y) {
    const { s, tx, ty } = this.view;
    return [x * s + tx, -y * s + ty];
  }

  toWorld(px, py) {
    const { s, tx, ty } = this.view;
    return [(px - tx) / s, -(py - ty) / s];
  }

  offsetFromCentre(x, y) {
    if (!this.view) return null;
    const [px, py] = this.toScreen(x, y);
    return { dx: Math.round(px - this.w / 2), dy: Math.round(py - this.h / 2) };
  }

  cellAt(x, y) {
    const m = this.map;
    const r = Math.floor((y - m.origin_y_m) / m.resolution_m + 0.5);
    const c = Math.floor((x - m.origin_x_m) / m.resolution_m + 0.5);
    if (r < 0 || c < 0 || r >= m.rows || c >= m.cols) return null;
    return m.cells[r * m.cols + c];
  }

  bindMouse() {
    const cv = this.canvas;
    let down = null;
    const pos = (ev) => {
      const r = cv.getBoundingClientRect();
      return [ev.clientX - r.left, ev.clientY - r.top];
    };
    cv.addEventListener("mousedown", (ev) => { down = { p: pos(ev), view: { ...this.view }, moved: false }; });
    cv.addEventListener("mousemove", (ev) => {
      const p = pos(ev);
      if (down && this.view) {
        const dx = p[0] - down.p[0], dy = p[1] - down.p[1];
        if (Math.hypot(dx, dy) > 4) down.moved = true;
        if (down.moved) {
          this.view = { ...down.view, tx: down.view.tx + dx, ty: down.view.ty + dy };
          this.v.requestDraw();
        }
      }
      if (this.map && this.view) {
        const [x, y] = this.toWorld(...p);
        const cell = this.cellAt(x, y);
        const word = cell === null ? "off the map"
          : ["water", "obstacle", "unknown"][cell & 3] + (cell & REVEALED ? " (revealed)" : "");
        const [lat, lon] = toLatLon(this.map, x, y);
        const under = this.layer ? this.layer.valueAt(x, y) : null;
        const water = under ? `; ${this.layer.quantity} ${fmtValue(under.value)} ${this.layer.unit}` : "";
        this.v.q(".cursor").textContent =
          `${hemi(lat, "N", "S")} ${hemi(lon, "E", "W")} (east ${x.toFixed(1)} m, north ${y.toFixed(1)} m): ${word}${water}`;
      }
    });
    cv.addEventListener("mouseup", (ev) => {
      if (down && !down.moved && this.view) {
        const [x, y] = this.toWorld(...pos(ev));
        this.pending = [x, y];
        this.v.pickPoint(x, y);
        this.v.requestDraw();
      }
      down = null;
    });
    cv.addEventListener("mouseleave", () => { down = null; });
    cv.addEventListener("wheel", (ev) => {
      if (!this.view) return;
      ev.preventDefault();
      const [px, py] = pos(ev);
      const k = Math.exp(-ev.deltaY * 0.0015);
      const { s, tx, ty } = this.view;
      this.view = { s: s * k, tx: px - (px - tx) * k, ty: py - (py - ty) * k };
      this.v.requestDraw();
    }, { passive: false });
  }

  // the map and its geofence; false (and a word why) while there is none
  background(none) {
    const ctx = this.ctx;
    ctx.clearRect(0, 0, this.w, this.h);
    if (!this.map || !this.view) {
      ctx.fillStyle = "#4a5863";
      ctx.fillText(none, 12, 20);
      return false;
    }
    const e = this.extent();
    const [ax, ay] = this.toScreen(e.x0, e.y1);
    const [bx, by] = this.toScreen(e.x1, e.y0);
    ctx.imageSmoothingEnabled = false;
    ctx.drawImage(this.map.image, ax, ay, bx - ax, by - ay);
    this.fence(this.map.fence || []);
    return true;
  }

  // a station: a ring of colour `ring` around `fill` (null: none), `text` inside in `ink`,
  // `label` beside it
  marker(px, py, ring, fill, text, label, ink = "#10202c") {
    const ctx = this.ctx;
    ctx.beginPath();
    ctx.arc(px, py, text ? 8 : 6, 0, 2 * Math.PI);
    if (fill) {
      ctx.fillStyle = fill;
      ctx.fill();
    }
    ctx.lineWidth = 2.5;
    ctx.strokeStyle = ring;
    ctx.stroke();
    if (text) {
      ctx.save();
      ctx.fillStyle = ink;
      ctx.font = "bold 10px system-ui, sans-serif";
      ctx.textAlign = "center";
      ctx.textBaseline = "middle";
      ctx.fillText(text, px, py + 0.5);
      ctx.restore();
    }
    ctx.fillStyle = "#10202c";
    ctx.fillText(label, px + 10, py - 7);
  }

  draw() {
    const ctx = this.ctx, v = this.v;
    if (!this.background(this.loading ? "loading the boat's map..." : "no map from the boat yet")) return;
    const layer = this.layer;
    if (layer) layer.draw(ctx);
    if (!layer || layer.kind !== "track") this.line(v.track, "#1f6fd1", 1.5, []);
    const idle = !v.status || v.status.mission_state === "idle"; // the last path is done
    const wps = v.path && !idle ? v.path.waypoints.map((w) => [w.x, w.y]) : [];
    this.line(wps, "#c2185b", 2, [6, 4]);
    const order = v.visitingOrder().filter((t) => t.x !== undefined);
    const route = order.map((t) => [t.x, t.y]);
    if (v.pose && route.length) route.unshift([v.pose.x, v.pose.y]);
    this.line(route, "rgba(24, 58, 86, 0.55)", 1, [2, 3]); // the order, not the water route
    ctx.font = "11px system-ui, sans-serif";
    for (const t of v.tasks) {
      if (t.x === undefined) continue;
      const [px, py] = this.toScreen(t.x, t.y);
      const n = v.orderOf.get(t.task_id);
      this.marker(px, py, TASK_COLOUR[t.status] || "#333", n ? "#fff" : null, n ? String(n) : "", t.task_id);
    }
    for (const s of v.samples) {
      const [px, py] = this.toScreen(s.x, s.y);
      const stats = layer && s.water && s.water[layer.quantity];
      // over a water layer, a sample is filled with its mean over the pump time
      ctx.fillStyle = stats && layer.min !== null ? layer.colour(stats.mean) : s.status === "ok" ? "#f1c40f" : "#e67e22";
      ctx.strokeStyle = "#333";
      ctx.lineWidth = 1;
      ctx.beginPath();
      for (let i = 0; i < 10; i++) {
        const a = (i * Math.PI) / 5 - Math.PI / 2, rad = i % 2 ? 3 : 7;
        ctx.lineTo(px + rad * Math.cos(a), py + rad * Math.sin(a));
      }
      ctx.closePath();
      ctx.fill();
      ctx.stroke();
    }
    if (this.pending) {
      const [px, py] = this.toScreen(...this.pending);
      ctx.strokeStyle = "#000";
      ctx.lineWidth = 1.5;
      ctx.beginPath();
      ctx.moveTo(px - 9, py); ctx.lineTo(px + 9, py); ctx.moveTo(px, py - 9); ctx.lineTo(px, py + 9);
      ctx.stroke();
    }
    if (v.pose) this.boat(v.pose);
    this.scaleBar();
  }

  scaleBar() {
    // bottom left: a bar of a round length, about 120 px long
    const ctx = this.ctx, m = niceLength(120 / this.view.s), px = m * this.view.s;
    const x0 = 12, y0 = this.h - 14;
    const label = m >= 1000 ? `${m / 1000} km` : `${m} m`;
    ctx.fillStyle = "rgba(255, 255, 255, 0.8)";
    ctx.fillRect(x0 - 6, y0 - 18, px + 12, 26);
    ctx.strokeStyle = "#10202c";
    ctx.lineWidth = 2;
    ctx.beginPath();
    ctx.moveTo(x0, y0 - 5); ctx.lineTo(x0, y0); ctx.lineTo(x0 + px, y0); ctx.lineTo(x0 + px, y0 - 5);
    ctx.stroke();
    ctx.fillStyle = "#10202c";
    ctx.font = "11px system-ui, sans-serif";
    ctx.textAlign = "center";
    ctx.fillText(label, x0 + px / 2, y0 - 6);
    ctx.textAlign = "start";
  }

  // the autopilot's geofence: inclusion zones orange, exclusion zones red, dashed
  fence(zones) {
    const ctx = this.ctx;
    for (const z of zones) {
      const colour = z.inclusion ? "#e67e22" : "#c0392b";
      if (z.ring) {
        this.line([...z.ring, z.ring[0]], colour, 2, [8, 4]);
        continue;
      }
      const [cx, cy] = this.toScreen(...z.center);
      const [ex] = this.toScreen(z.center[0] + z.radius, z.center[1]);
      ctx.beginPath();
      ctx.arc(cx, cy, Math.abs(ex - cx), 0, 2 * Math.PI);
      ctx.setLineDash([8, 4]);
      ctx.lineWidth = 2;
      ctx.strokeStyle = colour;
      ctx.stroke();
      ctx.setLineDash([]);
    }
  }

  line(points, colour, width, dash) {
    if (points.length < 2) return;
    const ctx = this.ctx;
    ctx.beginPath();
    points.forEach(([x, y], i) => {
      const [px, py] = this.toScreen(x, y);
      if (i) ctx.lineTo(px, py); else ctx.moveTo(px, py);
    });
    ctx.setLineDash(dash);
    ctx.strokeStyle = colour;
    ctx.lineWidth = width;
    ctx.stroke();
    ctx.setLineDash([]);
  }

  boat(p, fill = this.v.link === "live" ? "#ff6f00" : "#8a949c") {
    // heading: degrees clockwise from north
    const ctx = this.ctx, [px, py] = this.toScreen(p.x, p.y);
    const a = (p.heading_deg * Math.PI) / 180;
    ctx.save();
    ctx.translate(px, py);
    ctx.rotate(a);
    ctx.beginPath();
    ctx.moveTo(0, -11); ctx.lineTo(6, 7); ctx.lineTo(0, 3); ctx.lineTo(-6, 7);
    ctx.closePath();
    ctx.fillStyle = fill;
    ctx.strokeStyle = "#000";
    ctx.lineWidth = 1;
    ctx.fill();
    ctx.stroke();
    ctx.restore();
  }
}

// --- water layers -------------------------------------------------------------------------
// A quantity on the chart: the track coloured by its readings, or its interpolated surface
// (from the bridge: /api/vessels/<v>/water and /water/surface), on a 64-step viridis scale.
const SCALE_STEPS = 64;
const SCALE_ANCHORS = [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]];
const SCALE = Array.from({ length: SCALE_STEPS }, (_, i) => {
  const f = (i / (SCALE_STEPS - 1)) * (SCALE_ANCHORS.length - 1);
  const k = Math.min(Math.floor(f), SCALE_ANCHORS.length - 2), u = f - k;
  return SCALE_ANCHORS[k].map((c, j) => Math.round(c + (SCALE_ANCHORS[k + 1][j] - c) * u));
});
const SCALE_CSS = SCALE.map(([r, g, b]) => `rgb(${r},${g},${b})`);
const TRACK_GAP_M = 25, TRACK_GAP_S = 30; // no segment across a gap in space or time
const WATER_REFRESH_MS = 5000, SURFACE_REFRESH_MS = 20000;
const CURSOR_PX = 10; // the track reading under the cursor: the nearest within this

function floats(b64) {
  // little-endian float32, base64 (usvd.dashboard.water)
  const raw = atob(b64), bytes = new Uint8Array(raw.length);
  for (let i = 0; i < raw.length; i++) bytes[i] = raw.charCodeAt(i);
  return new Float32Array(bytes.buffer);
}

function joined(a, b) {
  if (!a.length) return b;
  const out = new Float32Array(a.length + b.length);
  out.set(a);
  out.set(b, a.length);
  return out;
}

function scaleIndex(v, lo, hi) {
  if (!(hi > lo)) return SCALE_STEPS >> 1;
  const k = Math.floor(((v - lo) / (hi - lo)) * SCALE_STEPS);
  return k < 0 ? 0 : k >= SCALE_STEPS ? SCALE_STEPS - 1 : k;
}

const fmtValue = (v) => String(Number(Number(v).toPrecision(4))); // 14.25, 7.512, 6400, 0.1534

class WaterLayer {
  constructor(chart, kind, quantity) {
    this.chart = chart;
    this.kind = kind; // "track" | "surface"
    this.quantity = quantity;
    this.x = new Float32Array(0); this.y = this.x; this.v = this.x; this.t = this.x;
    this.unit = ""; this.min = null; this.max = null; this.unplaced = 0;
    this.surface = null;
    this.cache = null; // the track drawn for one view: {key, canvas}
    this.error = null;
    this.timer = null;
    this.closed = false;
    this.startedAt = performance.now();
    this.load();
  }

  async get(path) {
    const res = await fetch(path, { cache: "no-store" });
    const text = await res.text();
    let m = null;
    try { m = JSON.parse(text); } catch (err) { /* an error page: its text is the reason */ }
    if (!res.ok || !m || !m.ok) throw new Error((m && m.error) || text || res.statusText);
    return m;
  }

  async load() {
    const id = encodeURIComponent(this.chart.v.id), q = encodeURIComponent(this.quantity);
    try {
      if (this.kind === "track") {
        const m = await this.get(`/api/vessels/${id}/water?quantity=${q}&from=${this.x.length}`);
        if (this.closed) return;
        const cols = ["x", "y", "value", "time"].map((c) => floats(m[c]));
        if (m.start !== this.x.length) this.x = this.y = this.v = this.t = new Float32Array(0);
        if (cols[0].length) {
          [this.x, this.y, this.v, this.t] = [this.x, this.y, this.v, this.t].map((a, i) => joined(a, cols[i]));
          this.cache = null;
        }
        Object.assign(this, { unit: m.unit, min: m.min, max: m.max, unplaced: m.unplaced });
      } else {
        const m = await this.get(`/api/vessels/${id}/water/surface?quantity=${q}`);
        if (this.closed) return;
        this.buildSurface(m);
      }
      this.error = null;
    } catch (err) {
      this.error = String(err.message || err);
    }
    if (this.closed) return;
    this.chart.v.showColourBar();
    this.chart.v.requestDraw();
    this.timer = setTimeout(() => this.load(), this.kind === "track" ? WATER_REFRESH_MS : SURFACE_REFRESH_MS);
  }

  close() {
    this.closed = true;
    clearTimeout(this.timer);
  }

  buildSurface(m) {
    const values = floats(m.values), img = document.createElement("canvas");
    img.width = m.cols;
    img.height = m.rows;
    const ictx = img.getContext("2d"), data = ictx.createImageData(m.cols, m.rows);
    const px = new Uint32Array(data.data.buffer);
    const lut = SCALE.map(([r, g, b]) => ((0xe0 << 24) | (b << 16) | (g << 8) | r) >>> 0);
    for (let i = 0; i < values.length; i++) {
      const v = values[i];
      px[i] = Number.isNaN(v) ? 0 : lut[scaleIndex(v, m.min, m.max)]; // row 0 is the north edge
    }
    ictx.putImageData(data, 0, 0);
    this.surface = { ...m, values, image: img };
    Object.assign(this, { unit: m.unit, min: m.min, max: m.max });
  }

  count() { return this.kind === "track" ? this.x.length : this.surface ? this.surface.readings : 0; }

  colour(v) { return SCALE_CSS[scaleIndex(v, this.min, this.max)]; }

  draw(ctx) {
    const c = this.chart;
    if (this.kind === "surface") {
      const s = this.surface;
      if (!s) return;
      const [ax, ay] = c.toScreen(s.west, s.north);
      const [bx, by] = c.toScreen(s.west + s.cols * s.resolution_m, s.north - s.rows * s.resolution_m);
      ctx.imageSmoothingEnabled = false;
      ctx.drawImage(s.image, ax, ay, bx - ax, by - ay);
      return;
    }
    if (!this.x.length) return;
    const { s, tx, ty } = c.view;
    const key = `${s}|${tx}|${ty}|${c.w}|${c.h}|${this.x.length}|${this.min}|${this.max}`;
    if (!this.cache || this.cache.key !== key) this.render(key);
    ctx.drawImage(this.cache.canvas, 0, 0, c.w, c.h);
  }

  render(key) {
    // each stretch of the track into the path of its colour (one of 64), then 64 strokes. A
    // reading less than a pixel from the last one drawn is skipped (at a lake's zoom most are:
    // 10 Hz at 1.5 m/s is 0.15 m), and a stretch of one colour is one polyline
    const t0 = performance.now(), c = this.chart, { s, tx, ty } = c.view;
    const canvas = (this.cache && this.cache.canvas) || document.createElement("canvas");
    const dpr = window.devicePixelRatio || 1;
    canvas.width = Math.round(c.w * dpr);
    canvas.height = Math.round(c.h * dpr);
    const g = canvas.getContext("2d");
    g.setTransform(dpr, 0, 0, dpr, 0, 0);
    const paths = SCALE.map(() => new Path2D());
    const { x, y, v, t, min, max } = this, gap2 = TRACK_GAP_M * TRACK_GAP_M;
    let segments = 0, last = 0, lastBin = -1, lx = x[0] * s + tx, ly = -y[0] * s + ty;
    for (let i = 1; i < x.length; i++) {
      const dx = x[i] - x[last], dy = y[i] - y[last];
      if (dx * dx + dy * dy > gap2 || Math.abs(t[i] - t[last]) > TRACK_GAP_S) {
        last = i; lastBin = -1; lx = x[i] * s + tx; ly = -y[i] * s + ty; // a gap: start anew
        continue;
      }
      const px = x[i] * s + tx, py = -y[i] * s + ty;
      if (Math.abs(px - lx) < 1 && Math.abs(py - ly) < 1) continue; // within the pixel
      const bin = scaleIndex(v[i], min, max), p = paths[bin];
      if (bin !== lastBin) p.moveTo(lx, ly);
      p.lineTo(px, py);
      last = i; lastBin = bin; lx = px; ly = py;
      segments++;
    }
    g.lineWidth = 3;
    g.lineJoin = "bevel";
    paths.forEach((p, k) => { g.strokeStyle = SCALE_CSS[k]; g.stroke(p); });
    g.getImageData(0, 0, 1, 1); // the strokes rasterised now, inside the time measured
    this.cache = { key, canvas };
    const now = performance.now();
    if (this.readyMs === undefined) this.readyMs = now - this.startedAt; // chosen -> first drawn
    dashboard.waterDraws[c.v.id] = {
      quantity: this.quantity, readings: x.length, segments, renderMs: now - t0, readyMs: this.readyMs,
    };
  }

  valueAt(wx, wy) {
    // the reading under the cursor (world metres): the surface's pixel, or the nearest
    // track reading within CURSOR_PX
    if (this.kind === "surface") {
      const s = this.surface;
      if (!s) return null;
      const col = Math.floor((wx - s.west) / s.resolution_m), row = Math.floor((s.north - wy) / s.resolution_m);
      if (row < 0 || col < 0 || row >= s.rows || col >= s.cols) return null;
      const v = s.values[row * s.cols + col];
      return Number.isNaN(v) ? null : { value: v };
    }
    const r = CURSOR_PX / this.chart.view.s, { x, y } = this;
    let best = r * r, at = -1;
    for (let i = 0; i < x.length; i++) {
      const dx = x[i] - wx, dy = y[i] - wy, d = dx * dx + dy * dy;
      if (d < best) { best = d; at = i; }
    }
    return at < 0 ? null : { value: this.v[at], time: this.t[at] };
  }
}

// --- the fleet ----------------------------------------------------------------------------
// One map for every boat (the first boat's map, by name, underneath): each boat in its colour
// with its track, its planned path and its stations still to do numbered in its visiting
// order; done stations filled, failed ones red, unassigned ones grey. The stations, the
// campaigns' progress and the ETA come from the fleet service (usv/<fleet>/status, in the
// feed as `fleet` and `fleet_events`), the boats' own lines from their sections.
const BOAT_COLOURS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#e67e22", "#17becf", "#8c564b", "#e377c2"];
const FLEET_EVENTS_SHOWN = 100;
const FLEET_DRAW_MS = 500; // the fleet's map is drawn at most twice a second
const FLEET_WARN = new Set(["reassigned", "released", "in_doubt", "boat_unfit", "chart_differs", "unallocated", "rpc_refused"]);

function duration(s) {
  if (s === null || s === undefined) return "-";
  const m = Math.floor(s / 60), h = Math.floor(m / 60);
  return h ? `${h} h ${m % 60} min` : m ? `${m} min ${Math.round(s % 60)} s` : `${Math.round(s)} s`;
}

class FleetChart extends Chart {
  // the base boat's map is the background: nothing of its own to fetch
  get map() { const b = this.v.base(); return b ? b.chart.map : null; }
  set map(m) { /* the boats' sections hold the maps */ }

  // metres to add to a boat's own x, y to place it on the base map (the boats' datums differ
  // by a translation over a lake)
  shift(v) {
    const base = this.map, own = v.chart.map;
    if (own) {
      if (own.datum_lat === base.datum_lat && own.datum_lon === base.datum_lon) return [0, 0];
      return fromLatLon(base, ...toLatLon(own, 0, 0));
    }
    if (!v.pose) return null;
    const [x, y] = fromLatLon(base, v.pose.lat, v.pose.lon);
    return [x - v.pose.x, y - v.pose.y];
  }

  draw() {
    const f = this.v;
    if (!this.map) this.view = null;
    else if (!this.view) this.fit();
    if (!this.background("no boat's map yet")) return;
    const ctx = this.ctx, drawn = { boats: {}, stations: {} };
    const shifted = (pts, [dx, dy]) => pts.map(([x, y]) => [x + dx, y + dy]);
    const here = new Map(); // boat -> its position on this map
    for (const name of f.names()) {
      const v = vessels.get(name);
      const d = v && this.shift(v);
      if (!d) continue;
      const colour = f.colour(name);
      this.line(shifted(v.track, d), colour, 1.5, []);
      const idle = !v.status || v.status.mission_state === "idle";
      if (v.path && !idle) this.line(shifted(v.path.waypoints.map((w) => [w.x, w.y]), d), colour, 2, [6, 4]);
      if (v.pose) here.set(name, [v.pose.x + d[0], v.pose.y + d[1]]);
    }
    const st = f.status, base = this.map;
    const stations = st ? st.stations.map((s) => ({ ...s, xy: fromLatLon(base, s.lat, s.lon) })) : [];
    for (const name of f.names()) { // each boat's order: from where it is through what is left
      const route = stations.filter((s) => s.boat === name && s.order).sort((a, b) => a.order - b.order);
      const pts = route.map((s) => s.xy);
      if (here.has(name) && pts.length) pts.unshift(here.get(name));
      this.line(pts, f.colour(name), 1, [2, 3]);
    }
    ctx.font = "11px system-ui, sans-serif";
    for (const s of stations) {
      const [px, py] = this.toScreen(...s.xy);
      const colour = s.boat && s.status !== "unassigned" ? f.colour(s.boat) : "#8a949c";
      if (s.order) this.marker(px, py, colour, "#fff", String(s.order), s.station_id);
      else if (s.status === "done") this.marker(px, py, colour, colour, "\u2713", s.station_id, "#fff");
      else if (s.status === "failed") this.marker(px, py, TASK_COLOUR.failed, "#fff", "\u2717", s.station_id, TASK_COLOUR.failed);
      else this.marker(px, py, "#8a949c", null, "", s.station_id);
      drawn.stations[s.station_id] = { x: s.xy[0], y: s.xy[1], order: s.order, status: s.status, colour, boat: s.boat };
    }
    for (const [name, [x, y]] of here) {
      const v = vessels.get(name);
      this.boat({ ...v.pose, x, y }, v.link === "live" ? f.colour(name) : "#8a949c");
      const [px, py] = this.toScreen(x, y);
      ctx.fillStyle = "#10202c";
      ctx.fillText(name, px + 12, py + 12);
      drawn.boats[name] = { x, y, colour: f.colour(name), track: v.track.length };
    }
    this.scaleBar();
    dashboard.fleetDrawn = drawn;
  }
}

class FleetView {
  constructor() {
    this.root = document.getElementById("fleet-view");
    this.status = null; // the fleet service's last status (without its events)
    this.events = []; // its events, oldest first
    this.colours = new Map(); // boat -> its colour, given in the order boats are first seen
    this.bad = null;
    this.chart = new FleetChart(this, this.q("canvas.chart"));
    this.q(".fit").addEventListener("click", () => this.chart.fit());
  }

  q(sel) { return this.root.querySelector(sel); }

  pickPoint() { /* points are placed on a boat's own map */ }

  names() {
    const names = new Set([...vessels.keys(), ...Object.keys((this.status && this.status.boats) || {})]);
    return [...names].sort();
  }

  colour(name) {
    if (!this.colours.has(name)) {
      for (const n of this.names()) if (!this.colours.has(n)) this.colours.set(n, BOAT_COLOURS[this.colours.size % BOAT_COLOURS.length]);
      if (!this.colours.has(name)) this.colours.set(name, BOAT_COLOURS[this.colours.size % BOAT_COLOURS.length]);
    }
    return this.colours.get(name);
  }

  base() {
    // the boat whose map is drawn underneath: the first by name that has one
    return this.names().map((n) => vessels.get(n)).find((v) => v && v.chart.map) || null;
  }

  load(f) {
    this.events = [];
    this.bad = f.bad && f.bad.count ? f.bad : null;
    this.onEvents(f.events || []);
    this.onStatus(f.status);
  }

  onStatus(st) {
    this.status = st;
    this.show();
  }

  onEvents(list) {
    this.events.push(...list);
    if (this.events.length > EVENTS_KEPT) this.events.splice(0, this.events.length - EVENTS_KEPT);
    const rows = this.events.slice(-FLEET_EVENTS_SHOWN).reverse().map((e) =>
      el("li", `${clock(e.utc)} #${e.seq} ${e.kind} ${e.message}`, `${FLEET_WARN.has(e.kind) ? "warning" : "info"} ${e.kind}`));
    this.q("ol.fleet-events").replaceChildren(...rows);
  }

  onBad(count, reason) {
    this.bad = { count, last: reason };
    this.show();
  }

  show() {
    const st = this.status;
    const word = this.q(".fleet-word");
    word.textContent = st ? `fleet service ${st.fleet}` : "no fleet service heard";
    word.className = `badge fleet-word ${st ? "open" : "stale"}`;
    const lines = st ? st.campaigns.filter((c) => c.status !== "cancelled").map((c) => {
      const li = el("li", `${c.name}: ${c.done} of ${c.stations} done, ${c.failed} failed${c.status === "done" ? " (finished)" : ""}`);
      li.dataset.campaign = c.name;
      return li;
    }) : [];
    this.q("ul.progress").replaceChildren(...lines);
    const eta = st && st.eta_s !== null && st.eta_s !== undefined;
    this.q(".eta").textContent = !st ? "" : eta
      ? `fleet ETA ${duration(st.eta_s)} (about ${clock(st.time + st.eta_s)})` : "fleet ETA: nothing left to do";
    const boats = (st && st.boats) || {};
    this.q("table.fleet-boats tbody").replaceChildren(...this.names().map((name) => {
      const b = boats[name], v = vessels.get(name), tr = el("tr");
      tr.dataset.boat = name;
      const sw = el("i", null, "sw");
      sw.style.background = this.colour(name);
      const who = el("td");
      who.append(sw, name);
      const link = v ? v.link : b && b.alive ? "live" : "gone";
      tr.append(who, el("td", link, `st ${link}`), el("td", (v && v.status && v.status.mission_state) || (b && b.state) || "-"),
        el("td", b ? b.remaining : "-"), el("td", b ? duration(b.remaining_s) : "-"), el("td", (b && b.unfit) || ""));
      return tr;
    }));
    const bad = this.q(".fleet-bad");
    bad.hidden = !this.bad;
    bad.textContent = this.bad ? `bad fleet status x${this.bad.count}: ${this.bad.last}` : "";
    this.requestDraw();
  }

  place() {
    // shown with a fleet service or two boats (one boat's own map says it all): first with a
    // fleet service (its campaign is the news), else after the boats' sections
    this.root.hidden = !this.status && vessels.size < 2;
    const main = document.getElementById("fleet");
    const at = this.status ? main.firstElementChild : main.lastElementChild;
    if (at !== this.root) {
      if (this.status) main.prepend(this.root);
      else main.append(this.root);
    }
  }

  requestDraw() {
    // at most every FLEET_DRAW_MS: every boat's pose asks, and the boats' own maps come first
    this.place();
    if (this.drawQueued) return;
    this.drawQueued = true;
    const wait = Math.max(0, FLEET_DRAW_MS - (performance.now() - (this.drawnAt || 0)));
    setTimeout(() => requestAnimationFrame(() => {
      this.drawQueued = false;
      this.drawnAt = performance.now();
      this.chart.draw();
    }), wait);
  }
}

// --- one boat -----------------------------------------------------------------------------
class Vessel {
  constructor(id) {
    this.id = id;
    this.root = document.getElementById("vessel-template").content.firstElementChild.cloneNode(true);
    this.root.id = `vessel-${id}`;
    this.root.dataset.vessel = id;
    this.q(".vid").textContent = id;
    document.getElementById("fleet").append(this.root);
    document.getElementById("empty").hidden = true;
    this.nav = el("a", id);
    this.nav.href = `#vessel-${id}`;
    document.getElementById("vessel-nav").append(this.nav);
    this.status = null; this.pose = null; this.path = null;
    this.tasks = []; this.samples = []; this.track = [];
    this.orderOf = new Map(); // task id -> its place in the visiting order (1, 2, ...)
    this.events = []; // the boat's events and this page's notes, oldest first
    this.link = "stale";
    this.heardAt = null;
    this.water = []; // usv/<v>/water: the latest value of each instrument's quantities
    this.quantities = "";
    this.chart = new Chart(this, this.q("canvas.chart"));
    this.bindActions();
  }

  q(sel) { return this.root.querySelector(sel); }

  remove() { this.root.remove(); this.nav.remove(); }

  load(s) {
    // a snapshot of this boat from the bridge
    this.track = s.track.map((p) => p.slice());
    this.events = [];
    s.events.forEach((e) => this.event(e));
    this.onStatus(s.status);
    this.pose = s.pose;
    this.onPath(s.path);
    this.onTasks(s.tasks);
    this.onSamples(s.samples);
    this.presence(s.link, s.age_s);
    this.showBad(s.bad);
    this.onWater(s.water || []);
    if (s.chart) this.chart.want(s.chart.version);
    this.requestDraw();
  }

  presence(link, ageS) {
    this.link = link;
    this.heardAt = ageS === null || ageS === undefined ? null : performance.now() - ageS * 1000;
    const badge = this.q(".badge.link");
    badge.textContent = link;
    badge.className = `badge link ${link}`;
    this.root.classList.toggle("stale", link === "stale");
    this.root.classList.toggle("gone", link === "gone");
    this.heard();
    this.requestDraw();
  }

  heard() {
    const h = this.q(".heard");
    if (this.link === "live" || this.heardAt === null) h.textContent = "";
    else h.textContent = `last heard ${Math.round((performance.now() - this.heardAt) / 1000)} s ago`;
  }

  set(field, text) { this.q(`[data-f="${field}"]`).textContent = text; }

  onStatus(st) {
    this.status = st;
    if (!st) return;
    const links = st.links || {}, loop = st.loop || {};
    this.heardAt = performance.now();
    const state = st.mission_state + (st.resume_to ? ` (then ${st.resume_to})` : "");
    this.q(".badge.state").textContent = st.mission_state;
    this.set("mission", state);
    this.set("mode", st.mode || "-");
    this.set("armed", st.armed ? "armed" : "disarmed");
    this.set("battery", `${fmt(st.battery_v, 2, " V")} ${fmt(st.battery_pct, 0, " %")}`);
    const fix = links.gps_fix === null || links.gps_fix === undefined ? "-" : GPS_FIX[links.gps_fix] || links.gps_fix;
    this.set("gps", `${fix}, ${links.satellites ?? "-"} satellites`);
    const ap = links.autopilot ? `autopilot ok (${fmt(links.autopilot_age_s, 1, " s")})` : "autopilot LOST";
    this.set("links", `${ap}, shore ${links.shore ? "seen" : links.shore === false ? "not seen" : "-"}`);
    this.set("loop", `${fmt(loop.period_ms_p99, 1, " ms")} (plan ${fmt(loop.plan_ms_last, 0, " ms")})`);
    this.set("task", `${st.current_task || "none"}; ${st.queue_length} queued, ${st.samples_taken} sampled`);
    this.showWater();
    this.requestDraw(); // the path is drawn only while the boat has somewhere to go
  }

  onPose(p, track) {
    this.pose = p;
    if (track) this.track.push(track);
    this.set("pose", `${p.lat.toFixed(6)}, ${p.lon.toFixed(6)}  hdg ${p.heading_deg.toFixed(0)}°  ${p.speed_m_s.toFixed(2)} m/s`);
    this.requestDraw();
  }

  onPath(p) {
    this.path = p;
    if (p) {
      const why = p.planner_reason ? `${p.reason}: ${p.planner_reason}` : p.reason;
      this.set("path", `${p.planner} (${why}), ${p.waypoints.length} waypoints, ${fmt(p.length_m, 0, " m")}`);
    }
    this.requestDraw();
  }

  visitingOrder() {
    // rpc/tasks lists the queue in the order the boat will visit it (active first)
    return this.tasks.filter((t) => ORDERED.has(t.status));
  }

  onTasks(tasks) {
    this.tasks = tasks;
    this.orderOf = new Map(this.visitingOrder().map((t, i) => [t.task_id, i + 1]));
    const body = this.q("table.queue tbody");
    body.replaceChildren(...tasks.map((t) => {
      const tr = el("tr");
      tr.dataset.task = t.task_id;
      const n = this.orderOf.get(t.task_id);
      tr.append(el("td", n ? `${n}. ${t.task_id}` : t.task_id), el("td", t.status, `st ${t.status}`), el("td", t.priority),
        el("td", `${t.hold_s ?? "-"} / ${t.pump_s ?? "-"}`), el("td", t.attempts ?? "-"), el("td", t.note || ""));
      const td = el("td");
      if (t.status === "queued" || t.status === "active") {
        const b = el("button", "cancel", "cancel");
        b.type = "button";
        b.addEventListener("click", () => this.act("sample_cancel", { task_id: t.task_id, reason: "cancelled from the dashboard" }));
        td.append(b);
      }
      tr.append(td);
      return tr;
    }));
    this.requestDraw();
  }

  onWater(values) {
    this.water = values;
    this.showWater();
  }

  showWater() {
    // the status panel's latest readings, one line per instrument, stale / unhealthy marked
    // (status.instruments), values from usv/<v>/water when newer than the status's
    const instruments = (this.status && this.status.instruments) || [];
    const latest = new Map();
    const keep = (w) => {
      const k = `${w.instrument}/${w.quantity}`, old = latest.get(k);
      if (!old || w.time >= old.time) latest.set(k, w);
    };
    instruments.forEach((i) => (i.latest || []).forEach(keep));
    this.water.forEach(keep);
    const byName = new Map(instruments.map((i) => [i.name, i]));
    for (const w of latest.values()) if (!byName.has(w.instrument)) byName.set(w.instrument, null);
    const rows = [...byName].map(([name, inst]) => {
      const values = [...latest.values()].filter((w) => w.instrument === name)
        .map((w) => `${w.quantity} ${fmtValue(w.value)} ${w.unit}`);
      const li = el("li", `${name}: ${values.length ? values.join(", ") : "no reading yet"}`);
      li.dataset.instrument = name;
      if (inst) {
        if (inst.age_s !== null && inst.age_s !== undefined) li.append(el("span", ` (${fmt(inst.age_s, 1, " s")} ago)`, "hint"));
        const drops = Object.entries(inst.dropped || {});
        if (drops.length) li.title = `dropped: ${drops.map(([k, n]) => `${k} ${n}`).join(", ")}`;
        for (const flag of ["unhealthy", "stale"]) {
          if (!inst[flag]) continue;
          li.classList.add(flag);
          li.append(el("span", flag.toUpperCase(), "flag"));
        }
      }
      return li;
    });
    this.q("ul.water-latest").replaceChildren(...(rows.length ? rows : [el("li", "no instrument", "hint")]));
    const names = new Set([...latest.values()].map((w) => w.quantity));
    this.samples.forEach((s) => Object.keys(s.water || {}).forEach((q) => names.add(q)));
    this.showLayers([...names].sort());
  }

  showLayers(quantities) {
    // the layer switch: the track coloured by, or the surface of, each quantity known
    const key = quantities.join("\n");
    if (key === this.quantities) return;
    this.quantities = key;
    const select = this.q("select.layer"), chosen = select.value;
    const options = [["", "no water layer"]];
    for (const q of quantities) options.push([`track:${q}`, `track by ${q}`], [`surface:${q}`, `surface of ${q}`]);
    if (chosen && !options.some(([k]) => k === chosen)) options.push([chosen, chosen.replace(":", " ")]);
    select.replaceChildren(...options.map(([k, label]) => {
      const o = el("option", label);
      o.value = k;
      return o;
    }));
    select.value = chosen;
  }

  showColourBar() {
    const layer = this.chart.layer, bar = this.q(".colourbar");
    bar.hidden = !layer;
    if (!layer) return;
    const cb = this.q("canvas.cb"), g = cb.getContext("2d");
    SCALE_CSS.forEach((c, k) => {
      g.fillStyle = c;
      g.fillRect((k * cb.width) / SCALE_STEPS, 0, cb.width / SCALE_STEPS + 1, cb.height);
    });
    const known = layer.min !== null && layer.min !== undefined;
    this.q(".cb-min").textContent = known ? fmtValue(layer.min) : "-";
    this.q(".cb-max").textContent = known ? fmtValue(layer.max) : "-";
    this.q(".cb-unit").textContent = `${layer.quantity} (${layer.unit || "?"})`;
    const n = layer.count(), off = layer.unplaced ? `, ${layer.unplaced} unplaced` : "";
    this.q(".cb-note").textContent = layer.error ? `: ${layer.error}` : `: ${n} readings${off}`;
  }

  onSamples(samples) {
    this.samples = samples;
    this.q("table.samples tbody").replaceChildren(...samples.map((s) => {
      const tr = el("tr");
      tr.dataset.task = s.task_id;
      tr.append(el("td", s.task_id), el("td", s.status, `st ${s.status}`), el("td", clock(s.started)), el("td", s.pump_result || ""));
      return tr;
    }));
    this.showWater(); // the samples' water statistics add quantities to the layer switch
    this.requestDraw();
  }

  event(e) {
    let text = e.message || e.reason || "";
    if (e.kind === "command_rejected") text = `${e.key}: ${e.reason}`;
    this.keepEvent({ time: e.time, seq: e.seq, kind: e.kind, severity: e.severity || "info", text });
  }

  note(text, cls = "action") {
    // this page's own lines (actions, bad messages) among the boat's events
    const severity = cls === "warning" ? "warning" : "info";
    this.keepEvent({ time: Date.now() / 1000, seq: null, kind: cls === "action" ? "shore" : "bad_message", severity, text, cls });
  }

  keepEvent(e) {
    this.events.push(e);
    if (this.events.length > EVENTS_KEPT) this.events.splice(0, this.events.length - EVENTS_KEPT);
    if (this.eventsQueued) return;
    this.eventsQueued = true;
    // a timer, not requestAnimationFrame: a page in a background tab gets no frames, and the
    // list is DOM text (seen: a second page opened, the first never showed its events)
    setTimeout(() => { this.eventsQueued = false; this.showEvents(); }, 50);
  }

  showEvents() {
    // repeats fold into one row (same kind, severity and text but for its numbers), newest
    // first; the filters keep one kind and / or a severity and worse
    const kind = this.q(".ev-kind").value, sev = this.q(".ev-sev").value;
    const least = SEVERITY_RANK[sev] ?? 0;
    const counts = new Map(), groups = new Map();
    for (const e of this.events) {
      counts.set(e.kind, (counts.get(e.kind) || 0) + 1);
      if ((kind && e.kind !== kind) || (SEVERITY_RANK[e.severity] ?? 0) < least) continue;
      const key = `${e.kind}|${e.severity}|${e.text.replace(/-?\d+(\.\d+)?/g, "#")}`;
      const g = groups.get(key);
      if (g) { g.n += 1; g.last = e; groups.delete(key); groups.set(key, g); } // newest last
      else groups.set(key, { n: 1, last: e });
    }
    const rows = [...groups.values()].reverse().slice(0, EVENTS_SHOWN).map(({ n, last: e }) => {
      const seq = e.seq === null ? "" : ` #${e.seq}`;
      return el("li", `${clock(e.time)}${seq} ${e.kind}${n > 1 ? ` x${n}` : ""} ${e.text}`,
        e.cls || `${e.severity} ${e.kind}`);
    });
    this.q("ol.events").replaceChildren(...rows);
    const select = this.q(".ev-kind");
    const options = [["", `every kind (${this.events.length})`],
      ...[...counts].sort().map(([k, c]) => [k, `${k} (${c})`])];
    if (!options.some(([k]) => k === kind)) options.push([kind, `${kind} (0)`]);
    select.replaceChildren(...options.map(([k, label]) => {
      const o = el("option", label);
      o.value = k;
      return o;
    }));
    select.value = kind;
    this.q(".ev-shown").textContent = `${groups.size} rows`;
  }

  showBad(bad) {
    const kinds = Object.entries(bad || {});
    this.q(".bad-row").hidden = !kinds.length;
    this.set("bad", kinds.map(([k, b]) => `${k} x${b.count}: ${b.last}`).join("; "));
  }

  requestDraw() {
    fleetView.requestDraw(); // the fleet's map shows this boat too
    if (this.drawQueued) return;
    this.drawQueued = true;
    requestAnimationFrame(() => {
      this.drawQueued = false;
      this.chart.draw();
    });
  }

  // --- actions ----------------------------------------------------------------------------
  bindActions() {
    this.root.querySelectorAll(".verbs button").forEach((b) => {
      b.addEventListener("click", () => {
        const verb = b.dataset.verb;
        if ((verb === "rtl" || verb === "abort") &&
          !window.confirm(`${verb} ${this.id}? ${verb === "rtl" ? "The boat drives home." : "The boat stops and holds."}`)) {
          this.showReply(verb, { ok: false, error: "not sent (not confirmed)" });
          return;
        }
        this.act(verb, { reason: `${verb} from the dashboard` });
      });
    });
    this.q(".fit").addEventListener("click", () => this.chart.fit());
    this.q("select.layer").addEventListener("change", (ev) => this.chart.setLayer(ev.target.value));
    for (const sel of [".ev-kind", ".ev-sev"]) this.q(sel).addEventListener("change", () => this.showEvents());
    this.q("form.add").addEventListener("submit", (ev) => {
      ev.preventDefault();
      const f = new FormData(ev.target), payload = {};
      for (const [k, raw] of f.entries()) {
        const text = String(raw).trim();
        if (text === "") continue;
        payload[k] = k === "task_id" ? text : Number(text);
      }
      this.act("sample_add", payload).then((reply) => {
        if (reply && reply.ok) { this.chart.pending = null; this.requestDraw(); }
      });
    });
  }

  pickPoint(x, y) {
    const form = this.q("form.add");
    form.elements.x.value = x.toFixed(1);
    form.elements.y.value = y.toFixed(1);
  }

  async act(verb, payload) {
    this.showReply(verb, null);
    let reply;
    try {
      const res = await fetch(`/api/vessels/${encodeURIComponent(this.id)}/rpc/${verb}`, {
        method: "POST",
        headers: { "Content-Type": "application/json", "X-Usvd-Token": TOKEN },
        body: JSON.stringify(payload),
      });
      reply = await res.json();
    } catch (err) {
      reply = { ok: false, error: `no answer from the dashboard server (${err})` };
    }
    this.showReply(verb, reply);
    return reply;
  }

  showReply(verb, reply) {
    const p = this.q(".reply");
    if (!reply) {
      p.textContent = `${verb}: sent, waiting for ${this.id}...`;
      p.className = "reply";
      return;
    }
    const extra = Object.entries(reply)
      .filter(([k]) => !["schema", "ok", "error"].includes(k))
      .map(([k, val]) => `${k} ${typeof val === "object" ? JSON.stringify(val) : val}`).join(", ");
    p.textContent = reply.ok ? `${verb}: accepted${extra ? ` (${extra})` : ""}` : `${verb}: refused: ${reply.error}`;
    p.className = `reply ${reply.ok ? "ok" : "refused"}`;
  }
}

// --- the feed -----------------------------------------------------------------------------
function vessel(id) {
  let v = vessels.get(id);
  if (!v) {
    v = new Vessel(id);
    vessels.set(id, v);
  }
  return v;
}

const HANDLERS = {
  snapshot(m) {
    const seen = new Set(m.vessels.map((s) => s.vessel_id));
    for (const [id, v] of vessels) if (!seen.has(id)) { v.remove(); vessels.delete(id); }
    m.vessels.forEach((s) => vessel(s.vessel_id).load(s));
    document.getElementById("empty").hidden = vessels.size > 0;
    fleetView.load(m.fleet);
  },
  fleet(m) { fleetView.onStatus(m.data); },
  fleet_events(m) { fleetView.onEvents(m.data); },
  fleet_bad(m) { fleetView.onBad(m.count, m.reason); },
  status(m) {
    const v = vessel(m.vessel);
    v.onStatus(m.data);
    const t = m.data.time;
    requestAnimationFrame(() => dashboard.statusLatency.push(Date.now() / 1000 - t));
  },
  pose(m) { vessel(m.vessel).onPose(m.data, m.track); },
  path(m) { vessel(m.vessel).onPath(m.data); },
  event(m) { vessel(m.vessel).event(m.data); },
  tasks(m) { vessel(m.vessel).onTasks(m.data); },
  samples(m) { vessel(m.vessel).onSamples(m.data); },
  water(m) { vessel(m.vessel).onWater(m.data); },
  presence(m) { vessel(m.vessel).presence(m.link, m.age_s); },
  chart(m) { vessel(m.vessel).chart.want(m.chart.version); },
  chart_delta(m) { vessel(m.vessel).chart.delta(m); },
  bad(m) {
    const v = vessel(m.vessel);
    v.note(`bad ${m.kind} message (${m.count}): ${m.reason}`, "warning");
  },
  action(m) {
    const v = vessel(m.vessel);
    v.showReply(m.verb, m.reply);
    v.note(`shore ${m.verb}: ${m.reply.ok ? "accepted" : `refused: ${m.reply.error}`}`);
  },
};

let backoff = 500;
async function refreshToken() {
  // a restarted server voids the old token: ask for ours again (and its cookie)
  try {
    const res = await fetch("/api/token", { cache: "no-store" });
    if (res.ok) TOKEN = (await res.json()).token;
  } catch (err) {
    // the server is down: the next attempt asks again
  }
}

function connect() {
  const badge = document.getElementById("feed");
  const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws`);
  ws.onopen = () => {
    backoff = 500;
    badge.textContent = "bridge connected";
    badge.className = "badge open";
  };
  ws.onmessage = (ev) => {
    const m = JSON.parse(ev.data);
    const h = HANDLERS[m.type];
    if (h) h(m);
  };
  ws.onclose = () => {
    badge.textContent = "bridge disconnected: reconnecting";
    badge.className = "badge closed";
    setTimeout(() => refreshToken().then(connect), backoff);
    backoff = Math.min(backoff * 2, 5000);
  };
}

const fleetView = (dashboard.fleet = new FleetView());
setInterval(() => vessels.forEach((v) => v.heard()), 1000);
connect();
