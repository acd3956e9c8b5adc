# Built with the project (it links the shared library like an application would)
# and run by ctest under the validation layer.
add_executable(embed main.cpp)
target_link_libraries(embed PRIVATE vkdps_shared Vulkan::Vulkan)
target_compile_options(embed PRIVATE ${VKDPS_WARNINGS})
