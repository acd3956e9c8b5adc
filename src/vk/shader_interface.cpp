#include "vk/shader_interface.hpp"

#include <algorithm>
#include <cstring>
#include <map>
#include <optional>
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

// What the interface is read from, gathered in one pass over the module's instructions.
struct SpirvModule {
  std::map<uint32_t, std::vector<uint32_t>> types;  // result id -> the instruction's words
  std::map<uint32_t, uint32_t> binding, set, spec_id;
  std::map<uint32_t, std::string> names;
  std::map<uint32_t, std::map<uint32_t, std::string>> member_names;  // struct -> member -> name
  // Specialization constants by result id: (type id, default value's bits).
  std::map<uint32_t, std::pair<uint32_t, uint32_t>> spec_constants;
  std::map<uint32_t, std::map<uint32_t, uint32_t>> member_offsets;  // struct -> member -> offset
  std::vector<std::pair<uint32_t, uint32_t>> variables;             // (pointer type, result id)
  std::optional<std::array<uint32_t, 3>> local_size;
};

// The words a type instruction needs, up to the operand read from it: width, image type;
// signedness, component count, Dim, pointee type.
uint32_t type_words_needed(uint32_t op) {
  return op == kOpTypeStruct || op == kOpTypeBool                                                ? 2
         : op == kOpTypeVector || op == kOpTypeImage || op == kOpTypePointer || op == kOpTypeInt ? 4
                                                                                                 : 3;
}

// Records what instruction `w` (`length` words, opcode `op`) says about the interface.
void read_instruction(const std::string& name, const uint32_t* w, uint32_t length, uint32_t op, SpirvModule& module) {
  // The words each instruction read here must have, so that no read runs past it.
  auto need = [&](uint32_t words_needed) {
    if (length < words_needed) fail(name, "malformed instruction " + std::to_string(op));
  };
  switch (op) {
    case kOpName:
      need(3);
      module.names[w[1]] = literal_string(w + 2, length - 2);
      break;
    case kOpMemberName:
      need(4);
      module.member_names[w[1]][w[2]] = literal_string(w + 3, length - 3);
      break;
    case kOpSpecConstant:
      need(4);  // 32-bit constants have one value word
      module.spec_constants[w[2]] = {w[1], w[3]};
      break;
    case kOpSpecConstantTrue:
    case kOpSpecConstantFalse:
      need(3);
      module.spec_constants[w[2]] = {w[1], op == kOpSpecConstantTrue ? 1u : 0u};
      break;
    case kOpExecutionMode:
      need(3);
      if (w[2] == kModeLocalSize && length == 6) module.local_size = std::array<uint32_t, 3>{w[3], w[4], w[5]};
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
      need(type_words_needed(op));
      module.types[w[1]] = std::vector<uint32_t>(w, w + length);
      break;
    case kOpVariable:
      need(4);
      module.variables.emplace_back(w[1], w[2]);
      break;
    case kOpDecorate:
      need(3);
      if (length == 4 && w[2] == kDecorationBinding) module.binding[w[1]] = w[3];
      if (length == 4 && w[2] == kDecorationDescriptorSet) module.set[w[1]] = w[3];
      if (length == 4 && w[2] == kDecorationSpecId) module.spec_id[w[1]] = w[3];
      break;
    case kOpMemberDecorate:
      if (length == 5 && w[3] == kDecorationOffset) module.member_offsets[w[1]][w[2]] = w[4];
      break;
    default:
      break;
  }
}

SpirvModule read_module(const std::string& name, const uint32_t* words, size_t size_bytes) {
  const size_t count = size_bytes / 4;
  if (size_bytes % 4 != 0 || count < 5 || words[0] != kMagic) fail(name, "not SPIR-V");
  SpirvModule module;
  for (size_t i = 5; i < count;) {
    const uint32_t length = words[i] >> 16, op = words[i] & 0xffffu;
    if (length == 0 || i + length > count) fail(name, "truncated instruction");
    read_instruction(name, words + i, length, op, module);
    i += length;
  }
  if (!module.local_size) fail(name, "no LocalSize execution mode");
  return module;
}

const std::vector<uint32_t>& type_of(const std::string& name, const SpirvModule& module, uint32_t id) {
  auto it = module.types.find(id);
  if (it == module.types.end()) fail(name, "a variable of an unsupported type");
  return it->second;
}

// The 32-bit scalar type `id` (all that shader interfaces hold here).
ScalarType scalar_type(const std::string& name, const SpirvModule& module, uint32_t id, const char* what) {
  const auto& t = type_of(name, module, id);
  if (opcode(t) == kOpTypeBool) return ScalarType::Bool;
  if (opcode(t) == kOpTypeInt && t[2] == 32) return t[3] != 0 ? ScalarType::Int32 : ScalarType::Uint32;
  if (opcode(t) == kOpTypeFloat && t[2] == 32) return ScalarType::Float32;
  fail(name, std::string(what) + " that is no 32-bit scalar");
}

// The value at `key` of `map`, or a default one where it has none.
template <typename Map>
typename Map::mapped_type value_or_default(const Map& map, const typename Map::key_type& key) {
  auto it = map.find(key);
  return it == map.end() ? typename Map::mapped_type{} : it->second;
}

