# A minimal application built against an installed vkdps, the way a user's
# project would: find_package(vkdps) and link vkdps::vkdps, which needs only
# Vulkan; with -DWITH_STATIC=ON also vkdps::vkdps_static (COMPONENTS static),
# which brings OpenCV and libzip to the link.
cmake_minimum_required(VERSION 3.22)
project(vkdps_consumer LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 20)
option(WITH_STATIC "Also link the static library" OFF)
if(WITH_STATIC)
  find_package(vkdps 0.1 REQUIRED COMPONENTS static)
  add_executable(consumer_static consumer.cpp)
  target_link_libraries(consumer_static PRIVATE vkdps::vkdps_static)
else()
  find_package(vkdps 0.1 REQUIRED)
endif()
add_executable(consumer consumer.cpp)
target_link_libraries(consumer PRIVATE vkdps::vkdps)
