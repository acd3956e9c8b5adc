# vkdps_embed_shaders(TARGET OUT_DIR SHADER...)
# Compiles each GLSL compute shader to SPIR-V with glslangValidator at build time
# (OUT_DIR/shaders/<name>.spv), then has vkdps_shader_header (src/tools/shader_header.cpp)
# write OUT_DIR/shaders/<name>.hpp: struct vkdps::shaders::<name> with the SPIR-V
# (`code`), the push-constant block (`Params`) and the specialization constants
# (`Constants`) as C++ types read from the SPIR-V, so that the GLSL states each
# once. Shaders may #include the shared code next to them (shaders/*.glsl). A
# shader that fails to compile, or whose interface the host cannot mirror, fails
# the build.
find_program(GLSLANG_VALIDATOR glslangValidator REQUIRED)

function(vkdps_embed_shaders target out_dir)
  set(headers)
  foreach(shader ${ARGN})
    get_filename_component(name ${shader} NAME_WE)
    get_filename_component(shader_dir ${shader} DIRECTORY)
    set(spirv ${out_dir}/shaders/${name}.spv)
    set(header ${out_dir}/shaders/${name}.hpp)
    # -I: the shared code in shaders/*.glsl (#include "x.glsl"); the depfile
    # glslangValidator writes names every file a shader includes, so that
    # editing one recompiles the shaders that include it.
    add_custom_command(
      OUTPUT ${spirv}
      COMMAND ${CMAKE_COMMAND} -E make_directory ${out_dir}/shaders
      COMMAND ${GLSLANG_VALIDATOR} -V --target-env vulkan1.1 --quiet -I${shader_dir}
              --depfile ${spirv}.d -o ${spirv} ${shader}
      DEPENDS ${shader}
      DEPFILE ${spirv}.d
      COMMENT "Compiling shader ${name}.comp"
      VERBATIM)
    add_custom_command(
      OUTPUT ${header}
      COMMAND vkdps_shader_header ${name} ${spirv} ${header}
      DEPENDS ${spirv} vkdps_shader_header
      COMMENT "Generating shaders/${name}.hpp"
      VERBATIM)
    list(APPEND headers ${header})
  endforeach()
  add_custom_target(${target} DEPENDS ${headers})
endfunction()