// The push-constant block `block_id`: its name, members and size.
void read_push_constants(const std::string& name, const SpirvModule& module, uint32_t block_id,
                         ShaderInterface& shader) {
  const auto& block = type_of(name, module, block_id);
  if (opcode(block) != kOpTypeStruct) fail(name, "a push constant that is no block");
  shader.push_block_name = value_or_default(module.names, block_id);
  const auto member_names = value_or_default(module.member_names, block_id);
  const auto member_offsets = value_or_default(module.member_offsets, block_id);
  for (uint32_t m = 0; m + 2 < block.size(); ++m) {
    PushConstantMember member;
    member.name = value_or_default(member_names, m);
    member.offset = value_or_default(member_offsets, m);
    const auto& t = type_of(name, module, block[m + 2]);
    const bool vector = opcode(t) == kOpTypeVector;
    member.components = vector ? t[3] : 1;
    member.type = scalar_type(name, module, vector ? t[2] : block[m + 2], "a push constant");
    if (member.type == ScalarType::Bool) fail(name, "a bool push constant (it has no host layout)");
    if (member.name.empty()) fail(name, "push constant " + std::to_string(m) + " has no name");
    shader.push_constant_bytes = std::max(shader.push_constant_bytes, member.offset + 4 * member.components);
    shader.push_constants.push_back(member);
  }
}

// Resource binding `index` of `storage` class, a pointer to `pointee`: a storage buffer or a
// uniform texel buffer (texel_buffer_mask).
void read_binding(const std::string& name, const SpirvModule& module, uint32_t index, uint32_t storage,
                  const std::vector<uint32_t>& pointee, ShaderInterface& shader) {
  const std::string binding_name = "binding " + std::to_string(index);
  // A uniform texel buffer is a textureBuffer: an image of Dim Buffer, Sampled 1, read with
  // texelFetch and no sampler. SPIR-V 1.6 forbids the sampled-image form glslang gives a
  // samplerBuffer, and Mesa 25 warns about it through the validation messenger.
  if (storage == kStorageUniformConstant && opcode(pointee) == kOpTypeSampledImage &&
      type_of(name, module, pointee[2])[3] == kDimBuffer)
    fail(name, binding_name + " is a samplerBuffer; declare it a textureBuffer");
  const bool texel = storage == kStorageUniformConstant && opcode(pointee) == kOpTypeImage &&
                     pointee[3] == kDimBuffer && pointee.size() > 7 && pointee[7] == kImageSampled;
  if (texel)
    shader.texel_buffer_mask |= 1u << index;
  else if (storage != kStorageStorageBuffer)
    fail(name, binding_name + " is neither a storage buffer nor a textureBuffer");
}

// The push-constant block and the resource bindings, from the module's variables.
void read_variables(const std::string& name, const SpirvModule& module, ShaderInterface& shader) {
  std::set<uint32_t> bindings;
  for (auto [pointer_id, id] : module.variables) {
    const auto& pointer = type_of(name, module, pointer_id);
    const uint32_t storage = pointer[2];
    if (storage == kStoragePushConstant) {
      read_push_constants(name, module, pointer[3], shader);
      continue;
    }
    auto b = module.binding.find(id);
    if (b == module.binding.end()) continue;  // not a resource (e.g. a workgroup or built-in variable)
    if (value_or_default(module.set, id) != 0)
      fail(name, "binding " + std::to_string(b->second) + " is not in descriptor set 0");
    if (!bindings.insert(b->second).second) fail(name, "binding " + std::to_string(b->second) + " is declared twice");
    if (b->second >= 32) fail(name, "binding " + std::to_string(b->second) + " is beyond the 32 supported");
    read_binding(name, module, b->second, storage, type_of(name, module, pointer[3]), shader);
  }
  shader.binding_count = static_cast<uint32_t>(bindings.size());
  if (!bindings.empty() && *bindings.rbegin() != shader.binding_count - 1)
    fail(name, "its bindings are not 0.." + std::to_string(shader.binding_count - 1));
}

// The specialization constants, by constant_id, which must run 0..K-1 and have names.
void read_specialization_constants(const std::string& name, const SpirvModule& module, ShaderInterface& shader) {
  const auto& spec_id = module.spec_id;
  shader.specialization_constants.resize(spec_id.size());
  for (auto [id, constant_id] : spec_id) {
    if (constant_id >= spec_id.size())
      fail(name, "its specialization constant ids are not 0.." + std::to_string(spec_id.size() - 1));
    auto constant_name = module.names.find(id);
    if (constant_name == module.names.end() || constant_name->second.empty())
      fail(name, "specialization constant " + std::to_string(constant_id) + " has no name");
    auto constant = module.spec_constants.find(id);
    if (constant == module.spec_constants.end())
      fail(name, "specialization constant " + constant_name->second + " is no scalar constant");
    shader.specialization_constants[constant_id] = {
        constant_name->second, scalar_type(name, module, constant->second.first, "a specialization constant"),
        constant->second.second};
  }
  for (const SpecializationConstant& constant : shader.specialization_constants)
    if (constant.name.empty())  // two constants share an id, and one id is left out
      fail(name, "its specialization constant ids are not 0.." + std::to_string(spec_id.size() - 1));
}

}  // namespace

ShaderInterface reflect_shader(const std::string& name, const uint32_t* words, size_t size_bytes) {
  const SpirvModule module = read_module(name, words, size_bytes);
  ShaderInterface shader;
  shader.local_size = *module.local_size;
  read_variables(name, module, shader);
  read_specialization_constants(name, module, shader);
  return shader;
}

}  // namespace vkdps::vk
