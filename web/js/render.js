// Pictures of decoded images and fields, as the service draws them for `Accept: image/png`:
// disparity in turbo over its valid range (invalid black), flow on the Middlebury colour wheel
// (normalised by the largest magnitude), normals as (n + 1) / 2, label maps one colour per label
// with their boundaries, any other float field in viridis over [min, max], or in a cool-warm
// diverging map centred on 0 when it has both signs. Overlays draw the answer's geometry
// (Hough lines and circles, keypoints, points, tracks, matches) over the input images.
// Pixel coordinates: x right, y down, (0, 0) the centre of the top-left pixel.

const VIRIDIS = [
  [0.27772733, 0.10509304, -0.33086183, -4.6342305, 6.22827, 4.776385, -5.435456],
  [0.0054073445, 1.4046135, 0.21484756, -5.799101, 14.179933, -13.745145, 4.6458526],
  [0.3340998, 1.3845901, 0.09509516, -19.332441, 56.69055, -65.35303, 26.312435],
];
const TURBO = [
  [0.13572138, 4.6153926, -42.66032, 132.13108, -152.9424, 59.28638],
  [0.09140261, 2.1941884, 4.8429666, -14.185033, 4.2772985, 2.829566],
  [0.1066733, 12.641946, -60.58205, 110.36277, -89.90311, 27.34825],
];
const COOL = [0.23, 0.299, 0.754];
const NEUTRAL = [0.865, 0.865, 0.865];
const WARM = [0.706, 0.016, 0.15];

const poly = (c, t) => c.reduceRight((acc, k) => acc * t + k, 0);
const clamp01 = (v) => (v < 0 ? 0 : v > 1 ? 1 : v);

/** A colour map: `t` in [0, 1] to sRGB in [0, 1]. */
export function colormap(name, t) {
  t = Number.isNaN(t) ? 0 : clamp01(t);
  if (name === "viridis") return VIRIDIS.map((k) => clamp01(poly(k, t)));
  if (name === "turbo") return TURBO.map((k) => clamp01(poly(k, t)));
  const [a, b, s] = t < 0.5 ? [COOL, NEUTRAL, 2 * t] : [NEUTRAL, WARM, 2 * t - 1];
  return [0, 1, 2].map((i) => a[i] * (1 - s) + b[i] * s);
}

function colorWheel() {
  const segs = [15, 6, 4, 11, 13, 6];
  const wheel = [];
  const [ry, yg, gc, cb, bm, mr] = segs;
  for (let i = 0; i < ry; i++) wheel.push([1, i / ry, 0]);
  for (let i = 0; i < yg; i++) wheel.push([1 - i / yg, 1, 0]);
  for (let i = 0; i < gc; i++) wheel.push([0, 1, i / gc]);
  for (let i = 0; i < cb; i++) wheel.push([0, 1 - i / cb, 1]);
  for (let i = 0; i < bm; i++) wheel.push([i / bm, 0, 1]);
  for (let i = 0; i < mr; i++) wheel.push([1, 0, 1 - i / mr]);
  return wheel;
}
const WHEEL = colorWheel();

/** Middlebury colour of the flow vector (u, v) already divided by the normalising magnitude. */
export function flowColor(u, v) {
  const n = WHEEL.length;
  const rad = Math.hypot(u, v);
  const a = Math.atan2(-v, -u) / Math.PI;
  const fk = ((a + 1) / 2) * (n - 1);
  const k0 = Math.min(Math.floor(fk), n - 1);
  const k1 = k0 + 1 === n ? 0 : k0 + 1;
  const f = fk - k0;
  return [0, 1, 2].map((c) => {
    const col = (1 - f) * WHEEL[k0][c] + f * WHEEL[k1][c];
    return rad <= 1 ? 1 - rad * (1 - col) : col * 0.75;
  });
}

function finiteRange(values, channels = 1, channel = 0) {
  let lo = Infinity;
  let hi = -Infinity;
  for (let i = channel; i < values.length; i += channels) {
    const v = values[i];
    if (Number.isFinite(v)) {
      if (v < lo) lo = v;
      if (v > hi) hi = v;
    }
  }
  return lo <= hi ? [lo, hi] : null;
}

