/**
 * A synthetic RTI scene with ground truth for any light: a height-field relief with
 * albedo, roughness and metallic maps, shaded with the Cook–Torrance microfacet BRDF
 * (GGX distribution, Smith–Schlick geometry, Schlick Fresnel — the "PBR" model of
 * learnopengl.com), a directional light of radiance π, an orthographic camera on +z,
 * and cast shadows marched through the height field. Output is 8-bit sRGB.
 */
import { linearToSrgb } from './color.ts';
import type { Vec3 } from './lights.ts';

export interface SyntheticScene {
  width: number;
  height: number;
  /** Height in pixels units (for shadows), width·height. */
  heights: Float32Array;
  /** Unit normals, xyz interleaved (x right, y up, z to camera). */
  normals: Float32Array;
  /** Linear albedo, RGB interleaved. */
  albedo: Float32Array;
  roughness: Float32Array;
  metallic: Float32Array;
}

export interface SyntheticOptions {
  width?: number;
  height?: number;
  seed?: number;
  /** Cast shadows (default true). */
  shadows?: boolean;
  /** Scale of the relief (default 1). */
  relief?: number;
}

/** Small deterministic PRNG (mulberry32). */
export function createRandom(seed: number): () => number {
  let a = seed >>> 0;
  return () => {
    a = (a + 0x6d2b79f5) >>> 0;
    let t = a;
    t = Math.imul(t ^ (t >>> 15), t | 1);
    t ^= t + Math.imul(t ^ (t >>> 7), t | 61);
    return ((t ^ (t >>> 14)) >>> 0) / 4294967296;
  };
}

/**
 * Build the scene: a coin-like disc with a raised rim, bumps and ridges, a gold
 * (metallic, smooth) inlay, painted matte regions and a rough background.
 *
 * @example
 * const scene = createSyntheticScene({ width: 128, height: 128, seed: 1 });
 * const rgb = renderSyntheticImage(scene, [0.3, 0.2, 0.93]);
 */
export function createSyntheticScene(options: SyntheticOptions = {}): SyntheticScene {
  const width = options.width ?? 256;
  const height = options.height ?? 256;
  const random = createRandom(options.seed ?? 1);
  const relief = options.relief ?? 1;
  const n = width * height;
  const heights = new Float32Array(n);
  const albedo = new Float32Array(n * 3);
  const roughness = new Float32Array(n);
  const metallic = new Float32Array(n);
  const size = Math.min(width, height);
  const bumps = Array.from({ length: 14 }, () => ({
    x: random(),
    y: random(),
    r: 0.03 + 0.08 * random(),
    h: (random() < 0.3 ? -1 : 1) * (0.02 + 0.05 * random()),
  }));
  const palette: Vec3[] = [
    [0.65, 0.18, 0.12],
    [0.15, 0.35, 0.6],
    [0.7, 0.62, 0.35],
    [0.2, 0.45, 0.2],
  ];
  for (let y = 0; y < height; y++) {
    for (let x = 0; x < width; x++) {
      const i = y * width + x;
      const u = (x + 0.5) / width;
      const v = (y + 0.5) / height;
      const dx = u - 0.5;
      const dy = v - 0.5;
      const r = Math.hypot(dx, dy);
      let h = 0;
      // disc with a rounded rim
      h += 0.04 * smoothstep(0.42, 0.4, r);
      h += 0.03 * Math.exp(-(((r - 0.38) / 0.015) ** 2));
      // concentric ridges and a wave pattern inside the disc
      if (r < 0.36) h += 0.008 * Math.sin(60 * r) + 0.006 * Math.sin(25 * u + 18 * v);
      for (const b of bumps) h += b.h * Math.exp(-((u - b.x) ** 2 + (v - b.y) ** 2) / (b.r * b.r));
      heights[i] = 0.5 * h * size * relief;
      // materials
      const inlay = r < 0.16;
      const region = Math.floor((Math.atan2(dy, dx) / (2 * Math.PI) + 0.5) * 4) % 4;
      let a: Vec3;
      let rough: number;
      let metal: number;
      if (inlay) {
        a = [1.0, 0.78, 0.34]; // gold F0
        rough = 0.25 + 0.1 * Math.sin(40 * u);
        metal = 1;
      } else if (r < 0.42) {
        a = palette[region];
        rough = 0.45 + 0.3 * v;
        metal = r > 0.36 ? 0.8 : 0;
        if (r > 0.36) a = [0.75, 0.75, 0.78];
      } else {
        const stripe = (Math.floor(u * 12) + Math.floor(v * 12)) % 2;
        a = stripe ? [0.55, 0.5, 0.45] : [0.35, 0.3, 0.27];
        rough = 0.85;
        metal = 0;
      }
      albedo[3 * i] = a[0];
      albedo[3 * i + 1] = a[1];
      albedo[3 * i + 2] = a[2];
      roughness[i] = Math.min(1, Math.max(0.05, rough));
      metallic[i] = metal;
    }
  }
  const normals = new Float32Array(n * 3);
  for (let y = 0; y < height; y++) {
    for (let x = 0; x < width; x++) {
      const i = y * width + x;
      const hl = heights[y * width + Math.max(0, x - 1)];
      const hr = heights[y * width + Math.min(width - 1, x + 1)];
      const hu = heights[Math.max(0, y - 1) * width + x]; // row above = +y
      const hd = heights[Math.min(height - 1, y + 1) * width + x];
      const gx = (hr - hl) / 2;
      const gy = (hu - hd) / 2;
      const len = Math.hypot(gx, gy, 1);
      normals[3 * i] = -gx / len;
      normals[3 * i + 1] = -gy / len;
      normals[3 * i + 2] = 1 / len;
    }
  }
  const scene: SyntheticScene = { width, height, heights, normals, albedo, roughness, metallic };
  shadowsEnabled.set(scene, options.shadows ?? true);
  return scene;
}

