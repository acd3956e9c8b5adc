find_package(GTest REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)

# Every Vulkan test runs on lavapipe with the validation layer on (see tests/gpu_test.hpp);
# VKDPS_TEST_DEVICE overrides the device, e.g. to run the suite on a real GPU.
set(VKDPS_TEST_DEVICE "llvmpipe" CACHE STRING "Device selector the tests use")

# A test fails if anything it runs prints a validation-layer message (vkdps
# prints them as "[validation error] ..." / "[validation warning] ..."), on top
# of the checks in the tests themselves; with VKDPS_SYNC_VALIDATION=1 in the
# environment the layer also validates synchronization (scripts/ci_reliability.sh).
set(VKDPS_TEST_FAIL_REGEX "\\[validation (error|warning)\\]|Validation (Error|Warning)|VUID-")

# What every test process gets. gtest_discover_tests(PROPERTIES ENVIRONMENT ...)
# cannot carry it: CMake 3.25 splits a list-valued ENVIRONMENT into separate
# properties, so only the first variable arrived. The environment is set instead
# by a script ctest runs after each binary's discovered tests are added, from
# the TEST_LIST it fills; tests/test_environment_guard.cpp fails any test
# process that runs without it.
# VKDPS_CACHE_DIR: the tests run the kernel table's defaults whatever `vkdps tune` kept in the
# user's own cache (net/conv_tuning.hpp); a test of the tuning gives it a folder of its own.
set(VKDPS_TEST_ENVIRONMENT
    "VKDPS_DEVICE=${VKDPS_TEST_DEVICE};VKDPS_VALIDATION=1;VKDPS_SOURCE_DIR=${PROJECT_SOURCE_DIR};VKDPS_CACHE_DIR=${CMAKE_CURRENT_BINARY_DIR}/no_tuning_cache")

function(vkdps_add_test name)
  add_executable(${name} ${ARGN} test_environment_guard.cpp)
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR}/src ${PROJECT_SOURCE_DIR}/tests)
  target_link_libraries(${name} PRIVATE vkdps_io vkdps_recon vkdps_reference GTest::gtest GTest::gtest_main ${OpenCV_LIBS}
                                        Eigen3::Eigen nlohmann_json::nlohmann_json)
  target_compile_options(${name} PRIVATE ${VKDPS_WARNINGS})
  gtest_discover_tests(${name}
    TEST_LIST ${name}_TESTS
    PROPERTIES FAIL_REGULAR_EXPRESSION "${VKDPS_TEST_FAIL_REGEX}"
    DISCOVERY_TIMEOUT 60)
  set(script ${CMAKE_CURRENT_BINARY_DIR}/${name}_environment.cmake)
  file(GENERATE OUTPUT ${script} CONTENT
       "foreach(test \${${name}_TESTS})\n  set_tests_properties(\${test} PROPERTIES ENVIRONMENT [==[${VKDPS_TEST_ENVIRONMENT}]==])\nendforeach()\n")
  set_property(DIRECTORY APPEND PROPERTY TEST_INCLUDE_FILES ${script})
endfunction()

include(GoogleTest)
# The op tests, one file per op (its shaders), and the shaders' interfaces, in one binary.
vkdps_add_test(test_ops test_conv2d.cpp test_conv3d.cpp test_avgpool2d.cpp test_upsample_bilinear.cpp
               test_plane_sweep_warp.cpp test_depth_regression.cpp test_copy_strided.cpp test_count_nonfinite.cpp test_unpack_rgba8.cpp
               test_shader_interface.cpp test_texel_views.cpp conv_test_util.cpp gpu_test.cpp)
# The interface and workgroup-count tests bind embedded shaders directly, and a
# test shader that exercises every kind of interface the generated headers support.
vkdps_embed_shaders(vkdps_test_shaders ${CMAKE_CURRENT_BINARY_DIR}/generated
                    ${CMAKE_CURRENT_SOURCE_DIR}/shaders/interface_probe.comp)
