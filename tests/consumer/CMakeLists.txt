# A minimal application built against an installed vkdps, the way a user's
# project would: find_package(vkdps) and link vkdps::vkdps.
cmake_minimum_required(VERSION 3.22)
project(vkdps_consumer LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 20)
find_package(vkdps 0.1 REQUIRED)
add_executable(consumer consumer.cpp)
target_link_libraries(consumer PRIVATE vkdps::vkdps)
add_executable(consumer_static consumer.cpp)
target_link_libraries(consumer_static PRIVATE vkdps::vkdps_static)
