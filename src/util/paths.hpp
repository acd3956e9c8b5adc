// Whether an output would replace an input, checked before any work: folders are
// compared as the file system resolves them (symbolic links, "..") and, where they
// exist, by device and inode, which also sees through hard links and bind mounts.
#pragma once

#include <string>

namespace vkdps {

// Whether the folder `inner` is the folder `outer` or lies inside it; `inner` need not exist.
bool folder_within(const std::string& inner, const std::string& outer);

// Throws Error(InvalidArgument) naming both when the folder `output` is the folder `input`
// or lies inside it, or, with `or_containing`, holds it: its outputs could replace the
// input's files. `output_what` and `input_what` name them ("the output folder", "the scene").
void check_output_apart(const std::string& output, const std::string& output_what, const std::string& input,
                        const std::string& input_what, bool or_containing);

// Throws Error(InvalidArgument) when the file `output` is the file `input` itself (the same
// inode, through any link): writing it would replace the input.
void check_not_same_file(const std::string& output, const std::string& input, const std::string& input_what);

}  // namespace vkdps
