# The embedding example: an application with its own Vulkan instance, device and images
# that runs vkdps inside them (docs/embedding.md). In the vkdps tree it is built with the
# project and run by ctest under the validation layer; installed, it builds on its own:
#   cmake -S PREFIX/share/vkdps/examples/embed -B build -DCMAKE_PREFIX_PATH=PREFIX
#   PREFIX/bin/vkdps make-weights --random weights.vkdpsw && build/embed weights.vkdpsw
if(TARGET vkdps_shared)
  add_executable(embed main.cpp)
  target_link_libraries(embed PRIVATE vkdps_shared Vulkan::Vulkan)
  target_compile_options(embed PRIVATE ${VKDPS_WARNINGS})
else()
  cmake_minimum_required(VERSION 3.22)
  project(vkdps_embed LANGUAGES CXX)
  set(CMAKE_CXX_STANDARD 20)
  find_package(vkdps 0.1 REQUIRED)
  find_package(Vulkan REQUIRED)
  add_executable(embed main.cpp)
  target_link_libraries(embed PRIVATE vkdps::vkdps Vulkan::Vulkan)
endif()
