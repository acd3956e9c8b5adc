#include "vk/shader_interface.hpp"

#include <algorithm>
#include <cstring>
#include <map>
#include <set>
#include <vector>

#include "vkdps/error.hpp"

namespace vkdps::vk {
namespace {

// The few SPIR-V opcodes, decorations and enumerants the interface is read from
// (SPIR-V specification, section 3).
constexpr uint32_t kOpName = 5, kOpExecutionMode = 16, kOpTypeInt = 21, kOpTypeFloat = 22, kOpTypeVector = 23,
                   kOpTypeImage = 25, kOpTypeSampledImage = 27, kOpTypeStruct = 30, kOpTypePointer = 32,
                   kOpVariable = 59, kOpDecorate = 71, kOpMemberDecorate = 72, kOpExecutionModeId = 331;
constexpr uint32_t kMagic = 0x07230203;
constexpr uint32_t kModeLocalSize = 17;
constexpr uint32_t kDecorationSpecId = 1, kDecorationBinding = 33, kDecorationDescriptorSet = 34,
                   kDecorationOffset = 35;
constexpr uint32_t kStorageUniformConstant = 0, kStoragePushConstant = 9, kStorageStorageBuffer = 12;
constexpr uint32_t kDimBuffer = 5;

uint32_t opcode(const std::vector<uint32_t>& instruction) { return instruction[0] & 0xffffu; }

[[noreturn]] void fail(const std::string& shader, const std::string& what) {
  throw Error(ErrorCode::InvalidArgument, "shader " + shader + ": " + what);
}

}  // namespace

ShaderInterface reflect_shader(const std::string& name, const uint32_t* words, size_t size_bytes) {
  const size_t count = size_bytes / 4;
  if (size_bytes % 4 != 0 || count < 5 || words[0] != kMagic) fail(name, "not SPIR-V");

  std::map<uint32_t, std::vector<uint32_t>> types;  // result id -> the instruction's words
  std::map<uint32_t, uint32_t> binding, set, spec_id;
  std::map<uint32_t, std::string> names;
  std::map<uint32_t, std::map<uint32_t, uint32_t>> member_offsets;  // struct -> member -> offset
  std::vector<std::pair<uint32_t, uint32_t>> variables;             // (pointer type, result id)
  ShaderInterface shader;
  bool local_size = false;
  for (size_t i = 5; i < count;) {
    const uint32_t length = words[i] >> 16, op = words[i] & 0xffffu;
    if (length == 0 || i + length > count) fail(name, "truncated instruction");
    const uint32_t* w = words + i;
    // The words each instruction read here must have, so that no read runs past it.
    auto need = [&](uint32_t words_needed) {
      if (length < words_needed) fail(name, "malformed instruction " + std::to_string(op));
    };
    switch (op) {
      case kOpName:
        need(3);
        // A nul-terminated string packed into the words after the target.
        names[w[1]] = std::string(reinterpret_cast<const char*>(w + 2),
                                  strnlen(reinterpret_cast<const char*>(w + 2), (length - 2) * 4));
        break;
      case kOpExecutionMode:
        need(3);
        if (w[2] == kModeLocalSize && length == 6) {
          shader.local_size = {w[3], w[4], w[5]};
          local_size = true;
        }
        break;
      case kOpExecutionModeId:
        fail(name, "the workgroup size is set by specialization constants");
      case kOpTypeInt:
      case kOpTypeFloat:
      case kOpTypeSampledImage:
      case kOpTypeVector:
      case kOpTypeImage:
      case kOpTypePointer:
      case kOpTypeStruct:
        // Up to the operand read below: width, image type; component count, Dim, pointee type.
        need(op == kOpTypeStruct ? 2 : op == kOpTypeVector || op == kOpTypeImage || op == kOpTypePointer ? 4 : 3);
        types[w[1]] = std::vector<uint32_t>(w, w + length);
        break;
      case kOpVariable:
        need(4);
        variables.emplace_back(w[1], w[2]);
        break;
      case kOpDecorate:
        need(3);
        if (length == 4 && w[2] == kDecorationBinding) binding[w[1]] = w[3];
        if (length == 4 && w[2] == kDecorationDescriptorSet) set[w[1]] = w[3];
        if (length == 4 && w[2] == kDecorationSpecId) spec_id[w[1]] = w[3];
        break;
      case kOpMemberDecorate:
        if (length == 5 && w[3] == kDecorationOffset) member_offsets[w[1]][w[2]] = w[4];
        break;
      default:
        break;
    }
    i += length;
  }
  if (!local_size) fail(name, "no LocalSize execution mode");
  auto type = [&](uint32_t id) -> const std::vector<uint32_t>& {
    auto it = types.find(id);
    if (it == types.end()) fail(name, "a variable of an unsupported type");
    return it->second;
  };
  // Bytes of a scalar or vector type (all that push-constant blocks hold here).
  auto scalar_or_vector_bytes = [&](uint32_t id) -> uint32_t {
    const auto& t = type(id);
    if (opcode(t) == kOpTypeVector) {
      const auto& component = type(t[2]);
      return t[3] * component[2] / 8;
    }
    if (opcode(t) == kOpTypeInt || opcode(t) == kOpTypeFloat) return t[2] / 8;
    fail(name, "a push constant that is no scalar or vector");
  };

  std::set<uint32_t> bindings;
  for (auto [pointer_id, id] : variables) {
    const auto& pointer = type(pointer_id);
    const uint32_t storage = pointer[2];
    if (storage == kStoragePushConstant) {
      const auto& block = type(pointer[3]);
      for (uint32_t m = 0; m + 2 < block.size(); ++m)
        shader.push_constant_bytes =
            std::max(shader.push_constant_bytes, member_offsets[pointer[3]][m] + scalar_or_vector_bytes(block[m + 2]));
      continue;
    }
    auto b = binding.find(id);
    if (b == binding.end()) continue;  // not a resource (e.g. a workgroup or built-in variable)
    if (set[id] != 0) fail(name, "binding " + std::to_string(b->second) + " is not in descriptor set 0");
    if (!bindings.insert(b->second).second) fail(name, "binding " + std::to_string(b->second) + " is declared twice");
    if (b->second >= 32) fail(name, "binding " + std::to_string(b->second) + " is beyond the 32 supported");
    const auto& pointee = type(pointer[3]);
    const bool texel = storage == kStorageUniformConstant && opcode(pointee) == kOpTypeSampledImage &&
                       type(pointee[2])[3] == kDimBuffer;
    if (texel)
      shader.texel_buffer_mask |= 1u << b->second;
    else if (storage != kStorageStorageBuffer)
      fail(name, "binding " + std::to_string(b->second) + " is neither a storage nor a uniform texel buffer");
  }
  shader.binding_count = static_cast<uint32_t>(bindings.size());
  if (!bindings.empty() && *bindings.rbegin() != shader.binding_count - 1)
    fail(name, "its bindings are not 0.." + std::to_string(shader.binding_count - 1));

  shader.specialization_names.resize(spec_id.size());
  for (auto [id, constant_id] : spec_id) {
    if (constant_id >= spec_id.size())
      fail(name, "its specialization constant ids are not 0.." + std::to_string(spec_id.size() - 1));
    auto constant_name = names.find(id);
    if (constant_name == names.end() || constant_name->second.empty())
      fail(name, "specialization constant " + std::to_string(constant_id) + " has no name");
    shader.specialization_names[constant_id] = constant_name->second;
  }
  for (const std::string& constant : shader.specialization_names)
    if (constant.empty())  // two constants share an id, and one id is left out
      fail(name, "its specialization constant ids are not 0.." + std::to_string(spec_id.size() - 1));
  return shader;
}

}  // namespace vkdps::vk
