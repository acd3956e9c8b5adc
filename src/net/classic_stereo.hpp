// A weights-free classical plane sweep on the same Vulkan kernels as DPSNet:
// the homography warp of each source image, a ZNCC matching cost averaged over
// views, guided-filter cost aggregation with the reference image as guide
// (Rhemann et al., "Fast cost-volume filtering", 2011 - the classical ancestor
// of DPSNet's context-aware aggregation), and softmax / soft-argmin regression
// over DPSNet's inverse-depth labels.
#pragma once

#include <array>
#include <functional>
#include <string>
#include <vector>

#include "net/dpsnet_input.hpp"
#include "runtime/gpu_context.hpp"

namespace vkdps::net {

// Defaults chosen on mvs_test_00000 against its ground truth (README.md, which has the
// figures).
struct ClassicOptions {
  int downscale = 2;         // the cost volume is built at 1/downscale of the input size
  int zncc_radius = 5;       // matching window (2r+1)^2, at the cost-volume scale
  int filter_radius = 15;    // guided filter window, at the cost-volume scale
  float filter_eps = 1e-2f;  // guided filter regulariser (intensities in [0, 1])
  float sharpness = 70.0f;   // softmax over -sharpness * cost (1 - ZNCC lies in [0, 2])
};

struct ClassicOutputs {
  int height = 0, width = 0;
  std::vector<float> depth;       // height x width
  std::vector<float> confidence;  // height x width, softmax mass around the depth (see ops::DepthRegressionArgs)
  size_t peak_device_bytes = 0;
};

// Grey levels in [0, 1] of a view's image, resized to w x h (area averaging).
std::vector<float> classic_grey_levels(const ViewInput& view, int w, int h);

class ClassicStereo {
 public:
  ClassicStereo(GpuContext& gpu, const ClassicOptions& options = {});
  ClassicOutputs run(const DpsnetInput& input, const std::function<void(const std::string&, double)>& progress = {});
  // Throws LimitExceeded when a request of this size cannot run on the device: its
  // image, its labels' filtered volume (one texel binding) or its views' grey levels
  // (one storage binding) too large. run() checks it before any host work.
  void check_fits(int height, int width, int labels, int sources) const;

 private:
  size_t binding_limit() const;  // elements of one label chunk's volume
  GpuContext& gpu_;
  ClassicOptions options_;
};

}  // namespace vkdps::net
