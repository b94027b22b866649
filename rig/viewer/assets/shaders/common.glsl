// Shared by every pass of the hdrig viewer (GLSL ES 3.00).
precision highp float;
precision highp int;
precision highp sampler2D;
precision highp samplerCube;

const vec3 REC709 = vec3(0.2126, 0.7152, 0.0722);
const float TINY = 1e-30;

// Bilinear read of `t` (size `src`) at the centre of this fragment of a `dst`-sized
// target: OpenGL LINEAR filtering with CLAMP_TO_EDGE, done with four texelFetch so the
// weights are full floats on every GPU (pipeline.tonemap.pyramid.resize_bilinear); in
// software renderers (SwiftShader) this is also faster than the filtering unit.
vec4 bilinear(sampler2D t, ivec2 src, vec2 frag, vec2 dst) {
  vec2 x = frag * (vec2(src) / dst) - 0.5;
  vec2 x0 = floor(x);
  vec2 f = x - x0;
  ivec2 i0 = clamp(ivec2(x0), ivec2(0), src - 1);
  ivec2 i1 = clamp(ivec2(x0) + 1, ivec2(0), src - 1);
  vec4 a = texelFetch(t, ivec2(i0.x, i0.y), 0);
  vec4 b = texelFetch(t, ivec2(i1.x, i0.y), 0);
  vec4 c = texelFetch(t, ivec2(i0.x, i1.y), 0);
  vec4 d = texelFetch(t, ivec2(i1.x, i1.y), 0);
  vec4 lo = a + (c - a) * f.y;
  vec4 hi = b + (d - b) * f.y;
  return lo + (hi - lo) * f.x;
}
