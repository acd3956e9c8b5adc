// A compute shader's interface as its SPIR-V states it, so that the host never
// restates it: how many buffers it binds and which of them are uniform texel
// buffers, its workgroup size, the names of its specialization constants and
// how large its push-constant block is.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace vkdps::vk {

struct ShaderInterface {
  // Bindings 0..binding_count-1 at set 0 (storage buffers, or uniform texel buffers where
  // bit i of texel_buffer_mask is set).
  uint32_t binding_count = 0;
  uint32_t texel_buffer_mask = 0;
  std::array<uint32_t, 3> local_size{};
  // The GLSL names of the specialization constants, by constant_id (0..K-1).
  std::vector<std::string> specialization_names;
  // Bytes of the push-constant block (0 without one).
  uint32_t push_constant_bytes = 0;
};

// Reads the interface of the SPIR-V compute shader `name`; throws InvalidArgument
// for SPIR-V outside what ComputePipeline supports (other descriptor types or sets,
// bindings with gaps, specialization ids with gaps or without names, a
// workgroup size set by specialization constants).
ShaderInterface reflect_shader(const std::string& name, const uint32_t* words, size_t size_bytes);

}  // namespace vkdps::vk
