// Test tool: writes a DPSNet weights file with random values (random_weights.hpp)
// for tests and examples that need one without PyTorch.
#include <cstdio>

#include "random_weights.hpp"

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: make_random_weights OUT.vkdpsw\n");
    return 2;
  }
  vkdps::WeightsFile::save(argv[1], vkdps::WeightsHeader{}, vkdps::testing::random_dpsnet_weights(11).tensors(), false);
  return 0;
}
