cmake_minimum_required(VERSION 3.22)
project(vkdps VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

list(APPEND CMAKE_MODULE_PATH ${CMAKE_CURRENT_SOURCE_DIR}/cmake)
include(GNUInstallDirs)
include(EmbedShaders)
include(Sanitizers)

find_package(Vulkan REQUIRED)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)

# Vulkan structs are initialised as `VkFoo info{VK_STRUCTURE_TYPE_FOO}`, which zeroes the
# remaining members by design; -Wmissing-field-initializers would flag every one.
set(VKDPS_WARNINGS -Wall -Wextra -Wno-missing-field-initializers)

set(VKDPS_SHADERS
  shaders/conv2d.comp
  shaders/conv3d.comp
  shaders/conv2d_winograd.comp
  shaders/conv3d_winograd.comp
  shaders/avgpool2d.comp
  shaders/upsample_bilinear.comp
  shaders/plane_sweep_warp.comp
  shaders/depth_regression.comp
  shaders/copy_strided.comp
  shaders/count_nonfinite.comp
  shaders/zncc_cost.comp
  shaders/box_filter.comp
  shaders/guided_filter.comp
  shaders/unpack_rgba8.comp
  shaders/winograd_oc_lanes.comp
  shaders/patchmatch.comp
  shaders/patchmatch_upsample.comp
  shaders/patchmatch_fill_scan.comp
  shaders/patchmatch_fill.comp
  shaders/patchmatch_median.comp
)
list(TRANSFORM VKDPS_SHADERS PREPEND ${CMAKE_CURRENT_SOURCE_DIR}/)
set(VKDPS_GENERATED ${CMAKE_CURRENT_BINARY_DIR}/generated)
# The build step that turns each shader's SPIR-V into its C++ interface.
add_executable(vkdps_shader_header src/tools/shader_header.cpp src/vk/shader_interface.cpp)
target_include_directories(vkdps_shader_header PRIVATE include src)
target_compile_options(vkdps_shader_header PRIVATE ${VKDPS_WARNINGS})
vkdps_embed_shaders(vkdps_shaders ${VKDPS_GENERATED} ${VKDPS_SHADERS})

find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
# libjpeg (Debian: libjpeg-dev, libjpeg-turbo) checks each JPEG before OpenCV decodes it:
# its warnings about corrupt data refuse the image (src/io/image.cpp).
find_package(JPEG REQUIRED)
find_package(CLI11 REQUIRED)
find_package(nlohmann_json REQUIRED)
# PyTorch's zip checkpoints are read with libzip (Debian: libzip-dev). Through
# pkg-config: Debian's libzip CMake package also wants the zip tools installed.
find_package(PkgConfig REQUIRED)
pkg_check_modules(LIBZIP REQUIRED IMPORTED_TARGET libzip)

# The build's layers, lowest first (docs/architecture.md draws them). Each is a
# target that sees only its own folders of src/ and those of the layers below
# it: its include path is a folder of links made here (build/layers/NAME),
# SEES naming the folders of src/ and HEADERS the public headers it may
# include, so an include that runs up the layers fails to compile.
#   vkdps_util       errors, text, bounded file reads and atomic file writes
#   vkdps_vk         the Vulkan wrappers and the GPU context
#   vkdps_ops        the host side of the compute shaders
#   vkdps_weights    the weights file, the restricted unpickler, the checkpoint reader
#   vkdps_net        DPSNet, the classic method and PatchMatch on the ops
#   vkdps_api        the public API (include/vkdps/vkdps.hpp) over the methods
# which together are the shipped library libvkdps, static (vkdps_core) and
# shared (vkdps_shared); above it the scene, image and depth-map files
# (include/vkdps/io), installed as the optional io component (libvkdps_io,
# vkdps_io_shared) and, with the depth metrics, the in-tree static vkdps_io;
# and, for the CLI, the benchmark, the Python module and the tests only, never
# installed:
#   vkdps_recon      scene reconstruction and fusion (the CLI's reconstruct)
#   vkdps_reference  the CPU reference and its comparison measures (tests, bench)
# The CLI, the benchmark, the Python module and the tests sit on top and see all of src/.
set(VKDPS_LAYER_VIEWS ${CMAKE_CURRENT_BINARY_DIR}/layers)
function(vkdps_layer name type)
  cmake_parse_arguments(LAYER "" "" "SOURCES;SEES;HEADERS" ${ARGN})
  add_library(${name} ${type} ${LAYER_SOURCES})
  set(view ${VKDPS_LAYER_VIEWS}/${name})
  file(REMOVE_RECURSE ${view})
  file(MAKE_DIRECTORY ${view}/vkdps)
  foreach(folder ${LAYER_SEES})
    file(CREATE_LINK ${CMAKE_CURRENT_SOURCE_DIR}/src/${folder} ${view}/${folder} SYMBOLIC)
  endforeach()
  foreach(header ${LAYER_HEADERS})
    file(CREATE_LINK ${CMAKE_CURRENT_SOURCE_DIR}/include/vkdps/${header} ${view}/vkdps/${header} SYMBOLIC)
  endforeach()
  target_include_directories(${name} PRIVATE ${view})
  target_compile_options(${name} PRIVATE ${VKDPS_WARNINGS})