function labelColor(k) {
  // Golden-angle hues: neighbouring labels get distinct colours.
  const h = (k * 0.618033988749895) % 1;
  const s = 0.55 + 0.35 * ((k * 7) % 3) / 2;
  const l = 0.5 + 0.15 * (((k * 5) % 3) - 1);
  const q = l < 0.5 ? l * (1 + s) : l + s - l * s;
  const p = 2 * l - q;
  const hue = (t) => {
    t = (t + 1) % 1;
    if (t < 1 / 6) return p + (q - p) * 6 * t;
    if (t < 1 / 2) return q;
    if (t < 2 / 3) return p + (q - p) * (2 / 3 - t) * 6;
    return p;
  };
  return [hue(h + 1 / 3), hue(h), hue(h - 1 / 3)];
}

/** Whether pixel i of a w x h label map has a right or lower neighbour with another label. */
export function isBoundary(labels, w, h, i) {
  const x = i % w;
  const y = (i - x) / w;
  return (x + 1 < w && labels[i + 1] !== labels[i]) || (y + 1 < h && labels[i + w] !== labels[i]);
}

/**
 * How to picture an output field: `{rgba, legend, note}`. `legend` is `{map, lo, hi}` for a
 * colour-mapped field, `{wheel: max}` for a flow, or null.
 */
export function picture(img, name = "", description = "") {
  const { width: w, height: h, channels: c, values, encoding } = img;
  const n = w * h;
  const rgba = new Uint8ClampedArray(4 * n);
  const put = (i, rgb, a = 1) => {
    rgba[4 * i] = Math.round(rgb[0] * 255);
    rgba[4 * i + 1] = Math.round(rgb[1] * 255);
    rgba[4 * i + 2] = Math.round(rgb[2] * 255);
    rgba[4 * i + 3] = Math.round(a * 255);
  };
  const field = encoding === "raw" || encoding === "pfm";
  const isLabels = c === 1 && img.ints && /label/i.test(name + " " + description) && encoding === "png16";
  const isDisparity = c === 1 && /disparity/i.test(name);
  if (isLabels) {
    const labels = img.ints;
    let count = 0;
    for (let i = 0; i < n; i++) {
      put(i, labelColor(labels[i]));
      if (labels[i] + 1 > count) count = labels[i] + 1;
    }
    return { rgba, legend: null, note: `label map: labels 0..${count - 1}, boundaries black`, labels, kind: "labels", edges: "#000" };
  }
  if (isDisparity) {
    const d = new Float32Array(n);
    for (let i = 0; i < n; i++) {
      d[i] = encoding === "png16" ? (img.ints[i] === 0 ? NaN : img.ints[i] / 256) : values[i];
    }
    const r = finiteRange(d);
    for (let i = 0; i < n; i++) {
      put(i, Number.isFinite(d[i]) && r ? colormap("turbo", r[1] > r[0] ? (d[i] - r[0]) / (r[1] - r[0]) : 0.5) : [0, 0, 0]);
    }
    return { rgba, legend: r ? { map: "turbo", lo: r[0], hi: r[1], unit: "px" } : null, note: "turbo over the valid range, invalid black", field: d, kind: "disparity" };
  }
  if (c === 2 && field) {
    let max = 0;
    const known = (u, v) => Number.isFinite(u) && Number.isFinite(v) && Math.abs(u) <= 1e9 && Math.abs(v) <= 1e9;
    for (let i = 0; i < n; i++) {
      const u = values[2 * i];
      const v = values[2 * i + 1];
      if (known(u, v)) max = Math.max(max, Math.hypot(u, v));
    }
    const m = max > 0 ? max : 1;
    for (let i = 0; i < n; i++) {
      const u = values[2 * i];
      const v = values[2 * i + 1];
      put(i, known(u, v) ? flowColor(u / m, v / m) : [0, 0, 0]);
    }
    return { rgba, legend: { wheel: max }, note: "Middlebury colour wheel, normalised by the largest magnitude", kind: "flow" };
  }
  if (c === 3 && /normal/i.test(name)) {
    for (let i = 0; i < n; i++) {
      const p = [values[3 * i], values[3 * i + 1], values[3 * i + 2]];
      put(i, p.every(Number.isFinite) ? p.map((v) => clamp01((v + 1) / 2)) : [0, 0, 0]);
    }
    return { rgba, legend: null, note: "(n + 1) / 2 as RGB", kind: "normals" };
  }
  const r = finiteRange(values);
  const inUnit = r && r[0] >= 0 && r[1] <= 1;
  if (c === 1 && field && !(inUnit && /^(image|images|other)$/.test(name))) {
    const diverging = r && r[0] < 0 && r[1] > 0;
    const [lo, hi] = r ? (diverging ? [-Math.max(-r[0], r[1]), Math.max(-r[0], r[1])] : r) : [0, 1];
    const map = diverging ? "coolwarm" : "viridis";
    for (let i = 0; i < n; i++) {
      const v = values[i];
      put(i, Number.isFinite(v) ? colormap(map, hi > lo ? (v - lo) / (hi - lo) : 0.5) : [0, 0, 0]);
    }
    return { rgba, legend: r ? { map, lo, hi } : null, note: diverging ? "cool-warm, 0 grey" : "viridis over [min, max]", kind: "field" };
  }
  if (field && !inUnit && c >= 3) {
    const ranges = [0, 1, 2].map((k) => finiteRange(values, c, k));
    for (let i = 0; i < n; i++) {
      put(
        i,
        [0, 1, 2].map((k) => {
          const v = values[c * i + k];
          const rk = ranges[k];
          return !Number.isFinite(v) || !rk ? 0 : rk[1] > rk[0] ? (v - rk[0]) / (rk[1] - rk[0]) : 0.5;
        }),
      );
    }
    return { rgba, legend: null, note: "each channel min-max normalised", kind: "channels" };
  }
  for (let i = 0; i < n; i++) {
    const s = (k) => clamp01(values[c * i + k] || 0);
    if (c === 1) put(i, [s(0), s(0), s(0)]);
    else if (c === 2) put(i, [s(0), s(0), s(0)], s(1));
    else put(i, [s(0), s(1), s(2)], c === 4 ? s(3) : 1);
  }
  return { rgba, legend: null, note: c === 1 ? "gray" : c === 2 ? "gray + alpha" : c === 4 ? "RGBA" : "RGB", kind: "image" };
}

