// Linked into every test binary: a process that ctest starts without the test
// environment (tests/CMakeLists.txt) fails before any test runs. Without it the
// library and the CLI would run with the validation layer off and on whatever
// device the machine prefers, so a validation message could not fail a test.
#include <gtest/gtest.h>

#include <cstdio>
#include <cstdlib>
#include <string>

namespace {

void refuse(const std::string& why) {
  std::fprintf(stderr, "test environment guard: %s; run the tests through ctest (tests/CMakeLists.txt sets it)\n",
               why.c_str());
  // Not a gtest failure: a fatal failure in an environment's SetUp() skips the
  // tests, and ctest reports "[  SKIPPED ]" as a skip, not a failure.
  std::exit(1);
}

class TestEnvironmentGuard : public ::testing::Environment {
 public:
  void SetUp() override {
    for (const char* name : {"VKDPS_DEVICE", "VKDPS_SOURCE_DIR"}) {
      const char* value = std::getenv(name);
      if (value == nullptr || *value == '\0') refuse(std::string(name) + " is not set");
    }
    const char* validation = std::getenv("VKDPS_VALIDATION");
    if (validation == nullptr || std::string(validation) != "1")
      refuse("VKDPS_VALIDATION=1 is not set, so Vulkan would run without the Khronos validation layer");
  }
};

[[maybe_unused]] const ::testing::Environment* const kGuard =
    ::testing::AddGlobalTestEnvironment(new TestEnvironmentGuard);

}  // namespace
