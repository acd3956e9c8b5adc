// The Winograd conv shaders' epilogue parameters, included after their loop over
// the input channels: scale and shift of the OC_VECS float4 groups of output
// channels from block ocb on, and oc0, the first of those channels.
const int ebase = p.e_base + ocb * 4;
vec4 scale[OC_VECS], shift[OC_VECS];
[[unroll]] for (int h = 0; h < OC_VECS; ++h) {
  scale[h] = texelFetch(e, ebase + (h / 2) * 4 + h % 2);
  shift[h] = texelFetch(e, ebase + (h / 2) * 4 + 2 + h % 2);
}
const int oc0 = ocb * 8;
