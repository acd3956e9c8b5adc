// The Winograd conv shaders' end, included last in main(): transforms the sums
// acc back (A^T M A), applies the epilogue y = act(conv * scale + shift) with
// the residual at res_n before the activation (HAS_RESIDUAL 2) or after it (1),
// and stores the strip's outputs at out_n, masking those past the map. The
// shader defines where a tile's outputs lie: WINOGRAD_OY(ry) and
// WINOGRAD_OX(t, rx), the output row and column of point (ry, rx) of tile t,
// in a map of WINOGRAD_OUT_H x WINOGRAD_OUT_W; out_index() places
// (channel, y, x) in one item of the output. scale, shift and oc0 come from
// winograd_scale_shift.glsl.
[[unroll]] for (int t = 0; t < TILES; ++t) {
  [[unroll]] for (int h = 0; h < OC_VECS; ++h) {
    // A^T M A: rows first, then columns.
    vec4 m0[4], m1[4];
    [[unroll]] for (int c = 0; c < 4; ++c) {
      m0[c] = acc[t][c][h] + acc[t][4 + c][h] + acc[t][8 + c][h];
      m1[c] = acc[t][4 + c][h] - acc[t][8 + c][h] - acc[t][12 + c][h];
    }
    vec4 yt[2][2];
    yt[0][0] = m0[0] + m0[1] + m0[2];
    yt[0][1] = m0[1] - m0[2] - m0[3];
    yt[1][0] = m1[0] + m1[1] + m1[2];
    yt[1][1] = m1[1] - m1[2] - m1[3];
    [[unroll]] for (int ry = 0; ry < 2; ++ry) {
      int oy = WINOGRAD_OY(ry);
      if (oy >= WINOGRAD_OUT_H) break;
      [[unroll]] for (int rx = 0; rx < 2; ++rx) {
        int ox = WINOGRAD_OX(t, rx);
        if (ox >= WINOGRAD_OUT_W) break;
        vec4 val = yt[ry][rx] * scale[h] + shift[h];
        if (HAS_RESIDUAL == 2)
          [[unroll]] for (int j = 0; j < 4; ++j) {
            int oc = min(oc0 + h * 4 + j, p.out_c - 1);  // padding channels are not stored
            val[j] += texelFetch(r, res_n + out_index(oc, oy, ox)).r;
          }
        if (ACTIVATION == 1) val = relu(val);
        if (ACTIVATION == 2) val = leaky_relu(val);
        [[unroll]] for (int j = 0; j < 4; ++j) {
          int oc = oc0 + h * 4 + j;
          if (oc >= p.out_c) break;
          int pix = out_index(oc, oy, ox);
          float value = val[j];
          if (HAS_RESIDUAL == 1) value += texelFetch(r, res_n + pix).r;
          y[out_n + pix] = flush_denormal(value);
        }
      }
    }
  }
}
