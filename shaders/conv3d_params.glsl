// The push-constant block of the 3D conv shaders (conv3d.comp, conv3d_winograd.comp):
// one block for both, so that the host fills one struct for either.
layout(push_constant) uniform Params {
  int in_base, out_base, res_base;  // in texels / floats of each binding
  int w_base, e_base;               // in float4 texels
  int in_c, out_c, depth, h, w;
  int first_label;      // absolute output label of this dispatch's z = 0
  int in_label_first;   // absolute label stored at in_base
  int out_label_first;  // absolute label stored at out_base / res_base
  int oc_groups;        // the z dimension's groups of output channels per label
  int strips_x;         // Winograd: strips per tile row (conv3d.comp does not read it)
} p;
