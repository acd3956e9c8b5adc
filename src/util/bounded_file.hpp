// Whole-file reads with a size cap checked before anything is allocated, so a
// bogus path (a device, a huge file) cannot exhaust memory.
#pragma once

#include <cstdint>
#include <string>
#include <sys/types.h>
#include <vector>

namespace vkdps {

// "a regular file", "a FIFO", "a symbolic link", ... for a stat mode.
const char* file_kind(mode_t mode);

// The size of the regular file at `path` (a symbolic link is followed). Throws
// vkdps::Error(InvalidInput, "<path>: ...") when there is none ("cannot open:
// no such file", "is a FIFO, not a regular file") or its size cannot be
// determined. Checked before opening, so a FIFO is never opened (which would
// block until something writes to it).
uint64_t regular_file_size(const std::string& path);

// The bytes of the regular file at `path`. Throws vkdps::Error(InvalidInput,
// "<path>: ...") as regular_file_size() does, when it cannot be read, or when
// it has more than `max_bytes` bytes; `what` names the kind of file in that
// message ("a weights file").
std::vector<uint8_t> read_file_bounded(const std::string& path, uint64_t max_bytes, const std::string& what);

}  // namespace vkdps
