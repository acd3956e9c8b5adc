// Whole-file writes that never leave a half-written file behind: an
// interrupted run leaves either the old file or the complete new one.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace vkdps {

// Writes `bytes` to a temporary file in the directory of `path`, then renames
// it over `path` (rename is atomic within one file system, which is why the
// temporary lives next to the target). The temporary is removed on failure.
// No fsync: this guards against interrupted runs, not against power loss.
// Throws vkdps::Error(Io, "<path>: ...") when anything fails.
void write_file_atomically(const std::string& path, const std::vector<uint8_t>& bytes);

}  // namespace vkdps
