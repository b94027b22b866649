// Pass 1: the scene's exposure-scaled radiance (rig/viewer/reference.py, steps 1-2).
// Drawn twice: SPHERES 0 over the whole view (the environment only; MIPS 0 when no pixel
// of the view is coarser than a texel), then SPHERES 1 over each sphere's screen
// rectangle (nearest sphere, or discard). Compiled once per IRR_SH9
// (diffuse light from SH9, else the irradiance map) and FRESNEL (Schlick on the mirror,
// else a perfect mirror).
uniform vec2 uSize;          // target size (px)
uniform vec3 uEye;           // camera position
uniform mat3 uBasis;         // columns: right, up, back
uniform float uTan;          // tan(fov / 2)
uniform float uPixelAngle;   // footprint of a centre pixel (rad)
uniform samplerCube uEnv;
uniform float uEnvGain;      // stored value -> exposure-scaled radiance
uniform float uEnvTexel;     // 2 / N: footprint of a texel at a face centre (rad)
uniform float uEnvMaxLod;
uniform samplerCube uIrr;
uniform float uIrrGain;      // stored irradiance -> exposure-scaled radiance (albedo / pi)
uniform vec3 uSH[9];         // SH9 coefficients times the same gain
uniform vec4 uMirror;
uniform vec4 uMatte;
uniform float uF0;           // Schlick's F0 (when FRESNEL is 1)
out vec4 outColor;

const float EPS = 1e-4;
const float HALF_MAX = 65504.0;

float hitSphere(vec3 o, vec3 d, vec4 s) {
  vec3 oc = o - s.xyz;
  float b = dot(oc, d);
  float c = dot(oc, oc) - s.w * s.w;
  float h = b * b - c;
  if (h < 0.0) return -1.0;
  h = sqrt(h);
  float t = -b - h;
  if (t > EPS) return t;
  t = -b + h;
  return t > EPS ? t : -1.0;
}

vec3 environment(vec3 d, float footprint) {
  vec3 a = abs(d);
  float ma = max(a.x, max(a.y, a.z));
  // a texel's footprint at this place of its face: (2 / N) ma^1.5 (unit d)
  float texel = uEnvTexel * ma * sqrt(ma);
  float lod = clamp(log2(footprint / texel) - 0.5, 0.0, uEnvMaxLod);
  return textureLod(uEnv, d, lod).rgb * uEnvGain;
}

vec3 diffuse(vec3 n) {
#if IRR_SH9
  {
    // Ramamoorthi & Hanrahan 2001, eq. 13
    const float c1 = 0.429043, c2 = 0.511664, c3 = 0.743125, c4 = 0.886227, c5 = 0.247708;
    float x = n.x, y = n.y, z = n.z;
    vec3 e = c1 * uSH[8] * (x * x - y * y) + c3 * uSH[6] * z * z + c4 * uSH[0] - c5 * uSH[6]
           + 2.0 * c1 * (uSH[4] * x * y + uSH[7] * x * z + uSH[5] * y * z)
           + 2.0 * c2 * (uSH[3] * x + uSH[1] * y + uSH[2] * z);
    return max(e, vec3(0.0));
  }
#else
  return max(textureLod(uIrr, n, 0.0).rgb, vec3(0.0)) * uIrrGain;
#endif
}

vec3 ray() {
  vec2 ndc = 2.0 * gl_FragCoord.xy / uSize - 1.0;
  return normalize(ndc.x * uTan * (uSize.x / uSize.y) * uBasis[0] + ndc.y * uTan * uBasis[1]
                   - uBasis[2]);
}

#if SPHERES == 0
void main() {
#if MIPS
  vec3 col = environment(ray(), uPixelAngle);
#else
  // the view's pixels are no larger than the finest texels (level of detail <= 0 everywhere):
  // a plain bilinear read, through a sampler without mip-maps
  vec3 col = textureLod(uEnv, ray(), 0.0).rgb * uEnvGain;
#endif
  outColor = vec4(min(col, vec3(HALF_MAX)), 1.0);
}
#else
void main() {
  vec3 d = ray();
  float tm = hitSphere(uEye, d, uMirror);
  float td = hitSphere(uEye, d, uMatte);
  if (tm < 0.0 && td < 0.0) discard;
  // what this pixel shows: the environment along `look`, or the diffuse sphere at normal `n`
  vec3 look = d;
  float footprint = uPixelAngle;
  float weight = 1.0;
  bool matte = td > 0.0;
  vec3 n = (uEye + d * td - uMatte.xyz) / uMatte.w;
  if (tm > 0.0 && (td < 0.0 || tm <= td)) {
    vec3 p = uEye + d * tm;
    vec3 m = (p - uMirror.xyz) / uMirror.w;
    float c = clamp(-dot(d, m), 0.0, 1.0);
    look = normalize(d + 2.0 * c * m);
    float t2 = hitSphere(p + look * EPS, look, uMatte);
    matte = t2 > 0.0;
    n = (p + look * (EPS + t2) - uMatte.xyz) / uMatte.w;
    footprint *= sqrt((1.0 + 2.0 * tm / (uMirror.w * max(c, 1e-3))) * (1.0 + 2.0 * tm / uMirror.w));
#if FRESNEL
    float k = 1.0 - c;
    weight = uF0 + (1.0 - uF0) * k * k * k * k * k;
#endif
  }
  vec3 col = matte ? diffuse(n) : environment(look, footprint);
  outColor = vec4(min(col * weight, vec3(HALF_MAX)), 1.0);
}
#endif