add_dependencies(test_ops vkdps_test_shaders)
target_include_directories(test_ops PRIVATE ${VKDPS_GENERATED} ${CMAKE_CURRENT_BINARY_DIR}/generated)
add_dependencies(test_ops vkdps_shaders)
# Every shader must work at both of lavapipe's subgroup sizes: the driver matrix below also
# runs the op tests at the vector width the system driver's default run does not use (vkdps
# asks for 512-bit vectors under Mesa 22 on a CPU with AVX-512, see vk/lavapipe_settings.hpp).
file(READ /proc/cpuinfo VKDPS_CPUINFO LIMIT 65536)
if(VKDPS_CPUINFO MATCHES " avx512f")
  set(VKDPS_OTHER_VECTOR_WIDTH 256)
else()
  set(VKDPS_OTHER_VECTOR_WIDTH 512)
endif()
vkdps_add_test(test_dpsnet test_dpsnet.cpp gpu_test.cpp)
# The kernel table, the tuning cache and the tuning pass (on the default driver only).
vkdps_add_test(test_conv_tuning test_conv_tuning.cpp gpu_test.cpp)

# The driver matrix. The op tests, the network tests and a command-line smoke test of each
# method (tests/driver_smoke.sh) also run at the system driver's other vector width and on
# every lavapipe unpacked into drivers/ (scripts/install_mesa_backport.sh, which
# `scripts/install_deps.sh --test` runs: Mesa 25's) at 256 and at 512 bits, each a process
# of its own. There the conv tests run the kernels the table gives the device
# (VKDPS_TEST_CONV_KERNELS=defaults; the default run tests every candidate, and LLVM under
# Mesa 25 compiles some for minutes at 512 bits); the op tests leave out the two that run
# every product of channel layouts and residual modes (64 pipelines of the direct kernel
# alone, 2 of the 7 minutes of the op tests under Mesa 25 at 512 bits on an empty cache) and
# the counts of lavapipe's compiled variants, all of them host logic that the default run
# covers; the network tests leave out the GPUs' kernels on lavapipe.
set(VKDPS_SMOKE_SCENE ${PROJECT_SOURCE_DIR}/samples/mvs_test_00000)
function(vkdps_driver_tests driver width environment)
  set(env "${VKDPS_TEST_ENVIRONMENT};${environment};LP_NATIVE_VECTOR_WIDTH=${width};VKDPS_TEST_VECTOR_WIDTH=${width}")
  set(prefix driver_${driver}_${width})
  add_test(NAME ${prefix}_ops COMMAND test_ops
           --gtest_filter=-GpuTest.Conv2dPackedChannelLayouts:GpuTest.Conv3dPackedChannelLayouts:TexelViews.*)
  add_test(NAME ${prefix}_network COMMAND test_dpsnet --gtest_filter=-*gpu_kernels*)
  add_test(NAME ${prefix}_cli COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/driver_smoke.sh $<TARGET_FILE:vkdps>
                                  ${VKDPS_SMOKE_SCENE} ${CMAKE_CURRENT_BINARY_DIR}/random.vkdpsw
                                  ${CMAKE_CURRENT_BINARY_DIR}/${prefix}_cli)
  set_tests_properties(${prefix}_ops PROPERTIES ENVIRONMENT "${env};VKDPS_TEST_CONV_KERNELS=defaults")
  set_tests_properties(${prefix}_network ${prefix}_cli PROPERTIES ENVIRONMENT "${env}")
  set_tests_properties(${prefix}_cli PROPERTIES FIXTURES_REQUIRED random_weights)
  # One after another, so that each finds the pipelines the one before compiled in the
  # driver's shader cache (the network's and the CLI's forwards bind the same ones).
  set_tests_properties(${prefix}_network PROPERTIES DEPENDS ${prefix}_ops)
  set_tests_properties(${prefix}_cli PROPERTIES DEPENDS ${prefix}_network)
  set_tests_properties(${prefix}_ops ${prefix}_network ${prefix}_cli PROPERTIES
                       FAIL_REGULAR_EXPRESSION "${VKDPS_TEST_FAIL_REGEX}")
