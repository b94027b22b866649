// Last pass: bloom added, one tone-mapping operator, the sRGB curve (reference.py, 3-5).
// Compiled once per OP (0 linear, 1 S-curve, 2 retinex, 3 Reinhard) and PYRAMID (1: the
// blur pyramid was built this frame, for bloom or retinex).
uniform sampler2D uScene;
uniform sampler2D uGlow;     // U_1: (sum of bloom levels, sum of log surrounds)
uniform ivec2 uGlowSize;
uniform vec2 uSize;
uniform float uBloom;        // strength
uniform float uSigma;
uniform float uN;
uniform float uGain;
uniform float uOffset;
uniform float uWhite;
out vec4 outColor;

const float LOG_FLOOR = 1e-6;

vec3 srgbEncode(vec3 x) {
  x = clamp(x, 0.0, 1.0);
  vec3 hi = 1.055 * pow(x, vec3(1.0 / 2.4)) - 0.055;
  return mix(hi, x * 12.92, vec3(lessThanEqual(x, vec3(0.0031308))));
}

float srgbDecode(float v) {
  v = clamp(v, 0.0, 1.0);
  return v <= 0.04045 ? v / 12.92 : pow((v + 0.055) / 1.055, 2.4);
}

float nakaRushton(float i) {
  if (i <= 0.0) return 0.0;
  if (uN == 1.0) return i / (i + uSigma);
  return 1.0 / (1.0 + exp(-uN * (log(max(i, TINY)) - log(uSigma))));
}

vec3 recolor(vec3 c, float lumIn, float lumOut) {
  return lumIn <= TINY ? vec3(lumOut) : c * (lumOut / max(lumIn, TINY));
}

void main() {
  ivec2 ij = ivec2(gl_FragCoord.xy);
  vec3 c = texelFetch(uScene, ij, 0).rgb;
#if PYRAMID
  vec4 g = bilinear(uGlow, uGlowSize, gl_FragCoord.xy, uSize);
  c = clamp(c + uBloom * g.rgb, 0.0, 1e30);
#endif
#if OP == 0
  vec3 o = c;
#elif OP == 1
  vec3 o = vec3(nakaRushton(c.r), nakaRushton(c.g), nakaRushton(c.b));
#elif OP == 2
  vec3 rel = min(c, vec3(1.0));
  float y = dot(rel, REC709);
  float r = log(max(y, LOG_FLOOR)) - g.a;
  float shown = clamp(uGain * r + uOffset, 0.0, 1.0);
  vec3 o = recolor(rel, y, srgbDecode(shown));
#else
  float l = dot(c, REC709);
  float ld = l * (1.0 + l / (uWhite * uWhite)) / (1.0 + l);
  vec3 o = recolor(c, l, ld);
#endif
  outColor = vec4(srgbEncode(o), 1.0);
}
