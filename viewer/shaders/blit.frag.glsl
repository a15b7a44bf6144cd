#version 300 es
// Baseline for the render benchmark: one plane texture through a trivial shader.
precision highp float;
precision highp sampler2D;

uniform sampler2D u_texture;

in vec2 v_uv;
out vec4 o_color;

void main() {
  o_color = vec4(texture(u_texture, v_uv).rgb, 1.0);
}
