// Benchmark floor: one full-screen textured quad.
uniform sampler2D uTex;
uniform vec2 uSize;
out vec4 outColor;

void main() {
  outColor = vec4(texture(uTex, gl_FragCoord.xy / uSize).rgb, 1.0);
}
