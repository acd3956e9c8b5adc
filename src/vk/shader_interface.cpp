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
constexpr uint32_t kOpName = 5, kOpMemberName = 6, kOpExecutionMode = 16, kOpTypeBool = 20, kOpTypeInt = 21,
                   kOpTypeFloat = 22, kOpTypeVector = 23, kOpTypeImage = 25, kOpTypeSampledImage = 27,
                   kOpTypeStruct = 30, kOpTypePointer = 32, kOpSpecConstantTrue = 48, kOpSpecConstantFalse = 49,
                   kOpSpecConstant = 50, kOpVariable = 59, kOpDecorate = 71, kOpMemberDecorate = 72,
                   kOpExecutionModeId = 331;
constexpr uint32_t kMagic = 0x07230203;
constexpr uint32_t kModeLocalSize = 17;
constexpr uint32_t kDecorationSpecId = 1, kDecorationBinding = 33, kDecorationDescriptorSet = 34,
                   kDecorationOffset = 35;
constexpr uint32_t kStorageUniformConstant = 0, kStoragePushConstant = 9, kStorageStorageBuffer = 12;
// OpTypeImage: Dim (word 3) Buffer, and Sampled (word 7) 1, an image read without a sampler.
constexpr uint32_t kDimBuffer = 5, kImageSampled = 1;

uint32_t opcode(const std::vector<uint32_t>& instruction) { return instruction[0] & 0xffffu; }

