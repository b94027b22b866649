// A screen rectangle (NDC corners uRect = x0, y0, x1, y1), drawn as a 4-vertex strip.
uniform vec4 uRect;

void main() {
  vec2 t = vec2(float(gl_VertexID & 1), float((gl_VertexID >> 1) & 1));
  gl_Position = vec4(mix(uRect.xy, uRect.zw, t), 0.0, 1.0);
}
