# The minimal host-pixels example, built against an installed vkdps:
#   cmake -S PREFIX/share/vkdps/examples/host_pixels -B build -DCMAKE_PREFIX_PATH=PREFIX
# It needs Vulkan's development package and vkdps, nothing else.
cmake_minimum_required(VERSION 3.22)
project(vkdps_host_pixels LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 20)
find_package(vkdps 0.1 REQUIRED COMPONENTS io)
add_executable(host_pixels main.cpp)
target_link_libraries(host_pixels PRIVATE vkdps::io)