// A nul-terminated string packed into the words from `w` on, `words` of them.
std::string literal_string(const uint32_t* w, uint32_t words) {
  return std::string(reinterpret_cast<const char*>(w), strnlen(reinterpret_cast<const char*>(w), words * 4));
}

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
  std::map<uint32_t, std::map<uint32_t, std::string>> member_names;  // struct -> member -> name
  // Specialization constants by result id: (type id, default value's bits).
  std::map<uint32_t, std::pair<uint32_t, uint32_t>> spec_constants;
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
        names[w[1]] = literal_string(w + 2, length - 2);
        break;
      case kOpMemberName:
        need(4);
        member_names[w[1]][w[2]] = literal_string(w + 3, length - 3);
        break;
      case kOpSpecConstant:
        need(4);  // 32-bit constants have one value word
        spec_constants[w[2]] = {w[1], w[3]};
        break;
      case kOpSpecConstantTrue:
      case kOpSpecConstantFalse:
        need(3);
        spec_constants[w[2]] = {w[1], op == kOpSpecConstantTrue ? 1u : 0u};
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
      case kOpTypeBool:
      case kOpTypeInt:
      case kOpTypeFloat:
      case kOpTypeSampledImage:
      case kOpTypeVector:
      case kOpTypeImage:
      case kOpTypePointer:
      case kOpTypeStruct:
        // Up to the operand read below: width, image type; signedness, component count, Dim,
        // pointee type.
        need(op == kOpTypeStruct || op == kOpTypeBool                                                ? 2
             : op == kOpTypeVector || op == kOpTypeImage || op == kOpTypePointer || op == kOpTypeInt ? 4
                                                                                                     : 3);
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
  // The 32-bit scalar type `id` (all that shader interfaces hold here).
  auto scalar_type = [&](uint32_t id, const char* what) {
    const auto& t = type(id);
    if (opcode(t) == kOpTypeBool) return ScalarType::Bool;
    if (opcode(t) == kOpTypeInt && t[2] == 32) return t[3] != 0 ? ScalarType::Int32 : ScalarType::Uint32;
    if (opcode(t) == kOpTypeFloat && t[2] == 32) return ScalarType::Float32;
    fail(name, std::string(what) + " that is no 32-bit scalar");
  };

  std::set<uint32_t> bindings;
  for (auto [pointer_id, id] : variables) {
    const auto& pointer = type(pointer_id);
    const uint32_t storage = pointer[2];
    if (storage == kStoragePushConstant) {
      const uint32_t block_id = pointer[3];
      const auto& block = type(block_id);
      if (opcode(block) != kOpTypeStruct) fail(name, "a push constant that is no block");
      shader.push_block_name = names[block_id];
      for (uint32_t m = 0; m + 2 < block.size(); ++m) {
        PushConstantMember member;
        member.name = member_names[block_id][m];
        member.offset = member_offsets[block_id][m];
        const auto& t = type(block[m + 2]);
        const bool vector = opcode(t) == kOpTypeVector;
        member.components = vector ? t[3] : 1;
        member.type = scalar_type(vector ? t[2] : block[m + 2], "a push constant");
        if (member.type == ScalarType::Bool) fail(name, "a bool push constant (it has no host layout)");
        if (member.name.empty()) fail(name, "push constant " + std::to_string(m) + " has no name");
        shader.push_constant_bytes = std::max(shader.push_constant_bytes, member.offset + 4 * member.components);
        shader.push_constants.push_back(member);
      }
      continue;
    }
    auto b = binding.find(id);
    if (b == binding.end()) continue;  // not a resource (e.g. a workgroup or built-in variable)
    if (set[id] != 0) fail(name, "binding " + std::to_string(b->second) + " is not in descriptor set 0");
    if (!bindings.insert(b->second).second) fail(name, "binding " + std::to_string(b->second) + " is declared twice");
    if (b->second >= 32) fail(name, "binding " + std::to_string(b->second) + " is beyond the 32 supported");
    const auto& pointee = type(pointer[3]);
    const std::string binding_name = "binding " + std::to_string(b->second);
    // A uniform texel buffer is a textureBuffer: an image of Dim Buffer, Sampled 1, read with
    // texelFetch and no sampler. SPIR-V 1.6 forbids the sampled-image form glslang gives a
    // samplerBuffer, and Mesa 25 warns about it through the validation messenger.
    if (storage == kStorageUniformConstant && opcode(pointee) == kOpTypeSampledImage &&
        type(pointee[2])[3] == kDimBuffer)
      fail(name, binding_name + " is a samplerBuffer; declare it a textureBuffer");
    const bool texel = storage == kStorageUniformConstant && opcode(pointee) == kOpTypeImage &&
                       pointee[3] == kDimBuffer && pointee.size() > 7 && pointee[7] == kImageSampled;
    if (texel)
      shader.texel_buffer_mask |= 1u << b->second;
    else if (storage != kStorageStorageBuffer)
      fail(name, binding_name + " is neither a storage buffer nor a textureBuffer");
  }
  shader.binding_count = static_cast<uint32_t>(bindings.size());
  if (!bindings.empty() && *bindings.rbegin() != shader.binding_count - 1)
    fail(name, "its bindings are not 0.." + std::to_string(shader.binding_count - 1));

  shader.specialization_constants.resize(spec_id.size());
  for (auto [id, constant_id] : spec_id) {
    if (constant_id >= spec_id.size())
      fail(name, "its specialization constant ids are not 0.." + std::to_string(spec_id.size() - 1));
    auto constant_name = names.find(id);
    if (constant_name == names.end() || constant_name->second.empty())
      fail(name, "specialization constant " + std::to_string(constant_id) + " has no name");
    auto constant = spec_constants.find(id);
    if (constant == spec_constants.end())
      fail(name, "specialization constant " + constant_name->second + " is no scalar constant");
    shader.specialization_constants[constant_id] = {constant_name->second,
                                                    scalar_type(constant->second.first, "a specialization constant"),
                                                    constant->second.second};
  }
  for (const SpecializationConstant& constant : shader.specialization_constants)
    if (constant.name.empty())  // two constants share an id, and one id is left out
      fail(name, "its specialization constant ids are not 0.." + std::to_string(spec_id.size() - 1));
  return shader;
}

}  // namespace vkdps::vk