/** Display scale: small images are enlarged (nearest neighbour) to about 320 px. */
export function displayScale(w, h) {
  const side = Math.max(w, h);
  return side >= 320 ? 1 : Math.max(1, Math.min(12, Math.floor(320 / side)));
}

/** A canvas of the picture at `scale` (nearest neighbour), with data-width/height set. */
export function canvasOf(rgba, w, h, scale = displayScale(w, h)) {
  const src = document.createElement("canvas");
  src.width = w;
  src.height = h;
  src.getContext("2d").putImageData(new ImageData(rgba, w, h), 0, 0);
  const out = document.createElement("canvas");
  out.width = w * scale;
  out.height = h * scale;
  const ctx = out.getContext("2d");
  ctx.imageSmoothingEnabled = false;
  ctx.drawImage(src, 0, 0, w * scale, h * scale);
  out.dataset.width = String(w);
  out.dataset.height = String(h);
  out.dataset.scale = String(scale);
  return out;
}

/** A horizontal colour bar of `map` with its ends labelled. */
export function legendBar(legend) {
  const box = document.createElement("div");
  box.className = "legend";
  if (legend.wheel !== undefined) {
    const size = 64;
    const c = document.createElement("canvas");
    c.width = size;
    c.height = size;
    const ctx = c.getContext("2d");
    const im = ctx.createImageData(size, size);
    for (let y = 0; y < size; y++) {
      for (let x = 0; x < size; x++) {
        const u = (x - size / 2 + 0.5) / (size / 2);
        const v = (y - size / 2 + 0.5) / (size / 2);
        const i = 4 * (y * size + x);
        const inside = Math.hypot(u, v) <= 1;
        const col = inside ? flowColor(u, v) : [1, 1, 1];
        im.data[i] = col[0] * 255;
        im.data[i + 1] = col[1] * 255;
        im.data[i + 2] = col[2] * 255;
        im.data[i + 3] = inside ? 255 : 0;
      }
    }
    ctx.putImageData(im, 0, 0);
    c.setAttribute("role", "img");
    c.setAttribute("aria-label", "flow colour wheel: hue is the direction, saturation the magnitude");
    const t = document.createElement("span");
    t.textContent = `colour = direction (x right, y down), saturation = magnitude; largest ${legend.wheel.toFixed(2)} px`;
    box.append(c, t);
    return box;
  }
  const c = document.createElement("canvas");
  c.width = 160;
  c.height = 10;
  const ctx = c.getContext("2d");
  for (let x = 0; x < 160; x++) {
    const [r, g, b] = colormap(legend.map, x / 159);
    ctx.fillStyle = `rgb(${r * 255},${g * 255},${b * 255})`;
    ctx.fillRect(x, 0, 1, 10);
  }
  c.setAttribute("role", "img");
  c.setAttribute("aria-label", `${legend.map} colour bar from ${fmt(legend.lo)} to ${fmt(legend.hi)}`);
  const lo = document.createElement("span");
  lo.textContent = fmt(legend.lo);
  const hi = document.createElement("span");
  hi.textContent = fmt(legend.hi) + (legend.unit ? ` ${legend.unit}` : "");
  box.append(lo, c, hi);
  return box;
}

