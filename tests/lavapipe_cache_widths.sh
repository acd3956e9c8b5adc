#!/usr/bin/env bash
# Mesa 25's lavapipe keys its on-disk shader cache without the vector width: a process at one
# width then ran code another compiled at the other width, and computed garbage (or crashed
# inside the compiled code). This runs the op tests twice over one MESA_SHADER_CACHE_DIR, on
# the driver the environment selects: at 256 bits a chain of convs in the kernel the device is
# given (which fills the cache), then at 512 bits the direct conv with a residual, which failed
# so until vkdps kept a cache folder per width (vk/lavapipe_settings.hpp).
#   tests/lavapipe_cache_widths.sh TEST_OPS
set -euo pipefail
test_ops=$1
root=$(mktemp -d)
trap 'rm -rf "$root"' EXIT
export MESA_SHADER_CACHE_DIR=$root
LP_NATIVE_VECTOR_WIDTH=256 VKDPS_TEST_VECTOR_WIDTH=256 "$test_ops" --gtest_filter=GpuTest.ChainedConvsInOneSubmission
LP_NATIVE_VECTOR_WIDTH=512 VKDPS_TEST_VECTOR_WIDTH=512 VKDPS_TEST_CONV_KERNELS=direct \
  "$test_ops" --gtest_filter=GpuTest.Conv2dBatchStridesAndResidualAliasingOutput