endfunction()
set(VKDPS_BASE_HEADERS error.hpp defaults.hpp camera.hpp)
set(VKDPS_LIBRARY_FOLDERS util vk runtime ops weights net api)

# The library's layers are object libraries: compiled once, linked into both
# the static and the shared library.
vkdps_layer(vkdps_util OBJECT SEES util HEADERS ${VKDPS_BASE_HEADERS} SOURCES
  src/error.cpp
  src/util/text.cpp
  src/util/bounded_file.cpp
  src/util/text_file.cpp
  src/util/atomic_file.cpp
  src/util/paths.cpp
)
vkdps_layer(vkdps_vk OBJECT SEES util vk runtime HEADERS ${VKDPS_BASE_HEADERS} SOURCES
  src/vk/check.cpp
  src/vk/instance.cpp
  src/vk/lavapipe_settings.cpp
  src/vk/device.cpp
  src/vk/memory_allocator.cpp
  src/vk/buffer.cpp
  src/vk/shader_interface.cpp
  src/vk/pipeline.cpp
  src/vk/command_recorder.cpp
  src/vk/timestamp_query_pool.cpp
  src/vk/fault_injection.cpp
  src/runtime/gpu_context.cpp
)
target_link_libraries(vkdps_vk PUBLIC vkdps_util Vulkan::Vulkan)
vkdps_layer(vkdps_ops OBJECT SEES util vk runtime ops HEADERS ${VKDPS_BASE_HEADERS} SOURCES
  src/ops/op_context.cpp
  src/ops/conv_common.cpp
  src/ops/conv_kernels.cpp
  src/ops/conv2d.cpp
  src/ops/conv3d.cpp
  src/ops/winograd_oc_lanes.cpp
  src/ops/avgpool2d.cpp
  src/ops/upsample_bilinear.cpp
  src/ops/plane_sweep_warp.cpp
  src/ops/depth_regression.cpp
  src/ops/copy_strided.cpp
  src/ops/count_nonfinite.cpp
  src/ops/zncc_cost.cpp
  src/ops/box_filter.cpp
  src/ops/guided_filter.cpp
  src/ops/unpack_rgba8.cpp
  src/ops/patchmatch.cpp
  src/ops/patchmatch_upsample.cpp
  src/ops/patchmatch_fill.cpp
  src/ops/patchmatch_median.cpp
)
add_dependencies(vkdps_ops vkdps_shaders)
# The ops fill each shader's generated Params with designated initializers: a
# push constant the GLSL adds and the host leaves out fails the build.
target_compile_options(vkdps_ops PRIVATE -Werror=missing-field-initializers)
target_include_directories(vkdps_ops PRIVATE ${VKDPS_GENERATED})
target_link_libraries(vkdps_ops PUBLIC vkdps_vk PRIVATE Eigen3::Eigen)
vkdps_layer(vkdps_weights OBJECT SEES util weights HEADERS ${VKDPS_BASE_HEADERS} SOURCES
  src/weights/weights_file.cpp
  src/weights/half_float.cpp
  src/weights/pickle_reader.cpp
  src/weights/zip_archive.cpp
  src/weights/torch_checkpoint.cpp
  src/weights/checkpoint_conversion.cpp
)
target_link_libraries(vkdps_weights PUBLIC vkdps_util PRIVATE PkgConfig::LIBZIP)
# The classic method resizes and converts its images with OpenCV's core and
# imgproc; reading image files (imgcodecs) is io's, not the library's.
set(VKDPS_LIBRARY_OPENCV opencv_core opencv_imgproc)
vkdps_layer(vkdps_net OBJECT SEES util vk runtime ops weights net HEADERS ${VKDPS_BASE_HEADERS} SOURCES
  src/net/dpsnet_architecture.cpp
  src/net/dpsnet_weights.cpp
  src/net/dpsnet_input.cpp
  src/net/random_weights.cpp
  src/net/device_weights.cpp
  src/net/conv_tuning.cpp
  src/net/dpsnet_vulkan.cpp
  src/net/classic_stereo.cpp
  src/net/segment_progress.cpp
  src/net/patchmatch_stereo.cpp
)
target_link_libraries(vkdps_net PUBLIC vkdps_ops vkdps_weights PRIVATE Eigen3::Eigen ${VKDPS_LIBRARY_OPENCV}
                                       nlohmann_json::nlohmann_json)
