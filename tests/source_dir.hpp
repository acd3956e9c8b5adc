// The source tree the tests read samples, scripts and fixtures from. It comes
// from VKDPS_SOURCE_DIR, which ctest sets (tests/CMakeLists.txt) and
// tests/test_environment_guard.cpp requires, so no path is compiled into a
// test binary.
#pragma once

#include <cstdlib>
#include <filesystem>
#include <stdexcept>

namespace vkdps {

inline std::filesystem::path source_dir() {
  const char* dir = std::getenv("VKDPS_SOURCE_DIR");
  if (dir == nullptr || *dir == '\0') throw std::runtime_error("VKDPS_SOURCE_DIR is not set; run the tests with ctest");
  return dir;
}

}  // namespace vkdps
