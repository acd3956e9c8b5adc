# libFuzzer targets for the readers of hostile files: weights, PyTorch
# checkpoints, scenes, depth maps, .npy arrays, images, pair files,
# sparse points and reconstruct.json. A project of its
# own, because it needs clang and none of Vulkan:
#   cmake -S fuzz -B build-fuzz -DCMAKE_CXX_COMPILER=clang++ && cmake --build build-fuzz
# scripts/fuzz.sh builds and runs them all.
cmake_minimum_required(VERSION 3.22)
project(vkdps_fuzz LANGUAGES CXX)

if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
  message(FATAL_ERROR "libFuzzer needs clang: configure with -DCMAKE_CXX_COMPILER=clang++")
endif()

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
find_package(JPEG REQUIRED)
find_package(nlohmann_json REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(LIBZIP REQUIRED IMPORTED_TARGET libzip)

# The same instrumentation for the readers and the targets: coverage feedback
# for libFuzzer plus ASan and UBSan, aborting on the first report; -g so that
# reports name lines. System libraries (OpenCV and the codecs behind it) are
# not instrumented, but a crash inside them still ends the run.
set(VKDPS_FUZZ_FLAGS -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all
                     -fno-omit-frame-pointer -O1 -g)
add_compile_options(${VKDPS_FUZZ_FLAGS} -Wall -Wextra)
add_link_options(-fsanitize=fuzzer,address,undefined)

# The readers without the rest of the engine (which needs Vulkan), compiled
# once for all targets.
set(VKDPS_ROOT ${CMAKE_CURRENT_SOURCE_DIR}/..)
add_library(vkdps_fuzz_readers STATIC
  ${VKDPS_ROOT}/src/error.cpp
  ${VKDPS_ROOT}/src/api/method.cpp
  ${VKDPS_ROOT}/src/util/text.cpp
  ${VKDPS_ROOT}/src/net/dpsnet_architecture.cpp
  ${VKDPS_ROOT}/src/net/dpsnet_weights.cpp
  ${VKDPS_ROOT}/src/net/dpsnet_input.cpp
  ${VKDPS_ROOT}/src/util/atomic_file.cpp
  ${VKDPS_ROOT}/src/io/depth_io.cpp
  ${VKDPS_ROOT}/src/io/image.cpp
  ${VKDPS_ROOT}/src/io/npy.cpp
  ${VKDPS_ROOT}/src/io/scene.cpp
  ${VKDPS_ROOT}/src/io/reconstruction.cpp
  ${VKDPS_ROOT}/src/util/bounded_file.cpp
  ${VKDPS_ROOT}/src/util/text_file.cpp
  ${VKDPS_ROOT}/src/weights/weights_file.cpp
  ${VKDPS_ROOT}/src/weights/half_float.cpp
  ${VKDPS_ROOT}/src/weights/pickle_reader.cpp
  ${VKDPS_ROOT}/src/weights/zip_archive.cpp
  ${VKDPS_ROOT}/src/weights/torch_checkpoint.cpp
  ${VKDPS_ROOT}/src/weights/checkpoint_conversion.cpp
  ${VKDPS_ROOT}/src/recon/pairs.cpp
  ${VKDPS_ROOT}/src/recon/view_selection.cpp
)
target_include_directories(vkdps_fuzz_readers PUBLIC ${VKDPS_ROOT}/include ${VKDPS_ROOT}/src)
target_link_libraries(vkdps_fuzz_readers PUBLIC Eigen3::Eigen ${OpenCV_LIBS} JPEG::JPEG PkgConfig::LIBZIP
                                                nlohmann_json::nlohmann_json)

# One executable per fuzz_*.cpp; scripts/fuzz.sh finds them the same way.
file(GLOB VKDPS_FUZZ_TARGETS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_*.cpp)
foreach(source IN LISTS VKDPS_FUZZ_TARGETS)
  get_filename_component(target ${source} NAME_WE)
  add_executable(${target} ${source})
  target_link_libraries(${target} PRIVATE vkdps_fuzz_readers)
endforeach()
