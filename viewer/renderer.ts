/**
 * WebGL2 relighting with three.js: one full-image quad, one texture per plane file, and
 * the shader of shaders/rti.frag.glsl. It draws only when asked (`render()`); the viewer
 * merges requests into one animation frame. Context loss is survived by three.js
 * (it re-creates its GL state on restore and re-uploads textures from the kept bitmaps).
 */
import {
  BufferAttribute,
  BufferGeometry,
  DataTexture,
  GLSL3,
  LinearFilter,
  LinearMipmapLinearFilter,
  Mesh,
  NoColorSpace,
  OrthographicCamera,
  RawShaderMaterial,
  RGBAFormat,
  Scene,
  Texture,
  UnsignedByteType,
  Vector4,
  WebGLRenderer,
  WebGLRenderTarget,
  ClampToEdgeWrapping,
  LinearSRGBColorSpace,
} from 'three';
import type { Vec3 } from '../core/lights.ts';
import type { RtiModel } from '../core/model.ts';
import { UnsupportedError } from './errors.ts';
import { fitWithin } from './view.ts';
import { computeDefines, computeDequantizationUniforms, computeLightUniforms, MAX_PLANE_FILES, type LightUniforms } from './uniforms.ts';
import vertexSource from './shaders/rti.vert.glsl?raw';
import fragmentSource from './shaders/rti.frag.glsl?raw';
import blitSource from './shaders/blit.frag.glsl?raw';

