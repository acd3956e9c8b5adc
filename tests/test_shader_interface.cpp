// The shaders' interfaces as read from their SPIR-V (vk/shader_interface.hpp),
// and the checks ComputePipeline and CommandRecorder::dispatch make with them.
#include <vector>

#include "gpu_test.hpp"
#include "ops/op_context.hpp"
#include "shaders/conv2d_winograd.hpp"
#include "shaders/copy_strided.hpp"
#include "shaders/guided_filter.hpp"
#include "shaders/plane_sweep_warp.hpp"
#include "vk/shader_interface.hpp"
#include "vkdps/error.hpp"

namespace vkdps::testing {
namespace {

// The interfaces as the GLSL declares them: texel and storage bindings, 1D and
// 2D workgroups, specialization constants, vec4 and scalar push constants.
TEST(ShaderInterface, ReadsWhatTheGlslDeclares) {
  const auto conv = vk::reflect_shader("conv2d_winograd", conv2d_winograd_spv, sizeof(conv2d_winograd_spv));
  EXPECT_EQ(conv.binding_count, 5u);
  EXPECT_EQ(conv.texel_buffer_mask, 0b10111u);
  EXPECT_EQ(conv.local_size, (std::array<uint32_t, 3>{64, 1, 1}));
  EXPECT_EQ(conv.specialization_names, (std::vector<std::string>{"ACTIVATION", "HAS_RESIDUAL", "DILATION", "TILES",
                                                                 "PACKED_IN", "PACKED_OUT", "OC_BLOCKS"}));
  EXPECT_EQ(conv.push_constant_bytes, 17u * 4);

  const auto warp = vk::reflect_shader("plane_sweep_warp", plane_sweep_warp_spv, sizeof(plane_sweep_warp_spv));
  EXPECT_EQ(warp.binding_count, 3u);
  EXPECT_EQ(warp.texel_buffer_mask, 0u);
  EXPECT_EQ(warp.local_size, (std::array<uint32_t, 3>{8, 8, 1}));
  EXPECT_TRUE(warp.specialization_names.empty());
  EXPECT_EQ(warp.push_constant_bytes, 3u * 16 + 11 * 4);
}

// A binding moved from 1 to 2 leaves a gap the pipeline layout cannot have.
TEST(ShaderInterface, RejectsBindingsWithAGap) {
  std::vector<uint32_t> words(copy_strided_spv, copy_strided_spv + sizeof(copy_strided_spv) / 4);
  bool moved = false;
  for (size_t i = 5; i < words.size() && !moved; i += words[i] >> 16) {
    const bool binding_decoration = (words[i] & 0xffffu) == 71 && (words[i] >> 16) == 4 && words[i + 2] == 33;
    if (binding_decoration && words[i + 3] == 1) {
      words[i + 3] = 2;
      moved = true;
    }
  }
  ASSERT_TRUE(moved);
  EXPECT_THROW(vk::reflect_shader("copy_strided", words.data(), words.size() * 4), Error);
  EXPECT_THROW(vk::reflect_shader("copy_strided", words.data(), 12), Error);  // truncated
}

// What the host hands a shader must match what the shader declares.
TEST_F(GpuTest, PipelinesAndDispatchesCheckTheShadersInterface) {
  EXPECT_THROW(gpu().pipelines().get(shaders::copy_strided, {{"SIZE", 1u}}), Error)
      << "copy_strided has no specialization constant SIZE";
  EXPECT_THROW(gpu().pipelines().get(shaders::guided_filter, {}), Error) << "guided_filter's STAGE left out";
  EXPECT_THROW(gpu().pipelines().get(shaders::guided_filter, {{"STAGE", 0u}, {"STAGE", 1u}}), Error)
      << "guided_filter's STAGE given twice";
  const vk::ComputePipeline& pipeline = gpu().pipelines().get(shaders::copy_strided, {});
  DeviceArray a = poisoned(64), b = poisoned(64);
  const vk::BufferBinding bindings[] = {ops::bind_span(gpu().device(), a.span(), false).binding,
                                        ops::bind_span(gpu().device(), b.span(), true).binding};
  const std::vector<uint8_t> push(pipeline.push_constant_bytes() + 4);
  vk::CommandRecorder recorder(gpu().device());
  recorder.begin();
  EXPECT_THROW(
      recorder.dispatch(pipeline, std::span(bindings, 1), push.data(), pipeline.push_constant_bytes(), 64, 1, 1), Error)
      << "one buffer bound of two";
  EXPECT_THROW(recorder.dispatch(pipeline, bindings, push.data(), static_cast<uint32_t>(push.size()), 64, 1, 1), Error)
      << "push constants larger than the shader's block";
  EXPECT_THROW(recorder.dispatch(pipeline, bindings, push.data(), 8, 64, 1, 1), Error)
      << "push constants smaller than the shader's block";
  recorder.submit_and_wait();
}

}  // namespace
}  // namespace vkdps::testing