vkdps_layer(vkdps_api OBJECT SEES ${VKDPS_LIBRARY_FOLDERS} HEADERS ${VKDPS_BASE_HEADERS} vkdps.hpp SOURCES
  src/api/depth_method.cpp
  src/api/dpsnet_method.cpp
  src/api/host_methods.cpp
  src/api/method.cpp
  src/api/vkdps.cpp
)
target_link_libraries(vkdps_api PUBLIC vkdps_net)
set(VKDPS_LIBRARY_LAYERS vkdps_util vkdps_vk vkdps_ops vkdps_weights vkdps_net vkdps_api)

add_library(vkdps_core STATIC)
add_library(vkdps_shared SHARED)
foreach(lib vkdps_core vkdps_shared)
  foreach(layer ${VKDPS_LIBRARY_LAYERS})
    target_sources(${lib} PRIVATE $<TARGET_OBJECTS:${layer}>)
  endforeach()
  target_include_directories(${lib} PUBLIC
    $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
  set_target_properties(${lib} PROPERTIES OUTPUT_NAME vkdps)
endforeach()
target_link_libraries(vkdps_shared PUBLIC Vulkan::Vulkan PRIVATE ${VKDPS_LIBRARY_OPENCV} PkgConfig::LIBZIP)
# A static library carries its dependencies to the final link.
target_link_libraries(vkdps_core PUBLIC Vulkan::Vulkan ${VKDPS_LIBRARY_OPENCV} PkgConfig::LIBZIP)
# A call from the library into a layer above it (io, recon, reference) fails
# its link instead of being left for the application to resolve. Clang's
# sanitizer runtimes are not linked into shared libraries, hence not there.
if(NOT VKDPS_SANITIZE)
  target_link_options(vkdps_shared PRIVATE LINKER:--no-undefined)
endif()
set_target_properties(vkdps_shared PROPERTIES VERSION ${PROJECT_VERSION} SOVERSION ${PROJECT_VERSION_MAJOR}
                                              EXPORT_NAME vkdps)
set_target_properties(vkdps_core PROPERTIES EXPORT_NAME vkdps_static)

# The io component's files, compiled once for both io libraries.
vkdps_layer(vkdps_io_files OBJECT SEES util io HEADERS ${VKDPS_BASE_HEADERS} vkdps.hpp io SOURCES
  src/io/scene.cpp
  src/io/image.cpp
  src/io/depth_io.cpp
  src/io/npy.cpp
  src/io/reconstruction.cpp
)
# nlohmann-json (header-only) parses reconstruct.json inside the library; no installed header names it.
target_link_libraries(vkdps_io_files PRIVATE Eigen3::Eigen ${OpenCV_LIBS} JPEG::JPEG nlohmann_json::nlohmann_json)
add_library(vkdps_io_shared SHARED $<TARGET_OBJECTS:vkdps_io_files>)
target_include_directories(vkdps_io_shared PUBLIC $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
# OpenCV decodes and encodes the images: a private dependency of the shared
# library, so a consumer of vkdps::io needs no OpenCV package.
target_link_libraries(vkdps_io_shared PUBLIC vkdps_shared PRIVATE ${OpenCV_LIBS} JPEG::JPEG)
# Installed beside libvkdps, which it needs: $ORIGIN finds it for a program that links only
# libvkdps_io (its own rpath reaches only its direct dependencies).
set_target_properties(vkdps_io_shared PROPERTIES OUTPUT_NAME vkdps_io VERSION ${PROJECT_VERSION}
                                                 SOVERSION ${PROJECT_VERSION_MAJOR} EXPORT_NAME io
                                                 INSTALL_RPATH "\$ORIGIN")
if(NOT VKDPS_SANITIZE)
  target_link_options(vkdps_io_shared PRIVATE LINKER:--no-undefined)
endif()

# The layers above the library link it (static), each what it includes.
vkdps_layer(vkdps_io STATIC SEES util io HEADERS ${VKDPS_BASE_HEADERS} vkdps.hpp io SOURCES
  $<TARGET_OBJECTS:vkdps_io_files> src/io/metrics.cpp)
target_link_libraries(vkdps_io PUBLIC vkdps_core PRIVATE Eigen3::Eigen ${OpenCV_LIBS} JPEG::JPEG nlohmann_json::nlohmann_json)
vkdps_layer(vkdps_recon STATIC SEES ${VKDPS_LIBRARY_FOLDERS} io recon HEADERS ${VKDPS_BASE_HEADERS} vkdps.hpp io
  SOURCES
  src/recon/pairs.cpp
  src/recon/view_selection.cpp
  src/recon/fusion.cpp
  src/recon/colmap_workspace.cpp
  src/recon/reconstruct.cpp
  src/recon/scene_eval.cpp
  src/recon/scale_estimate.cpp
)
target_link_libraries(vkdps_recon PUBLIC vkdps_io PRIVATE Eigen3::Eigen ${OpenCV_LIBS} nlohmann_json::nlohmann_json)
vkdps_layer(vkdps_reference STATIC SEES util vk runtime ops weights net reference HEADERS ${VKDPS_BASE_HEADERS}
  vkdps.hpp io
  SOURCES
  src/reference/reference_ops.cpp
  src/reference/dpsnet_reference.cpp
  src/reference/comparison.cpp
  src/reference/classic_reference.cpp
  src/reference/patchmatch_reference.cpp
)
target_link_libraries(vkdps_reference PUBLIC vkdps_core PRIVATE Eigen3::Eigen)
add_dependencies(vkdps_reference vkdps_shaders)
target_include_directories(vkdps_reference PRIVATE ${VKDPS_GENERATED})

add_executable(vkdps src/cli/main.cpp)
target_include_directories(vkdps PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_link_libraries(vkdps PRIVATE vkdps_io vkdps_recon CLI11::CLI11)
target_compile_options(vkdps PRIVATE ${VKDPS_WARNINGS})

add_executable(vkdps-bench bench/vkdps_bench.cpp bench/cpu_peak.cpp)
# The bench's own shaders (the device's arithmetic ceiling), embedded like the library's.
vkdps_embed_shaders(vkdps_bench_shaders ${CMAKE_CURRENT_BINARY_DIR}/bench_generated
                    ${CMAKE_CURRENT_SOURCE_DIR}/bench/shaders/mul_add_peak.comp)
add_dependencies(vkdps-bench vkdps_bench_shaders vkdps_shaders)
target_include_directories(vkdps-bench PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src ${VKDPS_GENERATED}
                                               ${CMAKE_CURRENT_BINARY_DIR}/bench_generated)
target_link_libraries(vkdps-bench PRIVATE vkdps_io vkdps_reference CLI11::CLI11 nlohmann_json::nlohmann_json)
target_compile_options(vkdps-bench PRIVATE ${VKDPS_WARNINGS})

include(Install)

option(VKDPS_BUILD_TESTS "Build the test suite" ON)
# GoogleTest is a test-only package (scripts/install_deps.sh --test); a
# machine set up to build and run vkdps builds it without the suite.
if(VKDPS_BUILD_TESTS)
  find_package(GTest QUIET)
  if(NOT GTest_FOUND)
    message(STATUS "GoogleTest not found: the test suite is not built (scripts/install_deps.sh --test installs it)")
    set(VKDPS_BUILD_TESTS OFF)
  endif()
endif()
option(VKDPS_BUILD_PYTHON "Build the Python module (needs pybind11-dev)" ON)
if(VKDPS_BUILD_PYTHON)
  add_subdirectory(python)
endif()
option(VKDPS_BUILD_EXAMPLES "Build the examples" ON)
if(VKDPS_BUILD_EXAMPLES)
  add_subdirectory(examples/embed)
endif()
if(VKDPS_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
