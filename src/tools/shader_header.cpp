// vkdps_shader_header NAME SHADER.spv HEADER.hpp
//
// Writes the header through which the host uses one compute shader
// (cmake/EmbedShaders.cmake runs this at build time, after glslangValidator):
// its SPIR-V words, and its interface as C++ types read from that SPIR-V, so
// that the GLSL is the one place where a push-constant block or a
// specialization constant is declared:
//   shaders::NAME::code       the SPIR-V, for PipelineCache
//   shaders::NAME::Params     the push-constant block, member for member, with
//                             static_asserts on every offset, and its size
//   shaders::NAME::Constants  the specialization constants with the shader's
//                             defaults, and values() in constant_id order
// The host fills both with designated initializers, so that a member renamed,
// reordered or added in the GLSL fails the host's compilation.
#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iterator>
#include <sstream>
#include <string>
#include <vector>

#include "vk/shader_interface.hpp"
#include "vkdps/error.hpp"

namespace {

using vkdps::vk::PushConstantMember;
using vkdps::vk::ScalarType;
using vkdps::vk::ShaderInterface;
using vkdps::vk::SpecializationConstant;

const char* cpp_scalar(ScalarType type) {
  switch (type) {
    case ScalarType::Int32:
      return "int32_t";
    case ScalarType::Uint32:
      return "uint32_t";
    case ScalarType::Float32:
      return "float";
    case ScalarType::Bool:
      return "bool";
  }
  return "";
}

std::string cpp_type(const PushConstantMember& member) {
  if (member.components == 1) return cpp_scalar(member.type);
  // GLSL aligns a vector of 2 to 8 bytes, of 3 or 4 to 16.
  const int align = member.components == 2 ? 8 : 16;
  return "alignas(" + std::to_string(align) + ") std::array<" + cpp_scalar(member.type) + ", " +
         std::to_string(member.components) + ">";
}

std::string default_value(const SpecializationConstant& constant) {
  switch (constant.type) {
    case ScalarType::Int32:
      return std::to_string(std::bit_cast<int32_t>(constant.default_bits));
    case ScalarType::Uint32:
      return std::to_string(constant.default_bits) + "u";
    case ScalarType::Bool:
      return constant.default_bits ? "true" : "false";
    case ScalarType::Float32: {
      const float value = std::bit_cast<float>(constant.default_bits);
      if (!std::isfinite(value)) return "std::bit_cast<float>(" + std::to_string(constant.default_bits) + "u)";
      char text[32];
      std::snprintf(text, sizeof(text), "%.9g", value);  // 9 digits: the float exactly
      std::string literal = text;
      // "5" would make the invalid literal 5f.
      if (literal.find_first_of(".e") == std::string::npos) literal += ".0";
      return literal + "f";
    }
  }
  return "";
}

std::string value_bits(const SpecializationConstant& constant) {
  if (constant.type == ScalarType::Bool) return constant.name + " ? 1u : 0u";
  if (constant.type == ScalarType::Uint32) return constant.name;
  return "std::bit_cast<uint32_t>(" + constant.name + ")";
}

std::string header(const std::string& name, const std::vector<uint32_t>& words, const ShaderInterface& shader) {
  std::ostringstream out;
  out << "// Generated from shaders/" << name << ".comp's SPIR-V by src/tools/shader_header.cpp\n"
      << "// (cmake/EmbedShaders.cmake): do not edit.\n"
      << "#pragma once\n\n"
      << "#include <array>\n#include <bit>\n#include <cstddef>\n#include <cstdint>\n#include <string_view>\n\n"
      << "#include \"vk/pipeline.hpp\"\n\n"
      << "namespace vkdps::shaders {\n\n"
      << "struct " << name << " {\n"
      << "  static constexpr uint32_t words[] = {";
  for (size_t i = 0; i < words.size(); ++i) {
    char word[16];
    std::snprintf(word, sizeof(word), "0x%08xu,", words[i]);
    out << (i % 8 == 0 ? "\n      " : " ") << word;
  }
  out << "\n  };\n"
      << "  static constexpr vk::ShaderCode code{\"" << name << "\", words, sizeof(words)};\n";

  if (!shader.push_constants.empty()) {
    out << "\n  // The push-constant block (GLSL " << shader.push_block_name << "), member for member.\n"
        << "  struct Params {\n";
    for (const auto& member : shader.push_constants) out << "    " << cpp_type(member) << " " << member.name << ";\n";
    out << "\n    // The block's bytes, which dispatch pushes (the struct may have tail padding).\n"
        << "    static constexpr uint32_t size_bytes = " << shader.push_constant_bytes << ";\n"
        << "  };\n"
        << "  // The block's members as type, name and offset: two shaders whose layouts are\n"
        << "  // equal take the same Params.\n"
        << "  static constexpr std::string_view params_layout = \"";
    for (const auto& member : shader.push_constants) {
      out << cpp_scalar(member.type);
      if (member.components > 1) out << "[" << member.components << "]";
      out << " " << member.name << " @" << member.offset << "; ";
    }
    out << "\";\n";
  }

  const auto& constants = shader.specialization_constants;
  out << "\n  // The specialization constants by constant_id, each with the shader's default.\n"
      << "  struct Constants {\n";
  for (const auto& constant : constants)
    out << "    " << cpp_scalar(constant.type) << " " << constant.name << " = " << default_value(constant) << ";\n";
  if (!constants.empty()) out << "\n";
  out << "    // Their 32-bit values, for VkSpecializationInfo.\n"
      << "    std::array<uint32_t, " << constants.size() << "> values() const {\n      return {";
  for (size_t i = 0; i < constants.size(); ++i) out << (i ? ",\n              " : "") << value_bits(constants[i]);
  out << "};\n    }\n  };\n};\n";

  if (!shader.push_constants.empty()) {
    out << "\n";
    for (const auto& member : shader.push_constants)
      out << "static_assert(offsetof(" << name << "::Params, " << member.name << ") == " << member.offset << ");\n";
    out << "static_assert(sizeof(" << name << "::Params) >= " << name << "::Params::size_bytes);\n";
  }
  out << "\n}  // namespace vkdps::shaders\n";
  return out.str();
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 4) {
    std::fprintf(stderr, "usage: vkdps_shader_header NAME SHADER.spv HEADER.hpp\n");
    return 2;
  }
  const std::string name = argv[1], spv = argv[2], out_path = argv[3];
  std::ifstream in(spv, std::ios::binary);
  const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (!in.good() && !in.eof()) {
    std::fprintf(stderr, "vkdps_shader_header: cannot read %s\n", spv.c_str());
    return 1;
  }
  std::vector<uint32_t> words(bytes.size() / 4);
  std::copy(bytes.data(), bytes.data() + words.size() * 4, reinterpret_cast<char*>(words.data()));
  try {
    const ShaderInterface shader = vkdps::vk::reflect_shader(name, words.data(), bytes.size());
    std::ofstream out(out_path, std::ios::binary | std::ios::trunc);
    out << header(name, words, shader);
    if (!out.flush()) {
      std::fprintf(stderr, "vkdps_shader_header: cannot write %s\n", out_path.c_str());
      std::remove(out_path.c_str());
      return 1;
    }
  } catch (const vkdps::Error& e) {
    std::fprintf(stderr, "vkdps_shader_header: %s: %s\n", spv.c_str(), e.what());
    return 1;
  }
  return 0;
}
