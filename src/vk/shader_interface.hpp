// A compute shader's interface as its SPIR-V states it, so that the host never
// restates it: how many buffers it binds and which of them are uniform texel
// buffers, its workgroup size, its specialization constants and its
// push-constant block. The pipeline reads it at run time; the build reads it
// too, to generate each shader's typed C++ interface (src/tools/shader_header.cpp).
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace vkdps::vk {

// The scalar types shader interfaces use (32-bit, as every vkdps shader's are).
enum class ScalarType { Int32, Uint32, Float32, Bool };

// One member of the push-constant block: a scalar or a vector of `components`.
struct PushConstantMember {
  std::string name;
  uint32_t offset = 0;
  ScalarType type = ScalarType::Int32;
  uint32_t components = 1;
};

// One specialization constant (layout(constant_id = ...) const T NAME = default).
struct SpecializationConstant {
  std::string name;
  ScalarType type = ScalarType::Int32;
  uint32_t default_bits = 0;  // the default value's 32 bits (0 or 1 for a bool)
};

struct ShaderInterface {
  // Bindings 0..binding_count-1 at set 0 (storage buffers, or uniform texel buffers where
  // bit i of texel_buffer_mask is set).
  uint32_t binding_count = 0;
  uint32_t texel_buffer_mask = 0;
  std::array<uint32_t, 3> local_size{};
  // The specialization constants, by constant_id (0..K-1).
  std::vector<SpecializationConstant> specialization_constants;
  // The push-constant block: its GLSL type name, its members in declaration
  // order and its size in bytes (empty and 0 without one).
  std::string push_block_name;
  std::vector<PushConstantMember> push_constants;
  uint32_t push_constant_bytes = 0;
};

// Reads the interface of the SPIR-V compute shader `name`; throws InvalidArgument
// for SPIR-V outside what ComputePipeline supports (other descriptor types or sets,
// bindings with gaps, specialization ids with gaps or without names, a
// workgroup size set by specialization constants, push constants other than
// 32-bit scalars and vectors).
ShaderInterface reflect_shader(const std::string& name, const uint32_t* words, size_t size_bytes);

}  // namespace vkdps::vk
