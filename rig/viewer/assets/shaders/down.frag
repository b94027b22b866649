// Pyramid: level k = bilinear resample of level k-1 at the centres of the half grid.
// At level 1 (FIRST 1) the source is the scene and each of the four texels is turned
// into (bright pass, retinex luminance) before they are blended
// (pipeline.tonemap.pyramid.bright_pass, retinex_surround).
uniform sampler2D uSrc;
uniform ivec2 uSrcSize;
uniform vec2 uDstSize;
uniform float uThreshold;    // bloom threshold (display-linear luminance)
out vec4 outColor;

const float MAX_GAIN = 1e4;

#if FIRST
vec4 tap(ivec2 ij) {
  vec3 c = texelFetch(uSrc, clamp(ij, ivec2(0), uSrcSize - 1), 0).rgb;
  float l = dot(c, REC709);
  float above = min(max(l - uThreshold, 0.0), MAX_GAIN * uThreshold);
  vec3 bright = c * (above / max(l, TINY));
  return vec4(bright, dot(min(c, vec3(1.0)), REC709));
}

void main() {
  vec2 x = gl_FragCoord.xy * (vec2(uSrcSize) / uDstSize) - 0.5;
  vec2 x0 = floor(x);
  vec2 f = x - x0;
  ivec2 i = ivec2(x0);
  vec4 a = tap(i), b = tap(i + ivec2(1, 0)), c = tap(i + ivec2(0, 1)), d = tap(i + ivec2(1, 1));
  vec4 lo = a + (c - a) * f.y;
  vec4 hi = b + (d - b) * f.y;
  outColor = lo + (hi - lo) * f.x;
}
#else
void main() {
  outColor = bilinear(uSrc, uSrcSize, gl_FragCoord.xy, uDstSize);
}
#endif
