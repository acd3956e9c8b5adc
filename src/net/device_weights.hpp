// DPSNet's convolution weights packed into the shaders' layout and uploaded
// once into one device buffer; any number of forwards (and engines on the
// same context) read them.
#pragma once

#include <map>
#include <string>

#include "net/dpsnet_architecture.hpp"
#include "ops/conv_common.hpp"
#include "runtime/gpu_context.hpp"
#include "weights/weights_file.hpp"

namespace vkdps::net {

class DeviceWeights {
 public:
  // Validates `file` against DPSNet's schema first; throws InvalidInput on mismatch.
  DeviceWeights(GpuContext& gpu, const WeightsFile& file);

  const ops::ConvWeights& conv(const ConvSpec& spec) const;
  size_t bytes() const { return buffer_.size(); }

 private:
  vk::Buffer buffer_;
  std::map<std::string, ops::ConvWeights> convs_;
};

}  // namespace vkdps::net
