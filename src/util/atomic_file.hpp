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
// Throws vkdps::Error(Io, "<path>: ...") when anything fails, and check_output_file's
// error when `path` is something other than a regular file.
void write_file_atomically(const std::string& path, const std::vector<uint8_t>& bytes);

// An output file may be new or a regular file, which the rename replaces. Anything else
// that exists at `path` (a symbolic link, a device, a FIFO, a socket, a directory) would be
// replaced by a regular file, so it is refused: Error(InvalidArgument, "<path>: exists and
// is a ..., not a regular file ...").
void check_output_file(const std::string& path);

// An output folder may be new or a directory (or a symbolic link to one); anything else is
// refused with Error(InvalidArgument), before any work is done.
void check_output_directory(const std::string& path);

}  // namespace vkdps
