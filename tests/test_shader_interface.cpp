// The shaders' interfaces as read from their SPIR-V (vk/shader_interface.hpp),
// the C++ types the build generates from them (src/tools/shader_header.cpp),
// and the checks ComputePipeline and CommandRecorder::dispatch make with them.
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <tuple>
#include <vector>

#include "gpu_test.hpp"
#include "ops/op_context.hpp"
#include "shaders/avgpool2d.hpp"
#include "shaders/box_filter.hpp"
#include "shaders/conv2d.hpp"
#include "shaders/conv2d_winograd.hpp"
#include "shaders/conv3d.hpp"
#include "shaders/conv3d_winograd.hpp"
#include "shaders/copy_strided.hpp"
#include "shaders/depth_regression.hpp"
#include "shaders/guided_filter.hpp"
#include "shaders/interface_probe.hpp"
#include "shaders/plane_sweep_warp.hpp"
#include "shaders/unpack_rgba8.hpp"
#include "shaders/upsample_bilinear.hpp"
#include "shaders/winograd_oc_lanes.hpp"
#include "shaders/zncc_cost.hpp"
#include "vk/lavapipe_settings.hpp"
#include "vk/shader_interface.hpp"
#include "vkdps/error.hpp"

namespace vkdps::testing {
namespace {

vk::ShaderInterface reflect(const vk::ShaderCode& code) {
  return vk::reflect_shader(code.name, code.words, code.size_bytes);
}

// The interfaces as the GLSL declares them: texel and storage bindings, 1D and
// 2D workgroups, specialization constants, vec4 and scalar push constants.
TEST(ShaderInterface, ReadsWhatTheGlslDeclares) {
  const auto conv = reflect(shaders::conv2d_winograd::code);
  EXPECT_EQ(conv.binding_count, 5u);
  EXPECT_EQ(conv.texel_buffer_mask, 0b10111u);
  EXPECT_EQ(conv.local_size, (std::array<uint32_t, 3>{64, 1, 1}));
  std::vector<std::tuple<std::string, vk::ScalarType, uint32_t>> constants;
  for (const auto& c : conv.specialization_constants) constants.emplace_back(c.name, c.type, c.default_bits);
  const auto i32 = vk::ScalarType::Int32;
  EXPECT_EQ(constants, (decltype(constants){{"ACTIVATION", i32, 0},
                                            {"HAS_RESIDUAL", i32, 0},
                                            {"DILATION", i32, 1},
                                            {"TILES", i32, 4},
                                            {"PACKED_IN", i32, 0},
                                            {"PACKED_OUT", i32, 0},
                                            {"OC_BLOCKS", i32, 1}}));
  EXPECT_EQ(conv.push_block_name, "Params");
  EXPECT_EQ(conv.push_constant_bytes, 17u * 4);

  const auto warp = reflect(shaders::plane_sweep_warp::code);
  EXPECT_EQ(warp.binding_count, 3u);
  EXPECT_EQ(warp.texel_buffer_mask, 0b011u);
  EXPECT_EQ(warp.local_size, (std::array<uint32_t, 3>{8, 8, 1}));
  constants.clear();
  for (const auto& c : warp.specialization_constants) constants.emplace_back(c.name, c.type, c.default_bits);
  EXPECT_EQ(constants, (decltype(constants){{"PACKED", i32, 0}}));
  EXPECT_EQ(warp.push_constant_bytes, 3u * 16 + 11 * 4);
  ASSERT_EQ(warp.push_constants.size(), 14u);
  const auto& m2 = warp.push_constants[2];
  EXPECT_EQ(std::tie(m2.name, m2.offset, m2.type, m2.components),
            std::make_tuple(std::string("m2"), 32u, vk::ScalarType::Float32, 4u));
  const auto& labels = warp.push_constants[10];
  EXPECT_EQ(std::tie(labels.name, labels.offset, labels.type, labels.components),
            std::make_tuple(std::string("labels"), 76u, vk::ScalarType::Int32, 1u));
  EXPECT_EQ(warp.push_constants[13].type, vk::ScalarType::Float32);  // min_depth

  const auto regression = reflect(shaders::depth_regression::code);
  EXPECT_EQ(regression.texel_buffer_mask, 0b001u);
  ASSERT_FALSE(regression.push_constants.empty());
  EXPECT_EQ(regression.push_constants[0].name, "in_base");
  EXPECT_EQ(regression.push_constants[0].type, vk::ScalarType::Uint32);
}

// Every shader's generated header against its SPIR-V: Params holds the
// block's bytes (the offsets are static_asserts in the header), and
// Constants{} gives each constant's default, in constant_id order.
template <typename Shader>
void expect_generated_interface_matches_spirv() {
  SCOPED_TRACE(Shader::code.name);
  const auto shader = reflect(Shader::code);
  EXPECT_EQ(Shader::Params::size_bytes, shader.push_constant_bytes);
  EXPECT_LE(Shader::Params::size_bytes, sizeof(typename Shader::Params));
  const auto values = typename Shader::Constants{}.values();
  ASSERT_EQ(values.size(), shader.specialization_constants.size());
  for (size_t id = 0; id < values.size(); ++id)
    EXPECT_EQ(values[id], shader.specialization_constants[id].default_bits) << shader.specialization_constants[id].name;
}

TEST(ShaderInterface, GeneratedTypesMatchTheSpirv) {
  expect_generated_interface_matches_spirv<shaders::avgpool2d>();
  expect_generated_interface_matches_spirv<shaders::box_filter>();
  expect_generated_interface_matches_spirv<shaders::conv2d>();
  expect_generated_interface_matches_spirv<shaders::conv2d_winograd>();
  expect_generated_interface_matches_spirv<shaders::conv3d>();
  expect_generated_interface_matches_spirv<shaders::conv3d_winograd>();
  expect_generated_interface_matches_spirv<shaders::copy_strided>();
  expect_generated_interface_matches_spirv<shaders::depth_regression>();
  expect_generated_interface_matches_spirv<shaders::guided_filter>();
  expect_generated_interface_matches_spirv<shaders::interface_probe>();
  expect_generated_interface_matches_spirv<shaders::plane_sweep_warp>();
  expect_generated_interface_matches_spirv<shaders::unpack_rgba8>();
  expect_generated_interface_matches_spirv<shaders::upsample_bilinear>();
  expect_generated_interface_matches_spirv<shaders::winograd_oc_lanes>();
  expect_generated_interface_matches_spirv<shaders::zncc_cost>();
  // The probe's defaults as its GLSL writes them, one of each type.
  const shaders::interface_probe::Constants probe{};
  EXPECT_EQ(probe.SIGNED, -3);
  EXPECT_EQ(probe.UNSIGNED, 7u);
  EXPECT_EQ(probe.SCALE, 0.1f);
  EXPECT_TRUE(probe.FLAG);
  EXPECT_EQ(shaders::interface_probe::Params::size_bytes, 40u);
  EXPECT_EQ(sizeof(shaders::interface_probe::Params), 48u);  // tail padding after a vec4 member
}

// The probe shader run with non-default constants and every push constant set:
// each value reaches the shader at the offset the GLSL reads it from.
TEST_F(GpuTest, GeneratedTypesCarryEachValueToTheShader) {
  const shaders::interface_probe::Constants constants{.SIGNED = -11, .UNSIGNED = 5u, .SCALE = 0.25f, .FLAG = false};
  const int count = 13, base = 3;
  const shaders::interface_probe::Params params{
      .base = base, .offset = {0.5f, -1.5f}, .weights = {1.0f, 2.0f, -0.5f, 0.125f}, .count = count, .bias = 7.0f};
  const vk::ComputePipeline& pipeline = gpu().pipelines().get<shaders::interface_probe>(constants);
  DeviceArray out = poisoned(base + count);
  const vk::BufferBinding bindings[] = {ops::bind_span(gpu().device(), out.span(), true).binding};
  vk::CommandRecorder recorder(gpu().device());
  recorder.begin();
  recorder.dispatch(pipeline, bindings, params, 4, ops::div_up(count, 4), 1);
  recorder.submit_and_wait();
  const std::vector<float> y = download(out);
  for (int i = 0; i < count; ++i) {
    const float f = static_cast<float>(i);
    const float expected = -11.0f + 5.0f * 0.25f + 0.0f + 0.5f + 2.0f * -1.5f +
                           (1.0f + 2.0f * f - 0.5f * f * f + 0.125f * f * f * f) + 7.0f;
    EXPECT_NEAR(y[base + i], expected, 1e-4f * std::max(1.0f, std::fabs(expected))) << "invocation " << i;
  }
  for (int i = 0; i < base; ++i) EXPECT_TRUE(std::isnan(y[i])) << "element " << i << " is before base";
}

// A binding moved from 1 to 2 leaves a gap the pipeline layout cannot have.
TEST(ShaderInterface, RejectsBindingsWithAGap) {
  const vk::ShaderCode& code = shaders::copy_strided::code;
  std::vector<uint32_t> words(code.words, code.words + code.size_bytes / 4);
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
  const uint32_t one = 1, two[] = {0, 1};
  EXPECT_THROW(gpu().pipelines().get(shaders::copy_strided::code, std::span(&one, 1)), Error)
      << "copy_strided has no specialization constant";
  EXPECT_THROW(gpu().pipelines().get(shaders::guided_filter::code, {}), Error) << "guided_filter's STAGE left out";
  EXPECT_THROW(gpu().pipelines().get(shaders::guided_filter::code, two), Error) << "guided_filter has one constant";
  const vk::ComputePipeline& pipeline = gpu().pipelines().get<shaders::copy_strided>();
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
  const shaders::avgpool2d::Params other{};
  EXPECT_THROW(recorder.dispatch(pipeline, bindings, other, 64, 1, 1), Error) << "another shader's Params";
  recorder.submit_and_wait();
}

// On lavapipe the subgroup size is the vector width: what LP_NATIVE_VECTOR_WIDTH says, which
// vkdps sets before the driver loads unless the user did: on a CPU with AVX-512, for DPSNet (the
// tests' contexts) 512 bits under Mesa 22 and 256 under later releases, for the classic and
// PatchMatch methods 256 (vk/lavapipe_settings.hpp; CliTest checks what `vkdps run` picks). The op tests run at both
// widths (tests/CMakeLists.txt), so this also checks that each run got the size it meant.
TEST_F(GpuTest, LavapipeSubgroupFollowsVectorWidth) {
  const vk::PhysicalDeviceInfo& info = gpu().device().info();
  const int mesa_major = vk::lavapipe_mesa_major(info.driver_id, info.driver_info);
  if (mesa_major == 0) GTEST_SKIP() << "not lavapipe";
  const char* width = std::getenv("LP_NATIVE_VECTOR_WIDTH");
  ASSERT_NE(width, nullptr) << "vkdps sets it when it creates the instance";
  EXPECT_EQ(gpu().device().subgroup_size(), static_cast<uint32_t>(std::atoi(width) / 32))
      << "LP_NATIVE_VECTOR_WIDTH=" << width;
  EXPECT_TRUE(gpu().device().subgroup_shuffle());
  if (const char* asked = std::getenv("VKDPS_TEST_VECTOR_WIDTH")) {
    EXPECT_STREQ(width, asked);
  } else {
#if defined(__x86_64__)
    if (__builtin_cpu_supports("avx512f")) {
      EXPECT_EQ(std::atoi(width), vk::preferred_lavapipe_width(mesa_major, vk::LavapipeWorkload::Convolutions))
          << "Mesa " << mesa_major << " on an AVX-512 CPU";
      EXPECT_EQ(vk::preferred_lavapipe_width(22, vk::LavapipeWorkload::Convolutions), 512);
      EXPECT_EQ(vk::preferred_lavapipe_width(25, vk::LavapipeWorkload::Convolutions), 256);
      EXPECT_EQ(vk::preferred_lavapipe_width(22, vk::LavapipeWorkload::Gathers), 256);
      EXPECT_EQ(vk::preferred_lavapipe_width(25, vk::LavapipeWorkload::Gathers), 256);
    }
#endif
  }
  // Each width keeps its own lavapipe shader cache (Mesa 25 keys the cache without it).
  const char* cache = std::getenv("MESA_SHADER_CACHE_DIR");
  ASSERT_NE(cache, nullptr);
  EXPECT_TRUE(std::string(cache).ends_with("/vkdps-lavapipe-" + std::string(width))) << cache;
}

}  // namespace
}  // namespace vkdps::testing
