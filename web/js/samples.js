// Sample images bundled into the binary (web/samples/SOURCE.md and src/http/examples/SOURCE.md
// say where they come from). A pair fills two consecutive image fields (left/right,
// frame1/frame2, image_a/image_b) or a list of images.

export const SAMPLES = [
  { id: "home", label: "Photo: home, 256 × 192 colour JPEG", files: ["/web/samples/home.jpg"] },
  {
    id: "teddy",
    label: "Stereo pair: Middlebury Teddy, 225 × 187 (disparities up to about 30)",
    files: ["/web/samples/teddy-left.jpg", "/web/samples/teddy-right.jpg"],
    parts: ["left view", "right view"],
  },
  {
    id: "rubberwhale",
    label: "Flow pair: Middlebury RubberWhale frames 10 and 11, 292 × 194 gray",
    files: ["/web/samples/rubberwhale-10.jpg", "/web/samples/rubberwhale-11.jpg"],
    parts: ["frame 10", "frame 11"],
  },
  {
    id: "overlap",
    label: "Overlapping pair: two 120 × 90 crops of the home photo",
    files: ["/web/samples/pair_a.png", "/web/samples/pair_b.png"],
    parts: ["crop A", "crop B"],
  },
  {
    id: "tsukuba",
    label: "Stereo pair: Tsukuba crop, 48 × 24 gray",
    files: ["/web/samples/left.png", "/web/samples/right.png"],
    parts: ["left view", "right view"],
  },
  { id: "shapes", label: "Edge map: two lines and a circle, 40 × 40", files: ["/web/samples/shapes.png"] },
  { id: "photo16", label: "Photo crop, 16 × 16 colour", files: ["/web/samples/photo.png"] },
  { id: "texture", label: "Texture crop, 16 × 16 gray", files: ["/web/samples/texture.png"] },
];

/** The options of a sample picker: one per file, `value` = `id:index`. */
export function sampleOptions() {
  const out = [];
  for (const s of SAMPLES) {
    s.files.forEach((f, i) => {
      out.push({ value: `${s.id}:${i}`, text: s.parts ? `${s.label}: ${s.parts[i]}` : s.label });
    });
  }
  return out;
}

/** The sample and file index of a picker value. */
export function sampleOf(value) {
  const [id, i] = String(value).split(":");
  const s = SAMPLES.find((x) => x.id === id);
  return s ? { sample: s, index: Number(i) || 0 } : null;
}

const cache = new Map();

/** The bytes of a bundled sample file (fetched from this server once). */
export async function sampleBytes(url) {
  if (!cache.has(url)) {
    cache.set(
      url,
      fetch(url).then(async (r) => {
        if (!r.ok) throw new Error(`${url}: HTTP ${r.status}`);
        return { bytes: new Uint8Array(await r.arrayBuffer()), type: r.headers.get("content-type") || "" };
      }),
    );
  }
  return cache.get(url);
}
