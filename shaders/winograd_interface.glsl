// The bindings and derived constants of the Winograd F(2x2, 3x3) conv shaders
// (conv2d_winograd.comp, conv3d_winograd.comp). Included after the shader's
// specialization constants TILES, PACKED_IN and OC_BLOCKS.
const int COLS = 2 * TILES + 2;  // input columns of a strip of TILES 2x2 tiles
const int IC_PER_TEXEL = PACKED_IN != 0 ? 4 : 1;
const int OC_VECS = 2 * OC_BLOCKS;  // float4 groups of output channels

layout(binding = 0) uniform textureBuffer x;  // R32F, or RGBA32F when PACKED_IN
layout(binding = 1) uniform textureBuffer w;  // RGBA32F
layout(binding = 2) uniform textureBuffer e;  // RGBA32F
layout(std430, binding = 3) writeonly buffer Output { float y[]; };
layout(binding = 4) uniform textureBuffer r;  // R32F; may alias the output
