// Whole-file writes that never leave a half-written file behind: an
// interrupted run leaves either the old file or the complete new one.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace vkdps {

// Writes `bytes` to a temporary file in the directory of `path` (".NAME.vkdps-tmp",
// locked while written), then renames it over `path` (rename is atomic within one file
// system, which is why the temporary lives next to the target). The temporary is removed
// on failure, and one that a killed run left is taken over by the next write of `path`;
// two writers of one path take turns.
// No fsync: this guards against interrupted runs, not against power loss.
// Throws vkdps::Error(Io, "<path>: ...") when anything fails, and check_output_file's
// error when `path` is something other than a regular file.
void write_file_atomically(const std::string& path, const std::vector<uint8_t>& bytes);

// An output file may be new or a regular file, which the rename replaces. Anything else
// that exists at `path` (a symbolic link, a device, a FIFO, a socket, a directory) would be
// replaced by a regular file, so it is refused: Error(InvalidArgument, "<path>: exists and
// is a ..., not a regular file ...").
void check_output_file(const std::string& path);

// A set of output files and folders that replaces the previous set in
// `folder` only once every file of it is written: they are written into a
// staging folder inside `folder` (the same file system, so moving them in is
// a rename each), and commit() moves them in, in name order (a folder of the
// old set is renamed aside, the new one renamed in, the old one removed). Until then nothing in `folder` has
// changed, and a set never committed (an exception, a full disk) is removed
// by the destructor. A kill -9 before commit() leaves the old set and the
// staging folder (".vkdps-staging-RANDOM", whose ".lock" its writer holds with
// flock while it lives), which the next StagedOutputs in `folder` removes once
// nobody holds that lock: a live writer's is kept whatever its process, PID
// namespace or machine. A kill during the renames themselves (a millisecond)
// leaves a mix of old and new files and the staging folder marked as
// committing, whose rest the next StagedOutputs in `folder` moves in first.
class StagedOutputs {
 public:
  // Creates `folder` if needed and the staging folder in it. Throws Error(Io).
  explicit StagedOutputs(const std::string& folder);
  ~StagedOutputs();
  StagedOutputs(const StagedOutputs&) = delete;
  StagedOutputs& operator=(const StagedOutputs&) = delete;

  // The folder to write the set into.
  const std::string& staging() const { return staging_; }
  // Moves every entry of the staging folder into `folder`, files checked with
  // check_output_file and folders with check_output_directory first, then
  // removes the staging folder. Throws Error(Io) or the checks' errors.
  void commit();

 private:
  struct Lock;
  std::string folder_, staging_;
  std::unique_ptr<Lock> lock_;  // the staging folder's, held until destruction
  bool committed_ = false;
};

// An output folder may be new or a directory (or a symbolic link to one); anything else is
// refused with Error(InvalidArgument), before any work is done.
void check_output_directory(const std::string& path);

}  // namespace vkdps
