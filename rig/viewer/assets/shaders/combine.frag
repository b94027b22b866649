// Pyramid collapse, coarsest first: U_k = up(U_{k+1}) + (w_k P_k.rgb, v_k log P_k.a).
uniform sampler2D uLevel;    // P_k
uniform sampler2D uCoarser;  // U_{k+1}
uniform ivec2 uCoarserSize;
uniform vec2 uDstSize;
uniform int uHasCoarser;
uniform float uBloomWeight;
uniform float uRetinexWeight;
out vec4 outColor;

const float LOG_FLOOR = 1e-6;

void main() {
  vec4 p = texelFetch(uLevel, ivec2(gl_FragCoord.xy), 0);
  vec4 v = vec4(uBloomWeight * p.rgb, uRetinexWeight * log(max(p.a, LOG_FLOOR)));
  if (uHasCoarser == 1) v += bilinear(uCoarser, uCoarserSize, gl_FragCoord.xy, uDstSize);
  outColor = v;
}