/** three.js prepends its own `#version` line (glslVersion GLSL3) before the defines. */
export function stripVersion(source: string): string {
  return source.replace(/^\s*#version[^\n]*\n/, '');
}

/** The part of the image the canvas shows, in image units (0…1): top-left corner and extent. */
export interface ViewRect {
  x: number;
  y: number;
  width: number;
  height: number;
}

export const FULL_VIEW: Readonly<ViewRect> = { x: 0, y: 0, width: 1, height: 1 };

/** True when the browser gives a WebGL2 context (checked on a throwaway canvas). */
export function hasWebGL2(): boolean {
  try {
    const canvas = document.createElement('canvas');
    const gl = canvas.getContext('webgl2');
    if (!gl) return false;
    gl.getExtension('WEBGL_lose_context')?.loseContext();
    return true;
  } catch {
    return false;
  }
}

function createQuad(): BufferGeometry {
  const geometry = new BufferGeometry();
  geometry.setAttribute('a_position', new BufferAttribute(new Float32Array([0, 0, 1, 0, 0, 1, 1, 1]), 2));
  geometry.setIndex([0, 2, 1, 1, 2, 3]);
  return geometry;
}

function createPlaceholder(): DataTexture {
  const texture = new DataTexture(new Uint8Array([0, 0, 0, 255]), 1, 1, RGBAFormat, UnsignedByteType);
  texture.colorSpace = NoColorSpace;
  texture.needsUpdate = true;
  return texture;
}

export interface RendererOptions {
  /** Pass a canvas you own; otherwise one is created. */
  canvas?: HTMLCanvasElement;
  /** Trivial one-texture shader instead of relighting (benchmark baseline). */
  baseline?: boolean;
}

/**
 * @example
 * const renderer = new RtiRenderer(model, { canvas });
 * renderer.setPlane(0, bitmap); renderer.setLight([0, 0, 1]); renderer.render();
 */
export class RtiRenderer {
  readonly canvas: HTMLCanvasElement;
  readonly model: RtiModel;
  private readonly gl: WebGLRenderer;
  private readonly scene = new Scene();
  private readonly camera = new OrthographicCamera(-1, 1, 1, -1, 0, 1);
  private readonly geometry = createQuad();
  private readonly material: RawShaderMaterial;
  private readonly placeholder = createPlaceholder();
  private readonly textures: (Texture | null)[];
  private readonly loaded: boolean[];
  private readonly lightUniforms: LightUniforms;
  private light: Vec3 = [0, 0, 1];
  private disposed = false;

  constructor(model: RtiModel, options: RendererOptions = {}) {
    if (model.planeFiles > MAX_PLANE_FILES)
      throw new UnsupportedError(`this dataset has ${model.planeFiles} plane files; the viewer renders at most ${MAX_PLANE_FILES} (${MAX_PLANE_FILES * 3} coefficient planes)`);
    this.model = model;
    this.canvas = options.canvas ?? document.createElement('canvas');
    try {
      this.gl = new WebGLRenderer({ canvas: this.canvas, antialias: false, alpha: false, depth: false, stencil: false, premultipliedAlpha: false, preserveDrawingBuffer: false, powerPreference: 'default' });
    } catch (e) {
      throw new UnsupportedError(`WebGL2 is not available in this browser (${(e as Error).message})`);
    }
    const context = this.gl.getContext();
    const units = context.getParameter(context.MAX_TEXTURE_IMAGE_UNITS) as number;
    if (units < model.planeFiles) throw new UnsupportedError(`this GPU has ${units} texture units but the dataset needs ${model.planeFiles}`);
    context.pixelStorei(context.UNPACK_COLORSPACE_CONVERSION_WEBGL, context.NONE);
    this.gl.outputColorSpace = LinearSRGBColorSpace; // no output conversion: the shader writes display values
    this.gl.autoClear = true;
    this.gl.setClearColor(0x000000, 1);
    this.textures = new Array(model.planeFiles).fill(null);
    this.loaded = new Array(model.planeFiles).fill(false);
    this.lightUniforms = computeLightUniforms(model, this.light, this.loaded);
    const dequantization = computeDequantizationUniforms(model);
    this.material = new RawShaderMaterial({
      glslVersion: GLSL3,
      vertexShader: stripVersion(vertexSource),
      fragmentShader: stripVersion(options.baseline ? blitSource : fragmentSource),
      defines: computeDefines(model),
      uniforms: {
        u_view: { value: new Vector4(0, 0, 1, 1) },
        u_planes: { value: new Array(model.planeFiles).fill(this.placeholder) },
        u_matrices: { value: this.lightUniforms.u_matrices },
        u_bias: { value: dequantization.u_bias },
        u_scale: { value: dequantization.u_scale },
        u_base: { value: this.lightUniforms.u_base },
        u_texture: { value: this.placeholder },
      },
      depthTest: false,
      depthWrite: false,
    });
    const mesh = new Mesh(this.geometry, this.material);
    mesh.frustumCulled = false;
    this.scene.add(mesh);
  }

  /** The largest texture side this GPU takes (planes larger than it are downscaled as they load). */
  get maxTextureSize(): number {
    const context = this.gl.getContext();
    return context.getParameter(context.MAX_TEXTURE_SIZE) as number;
  }

  /** The largest image renderFullResolution can draw: the render buffer and viewport limits. */
  private maxRenderSize(): number {
    const context = this.gl.getContext();
    const viewport = context.getParameter(context.MAX_VIEWPORT_DIMS) as Int32Array;
    return Math.min(context.getParameter(context.MAX_RENDERBUFFER_SIZE) as number, viewport[0], viewport[1]);
  }

  /** The size of the first plane texture uploaded (all planes load at one size), or null before it. */
  planeSize(): { width: number; height: number } | null {
    const image = this.textures[0]?.image as { width: number; height: number } | undefined;
    return image ? { width: image.width, height: image.height } : null;
  }

  /** Number of plane files uploaded so far. */
  get loadedCount(): number {
    return this.loaded.filter(Boolean).length;
  }

  /** Upload plane file j. The renderer keeps the bitmap (it is re-uploaded after a context loss) and closes it on dispose. */
  setPlane(j: number, image: ImageBitmap | HTMLCanvasElement | HTMLImageElement): void {
    const texture = new Texture(image as never);
    texture.colorSpace = NoColorSpace;
    texture.premultiplyAlpha = false;
    texture.flipY = false; // image row 0 is texture row 0; the vertex shader maps it to the top
    texture.generateMipmaps = true;
    texture.minFilter = LinearMipmapLinearFilter;
    texture.magFilter = LinearFilter;
    texture.wrapS = texture.wrapT = ClampToEdgeWrapping;
    texture.needsUpdate = true;
    this.textures[j]?.dispose();
    this.textures[j] = texture;
    this.loaded[j] = true;
    (this.material.uniforms.u_planes.value as Texture[])[j] = texture;
    if (j === 0) this.material.uniforms.u_texture.value = texture;
    this.updateLight();
  }

  setLight(light: Readonly<Vec3>): void {
    this.light = [light[0], light[1], light[2]];
    this.updateLight();
  }

  private updateLight(): void {
    computeLightUniforms(this.model, this.light, this.loaded, this.lightUniforms);
  }

  setView(view: Readonly<ViewRect>): void {
    (this.material.uniforms.u_view.value as Vector4).set(view.x, view.y, view.width, view.height);
  }

  /** Size the drawing buffer: CSS pixels × devicePixelRatio. */
  setSize(cssWidth: number, cssHeight: number, pixelRatio: number): void {
    this.gl.setPixelRatio(pixelRatio);
    this.gl.setSize(Math.max(1, cssWidth), Math.max(1, cssHeight), false);
  }

  /** True while the GL context is lost (drawing is skipped until it is restored). */
  get contextLost(): boolean {
    return this.gl.getContext().isContextLost();
  }

  render(): void {
    if (this.disposed || this.contextLost) return;
    this.gl.setRenderTarget(null);
    this.gl.render(this.scene, this.camera);
  }

  /** Wait for the GPU to finish the submitted work (used by benchmarks to time frames). */
  finish(): void {
    const context = this.gl.getContext();
    const pixel = new Uint8Array(4);
    context.readPixels(0, 0, 1, 1, context.RGBA, context.UNSIGNED_BYTE, pixel);
  }

  /**
   * Render the whole image at its full resolution into an offscreen target and read it
   * back: RGBA bytes, row 0 at the top (image order). A dataset larger than the GPU can
   * render (its render buffer or viewport limit) is drawn at the largest size that fits, with
   * the same aspect.
   */
  renderFullResolution(): { width: number; height: number; data: Uint8Array } {
    if (this.disposed) throw new Error('the renderer is disposed');
    if (this.contextLost) throw new UnsupportedError('the WebGL context is lost; try again when it is restored');
    const { width, height } = fitWithin(this.model.info.width, this.model.info.height, this.maxRenderSize());
    const target = new WebGLRenderTarget(width, height, { depthBuffer: false, stencilBuffer: false, generateMipmaps: false, minFilter: LinearFilter, magFilter: LinearFilter });
    target.texture.colorSpace = NoColorSpace;
    const view = (this.material.uniforms.u_view.value as Vector4).clone();
    try {
      this.setView(FULL_VIEW);
      this.gl.setRenderTarget(target);
      this.gl.render(this.scene, this.camera);
      const pixels = new Uint8Array(width * height * 4);
      this.gl.readRenderTargetPixels(target, 0, 0, width, height, pixels);
      // Render targets are drawn with clip y up, so row 0 of the readback is the image's top
      // only if we flip: the quad maps image row 0 to clip y = +1, the last framebuffer row.
      const flipped = new Uint8Array(pixels.length);
      const stride = width * 4;
      for (let y = 0; y < height; y++) flipped.set(pixels.subarray((height - 1 - y) * stride, (height - y) * stride), y * stride);
      return { width, height, data: flipped };
    } finally {
      this.gl.setRenderTarget(null);
      (this.material.uniforms.u_view.value as Vector4).copy(view);
      target.dispose();
    }
  }

  dispose(): void {
    if (this.disposed) return;
    this.disposed = true;
    for (const t of this.textures) {
      if (!t) continue;
      t.dispose();
      const image = t.image as unknown;
      if (typeof ImageBitmap !== 'undefined' && image instanceof ImageBitmap) image.close();
    }
    this.placeholder.dispose();
    this.geometry.dispose();
    this.material.dispose();
    this.gl.dispose();
    this.gl.forceContextLoss(); // browsers cap live contexts; give this one back now
  }
}