export function fmt(v) {
  if (!Number.isFinite(v)) return String(v);
  const a = Math.abs(v);
  if (a !== 0 && (a < 1e-3 || a >= 1e5)) return v.toExponential(2);
  return String(Number(v.toPrecision(4)));
}

/** RGBA of an input image's decoded values, for previews and overlays. */
export function rgbaOf(img) {
  return picture({ ...img, encoding: "png" }, "image").rgba;
}

/**
 * Overlays of the answer's geometry over the request's images: returns a list of
 * `{title, canvas, note}`. `inputs` is `[{name, img}]` in request order; `request` and
 * `answer` are the JSON bodies.
 */
export function overlays(inputs, request, answer) {
  const out = [];
  if (!inputs.length || !answer || typeof answer !== "object") return out;
  const base = inputs[0];
  const layer = (inp) => {
    const s = displayScale(inp.img.width, inp.img.height);
    const canvas = canvasOf(rgbaOf(inp.img), inp.img.width, inp.img.height, s);
    const ctx = canvas.getContext("2d");
    ctx.lineWidth = Math.max(1.5, s / 3);
    return { canvas, ctx, s, P: (x) => (x + 0.5) * s };
  };
  const isPt = (p) => Array.isArray(p) && p.length >= 2 && p.every((v) => typeof v === "number");
  const lines = Array.isArray(answer.lines) ? answer.lines.filter((l) => l && typeof l.rho === "number" && typeof l.theta === "number") : [];
  const circles = Array.isArray(answer.circles) ? answer.circles.filter((c) => c && typeof c.radius === "number") : [];
  if (lines.length || circles.length) {
    const L = layer(base);
    const { ctx, P, s } = L;
    const { width: w, height: h } = base.img;
    ctx.strokeStyle = "#ff2d55";
    for (const { rho, theta } of lines) {
      // x cos(theta) + y sin(theta) = rho, from the top-left pixel's centre.
      const c = Math.cos(theta);
      const sn = Math.sin(theta);
      const x0 = c * rho;
      const y0 = sn * rho;
      const far = 2 * (w + h);
      ctx.beginPath();
      ctx.moveTo(P(x0 - far * sn), P(y0 + far * c));
      ctx.lineTo(P(x0 + far * sn), P(y0 - far * c));
      ctx.stroke();
    }
    ctx.strokeStyle = "#00e5ff";
    for (const c of circles) {
      ctx.beginPath();
      ctx.arc(P(c.x), P(c.y), c.radius * s, 0, 2 * Math.PI);
      ctx.stroke();
    }
    out.push({ title: `${lines.length} lines, ${circles.length} circles over ${base.name}`, canvas: L.canvas, kind: "lines" });
  }
  if (Array.isArray(answer.keypoints) && answer.keypoints.length && typeof answer.keypoints[0] === "object") {
    const L = layer(base);
    const { ctx, P, s } = L;
    ctx.strokeStyle = "#39ff14";
    for (const k of answer.keypoints) {
      if (typeof k.x !== "number") continue;
      const r = (3 + 2 * (k.scale || 1)) * Math.max(1, s / 2);
      ctx.beginPath();
      ctx.arc(P(k.x), P(k.y), r, 0, 2 * Math.PI);
      if (typeof k.angle === "number") {
        ctx.moveTo(P(k.x), P(k.y));
        ctx.lineTo(P(k.x) + r * Math.cos(k.angle), P(k.y) + r * Math.sin(k.angle));
      }
      ctx.stroke();
    }
    out.push({ title: `${answer.keypoints.length} keypoints over ${base.name}`, canvas: L.canvas, kind: "keypoints" });
  }
  for (const key of ["points", "corners"]) {
    const pts = answer[key];
    if (!Array.isArray(pts) || !pts.length || !pts.every(isPt) || pts[0].length !== 2) continue;
    const from = Array.isArray(request[key]) && request[key].length === pts.length ? request[key] : null;
    const inp = from && inputs.length > 1 ? inputs[inputs.length - 1] : base;
    const L = layer(inp);
    const { ctx, P, s } = L;
    const r = Math.max(2, s);
    const status = Array.isArray(answer.status) ? answer.status : null;
    if (key === "corners") {
      ctx.strokeStyle = "#ffd60a";
      ctx.beginPath();
      pts.forEach((p, i) => (i ? ctx.lineTo(P(p[0]), P(p[1])) : ctx.moveTo(P(p[0]), P(p[1]))));
      ctx.stroke();
    }
    pts.forEach((p, i) => {
      const ok = !status || status[i];
      ctx.strokeStyle = ok ? "#39ff14" : "#ff2d55";
      if (from && isPt(from[i])) {
        ctx.beginPath();
        ctx.moveTo(P(from[i][0]), P(from[i][1]));
        ctx.lineTo(P(p[0]), P(p[1]));
        ctx.stroke();
      }
      ctx.beginPath();
      ctx.arc(P(p[0]), P(p[1]), r, 0, 2 * Math.PI);
      ctx.stroke();
    });
    out.push({
      title: from ? `${pts.length} tracks (from the request's ${key} to the answer's) over ${inp.name}` : `${pts.length} ${key} over ${inp.name}`,
      canvas: L.canvas,
      kind: key,
    });
  }
  const m = answer.matches;
  if (Array.isArray(m) && m.length && m.every((p) => isPt(p) && p.length === 4) && inputs.length >= 2) {
    const [a, b] = inputs;
    const s = Math.max(1, Math.min(8, Math.floor(640 / (a.img.width + b.img.width))));
    const w = a.img.width + b.img.width;
    const h = Math.max(a.img.height, b.img.height);
    const canvas = document.createElement("canvas");
    canvas.width = w * s;
    canvas.height = h * s;
    const ctx = canvas.getContext("2d");
    ctx.imageSmoothingEnabled = false;
    ctx.drawImage(canvasOf(rgbaOf(a.img), a.img.width, a.img.height, s), 0, 0);
    ctx.drawImage(canvasOf(rgbaOf(b.img), b.img.width, b.img.height, s), a.img.width * s, 0);
    const inl = new Set(Array.isArray(answer.inliers) ? answer.inliers : []);
    ctx.lineWidth = 1;
    m.forEach(([xa, ya, xb, yb], i) => {
      ctx.strokeStyle = inl.size === 0 || inl.has(i) ? "rgba(57,255,20,0.8)" : "rgba(255,45,85,0.8)";
      ctx.beginPath();
      ctx.moveTo((xa + 0.5) * s, (ya + 0.5) * s);
      ctx.lineTo((xb + 0.5 + a.img.width) * s, (yb + 0.5) * s);
      ctx.stroke();
    });
    canvas.dataset.width = String(w);
    canvas.dataset.height = String(h);
    out.push({ title: `${m.length} matches ${a.name} → ${b.name} (inliers green, outliers red)`, canvas, kind: "matches" });
  }
  return out;
}

