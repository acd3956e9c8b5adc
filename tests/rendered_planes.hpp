// Test scenes rendered exactly: textured planar patches seen by pinhole
// cameras, with each view's true depth and normals. A ray takes the nearest
// patch it hits, so patches in front of others occlude them. The texture is
// smooth value noise at three scales on the patch's own 2D coordinates,
// rendered with 3 x 3 supersampling.
#pragma once

#include <array>
#include <cstdint>
#include <vector>

#include "net/dpsnet_input.hpp"

namespace vkdps::testing {

struct PlanarPatch {
  std::array<double, 3> origin, u_axis, v_axis;  // world; the patch is origin + a u + b v
  double u_extent = 1e9, v_extent = 1e9;         // |a| <= u_extent, |b| <= v_extent
  uint32_t texture_seed = 1;
};

struct RenderedView {
  int width = 0, height = 0;
  std::array<double, 9> K{};
  std::array<double, 12> pose{};  // world-to-camera
  std::vector<uint8_t> rgb;       // height x width x 3
  std::vector<float> depth;       // 0 where no patch is hit
  std::vector<float> normals;     // 3 x height x width, camera frame, facing the camera
  net::ViewInput input() const;
};

// A camera at `centre` looking at `target` (y down), focal length f pixels, principal point at the centre.
RenderedView render_view(const std::vector<PlanarPatch>& patches, int width, int height, double f,
                         const std::array<double, 3>& centre, const std::array<double, 3>& target);

}  // namespace vkdps::testing
