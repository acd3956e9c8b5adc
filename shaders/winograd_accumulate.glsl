// The Winograd conv shaders' inner step, included in their loop over the input
// channels: fetches the 4 x COLS input points of texel g of the input plane at
// in_plane (rows row[], columns col[], zero where !row_in / !col_in),
// transforms them (V = B^T x B, adds only) and multiply-accumulates them with
// the transformed weights into acc[TILES][16][OC_VECS]. The weight texel of
// (block ocb + b, channel g + c, point q, half h) is
// wbase[b] + (g + c) * W_CHANNEL_TEXELS + q * 2 + h.
vec4 v[4][COLS];
[[unroll]] for (int j = 0; j < 4; ++j)
  [[unroll]] for (int k = 0; k < COLS; ++k) {
    vec4 t = texelFetch(x, in_plane + row[j] + col[k]);
    v[j][k] = (row_in[j] && col_in[k]) ? t : vec4(0.0);
  }
// B^T along y, once per column (shared by the strip's tiles) ...
vec4 b[4][COLS];
[[unroll]] for (int k = 0; k < COLS; ++k) {
  b[0][k] = v[0][k] - v[2][k];
  b[1][k] = v[1][k] + v[2][k];
  b[2][k] = v[2][k] - v[1][k];
  b[3][k] = v[1][k] - v[3][k];
}
// ... then B along x per tile, for each channel of the texel.
float V[IC_PER_TEXEL][TILES][16];
[[unroll]] for (int c = 0; c < IC_PER_TEXEL; ++c)
  [[unroll]] for (int t = 0; t < TILES; ++t)
    [[unroll]] for (int i = 0; i < 4; ++i) {
      V[c][t][i * 4 + 0] = b[i][2 * t][c] - b[i][2 * t + 2][c];
      V[c][t][i * 4 + 1] = b[i][2 * t + 1][c] + b[i][2 * t + 2][c];
      V[c][t][i * 4 + 2] = b[i][2 * t + 2][c] - b[i][2 * t + 1][c];
      V[c][t][i * 4 + 3] = b[i][2 * t + 1][c] - b[i][2 * t + 3][c];
    }
// Each accumulator takes the texel's channels in a row: lavapipe keeps a loop-carried value
// in memory and stores it under the loop's execution mask once per iteration, so this loads
// and stores it once per texel instead of once per channel. fma() keeps lavapipe from
// splitting each multiply-add in two.
[[unroll]] for (int q = 0; q < 16; ++q) {
  vec4 wq[IC_PER_TEXEL][OC_VECS];
  [[unroll]] for (int c = 0; c < IC_PER_TEXEL; ++c)
    [[unroll]] for (int h = 0; h < OC_VECS; ++h)
      wq[c][h] = texelFetch(w, wbase[h / 2] + (g + c) * W_CHANNEL_TEXELS + q * 2 + h % 2);
  [[unroll]] for (int t = 0; t < TILES; ++t)
    [[unroll]] for (int h = 0; h < OC_VECS; ++h) {
      vec4 a = acc[t][q][h];
      [[unroll]] for (int c = 0; c < IC_PER_TEXEL; ++c) a = fma(vec4(V[c][t][q]), wq[c][h], a);
      acc[t][q][h] = a;
    }
}
