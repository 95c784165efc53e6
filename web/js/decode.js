// Images on the wire, both ways (see the OpenAPI document's info and the image schemas).
//
// In: a picked file travels as `{"data": base64 of the file's bytes}`; the server sniffs the
// format (PNG, JPEG, PNM, PFM), so the bytes go as they are.
// Out: `{width, height, channels, encoding, data}` with encoding `png` (8-bit, v/255), `png16`
// (16-bit: v/65535 for images, the label itself for label maps, d x 256 for disparity), `pfm`
// (bottom-to-top rows) or `raw` (little-endian f32, row-major, channels interleaved).
// Decoded here to `{width, height, channels, values: Float32Array, ints?: Uint16Array}`, with
// `values` in the API's units. PNG is decoded by hand (DecompressionStream inflates) because a
// canvas would reduce 16-bit samples to 8 bits.

/** Base64 text to bytes. */
export function fromBase64(text) {
  const bin = atob(text);
  const out = new Uint8Array(bin.length);
  for (let i = 0; i < bin.length; i++) out[i] = bin.charCodeAt(i);
  return out;
}

/** Bytes (Uint8Array) to base64 text. */
export function toBase64(bytes) {
  let s = "";
  for (let i = 0; i < bytes.length; i += 0x8000) {
    s += String.fromCharCode.apply(null, bytes.subarray(i, i + 0x8000));
  }
  return btoa(s);
}

/** A Blob's bytes. */
export async function blobBytes(blob) {
  return new Uint8Array(await blob.arrayBuffer());
}

async function inflate(bytes) {
  const stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream("deflate"));
  return new Uint8Array(await new Response(stream).arrayBuffer());
}

/** Decodes a PNG file (any bit depth and colour type, not interlaced). */
export async function decodePng(bytes) {
  const sig = [137, 80, 78, 71, 13, 10, 26, 10];
  if (bytes.length < 8 || sig.some((b, i) => bytes[i] !== b)) throw new Error("not a PNG file");
  const view = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
  let pos = 8;
  let hdr = null;
  let palette = null;
  let trns = null;
  const idat = [];
  while (pos + 8 <= bytes.length) {
    const len = view.getUint32(pos);
    const type = String.fromCharCode(...bytes.subarray(pos + 4, pos + 8));
    const body = bytes.subarray(pos + 8, pos + 8 + len);
    if (type === "IHDR") {
      hdr = {
        width: view.getUint32(pos + 8),
        height: view.getUint32(pos + 12),
        depth: body[8],
        color: body[9],
        interlace: body[12],
      };
    } else if (type === "PLTE") palette = body;
    else if (type === "tRNS") trns = body;
    else if (type === "IDAT") idat.push(body);
    else if (type === "IEND") break;
    pos += 12 + len;
  }
  if (!hdr) throw new Error("PNG without IHDR");
  if (hdr.interlace) throw new Error("interlaced PNG");
  const { width: w, height: h, depth, color } = hdr;
  const spp = { 0: 1, 2: 3, 3: 1, 4: 2, 6: 4 }[color];
  if (!spp) throw new Error(`PNG colour type ${color}`);
  const total = idat.reduce((n, c) => n + c.length, 0);
  const joined = new Uint8Array(total);
  let o = 0;
  for (const c of idat) {
    joined.set(c, o);
    o += c.length;
  }
  const raw = await inflate(joined);
  const stride = Math.ceil((w * spp * depth) / 8);
  const bpp = Math.max(1, (spp * depth) / 8);
  if (raw.length < h * (stride + 1)) throw new Error("truncated PNG");
  const px = new Uint8Array(h * stride);
  for (let y = 0; y < h; y++) {
    const f = raw[y * (stride + 1)];
    const src = raw.subarray(y * (stride + 1) + 1, (y + 1) * (stride + 1));
    const row = px.subarray(y * stride, (y + 1) * stride);
    const up = y > 0 ? px.subarray((y - 1) * stride, y * stride) : null;
    for (let x = 0; x < stride; x++) {
      const a = x >= bpp ? row[x - bpp] : 0;
      const b = up ? up[x] : 0;
      const c = up && x >= bpp ? up[x - bpp] : 0;
      let v = src[x];
      if (f === 1) v += a;
      else if (f === 2) v += b;
      else if (f === 3) v += (a + b) >> 1;
      else if (f === 4) {
        const p = a + b - c;
        const pa = Math.abs(p - a);
        const pb = Math.abs(p - b);
        const pc = Math.abs(p - c);
        v += pa <= pb && pa <= pc ? a : pb <= pc ? b : c;
      }
      row[x] = v & 255;
    }
  }
  const n = w * h * spp;
  const ints = new Uint16Array(n);
  for (let y = 0; y < h; y++) {
    const row = px.subarray(y * stride, (y + 1) * stride);
    for (let i = 0; i < w * spp; i++) {
      let v;
      if (depth === 16) v = (row[2 * i] << 8) | row[2 * i + 1];
      else if (depth === 8) v = row[i];
      else {
        const bit = i * depth;
        v = (row[bit >> 3] >> (8 - depth - (bit & 7))) & ((1 << depth) - 1);
      }
      ints[y * w * spp + i] = v;
    }
  }
  if (color === 3) {
    if (!palette) throw new Error("palette PNG without PLTE");
    const ch = trns ? 4 : 3;
    const values = new Float32Array(w * h * ch);
    for (let i = 0; i < w * h; i++) {
      const k = ints[i];
      for (let c = 0; c < 3; c++) values[i * ch + c] = (palette[3 * k + c] || 0) / 255;
      if (trns) values[i * ch + 3] = (k < trns.length ? trns[k] : 255) / 255;
    }
    return { width: w, height: h, channels: ch, values, depth: 8 };
  }
  const max = (1 << depth) - 1;
  const values = new Float32Array(n);
  for (let i = 0; i < n; i++) values[i] = ints[i] / max;
  return { width: w, height: h, channels: spp, values, ints, depth };
}

