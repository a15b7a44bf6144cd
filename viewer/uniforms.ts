/**
 * The relighting shader's uniforms: the table every GLSL uniform must appear in (a vitest
 * test compares it with the .glsl sources) and the pure functions that compute their
 * values from a model and a light. Binding to GL is the renderer's job.
 */
import { computeRenderWeights, type RenderWeights, type RtiModel } from '../core/model.ts';
import type { Vec3 } from '../core/lights.ts';

/** Most plane files the fragment shader can sum (48 coefficient planes; also the WebGL2 minimum of 16 texture units). */
export const MAX_PLANE_FILES = 16;

export interface UniformSpec {
  /** GLSL type as declared. */
  type: 'sampler2D' | 'mat3' | 'vec3' | 'vec4';
  /** 'planes' when the uniform is an array of PLANE_FILES elements. */
  array?: 'planes';
  /** Which shader declares it. */
  shader: 'rti.vert' | 'rti.frag' | 'blit.frag';
}

/** Every uniform of viewer/shaders/*.glsl. */
export const UNIFORM_TABLE: Readonly<Record<string, UniformSpec>> = {
  u_view: { type: 'vec4', shader: 'rti.vert' },
  u_planes: { type: 'sampler2D', array: 'planes', shader: 'rti.frag' },
  u_matrices: { type: 'mat3', array: 'planes', shader: 'rti.frag' },
  u_bias: { type: 'vec3', array: 'planes', shader: 'rti.frag' },
  u_scale: { type: 'vec3', array: 'planes', shader: 'rti.frag' },
  u_base: { type: 'vec3', shader: 'rti.frag' },
  u_texture: { type: 'sampler2D', shader: 'blit.frag' },
};

/** Shader defines for a model: plane count and colour handling. */
export function computeDefines(model: RtiModel): Record<string, string | number> {
  const defines: Record<string, string | number> = { PLANE_FILES: model.planeFiles };
  if (model.lrgb) defines.LRGB = 1;
  if (model.linear) defines.LINEAR_RGB = 1;
  return defines;
}

export interface LightUniforms {
  u_base: Float32Array;
  u_matrices: Float32Array;
}

/**
 * Light-dependent uniform values. Plane files not loaded yet contribute nothing: their
 * matrices are zeroed, so a partly downloaded PCA or PTM dataset already shows its
 * leading terms (progressive display).
 */
export function computeLightUniforms(model: RtiModel, light: Readonly<Vec3>, loaded: readonly boolean[], out?: LightUniforms): LightUniforms {
  const weights: RenderWeights = computeRenderWeights(model, light);
  const result = out ?? { u_base: new Float32Array(3), u_matrices: new Float32Array(9 * model.planeFiles) };
  result.u_base.set(weights.base);
  result.u_matrices.set(weights.matrices);
  for (let j = 0; j < model.planeFiles; j++) if (!loaded[j]) result.u_matrices.fill(0, 9 * j, 9 * j + 9);
  return result;
}

/** Dequantization uniforms (light-independent): per plane file, three bias and three scale values. */
export function computeDequantizationUniforms(model: RtiModel): { u_bias: Float32Array; u_scale: Float32Array } {
  return { u_bias: Float32Array.from(model.bias), u_scale: Float32Array.from(model.scale) };
}
