// What one DPSNet forward consumes, its validation, and the geometry and
// pixel normalisation both implementations (Vulkan and CPU reference) share.
#pragma once

#include <vulkan/vulkan.h>

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "vkdps/camera.hpp"
#include "vkdps/defaults.hpp"

namespace vkdps::net {

// The smallest image side of every method: DPSNet's 32x32 average pooling runs on the
// 1/4-scale features; the classic method and PatchMatch take the same bound.
constexpr int kMinImageSide = 128;

struct ViewInput {
  int width = 0, height = 0;
  // Exactly one pixel source: host RGB8, or (Vulkan path only) the
  // application's RGBA8 VkImage or VkBuffer of tightly packed RGBA8 pixels.
  const uint8_t* rgb = nullptr;    // height x width x 3, row-major, RGB
  const float* rgb_f32 = nullptr;  // or float RGB, same layout, 0..255 scale
  VkImage image = VK_NULL_HANDLE;  // R8G8B8A8, usage TRANSFER_SRC, in image_layout
  VkImageLayout image_layout = VK_IMAGE_LAYOUT_TRANSFER_SRC_OPTIMAL;
  VkBuffer buffer = VK_NULL_HANDLE;  // usage TRANSFER_SRC
  VkDeviceSize buffer_offset = 0;
  std::array<double, 9> K{};      // intrinsics at the image's resolution, row-major
  std::array<double, 12> pose{};  // world-to-camera [R | t], row-major 3x4
  // Nonzero: every view given with this key has the same pixels, so the
  // Vulkan forward may reuse its features from an earlier forward
  // (DpsnetVulkan's feature cache). 0: computed every time.
  uint64_t feature_key = 0;
};

struct DpsnetInput {
  ViewInput reference;
  std::vector<ViewInput> sources;
  int labels = kDefaultLabels;
  float min_depth = kDefaultMinDepth;
};

// Throws vkdps::Error(InvalidArgument) naming the view and value at fault:
// images below 128 x 128 or of different sizes, no source view, non-finite or
// singular intrinsics, non-finite poses or a non-rotation R, labels < 2,
// min_depth not positive and finite. `method` names the method in the messages.
void validate_input(const DpsnetInput& input, const char* method = "DPSNet");
// Throws Error(InvalidArgument) when an image of this size is below kMinImageSide
// for `method`; `view` names the image ("the reference view").
void check_image_side(int width, int height, const char* method, const std::string& view);

// Feature-map size for an image dimension: two stride-2 3x3 convs with padding 1.
int feature_size(int image_size);
int half_size(int image_size);

// K with its first two rows divided by 4, as DPSNet does for its 1/4-scale features.
std::array<double, 9> feature_intrinsics(const std::array<double, 9>& K);

// Relative pose T = P_src * inverse(P_ref): reference camera -> source camera.
struct RelativePose {
  std::array<double, 9> R{};
  std::array<double, 3> t{};
};
RelativePose relative_pose(const std::array<double, 12>& reference, const std::array<double, 12>& source);

// Host RGB (8-bit or float) HWC -> float CHW with DPSNet's normalisation (v / 255 - 0.5) / 0.5.
std::vector<float> normalize_image(const ViewInput& view);

}  // namespace vkdps::net