endfunction()
# The system's driver at its other width.
vkdps_driver_tests(system ${VKDPS_OTHER_VECTOR_WIDTH} "")
file(GLOB VKDPS_EXTRA_DRIVERS ${PROJECT_SOURCE_DIR}/drivers/*/lvp_icd.json)
foreach(icd ${VKDPS_EXTRA_DRIVERS})
  get_filename_component(folder ${icd} DIRECTORY)
  get_filename_component(driver ${folder} NAME)
  file(GLOB lib_dirs LIST_DIRECTORIES true ${folder}/root/usr/lib/*-linux-gnu)
  set(environment "VK_DRIVER_FILES=${icd};VK_ICD_FILENAMES=${icd};LD_LIBRARY_PATH=${lib_dirs}")
  foreach(width 256 512)
    vkdps_driver_tests(${driver} ${width} "${environment}")
  endforeach()
  # Mesa 23 and later at 512 bits, a width vkdps never picks there itself: LLVM takes 10-30x
  # as long over the kernels as at 256 bits, 5 of the matrix's 8.5 minutes of two cores on an
  # empty shader cache. scripts/test.sh leaves them to .ci/run (scripts/ci_reliability.sh),
  # to keep within its 15 minutes on a fresh machine.
  if(NOT driver MATCHES "^mesa-2[0-2][.]")
    set_tests_properties(driver_${driver}_512_ops driver_${driver}_512_network driver_${driver}_512_cli
                         PROPERTIES LABELS slow-compile)
  endif()
  # Mesa 25's cache key without the vector width, reproduced (tests/lavapipe_cache_widths.sh).
  add_test(NAME driver_${driver}_cache_widths
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/lavapipe_cache_widths.sh $<TARGET_FILE:test_ops>)
  set_tests_properties(driver_${driver}_cache_widths PROPERTIES ENVIRONMENT "${VKDPS_TEST_ENVIRONMENT};${environment}"
                                                               FAIL_REGULAR_EXPRESSION "${VKDPS_TEST_FAIL_REGEX}")
endforeach()
vkdps_add_test(test_weights_file test_weights_file.cpp)
vkdps_add_test(test_checkpoint test_checkpoint.cpp)
# GCC 12 reports `"literal" + std::string` as overlapping memcpy (a known false
# positive of -Wrestrict, GCC bug 105329); this file builds pickles that way.
target_compile_options(test_checkpoint PRIVATE -Wno-restrict)
vkdps_add_test(test_dpsnet_torch test_dpsnet_torch.cpp gpu_test.cpp)
vkdps_add_test(test_cost_filtering test_cost_filtering.cpp gpu_test.cpp)
vkdps_add_test(test_patchmatch test_patchmatch.cpp rendered_planes.cpp gpu_test.cpp)
vkdps_add_test(test_cli test_cli.cpp)
target_compile_definitions(test_cli PRIVATE VKDPS_CLI="$<TARGET_FILE:vkdps>")
add_dependencies(test_cli vkdps)

# The benchmark harness on a tiny configuration, so it cannot rot: it checks
# every op against the CPU reference before timing it and exits non-zero if not.
add_test(NAME bench_tiny COMMAND vkdps-bench --tiny --variants --repeats 2 --e2e-runs 2 --json ${CMAKE_CURRENT_BINARY_DIR}/bench_tiny.json)
set_tests_properties(bench_tiny PROPERTIES ENVIRONMENT "${VKDPS_TEST_ENVIRONMENT}"
                                           FAIL_REGULAR_EXPRESSION "${VKDPS_TEST_FAIL_REGEX}")

# Scale-out on a real one-node Slurm that the test starts: the documented array job and
# the fusion after it write what one run writes (docs/scale-out.md).
add_test(NAME slurm_scale_out COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/slurm_scale_out.sh $<TARGET_FILE:vkdps>
                                      ${PROJECT_SOURCE_DIR})
set_tests_properties(slurm_scale_out PROPERTIES ENVIRONMENT "${VKDPS_TEST_ENVIRONMENT}" SKIP_RETURN_CODE 77
                                                FAIL_REGULAR_EXPRESSION "${VKDPS_TEST_FAIL_REGEX}")

# Photos through COLMAP keep their size in the scene vkdps reads.
add_test(NAME colmap_sfm_keeps_size COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/colmap_sfm_keeps_size.sh ${PROJECT_SOURCE_DIR})
set_tests_properties(colmap_sfm_keeps_size PROPERTIES SKIP_RETURN_CODE 77)

# The code's shape: no function over its limit (scripts/function_lengths.py), and
# each layer sees only the layers below it, as docs/architecture.md draws them.
add_test(NAME function_lengths COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/scripts/function_lengths.py)
add_test(NAME layer_includes COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/layer_includes.sh ${PROJECT_BINARY_DIR}
                                     ${PROJECT_SOURCE_DIR} ${CMAKE_CXX_COMPILER})

# The PyTorch reference model that the parity tests trust, checked on its own:
# the warp, the conv3d, the checkpoint formats, the feature-size rule.
add_test(NAME reference_selftest COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/reference/test_reference_selftest.py)
set_tests_properties(reference_selftest PROPERTIES ENVIRONMENT "${VKDPS_TEST_ENVIRONMENT}")

# `cmake --install` + a consumer project using find_package(vkdps) and pkg-config.
add_test(NAME install_consumer COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/install_consumer.sh ${PROJECT_BINARY_DIR} ${PROJECT_SOURCE_DIR})
set_tests_properties(install_consumer PROPERTIES ENVIRONMENT "${VKDPS_TEST_ENVIRONMENT}"
                                                 FAIL_REGULAR_EXPRESSION "${VKDPS_TEST_FAIL_REGEX}")

# A random-weights file for the tests and examples that need one without PyTorch,
# made as a user makes one.
add_test(NAME make_random_weights COMMAND vkdps make-weights --random ${CMAKE_CURRENT_BINARY_DIR}/random.vkdpsw)
set_tests_properties(make_random_weights PROPERTIES FIXTURES_SETUP random_weights)

if(VKDPS_BUILD_EXAMPLES)
  # The embedding example plays the application; validation messages fail it.
  add_test(NAME example_embed COMMAND embed ${CMAKE_CURRENT_BINARY_DIR}/random.vkdpsw)
  set_tests_properties(example_embed PROPERTIES
    FIXTURES_REQUIRED random_weights
    ENVIRONMENT "${VKDPS_TEST_ENVIRONMENT}"
    FAIL_REGULAR_EXPRESSION "${VKDPS_TEST_FAIL_REGEX}")
endif()
vkdps_add_test(test_api test_api.cpp)
vkdps_add_test(test_io test_io.cpp)
vkdps_add_test(test_faults test_faults.cpp gpu_test.cpp)
# Binds an embedded shader directly (a pipeline whose compilation fails).
target_include_directories(test_faults PRIVATE ${VKDPS_GENERATED})
add_dependencies(test_faults vkdps_shaders)
# Every input under fuzz/regressions/ (found by fuzz/), rejected with vkdps::Error.
vkdps_add_test(test_fuzz_regressions test_fuzz_regressions.cpp)
# Synchronization validation sees a missing barrier, and the recorder's barriers keep it silent.
vkdps_add_test(test_sync_validation test_sync_validation.cpp)
target_include_directories(test_sync_validation PRIVATE ${VKDPS_GENERATED})
add_dependencies(test_sync_validation vkdps_shaders)
# Scene reconstruction without a device: pairs, view selection, fusion, the COLMAP workspace.
vkdps_add_test(test_recon test_recon.cpp)
# Every API entry point with its k-th host allocation failing, k = 1, 2, ...:
# vkdps::Error(OutOfMemory) or success, never another exception (this binary
# replaces the global operator new).
vkdps_add_test(test_host_allocation test_host_allocation.cpp)

# The Python module (python/), with pytest, under the validation layer.
if(TARGET vkdps_python)
  add_test(NAME python_module COMMAND ${VKDPS_PYTHON} -m pytest -q -p no:cacheprovider
                                      ${CMAKE_CURRENT_SOURCE_DIR}/python)
  set_tests_properties(python_module PROPERTIES
    ENVIRONMENT "${VKDPS_TEST_ENVIRONMENT};PYTHONPATH=${VKDPS_PYTHON_DIR};VKDPS_CLI=$<TARGET_FILE:vkdps>"
    FAIL_REGULAR_EXPRESSION "${VKDPS_TEST_FAIL_REGEX}")
endif()
