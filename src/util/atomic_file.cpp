#include "util/atomic_file.hpp"

#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <random>
#include <string_view>
#include <utility>

#include "util/bounded_file.hpp"
#include "vkdps/error.hpp"

namespace vkdps {
namespace {

// stat (following links) or lstat of an output path; false when nothing is there.
bool inspect(const std::string& path, bool follow_links, struct stat* st) {
  if ((follow_links ? ::stat(path.c_str(), st) : ::lstat(path.c_str(), st)) == 0) return true;
  if (errno == ENOENT) return false;
  throw Error(ErrorCode::Io, path + ": cannot inspect the output path: " + std::strerror(errno));
}

}  // namespace

void check_output_file(const std::string& path) {
  struct stat st {};
  if (inspect(path, false, &st) && !S_ISREG(st.st_mode))
    throw Error(ErrorCode::InvalidArgument, path + ": exists and is " + file_kind(st.st_mode) +
                                                ", not a regular file; vkdps writes a new file and renames it "
                                                "over the old, which would replace it");
}

void check_output_directory(const std::string& path) {
  struct stat st {};
  if (inspect(path, true, &st) && !S_ISDIR(st.st_mode))
    throw Error(ErrorCode::InvalidArgument, path + ": exists and is " + file_kind(st.st_mode) +
                                                ", not a folder; give a new or existing folder as the output");
  // The folder, or the nearest ancestor that exists (where it will be
  // created), must be writable: a read-only mount is refused now, not after
  // the computation. access() sees EROFS even for root.
  std::filesystem::path existing = std::filesystem::absolute(path);
  while (!existing.empty() && ::access(existing.c_str(), F_OK) != 0 && existing != existing.parent_path()) {
    existing = existing.parent_path();
  }
  if (::access(existing.c_str(), W_OK | X_OK) != 0) {
    throw Error(ErrorCode::InvalidArgument,
                path + ": cannot write there (" + existing.string() + ": " + std::strerror(errno) + ")");
  }
}

namespace {

// An open file with an exclusive flock on it, released (with the descriptor) on destruction.
// flock works across PID namespaces and, on NFS, across machines, which PIDs do not.
class LockedFile {
 public:
  LockedFile() = default;
  LockedFile(const LockedFile&) = delete;
  LockedFile& operator=(const LockedFile&) = delete;
  LockedFile(LockedFile&& other) noexcept : fd_(std::exchange(other.fd_, -1)) {}
  ~LockedFile() {
    if (fd_ >= 0) ::close(fd_);
  }
  int fd() const { return fd_; }

  // Opens (creating) `path` and takes its lock, waiting for it when `wait`. The lock held
  // is `path`'s own only while `path` still names the file that was opened: a writer
  // that renamed it away between our open and our lock leaves us an inode under another
  // name, so we open again. Returns an empty LockedFile when not waiting and another
  // holds it; throws Error(Io) naming `what`.
  static LockedFile acquire(const std::string& path, bool wait, const std::string& what) {
    for (;;) {
      LockedFile file;
      file.fd_ = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
      if (file.fd_ < 0) throw Error(ErrorCode::Io, what + ": cannot create " + path + ": " + std::strerror(errno));
      while (::flock(file.fd_, LOCK_EX | (wait ? 0 : LOCK_NB)) != 0) {
        if (errno == EINTR) continue;
        if (errno == EWOULDBLOCK) return {};
        throw Error(ErrorCode::Io, what + ": cannot lock " + path + ": " + std::strerror(errno));
      }
      struct stat opened {
      }, named{};
      if (::fstat(file.fd_, &opened) == 0 && ::stat(path.c_str(), &named) == 0 && opened.st_ino == named.st_ino &&
          opened.st_dev == named.st_dev)
        return file;
    }
  }

 private:
  int fd_ = -1;
};

// The temporary of `path`, beside it: one name per target, so that a rerun takes over
// (truncates, then renames) what a killed run left; its lock keeps two writers of one
// path from writing it at once.
std::string temporary_of(const std::string& path) {
  const std::filesystem::path target(path);
  std::string name = ".";
  name.append(target.filename().string()).append(".vkdps-tmp");
  return (target.parent_path() / name).string();
}

void write_all(int fd, const std::vector<uint8_t>& bytes, const std::string& path, const std::string& temp) {
  if (::ftruncate(fd, 0) != 0)
    throw Error(ErrorCode::Io, path + ": writing " + temp + " failed: " + std::strerror(errno));
  size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t n = ::write(fd, bytes.data() + done, bytes.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) throw Error(ErrorCode::Io, path + ": writing " + temp + " failed: " + std::strerror(errno));
    done += static_cast<size_t>(n);
  }
}

}  // namespace

void write_file_atomically(const std::string& path, const std::vector<uint8_t>& bytes) {
  check_output_file(path);
  const std::string temp = temporary_of(path);
  const LockedFile file = LockedFile::acquire(temp, true, path);
  std::error_code ignored;
  try {
    write_all(file.fd(), bytes, path, temp);
  } catch (const Error&) {
    std::filesystem::remove(temp, ignored);
    throw;
  }
  std::error_code error;
  std::filesystem::rename(temp, path, error);
  if (error) {
    std::filesystem::remove(temp, ignored);
    throw Error(ErrorCode::Io, path + ": cannot rename " + temp + " to it: " + error.message());
  }
}

