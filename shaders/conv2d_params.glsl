// The push-constant block of the 2D conv shaders (conv2d.comp, conv2d_winograd.comp):
// one block for both, so that the host fills one struct for either.
layout(push_constant) uniform Params {
  int in_base, out_base, res_base;  // in texels / floats of each binding
  int w_base, e_base;               // in float4 texels
  int in_c, in_h, in_w;
  int out_c, out_h, out_w;
  int pad;
  int in_batch_stride, out_batch_stride, res_batch_stride;
  int oc_groups;  // the z dimension's groups of output channels per batch item
  int strips_x;   // Winograd: strips per tile row (conv2d.comp does not read it)
} p;
