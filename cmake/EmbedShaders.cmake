# vkdps_embed_shaders(TARGET OUT_DIR SHADER...)
# Compiles each GLSL compute shader to SPIR-V with glslangValidator at build time and
# emits it as a C array in OUT_DIR/shaders/<name>.spv.h (array <name>_spv), which the
# op's host file includes. Shaders may #include the shared code next to them
# (shaders/*.glsl). A shader that fails to compile fails the build.
find_program(GLSLANG_VALIDATOR glslangValidator REQUIRED)

function(vkdps_embed_shaders target out_dir)
  set(headers)
  foreach(shader ${ARGN})
    get_filename_component(name ${shader} NAME_WE)
    get_filename_component(shader_dir ${shader} DIRECTORY)
    set(header ${out_dir}/shaders/${name}.spv.h)
    # -I: the shared code in shaders/*.glsl (#include "x.glsl"); the depfile
    # glslangValidator writes names every file a shader includes, so that
    # editing one recompiles the shaders that include it.
    add_custom_command(
      OUTPUT ${header}
      COMMAND ${CMAKE_COMMAND} -E make_directory ${out_dir}/shaders
      COMMAND ${GLSLANG_VALIDATOR} -V --target-env vulkan1.2 --quiet --vn ${name}_spv -I${shader_dir}
              --depfile ${header}.d -o ${header} ${shader}
      DEPENDS ${shader}
      DEPFILE ${header}.d
      COMMENT "Compiling shader ${name}.comp"
      VERBATIM)
    list(APPEND headers ${header})
  endforeach()
  add_custom_target(${target} DEPENDS ${headers})
endfunction()