function headerTokens(bytes, count) {
  const tokens = [];
  let i = 0;
  while (tokens.length < count && i < bytes.length) {
    while (i < bytes.length && /\s/.test(String.fromCharCode(bytes[i]))) i++;
    if (bytes[i] === 35) {
      while (i < bytes.length && bytes[i] !== 10) i++;
      continue;
    }
    let t = "";
    while (i < bytes.length && !/\s/.test(String.fromCharCode(bytes[i]))) t += String.fromCharCode(bytes[i++]);
    tokens.push(t);
  }
  return { tokens, offset: i + 1 };
}

/** Decodes a PFM file (`PF` RGB or `Pf` gray; negative scale = little-endian; rows bottom-up). */
export function decodePfm(bytes) {
  const { tokens, offset } = headerTokens(bytes, 4);
  const [magic, ws, hs, ss] = tokens;
  const channels = magic === "PF" ? 3 : magic === "Pf" ? 1 : 0;
  if (!channels) throw new Error("not a PFM file");
  const w = Number(ws);
  const h = Number(hs);
  const little = Number(ss) < 0;
  const view = new DataView(bytes.buffer, bytes.byteOffset + offset);
  const values = new Float32Array(w * h * channels);
  for (let y = 0; y < h; y++) {
    for (let i = 0; i < w * channels; i++) {
      values[(h - 1 - y) * w * channels + i] = view.getFloat32((y * w * channels + i) * 4, little);
    }
  }
  return { width: w, height: h, channels, values };
}

/** Decodes a binary PGM/PPM (P5/P6, 8 or 16 bit) for previews of picked inputs. */
export function decodePnm(bytes) {
  const { tokens, offset } = headerTokens(bytes, 4);
  const [magic, ws, hs, ms] = tokens;
  const channels = magic === "P5" ? 1 : magic === "P6" ? 3 : 0;
  if (!channels) throw new Error("only binary PGM/PPM previews");
  const w = Number(ws);
  const h = Number(hs);
  const max = Number(ms);
  const values = new Float32Array(w * h * channels);
  for (let i = 0; i < values.length; i++) {
    values[i] = max > 255 ? ((bytes[offset + 2 * i] << 8) | bytes[offset + 2 * i + 1]) / max : bytes[offset + i] / max;
  }
  return { width: w, height: h, channels, values };
}

/** Raw little-endian f32 samples. */
export function decodeRaw(bytes, width, height, channels) {
  const n = width * height * channels;
  if (bytes.length < 4 * n) throw new Error("raw data shorter than width x height x channels");
  const view = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
  const values = new Float32Array(n);
  for (let i = 0; i < n; i++) values[i] = view.getFloat32(4 * i, true);
  return { width, height, channels, values };
}

/** Decodes an output image object of the API. */
export async function decodeOutput(obj) {
  const bytes = fromBase64(obj.data);
  let img;
  if (obj.encoding === "raw") img = decodeRaw(bytes, obj.width, obj.height, obj.channels);
  else if (obj.encoding === "pfm") img = decodePfm(bytes);
  else img = await decodePng(bytes);
  return { ...img, encoding: obj.encoding };
}

/** Decodes any file the service takes, for a preview: PNG by hand, PFM/PNM, else the browser. */
export async function decodeFile(bytes, mime) {
  const head = String.fromCharCode(...bytes.subarray(0, 2));
  if (bytes[0] === 137 && bytes[1] === 80) {
    try {
      return await decodePng(bytes);
    } catch (e) {
      /* interlaced: the browser decodes it below */
    }
  }
  if (head === "PF" || head === "Pf") return decodePfm(bytes);
  if (head === "P5" || head === "P6") return decodePnm(bytes);
  const bitmap = await createImageBitmap(new Blob([bytes], { type: mime || "" }));
  const canvas = document.createElement("canvas");
  canvas.width = bitmap.width;
  canvas.height = bitmap.height;
  const ctx = canvas.getContext("2d");
  ctx.drawImage(bitmap, 0, 0);
  const data = ctx.getImageData(0, 0, bitmap.width, bitmap.height).data;
  const values = new Float32Array(bitmap.width * bitmap.height * 3);
  for (let i = 0; i < bitmap.width * bitmap.height; i++) {
    for (let c = 0; c < 3; c++) values[3 * i + c] = data[4 * i + c] / 255;
  }
  return { width: bitmap.width, height: bitmap.height, channels: 3, values };
}
