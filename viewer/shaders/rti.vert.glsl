#version 300 es
// Full-image quad: a_position in 0…1 over the image (x right, y down, row 0 at the top).
// u_view maps image coordinates to clip space: clip = (p − u_view.xy) / u_view.zw · (2, −2) + (−1, 1),
// i.e. u_view.xy is the image point at the top-left corner of the canvas and u_view.zw the
// image extent the canvas shows.
precision highp float;

in vec2 a_position;
uniform vec4 u_view;
out vec2 v_uv;

void main() {
  vec2 p = (a_position - u_view.xy) / u_view.zw;
  gl_Position = vec4(p.x * 2.0 - 1.0, 1.0 - p.y * 2.0, 0.0, 1.0);
  // Textures are uploaded without flipping, so texture row 0 (v = 0) is image row 0.
  v_uv = a_position;
}