const shadowsEnabled = new WeakMap<SyntheticScene, boolean>();

function smoothstep(e0: number, e1: number, x: number): number {
  const t = Math.min(1, Math.max(0, (x - e0) / (e1 - e0)));
  return t * t * (3 - 2 * t);
}

/** Fraction of light reaching pixel (x, y): 0 in shadow, 1 lit, soft near the edge. */
function shadowFactor(scene: SyntheticScene, x: number, y: number, l: Readonly<Vec3>): number {
  const horizontal = Math.hypot(l[0], l[1]);
  if (horizontal < 1e-6 || l[2] <= 0) return l[2] > 0 ? 1 : 0;
  const { width, height, heights } = scene;
  const h0 = heights[y * width + x];
  const slope = l[2] / horizontal; // height gained per pixel travelled
  const sx = l[0] / horizontal;
  const sy = -l[1] / horizontal; // image rows grow downwards
  let lit = 1;
  for (let t = 1.5; t < 64; t *= 1.25) {
    const px = Math.round(x + sx * t);
    const py = Math.round(y + sy * t);
    if (px < 0 || py < 0 || px >= width || py >= height) break;
    const above = heights[py * width + px] - (h0 + slope * t);
    if (above > 0) lit = Math.min(lit, Math.max(0, 1 - above / 1.5));
    if (lit === 0) break;
  }
  return lit;
}

/** Shade one pixel (linear radiance) with Cook–Torrance. */
export function shadeSynthetic(scene: SyntheticScene, i: number, l: Readonly<Vec3>, out: Float64Array): void {
  const nx = scene.normals[3 * i];
  const ny = scene.normals[3 * i + 1];
  const nz = scene.normals[3 * i + 2];
  const ndl = nx * l[0] + ny * l[1] + nz * l[2];
  const ambient = 0.02;
  const ar = scene.albedo[3 * i];
  const ag = scene.albedo[3 * i + 1];
  const ab = scene.albedo[3 * i + 2];
  out[0] = ambient * ar;
  out[1] = ambient * ag;
  out[2] = ambient * ab;
  if (ndl <= 0) return;
  const ndv = Math.max(1e-4, nz);
  let hx = l[0];
  let hy = l[1];
  let hz = l[2] + 1;
  const hl = Math.hypot(hx, hy, hz);
  hx /= hl;
  hy /= hl;
  hz /= hl;
  const ndh = Math.max(0, nx * hx + ny * hy + nz * hz);
  const vdh = Math.max(0, hz);
  const rough = scene.roughness[i];
  const metal = scene.metallic[i];
  const alpha = rough * rough;
  const a2 = alpha * alpha;
  const denom = ndh * ndh * (a2 - 1) + 1;
  const d = a2 / (Math.PI * denom * denom);
  const k = ((rough + 1) * (rough + 1)) / 8;
  const g = (ndv / (ndv * (1 - k) + k)) * (ndl / (ndl * (1 - k) + k));
  const fw = (1 - vdh) ** 5;
  const radiance = Math.PI;
  const albedo = [ar, ag, ab];
  const x = i % scene.width;
  const y = (i - x) / scene.width;
  const shadow = shadowsEnabled.get(scene) === false ? 1 : shadowFactor(scene, x, y, l);
  for (let c = 0; c < 3; c++) {
    const f0 = 0.04 * (1 - metal) + albedo[c] * metal;
    const f = f0 + (1 - f0) * fw;
    const spec = (d * g * f) / (4 * ndl * ndv + 1e-4);
    const kd = (1 - f) * (1 - metal);
    out[c] += shadow * (kd * albedo[c] / Math.PI + spec) * radiance * ndl;
  }
}

/** Render the scene under a light: 8-bit sRGB, RGB interleaved. */
export function renderSyntheticImage(scene: SyntheticScene, light: Readonly<Vec3>): Uint8Array {
  const n = scene.width * scene.height;
  const out = new Uint8Array(n * 3);
  const px = new Float64Array(3);
  for (let i = 0; i < n; i++) {
    shadeSynthetic(scene, i, light, px);
    out[3 * i] = Math.round(linearToSrgb(px[0]) * 255);
    out[3 * i + 1] = Math.round(linearToSrgb(px[1]) * 255);
    out[3 * i + 2] = Math.round(linearToSrgb(px[2]) * 255);
  }
  return out;
}
