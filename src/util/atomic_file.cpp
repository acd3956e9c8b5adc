#include "util/atomic_file.hpp"

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>
#include <csignal>
#include <cstdlib>
#include <string_view>
#include <sys/stat.h>
#include <unistd.h>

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

void write_file_atomically(const std::string& path, const std::vector<uint8_t>& bytes) {
  check_output_file(path);
  // A random suffix keeps concurrent writers of the same path apart.
  const std::string temp = path + ".tmp-" + std::to_string(std::random_device{}());
  std::error_code ignored;
  {
    std::ofstream out(temp, std::ios::binary | std::ios::trunc);
    if (!out) {
      throw Error(ErrorCode::Io, path + ": cannot create " + temp + ": " + std::strerror(errno));
    }
    out.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
    out.close();
    if (!out) {
      const std::string reason = std::strerror(errno);
      std::filesystem::remove(temp, ignored);
      throw Error(ErrorCode::Io, path + ": writing " + temp + " failed: " + reason);
    }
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

std::string host_name() {
  char name[256] = {};
  if (::gethostname(name, sizeof name - 1) != 0) return "host";
  std::string text = name;
  std::replace(text.begin(), text.end(), '-', '_');  // '-' separates the fields of the folder's name
  return text;
}

// Staging folders of this host whose process is gone (a kill -9 before
// commit): "<prefix><host>-<pid>-<random>". Another host's (an output folder
// on a shared file system) are left alone: their processes cannot be asked.
void remove_abandoned_staging(const std::filesystem::path& folder, const std::string& host) {
  std::error_code error;
  for (const auto& entry : std::filesystem::directory_iterator(folder, error)) {
    const std::string name = entry.path().filename().string();
    const std::string mine = std::string(kStagingPrefix) + host + "-";
    if (name.rfind(mine, 0) != 0) continue;
    const long pid = std::strtol(name.c_str() + mine.size(), nullptr, 10);
    if (pid > 0 && ::kill(static_cast<pid_t>(pid), 0) != 0 && errno == ESRCH) {
      std::error_code ignored;
      std::filesystem::remove_all(entry.path(), ignored);
    }
  }
}

}  // namespace

StagedOutputs::StagedOutputs(const std::string& folder) : folder_(folder) {
  std::error_code error;
  std::filesystem::create_directories(folder, error);
  if (error) throw Error(ErrorCode::Io, folder + ": cannot create the folder: " + error.message());
  const std::string host = host_name();
  remove_abandoned_staging(folder, host);
  staging_ = (std::filesystem::path(folder) / (std::string(kStagingPrefix) + host + "-" + std::to_string(::getpid()) +
                                               "-" + std::to_string(std::random_device{}())))
                 .string();
  std::filesystem::create_directory(staging_, error);
  if (error) throw Error(ErrorCode::Io, staging_ + ": cannot create the staging folder: " + error.message());
}

StagedOutputs::~StagedOutputs() {
  std::error_code ignored;
  if (!committed_) std::filesystem::remove_all(staging_, ignored);
}

void StagedOutputs::commit() {
  namespace fs = std::filesystem;
  std::vector<fs::path> entries;
  std::error_code error;
  for (const auto& entry : fs::directory_iterator(staging_, error)) entries.push_back(entry.path());
  if (error) throw Error(ErrorCode::Io, staging_ + ": cannot list the staging folder: " + error.message());
  std::sort(entries.begin(), entries.end());
  for (const auto& entry : entries) {
    const std::string target = (fs::path(folder_) / entry.filename()).string();
    if (fs::is_directory(fs::symlink_status(entry, error))) {
      check_output_directory(target);
    } else {
      check_output_file(target);
    }
  }
  auto fail = [](const std::string& path, const std::error_code& code) {
    throw Error(ErrorCode::Io, path + ": cannot move the new output in: " + code.message());
  };
  for (const auto& entry : entries) {
    const fs::path target = fs::path(folder_) / entry.filename();
    if (fs::is_directory(fs::symlink_status(entry, error)) && fs::exists(fs::symlink_status(target, error))) {
      // rename() cannot replace a folder that has files: the old one goes
      // aside into the staging folder, which is removed once all is in.
      const fs::path aside = fs::path(staging_) / (".old-" + entry.filename().string());
      fs::rename(target, aside, error);
      if (error) fail(target.string(), error);
    }
    fs::rename(entry, target, error);
    if (error) fail(target.string(), error);
  }
  committed_ = true;
  fs::remove_all(staging_, error);
}

}  // namespace vkdps
