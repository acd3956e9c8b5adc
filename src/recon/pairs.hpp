// Which source views each reference view is matched against, and the
// MVSNet pair.txt format that carries the choice between programs:
//
//   N                         number of entries
//   REF                       a view index (0-based, scene order)
//   K SRC0 SCORE0 SRC1 ...    K neighbours, best first, with their scores
//   ... (N times REF + neighbour line)
//
// MVSNet names views by the integer of their file name; vkdps by their index
// in the scene's order (file name order for DeMoN folders, images.txt order
// for COLMAP models), which is what `vkdps reconstruct` prints next to the names.
#pragma once

#include <cstddef>
#include <string>
#include <vector>

namespace vkdps::recon {

struct Neighbour {
  size_t view = 0;
  double score = 0;
};

struct PairEntry {
  size_t reference = 0;
  std::vector<Neighbour> neighbours;  // best first
};

using PairList = std::vector<PairEntry>;

// The file's text for `pairs` (scores printed with 6 significant digits).
std::string format_pairs(const PairList& pairs);

// Reads a pair.txt for a scene of `view_count` views. Throws
// vkdps::Error(InvalidInput, "<path>:<line>: ...") for anything malformed: a
// missing or non-integer field, an index outside the scene, a view that is its
// own neighbour, a neighbour or a reference listed twice, a non-finite score,
// fewer or more entries than announced; and, by its size before anything is
// read, a file larger than a scene of `view_count` views needs (every other
// view a neighbour of each, a few bytes a number).
PairList read_pairs(const std::string& path, size_t view_count);

// Writes the file atomically (util/atomic_file.hpp).
void write_pairs(const std::string& path, const PairList& pairs);

}  // namespace vkdps::recon
