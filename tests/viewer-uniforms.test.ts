/**
 * Every uniform declared in viewer/shaders/*.glsl appears in the TypeScript uniform table
 * with the same type and array-ness, and vice versa; and the light uniforms come from core
 * computeRenderWeights (missing plane files contribute nothing).
 */
import { readdirSync, readFileSync } from 'node:fs';
import { join } from 'node:path';
import { describe, expect, it } from 'vitest';
import { parseInfo } from '../core/format.ts';
import { computeRenderWeights, createModel } from '../core/model.ts';
import { computeDefines, computeLightUniforms, UNIFORM_TABLE } from '../viewer/uniforms.ts';
import { lightFromKey, lightFromPointer } from '../viewer/controller.ts';
import { computeViewRect, createViewState, zoomView } from '../viewer/view.ts';

const SHADERS = new URL('../viewer/shaders/', import.meta.url).pathname;

function declaredUniforms(): Map<string, { type: string; array: string | undefined; shader: string }> {
  const found = new Map<string, { type: string; array: string | undefined; shader: string }>();
  for (const file of readdirSync(SHADERS).filter((f) => f.endsWith('.glsl'))) {
    const source = readFileSync(join(SHADERS, file), 'utf8').replace(/\/\/[^\n]*/g, '');
    for (const m of source.matchAll(/^\s*uniform\s+(?:(?:highp|mediump|lowp)\s+)?(\w+)\s+(\w+)\s*(?:\[\s*(\w+)\s*\])?\s*;/gm)) {
      found.set(m[2], { type: m[1], array: m[3], shader: file.replace(/\.glsl$/, '') });
    }
  }
  return found;
}

describe('shader uniforms', () => {
  const declared = declaredUniforms();
  it('declares exactly the uniforms of the table', () => {
    expect([...declared.keys()].sort()).toEqual(Object.keys(UNIFORM_TABLE).sort());
  });
  for (const [name, spec] of Object.entries(UNIFORM_TABLE)) {
    it(`${name}: ${spec.type}${spec.array ? '[PLANE_FILES]' : ''} in ${spec.shader}.glsl`, () => {
      const d = declared.get(name);
      expect(d).toBeDefined();
      expect(d!.type).toBe(spec.type);
      expect(d!.shader).toBe(spec.shader);
      expect(d!.array).toBe(spec.array ? 'PLANE_FILES' : undefined);
    });
  }
  it('uses u_ for uniforms, v_ for varyings and #version 300 es', () => {
    for (const file of readdirSync(SHADERS).filter((f) => f.endsWith('.glsl'))) {
      const source = readFileSync(join(SHADERS, file), 'utf8');
      expect(source.startsWith('#version 300 es\n'), file).toBe(true);
      for (const m of source.matchAll(/^\s*(in|out)\s+\w+\s+(\w+)\s*;/gm)) {
        if (m[2].startsWith('a_') || m[2].startsWith('o_')) continue;
        expect(m[2], file).toMatch(/^v_/);
      }
    }
  });
});

describe('light uniforms', () => {
  const info = parseInfo({ width: 4, height: 4, type: 'ptm', colorspace: 'rgb', nplanes: 18, colorprofile: 'RGB', materials: [{ scale: new Array(18).fill(2), bias: new Array(18).fill(0.5) }] });
  const model = createModel(info);
  it('match core computeRenderWeights, zeroing files not loaded', () => {
    const light: [number, number, number] = [0.3, 0.2, Math.sqrt(1 - 0.13)];
    const weights = computeRenderWeights(model, light);
    const loaded = [true, false, true, true, false, true];
    const u = computeLightUniforms(model, light, loaded);
    expect(Array.from(u.u_base)).toEqual(Array.from(weights.base));
    for (let j = 0; j < 6; j++) {
      const got = Array.from(u.u_matrices.subarray(9 * j, 9 * j + 9));
      expect(got).toEqual(loaded[j] ? Array.from(weights.matrices.subarray(9 * j, 9 * j + 9)) : new Array(9).fill(0));
    }
  });
  it('defines the plane count and the linear-to-sRGB step', () => {
    expect(computeDefines(model)).toEqual({ PLANE_FILES: 6, LINEAR_RGB: 1 });
  });
});

describe('pointer and view math', () => {
  it('maps the pointer to the light: centre is frontal, right is +x, up is +y', () => {
    expect(lightFromPointer(50, 50, 100, 100)).toEqual([0, 0, 1]);
    const right = lightFromPointer(100, 50, 100, 100);
    expect(right[0]).toBeCloseTo(1, 12);
    expect(lightFromPointer(50, 0, 100, 100)[1]).toBeCloseTo(1, 12);
    const outside = lightFromPointer(200, 50, 100, 100);
    expect(outside).toEqual([1, 0, 0]);
  });
  it('moves the light with arrow keys and stays on the hemisphere', () => {
    let l: [number, number, number] = [0, 0, 1];
    for (let i = 0; i < 40; i++) l = lightFromKey(l, 'ArrowRight')!;
    expect(l[0]).toBeCloseTo(1, 12);
    expect(l[2]).toBe(0);
    expect(lightFromKey(l, 'KeyA')).toBeNull();
  });
  it('zooms around the pointer', () => {
    const view = createViewState();
    zoomView(view, 2, 0, 0, 100, 100, 100, 100);
    const rect = computeViewRect(view, 100, 100, 100, 100);
    expect(rect.x).toBeCloseTo(0, 12);
    expect(rect.width).toBeCloseTo(0.5, 12);
  });
});
