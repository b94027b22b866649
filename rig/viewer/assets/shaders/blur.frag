// Pyramid: the binomial [1 4 6 4 1] / 16 blur along one axis, edges replicated.
uniform sampler2D uSrc;
uniform ivec2 uSrcSize;
uniform ivec2 uDir;          // (1, 0) or (0, 1)
out vec4 outColor;

void main() {
  ivec2 ij = ivec2(gl_FragCoord.xy);
  ivec2 hi = uSrcSize - 1;
  outColor = (texelFetch(uSrc, clamp(ij - 2 * uDir, ivec2(0), hi), 0)
            + 4.0 * texelFetch(uSrc, clamp(ij - uDir, ivec2(0), hi), 0)
            + 6.0 * texelFetch(uSrc, ij, 0)
            + 4.0 * texelFetch(uSrc, clamp(ij + uDir, ivec2(0), hi), 0)
            + texelFetch(uSrc, clamp(ij + 2 * uDir, ivec2(0), hi), 0)) * (1.0 / 16.0);
}