/**
 * Draws the boundaries of a label map on a canvas showing it at `scale`: at scale 1 the
 * pixels whose right or lower neighbour has another label, larger the edges between pixels.
 */
export function drawLabelEdges(canvas, labels, w, h, color) {
  const s = Number(canvas.dataset.scale) || 1;
  const ctx = canvas.getContext("2d");
  ctx.fillStyle = color;
  const t = s >= 3 ? Math.max(1, Math.round(s / 6)) : 1;
  for (let y = 0; y < h; y++) {
    for (let x = 0; x < w; x++) {
      const i = y * w + x;
      if (s < 3) {
        if (isBoundary(labels, w, h, i)) ctx.fillRect(x * s, y * s, s, s);
        continue;
      }
      if (x + 1 < w && labels[i + 1] !== labels[i]) ctx.fillRect((x + 1) * s - t, y * s, 2 * t, s);
      if (y + 1 < h && labels[i + w] !== labels[i]) ctx.fillRect(x * s, (y + 1) * s - t, s, 2 * t);
    }
  }
  return canvas;
}

/** The label map's boundaries drawn in yellow over an input of the same size. */
export function boundariesOver(labels, inp) {
  const { width: w, height: h } = inp.img;
  return drawLabelEdges(canvasOf(rgbaOf(inp.img), w, h), labels, w, h, "#ffd60a");
}
