#version 300 es
// RTI relighting (see core/model.ts): colour = base + Σ_j M_j · ((texel_j − bias_j) · scale_j),
// or for LRGB colour = albedo(file 0) · Σ_{j≥1} M_j · t_j; clamped to 0…1, then encoded to
// sRGB when the coefficients are linear (LINEAR_RGB). All light-dependent work (basis
// functions, PCA interpolation, YCoCg → RGB) is folded into u_base and u_matrices on the CPU.
// PLANE_FILES (1…16) is injected as a #define; LRGB and LINEAR_RGB are defined when needed.
precision highp float;
precision highp sampler2D;

uniform sampler2D u_planes[PLANE_FILES];
uniform mat3 u_matrices[PLANE_FILES];
uniform vec3 u_bias[PLANE_FILES];
uniform vec3 u_scale[PLANE_FILES];
uniform vec3 u_base;

in vec2 v_uv;
out vec4 o_color;

// Sampler arrays may only be indexed by constant expressions in GLSL ES 3.00, so the
// per-file term is a macro expanded with literal indices (each texture fetched once).
#define TERM(j) (u_matrices[j] * ((texture(u_planes[j], v_uv).rgb - u_bias[j]) * u_scale[j]))

#ifdef LRGB
#define ADD(j) light += TERM(j);
#else
#define ADD(j) color += TERM(j);
#endif

vec3 linearToSrgb(vec3 c) {
  // IEC 61966-2-1, as core/color.ts linearToSrgb.
  vec3 low = c * 12.92;
  vec3 high = 1.055 * pow(c, vec3(1.0 / 2.4)) - 0.055;
  return mix(high, low, vec3(lessThanEqual(c, vec3(0.0031308))));
}

void main() {
  vec3 color = u_base;
  vec3 light = vec3(0.0);
#ifdef LRGB
  color += TERM(0);
#else
  ADD(0)
#endif
#if PLANE_FILES > 1
  ADD(1)
#endif
#if PLANE_FILES > 2
  ADD(2)
#endif
#if PLANE_FILES > 3
  ADD(3)
#endif
#if PLANE_FILES > 4
  ADD(4)
#endif
#if PLANE_FILES > 5
  ADD(5)
#endif
#if PLANE_FILES > 6
  ADD(6)
#endif
#if PLANE_FILES > 7
  ADD(7)
#endif
#if PLANE_FILES > 8
  ADD(8)
#endif
#if PLANE_FILES > 9
  ADD(9)
#endif
#if PLANE_FILES > 10
  ADD(10)
#endif
#if PLANE_FILES > 11
  ADD(11)
#endif
#if PLANE_FILES > 12
  ADD(12)
#endif
#if PLANE_FILES > 13
  ADD(13)
#endif
#if PLANE_FILES > 14
  ADD(14)
#endif
#if PLANE_FILES > 15
  ADD(15)
#endif
#ifdef LRGB
  color *= light;
#endif
  color = clamp(color, 0.0, 1.0);
#ifdef LINEAR_RGB
  color = linearToSrgb(color);
#endif
  o_color = vec4(color, 1.0);
}