namespace {

constexpr std::string_view kStagingPrefix = ".vkdps-staging-";
constexpr std::string_view kStagingMadePrefix = ".vkdps-staging-new-";
// Inside a staging folder: the file its writer holds locked while it lives.
constexpr std::string_view kStagingLock = ".lock";
// Made in a staging folder as its renames begin: one left by a killed writer holds the rest
// of a set whose first files are in already, which the next writer moves in.
constexpr std::string_view kStagingCommitting = ".committing";
// A folder of the old set, moved aside into the staging folder during the renames.
constexpr std::string_view kStagingAside = ".old-";

std::string random_hex() {
  std::random_device random;
  const uint64_t value = (static_cast<uint64_t>(random()) << 32) ^ random();
  char text[17];
  std::snprintf(text, sizeof text, "%016llx", static_cast<unsigned long long>(value));
  return text;
}

// The set's entries in a staging folder, in name order: all but its lock, marker and the
// old set's folders moved aside.
std::vector<std::filesystem::path> staged_entries(const std::string& staging) {
  std::vector<std::filesystem::path> entries;
  std::error_code error;
  for (const auto& entry : std::filesystem::directory_iterator(staging, error)) {
    const std::string name = entry.path().filename().string();
    if (name != kStagingLock && name != kStagingCommitting && name.rfind(kStagingAside, 0) != 0)
      entries.push_back(entry.path());
  }
  if (error) throw Error(ErrorCode::Io, staging + ": cannot list the staging folder: " + error.message());
  std::sort(entries.begin(), entries.end());
  return entries;
}

// Renames each entry into `folder`: a folder of the old set first goes aside into the
// staging folder (rename() cannot replace a folder that has files).
void move_entries_in(const std::vector<std::filesystem::path>& entries, const std::string& staging,
                     const std::string& folder) {
  namespace fs = std::filesystem;
  std::error_code error;
  auto fail = [](const std::string& path, const std::error_code& code) {
    throw Error(ErrorCode::Io, path + ": cannot move the new output in: " + code.message());
  };
  for (const auto& entry : entries) {
    const fs::path target = fs::path(folder) / entry.filename();
    if (fs::is_directory(fs::symlink_status(entry, error)) && fs::exists(fs::symlink_status(target, error))) {
      const fs::path aside = fs::path(staging) / (std::string(kStagingAside) + entry.filename().string());
      fs::rename(target, aside, error);
      if (error) fail(target.string(), error);
    }
    fs::rename(entry, target, error);
    if (error) fail(target.string(), error);
  }
}

// Staging folders whose writer is gone (a kill -9 before commit), found by taking their
// lock: one held is a live writer's, in whatever process, PID namespace or (on a shared
// file system) machine; that holds for one still being made (".vkdps-staging-new-", killed
// before its rename) too. A folder without its lock file is being created, or is not ours.
void remove_abandoned_staging(const std::filesystem::path& folder) {
  std::error_code error;
  for (const auto& entry : std::filesystem::directory_iterator(folder, error)) {
    const std::string name = entry.path().filename().string();
    if (name.rfind(kStagingPrefix, 0) != 0) continue;
    const std::string lock = (entry.path() / kStagingLock).string();
    if (::access(lock.c_str(), F_OK) != 0) continue;
    try {
      const LockedFile held = LockedFile::acquire(lock, false, entry.path().string());
      if (held.fd() < 0) continue;
      // Killed among its renames: the folder holds old and new files, so the rest go in.
      if (::access((entry.path() / kStagingCommitting).c_str(), F_OK) == 0)
        move_entries_in(staged_entries(entry.path().string()), entry.path().string(), folder.string());
      std::error_code ignored;
      std::filesystem::remove_all(entry.path(), ignored);
    } catch (const Error&) {
      // A lock this file system cannot take: the folder is left, as its writer cannot be asked.
    }
  }
}

}  // namespace

struct StagedOutputs::Lock {
  LockedFile file;
};

StagedOutputs::StagedOutputs(const std::string& folder) : folder_(folder) {
  namespace fs = std::filesystem;
  std::error_code error;
  fs::create_directories(folder, error);
  if (error) throw Error(ErrorCode::Io, folder + ": cannot create the folder: " + error.message());
  remove_abandoned_staging(folder);
  // Made under another prefix and renamed once locked, so that no other writer sees it unlocked.
  const std::string name = random_hex();
  const std::string made = (fs::path(folder) / (std::string(kStagingMadePrefix) + name)).string();
  fs::create_directory(made, error);
  if (error) throw Error(ErrorCode::Io, made + ": cannot create the staging folder: " + error.message());
  lock_ = std::make_unique<Lock>(Lock{LockedFile::acquire((fs::path(made) / kStagingLock).string(), true, made)});
  staging_ = (fs::path(folder) / (std::string(kStagingPrefix) + name)).string();
  fs::rename(made, staging_, error);
  if (error) {
    fs::remove_all(made, error);
    throw Error(ErrorCode::Io, staging_ + ": cannot create the staging folder: " + error.message());
  }
}

StagedOutputs::~StagedOutputs() {
  std::error_code ignored;
  if (!committed_) std::filesystem::remove_all(staging_, ignored);
}

void StagedOutputs::commit() {
  namespace fs = std::filesystem;
  const std::vector<fs::path> entries = staged_entries(staging_);
  std::error_code error;
  for (const auto& entry : entries) {
    const std::string target = (fs::path(folder_) / entry.filename()).string();
    if (fs::is_directory(fs::symlink_status(entry, error))) {
      check_output_directory(target);
    } else {
      check_output_file(target);
    }
  }
  write_file_atomically((fs::path(staging_) / kStagingCommitting).string(), {});
  move_entries_in(entries, staging_, folder_);
  committed_ = true;
  fs::remove_all(staging_, error);
}

}  // namespace vkdps
