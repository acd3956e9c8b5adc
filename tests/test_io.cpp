// Tests for the host-side I/O library: scene loading, images, depth and point
// cloud files, and the evaluation metrics. No GPU involved.
#include <gtest/gtest.h>
#include <stdlib.h>
#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
#include <limits>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <optional>
#include <random>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include "util/atomic_file.hpp"
#include "util/text_file.hpp"
#include "vkdps/io/depth_io.hpp"
#include "vkdps/io/image.hpp"
#include "io/metrics.hpp"
#include "io/npy.hpp"
#include "vkdps/io/scene.hpp"
#include "net/dpsnet_input.hpp"
#include "source_dir.hpp"
#include "vkdps/error.hpp"

namespace vkdps::io {
namespace {

namespace fs = std::filesystem;

constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();
constexpr float kInf = std::numeric_limits<float>::infinity();

// --- Helpers -----------------------------------------------------------------

fs::path sample(const std::string& name) { return source_dir() / "samples" / name; }

class TempDir {
 public:
  TempDir() {
    std::string pattern = (fs::temp_directory_path() / "vkdps_test_io_XXXXXX").string();
    if (!mkdtemp(pattern.data())) throw std::runtime_error("mkdtemp failed");
    path_ = pattern;
  }
  ~TempDir() {
    std::error_code ignored;
    fs::remove_all(path_, ignored);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;

  std::string file(const std::string& name) const { return (path_ / name).string(); }
  const fs::path& path() const { return path_; }

 private:
  fs::path path_;
};

void write_text(const fs::path& path, const std::string& text) {
  fs::create_directories(path.parent_path());
  std::ofstream(path, std::ios::binary) << text;
}

void write_bytes(const fs::path& path, const std::vector<uint8_t>& bytes) {
  std::ofstream(path, std::ios::binary)
      .write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
}

std::vector<uint8_t> read_bytes(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  return std::vector<uint8_t>(std::istreambuf_iterator<char>(in), {});
}

void write_tiny_image(const fs::path& path) {
  fs::create_directories(path.parent_path());
  ASSERT_TRUE(cv::imwrite(path.string(), cv::Mat(4, 6, CV_8UC3, cv::Scalar(10, 20, 30))));
}

struct Failure {
  ErrorCode code;
  std::string message;
};

std::optional<Failure> failure_of(const std::function<void()>& action) {
  try {
    action();
  } catch (const Error& error) {
    return Failure{error.code(), error.what()};
  }
  return std::nullopt;
}

// Runs `statement`, expects a vkdps::Error with `code` whose message contains
// every further argument.
#define EXPECT_VKDPS_ERROR(statement, expected_code, ...)                   \
  do {                                                                      \
    const auto failure = failure_of([&] { statement; });                    \
    ASSERT_TRUE(failure.has_value()) << #statement " did not throw";        \
    EXPECT_EQ(failure->code, expected_code) << failure->message;            \
    for (const std::string& part : std::vector<std::string>{__VA_ARGS__}) { \
      EXPECT_NE(failure->message.find(part), std::string::npos)             \
          << "'" << part << "' is missing from: " << failure->message;      \
    }                                                                       \
  } while (0)

const std::string kIdentityPose = "1 0 0 0 0 1 0 0 0 0 1 0\n";
const std::string kCam = "500 0 3.2e+02\n0 5.0e2 240\n0 0 1\n";

// A DeMoN folder with `images` small PNGs named 0000.png, 0001.png, ...
fs::path make_demon_scene(const TempDir& dir, int images, const std::string& cam, const std::string& poses) {
  const fs::path root = dir.path() / "demon";
  for (int i = 0; i < images; ++i) {
    char name[16];
    std::snprintf(name, sizeof name, "%04d.png", i);
    write_tiny_image(root / name);
  }
  write_text(root / "cam.txt", cam);
  write_text(root / "poses.txt", poses);
  return root;
}

const std::string kColmapImages =
    "# Image list with two lines of data per image:\n"
    "1 1 0 0 0 0.5 0 0 1 a.png\n"
    "\n"
    "2 0.7071067811865476 0 0.7071067811865476 0 0 1 2 1 b.png\n"
    "10.5 20.5 -1 11 12 3\n";

fs::path make_colmap_scene(const TempDir& dir, const std::string& cameras, const std::string& images,
                           const std::vector<std::string>& names = {"a.png", "b.png"}) {
  const fs::path root = dir.path() / "colmap";
  for (const std::string& name : names) write_tiny_image(root / "images" / name);
  write_text(root / "sparse" / "cameras.txt", cameras);
  write_text(root / "sparse" / "images.txt", images);
  return root;
}

// R for a Hamilton unit quaternion (w, x, y, z), written out independently of
// the loader's use of Eigen.
std::array<double, 9> quaternion_to_rotation(double w, double x, double y, double z) {
  const double n = std::sqrt(w * w + x * x + y * y + z * z);
  w /= n, x /= n, y /= n, z /= n;
  return {1 - 2 * (y * y + z * z), 2 * (x * y - w * z),     2 * (x * z + w * y),
          2 * (x * y + w * z),     1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
          2 * (x * z - w * y),     2 * (y * z + w * x),     1 - 2 * (x * x + y * y)};
}

bool same_values(const std::vector<float>& a, const std::vector<float>& b) {
  if (a.size() != b.size()) return false;
  for (size_t i = 0; i < a.size(); ++i) {
    if (std::isnan(a[i]) ? !std::isnan(b[i]) : std::bit_cast<uint32_t>(a[i]) != std::bit_cast<uint32_t>(b[i])) {
      return false;
    }
  }
  return true;
}

// A depth map with ordinary values and the invalid kinds (0, NaN, infinity).
DepthMap test_depth(int width = 7, int height = 5) {
  DepthMap depth{width, height, std::vector<float>(size_t(width) * height)};
  for (int y = 0; y < height; ++y) {
    for (int x = 0; x < width; ++x) depth.values[size_t(y) * width + x] = 0.5f + 0.37f * x + 1.13f * y;
  }
  depth.values[1] = 0;
  depth.values[size_t(width) + 2] = kNaN;
  depth.values[size_t(width) * 2 + 3] = kInf;
  return depth;
}

// --- write_file_atomically ---------------------------------------------------

// A text file that ends before the size it had when opened (a read error reads as an early
// end, as does a file cut short meanwhile) is an error, not a shorter file.
TEST(TextFileReader, AnEarlyEndIsAnErrorNotFewerLines) {
  TempDir dir;
  const std::string path = dir.file("points3D.txt");
  { std::ofstream(path) << std::string(4000, 'x') << "\n" << std::string(4000, 'y') << "\n"; }
  TextFile whole(path, {10000, 1 << 20}, "a test file");
  std::string line;
  size_t lines = 0;
  while (whole.next(line)) ++lines;
  EXPECT_EQ(lines, 2u);
  TextFile cut(path, {10000, 1 << 20}, "a test file");
  fs::resize_file(path, 1000);
  EXPECT_VKDPS_ERROR(while (cut.next(line)){}, ErrorCode::Io, path, "reading failed after 1000 of its 8002 bytes");
}

TEST(AtomicFile, WritesReplacesAndLeavesNoTemporary) {
  TempDir dir;
  const std::string path = dir.file("out.bin");
  write_file_atomically(path, {1, 2, 3});
  write_file_atomically(path, {4, 5});
  EXPECT_EQ(read_bytes(path), (std::vector<uint8_t>{4, 5}));
  EXPECT_EQ(std::distance(fs::directory_iterator(dir.path()), fs::directory_iterator()), 1);

  EXPECT_VKDPS_ERROR(write_file_atomically(dir.file("missing/out.bin"), {1}), ErrorCode::Io,
                     dir.file("missing/out.bin"));
  EXPECT_EQ(std::distance(fs::directory_iterator(dir.path()), fs::directory_iterator()), 1);
}

// Forks a process that holds an flock on `path` until it is killed; returns once it does.
pid_t hold_lock_until_killed(const std::string& path) {
  int ready[2];
  EXPECT_EQ(::pipe(ready), 0);
  const pid_t child = ::fork();
  if (child == 0) {
    const int fd = ::open(path.c_str(), O_RDWR | O_CREAT, 0644);
    if (fd < 0 || ::flock(fd, LOCK_EX) != 0) ::_exit(1);
    [[maybe_unused]] const ssize_t written = ::write(ready[1], "x", 1);
    for (;;) ::pause();
  }
  char byte = 0;
  EXPECT_EQ(::read(ready[0], &byte, 1), 1);
  ::close(ready[0]);
  ::close(ready[1]);
  return child;
}

// The temporary a killed writer left is taken over by the next write of the path; a live
// writer of the same path (its temporary locked) is waited for, not written over.
TEST(AtomicFile, TakesOverAKilledWritersTemporaryAndWaitsForALiveOne) {
  TempDir dir;
  const std::string path = dir.file("out.bin"), temp = dir.file(".out.bin.vkdps-tmp");
  { std::ofstream(temp) << "left by a kill -9"; }
  write_file_atomically(path, {1});
  EXPECT_EQ(read_bytes(path), (std::vector<uint8_t>{1}));
  EXPECT_EQ(std::distance(fs::directory_iterator(dir.path()), fs::directory_iterator()), 1) << "no temporary left";

  int ready[2];
  ASSERT_EQ(::pipe(ready), 0);
  const pid_t other = ::fork();
  if (other == 0) {  // another writer of the same path, slow between its lock and its rename
    const int fd = ::open(temp.c_str(), O_RDWR | O_CREAT, 0644);
    if (fd < 0 || ::flock(fd, LOCK_EX) != 0) ::_exit(1);
    [[maybe_unused]] const ssize_t signalled = ::write(ready[1], "x", 1);
    ::usleep(300 * 1000);
    [[maybe_unused]] const ssize_t written = ::write(fd, "\7", 1);
    ::_exit(::rename(temp.c_str(), path.c_str()) == 0 ? 0 : 1);
  }
  char byte = 0;
  ASSERT_EQ(::read(ready[0], &byte, 1), 1);
  write_file_atomically(path, {2});  // after the other's rename, whose inode it must not reuse
  int status = 0;
  ::waitpid(other, &status, 0);
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0);
  EXPECT_EQ(read_bytes(path), (std::vector<uint8_t>{2}));
  EXPECT_EQ(std::distance(fs::directory_iterator(dir.path()), fs::directory_iterator()), 1) << "no temporary left";
  ::close(ready[0]);
  ::close(ready[1]);
}

// A staged set replaces the old files and folders only when committed; one
// never committed leaves the folder as it was, with nothing staged left over.
TEST(StagedOutputs, ReplacesTheOldSetOnlyWhenCommitted) {
  TempDir dir;
  const std::string out = dir.file("out");
  auto write_set = [&](uint8_t value, bool commit) {
    StagedOutputs staged(out);
    write_file_atomically(staged.staging() + "/fused.ply", {value});
    fs::create_directories(staged.staging() + "/masks");
    write_file_atomically(staged.staging() + "/masks/a.png", {value});
    if (commit) staged.commit();
  };
  write_set(1, true);
  write_file_atomically(out + "/masks/stale.png", {9});  // of the old set only
  write_set(2, false);
  EXPECT_EQ(read_bytes(out + "/fused.ply"), (std::vector<uint8_t>{1}));
  EXPECT_EQ(read_bytes(out + "/masks/a.png"), (std::vector<uint8_t>{1}));
  EXPECT_EQ(std::distance(fs::directory_iterator(out), fs::directory_iterator()), 2) << "nothing staged is left";
  write_set(3, true);
  EXPECT_EQ(read_bytes(out + "/fused.ply"), (std::vector<uint8_t>{3}));
  EXPECT_EQ(read_bytes(out + "/masks/a.png"), (std::vector<uint8_t>{3}));
  EXPECT_FALSE(fs::exists(out + "/masks/stale.png")) << "the folder is replaced, not merged";
  EXPECT_EQ(std::distance(fs::directory_iterator(out), fs::directory_iterator()), 2);
  // A staging folder whose writer is gone (nobody holds its lock) is removed by the next
  // set; one whose lock is held, by a live writer in whatever PID namespace, is left.
  const std::string abandoned = out + "/.vkdps-staging-00000000000000a1";
  const std::string live = out + "/.vkdps-staging-00000000000000a2";
  fs::create_directories(abandoned);
  fs::create_directories(live);
  write_file_atomically(abandoned + "/.lock", {});
  const pid_t writer = hold_lock_until_killed(live + "/.lock");
  write_set(5, true);
  EXPECT_FALSE(fs::exists(abandoned));
  EXPECT_TRUE(fs::exists(live));
  ::kill(writer, SIGKILL);
  ::waitpid(writer, nullptr, 0);
  write_set(5, true);
  EXPECT_FALSE(fs::exists(live)) << "its writer is gone";
  // A writer killed among its renames (fused.ply of its set 6 moved in, masks/ not yet):
  // the next set moves the rest of that one in before it starts.
  const std::string half = out + "/.vkdps-staging-00000000000000a3";
  fs::create_directories(half + "/masks");
  write_file_atomically(half + "/.lock", {});
  write_file_atomically(half + "/.committing", {});
  write_file_atomically(half + "/masks/a.png", {6});
  write_file_atomically(out + "/fused.ply", {6});
  { StagedOutputs next(out); }
  EXPECT_EQ(read_bytes(out + "/masks/a.png"), (std::vector<uint8_t>{6})) << "the killed set completed";
  EXPECT_EQ(read_bytes(out + "/fused.ply"), (std::vector<uint8_t>{6}));
  EXPECT_FALSE(fs::exists(half));
  // A folder where the set has a file is refused, and nothing moves.
  fs::remove(out + "/fused.ply");
  fs::create_directories(out + "/fused.ply");
  EXPECT_VKDPS_ERROR(write_set(4, true), ErrorCode::InvalidArgument, "is a directory");
  EXPECT_EQ(read_bytes(out + "/masks/a.png"), (std::vector<uint8_t>{6}));
}

// A FIFO, a symbolic link or a folder at the path would be replaced by the rename: refused,
// and left as it was (the link's target too), with no temporary left behind.
TEST(AtomicFile, NeverReplacesWhatIsNotARegularFile) {
  TempDir dir;
  const std::string fifo = dir.file("fifo"), link = dir.file("link"), target = dir.file("target");
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  write_file_atomically(target, {7});
  fs::create_symlink(target, link);
  EXPECT_VKDPS_ERROR(write_file_atomically(fifo, {1}), ErrorCode::InvalidArgument, "is a FIFO");
  EXPECT_VKDPS_ERROR(write_file_atomically(link, {1}), ErrorCode::InvalidArgument, "is a symbolic link");
  EXPECT_VKDPS_ERROR(write_file_atomically(dir.path().string(), {1}), ErrorCode::InvalidArgument, "is a directory");
  EXPECT_TRUE(fs::is_fifo(fs::symlink_status(fifo)));
  EXPECT_TRUE(fs::is_symlink(fs::symlink_status(link)));
  EXPECT_EQ(read_bytes(target), (std::vector<uint8_t>{7}));
  EXPECT_EQ(std::distance(fs::directory_iterator(dir.path()), fs::directory_iterator()), 3);
  EXPECT_VKDPS_ERROR(check_output_directory(target), ErrorCode::InvalidArgument, "is a regular file, not a folder");
  check_output_directory(dir.path().string());
  check_output_directory(dir.file("new"));
}

// --- Scenes ------------------------------------------------------------------

TEST(Scene, LoadsTheDemonSample) {
  const Scene scene = load_scene(sample("mvs_test_00000").string());
  EXPECT_EQ(scene.format, "demon");
  ASSERT_EQ(scene.views.size(), 2u);
  EXPECT_EQ(scene.views[0].name, "0000.jpg");
  EXPECT_EQ(scene.views[1].name, "0001.jpg");
  EXPECT_TRUE(fs::is_regular_file(scene.views[1].image_path));
  const std::array<double, 9> K = {570.3422, 0, 320, 0, 570.3422, 240, 0, 0, 1};
  for (const SceneView& view : scene.views) {
    for (int i = 0; i < 9; ++i) EXPECT_DOUBLE_EQ(view.K[i], K[i]) << i;
    EXPECT_EQ(view.width, 640);  // the image's own size, from its header
    EXPECT_EQ(view.height, 480);
  }
  EXPECT_DOUBLE_EQ(scene.views[0].pose[0], -5.697859e-01);
  EXPECT_DOUBLE_EQ(scene.views[0].pose[3], -5.118300e-01);
  EXPECT_DOUBLE_EQ(scene.views[1].pose[7], -1.818720e+00);
  EXPECT_DOUBLE_EQ(scene.views[1].pose[11], 2.868310e+00);

  const ViewSelection selection = select_views(scene, "", {});
  EXPECT_EQ(selection.reference, 0u);
  EXPECT_EQ(selection.sources, (std::vector<size_t>{1}));
}

TEST(Scene, LoadsTheColmapSample) {
  const Scene scene = load_scene(sample("hololens_00142").string());
  EXPECT_EQ(scene.format, "colmap");
  ASSERT_EQ(scene.views.size(), 3u);
  // images.txt order, not file name order: the reference comes first.
  EXPECT_EQ(scene.views[0].name, "00142.png");
  EXPECT_EQ(scene.views[1].name, "00140.png");
  EXPECT_EQ(scene.views[2].name, "00138.png");
  for (const SceneView& view : scene.views) {
    EXPECT_EQ(view.width, 540);
    EXPECT_EQ(view.height, 360);
    // COLMAP's principal point moves by half a pixel to the pixel-centre convention.
    const double cx = 269.502897 - 0.5, cy = 169.194112 - 0.5;
    const std::array<double, 9> K = {495.567757, 0, cx, 0, 495.481963, cy, 0, 0, 1};
    for (int i = 0; i < 9; ++i) EXPECT_DOUBLE_EQ(view.K[i], K[i]) << i;
  }
  // IMAGE_ID 2 in images.txt: QW QX QY QZ, then TX TY TZ.
  const auto R = quaternion_to_rotation(0.045424839, -0.236438027, 0.129969894, -0.961842747);
  const std::array<double, 3> t = {-3.094596816, -0.409172224, 1.624284754};
  const auto& pose = scene.views[1].pose;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) EXPECT_NEAR(pose[4 * r + c], R[3 * r + c], 1e-12) << r << c;
    EXPECT_DOUBLE_EQ(pose[4 * r + 3], t[r]);
  }
  const ViewSelection selection = select_views(scene, "", {});
  EXPECT_EQ(selection.reference, 0u);
  EXPECT_EQ(selection.sources, (std::vector<size_t>{1, 2}));

  // The images match their camera, and a wrong size is caught.
  for (const SceneView& view : scene.views) {
    const RgbImage image = read_image(view.image_path);
    EXPECT_NO_THROW(check_image_size(view, image.width, image.height));
  }
  EXPECT_VKDPS_ERROR(check_image_size(scene.views[0], 640, 480), ErrorCode::InvalidInput, "640x480", "540x360",
                     "00142.png");
}

TEST(Scene, SelectsViewsByName) {
  const Scene scene = load_scene(sample("hololens_00142").string());
  ViewSelection selection = select_views(scene, "00140.png", {});
  EXPECT_EQ(selection.reference, 1u);
  EXPECT_EQ(selection.sources, (std::vector<size_t>{0, 2}));
  selection = select_views(scene, "00138.png", {"00142.png"});
  EXPECT_EQ(selection.reference, 2u);
  EXPECT_EQ(selection.sources, (std::vector<size_t>{0}));

  EXPECT_VKDPS_ERROR(select_views(scene, "nope.png", {}), ErrorCode::InvalidArgument, "nope.png",
                     "00142.png, 00140.png, 00138.png");
  EXPECT_VKDPS_ERROR(select_views(scene, "", {"00140.png", "x.png"}), ErrorCode::InvalidArgument, "x.png", "00138.png");
  EXPECT_VKDPS_ERROR(select_views(scene, "00140.png", {"00140.png"}), ErrorCode::InvalidArgument, "its own source");
  EXPECT_VKDPS_ERROR(select_views(scene, "", {"00140.png", "00140.png"}), ErrorCode::InvalidArgument, "twice");
}

TEST(Scene, OneImageIsNotEnough) {
  TempDir dir;
  const fs::path root = make_demon_scene(dir, 1, kCam, kIdentityPose);
  const Scene scene = load_scene(root.string());
  ASSERT_EQ(scene.views.size(), 1u);
  EXPECT_VKDPS_ERROR(select_views(scene, "", {}), ErrorCode::InvalidInput,
                     "scene " + root.string() + " has only one image; DPSNet needs at least one source view");
}

TEST(Scene, DemonFolderDetails) {
  TempDir dir;
  const fs::path root = dir.path() / "mixed";
  write_tiny_image(root / "b.PNG");
  write_tiny_image(root / "a.jpg");
  write_tiny_image(root / "c.JPEG");
  write_text(root / "notes.txt", "not an image");
  write_tiny_image(root / "sub" / "d.png");  // not in the folder itself
  write_text(root / "cam.txt", "# K\r\n500 0 320\r\n0 500 240  # row 2\r\n0 0 1\r\n\r\n");
  write_text(root / "poses.txt", kIdentityPose + "\n" + kIdentityPose + "+1 0 0 0 0 1 0 0 0 0 1 -2.5e-3\n\n\n");
  const Scene scene = load_scene(root.string());
  ASSERT_EQ(scene.views.size(), 3u);
  EXPECT_EQ(scene.views[0].name, "a.jpg");
  EXPECT_EQ(scene.views[1].name, "b.PNG");
  EXPECT_EQ(scene.views[2].name, "c.JPEG");
  EXPECT_DOUBLE_EQ(scene.views[2].pose[11], -2.5e-3);
  EXPECT_DOUBLE_EQ(scene.views[0].K[5], 240);
}

TEST(Scene, DemonErrorsNameFileAndLine) {
  TempDir dir;
  const std::string poses2 = kIdentityPose + kIdentityPose;
  {
    const fs::path root = make_demon_scene(dir, 2, kCam, poses2);
    fs::remove(root / "cam.txt");
    EXPECT_VKDPS_ERROR(load_scene(root.string()), ErrorCode::InvalidInput, "no cam.txt");
  }
  struct Case {
    std::string cam, poses, expected_location, expected_detail;
  } cases[] = {
      {"500 0 320\n0 500 abc\n0 0 1\n", poses2, "cam.txt:2:", "'abc'"},
      {"500 0 320 1\n0 500 240\n0 0 1\n", poses2, "cam.txt:1:", "found 4"},
      {"500 0 320\n0 500 240\n", poses2, "cam.txt", "found 2"},
      {kCam + "0 0 1\n", poses2, "cam.txt:4:", "fourth row"},
      {"-500 0 320\n0 500 240\n0 0 1\n", poses2, "cam.txt:1:", "positive"},
      {"500 0 320\n1 500 240\n0 0 1\n", poses2, "cam.txt:2:", "K(2,1)"},
      {"500 0 320\n0 500 240\n0 0 2\n", poses2, "cam.txt:3:", "K(3,3)"},
      {"500 0 nan\n0 500 240\n0 0 1\n", poses2, "cam.txt:1:", "not finite"},
      {kCam, kIdentityPose, "2 images", "has 1 poses"},
      {kCam, poses2 + kIdentityPose, "2 images", "has 3 poses"},
      {kCam, kIdentityPose + "1 0 0 0 0 1 0 0 0 0 1 inf\n", "poses.txt:2:", "not finite ('inf')"},
      {kCam, kIdentityPose + "\n1 0 0 0 0 1 0 NaN 0 0 1 0\n", "poses.txt:3:", "not finite ('NaN')"},
      {kCam, kIdentityPose + "1 0 0 0 0 1 0 0 0 0 1 1e999\n", "poses.txt:2:", "out of the range"},
      {kCam, kIdentityPose + "1 0 0 0 0 1 0 0 0 0 1\n", "poses.txt:2:", "found 11"},
      {kCam, kIdentityPose + "1 0 0 0 0 1 0 0 0 0 1 0 7\n", "poses.txt:2:", "found 13"},
      {kCam, kIdentityPose + "2 0 0 0 0 2 0 0 0 0 2 0\n", "poses.txt:2:", "not a rotation"},
      {kCam, kIdentityPose + "-1 0 0 0 0 1 0 0 0 0 1 0\n", "poses.txt:2:", "reflection"},
      {kCam, kIdentityPose + "1 0 0 0 0 1 0 0 0 0 1 0x10\n", "poses.txt:2:", "'0x10'"},
  };
  int index = 0;
  for (const Case& c : cases) {
    SCOPED_TRACE(index);
    TempDir case_dir;
    const fs::path root = make_demon_scene(case_dir, 2, c.cam, c.poses);
    EXPECT_VKDPS_ERROR(load_scene(root.string()), ErrorCode::InvalidInput, c.expected_location, c.expected_detail);
    ++index;
  }
}

TEST(Scene, SurvivesBinaryGarbage) {
  std::mt19937 rng(7);
  for (const char* target : {"cam.txt", "poses.txt"}) {
    for (int trial = 0; trial < 20; ++trial) {
      TempDir dir;
      const fs::path root = make_demon_scene(dir, 2, kCam, kIdentityPose + kIdentityPose);
      std::vector<uint8_t> garbage(1 + rng() % 4000);
      for (uint8_t& byte : garbage) byte = static_cast<uint8_t>(rng());
      write_bytes(root / target, garbage);
      EXPECT_VKDPS_ERROR(load_scene(root.string()), ErrorCode::InvalidInput, target);
    }
  }
  TempDir dir;
  const fs::path root = make_colmap_scene(dir, "1 PINHOLE 6 4 5 5 3 2\n", kColmapImages);
  std::vector<uint8_t> garbage(5000);
  for (uint8_t& byte : garbage) byte = static_cast<uint8_t>(rng());
  write_bytes(root / "sparse" / "images.txt", garbage);
  EXPECT_VKDPS_ERROR(load_scene(root.string()), ErrorCode::InvalidInput, "images.txt");
}

TEST(Scene, RecognisesFolders) {
  TempDir dir;
  EXPECT_VKDPS_ERROR(load_scene(dir.file("absent")), ErrorCode::InvalidInput, dir.file("absent"),
                     "no such scene folder");
  EXPECT_VKDPS_ERROR(load_scene(dir.path().string()), ErrorCode::InvalidInput, dir.path().string(),
                     "not a scene folder (expected cam.txt + poses.txt, or sparse/cameras.txt + "
                     "sparse/images.txt)");
  write_text(dir.path() / "file", "x");
  EXPECT_VKDPS_ERROR(load_scene(dir.file("file")), ErrorCode::InvalidInput, "not a folder");
  write_text(dir.path() / "images_only" / "cam.txt", kCam);
  EXPECT_VKDPS_ERROR(load_scene(dir.file("images_only")), ErrorCode::InvalidInput, "no poses.txt");
  write_text(dir.path() / "no_images" / "cam.txt", kCam);
  write_text(dir.path() / "no_images" / "poses.txt", kIdentityPose);
  EXPECT_VKDPS_ERROR(load_scene(dir.file("no_images")), ErrorCode::InvalidInput, "no images");
}

TEST(Scene, ColmapPerImageIntrinsics) {
  TempDir dir;
  const fs::path root =
      make_colmap_scene(dir, "# cameras\n1 PINHOLE 6 4 5 6 3 2\n2 SIMPLE_PINHOLE 6 4 7 3.5 2.5\n",
                        "1 1 0 0 0 0.5 0 0 1 a.png\n\n2 0.7071067811865476 0 0.7071067811865476 0 0 1 2 2 b.png\n");
  const Scene scene = load_scene(root.string());
  ASSERT_EQ(scene.views.size(), 2u);
  EXPECT_EQ(scene.views[0].K, (std::array<double, 9>{5, 0, 2.5, 0, 6, 1.5, 0, 0, 1}));
  EXPECT_EQ(scene.views[1].K, (std::array<double, 9>{7, 0, 3, 0, 7, 2, 0, 0, 1}));
  EXPECT_EQ(scene.views[0].image_path, (root / "images" / "a.png").string());
  // 90 degrees about y: x_cam = -z_world, z_cam = x_world.
  const auto& pose = scene.views[1].pose;
  EXPECT_NEAR(pose[2], 1, 1e-12);
  EXPECT_NEAR(pose[8], -1, 1e-12);
  EXPECT_NEAR(pose[5], 1, 1e-12);
  EXPECT_DOUBLE_EQ(pose[7], 1);
  EXPECT_DOUBLE_EQ(pose[11], 2);
  EXPECT_NO_THROW(check_image_size(scene.views[0], 6, 4));
  EXPECT_VKDPS_ERROR(check_image_size(scene.views[0], 4, 6), ErrorCode::InvalidInput, "4x6", "6x4");
}

// DeMoN names come from the folder's listing: one with a space or a newline
// is refused by name (the COLMAP workspace vkdps writes could not hold it).
TEST(Scene, DemonRefusesNamesColmapCannotHold) {
  for (const std::string name : {"with space.png", "new\nline.png"}) {
    TempDir dir;
    const fs::path root = make_demon_scene(dir, 1, kCam, kIdentityPose + kIdentityPose);
    write_tiny_image(root / name);
    EXPECT_VKDPS_ERROR(load_scene(root.string()), ErrorCode::InvalidInput, "which a COLMAP model cannot hold");
  }
}

TEST(Scene, ColmapErrorsNameFileAndLine) {
  const std::string cam = "# c\n1 PINHOLE 6 4 5 5 3 2\n";
  struct Case {
    std::string cameras, images, expected_location, expected_detail;
  } cases[] = {
      {"# c\n1 SIMPLE_RADIAL 6 4 5 3 2 0.1\n", kColmapImages, "cameras.txt:2:", "colmap image_undistorter"},
      {"1 OPENCV 6 4 5 5 3 2 0 0 0 0\n", kColmapImages, "cameras.txt:1:", "'OPENCV' is not supported"},
      {"1 PINHOLE 6 4 5 5 3\n", kColmapImages, "cameras.txt:1:", "takes 4 parameters, found 3"},
      {"1 PINHOLE 6 4 0 5 3 2\n", kColmapImages, "cameras.txt:1:", "positive"},
      {"1 PINHOLE 0 4 5 5 3 2\n", kColmapImages, "cameras.txt:1:", "WIDTH"},
      {"1 PINHOLE 6 4 5 5 3 2\n1 PINHOLE 6 4 5 5 3 2\n", kColmapImages, "cameras.txt:2:", "twice"},
      {"x PINHOLE 6 4 5 5 3 2\n", kColmapImages, "cameras.txt:1:", "CAMERA_ID"},
      {cam, "1 1 0 0 0 0 0 0 7 a.png\n\n", "images.txt:1:", "unknown CAMERA_ID 7"},
      {cam, "# i\n1 0 0 0 0 0 0 0 1 a.png\n\n", "images.txt:2:", "quaternion"},
      {cam, "1 nan 0 0 0 0 0 0 1 a.png\n\n", "images.txt:1:", "QW is not finite"},
      {cam, "1 1e300 1e300 0 0 0 0 0 1 a.png\n\n", "images.txt:1:", "quaternion"},
      {cam, "1 1 0 0 0 0 0 0 1 a.png\n2 1 0 0 0 0 0 0 1 b.png\n\n", "images.txt:2:", "POINTS2D"},
      {cam, "1 1 0 0 0 0 0 0 1 a.png extra\n\n", "images.txt:1:", "found 11 fields"},
      {cam, "1 1 0 0 0 0 0 0 1\n\n", "images.txt:1:", "found 9 fields"},
      {cam, "1 1 0 0 0 0 0 0 1 missing.png\n\n", "images.txt:1:", "does not exist"},
      {cam, "1 1 0 0 0 0 0 0 1 a.png\n\n1 1 0 0 0 0 0 0 1 b.png\n\n", "images.txt:3:", "IMAGE_ID 1 listed twice"},
      {cam, "1 1 0 0 0 0 0 0 1 a.png\n\n2 1 0 0 0 0 0 0 1 a.png\n\n", "images.txt:3:", "listed twice"},
      {cam, "# nothing\n", "images.txt", "no images"},
      // NAME must stay inside images/: no "..", no absolute path (the files exist).
      {cam, "1 1 0 0 0 0 0 0 1 ../sparse/cameras.txt\n\n",
       "images.txt:1:", "image name ../sparse/cameras.txt is not a path inside the images folder"},
      {cam, "1 1 0 0 0 0 0 0 1 a.png\n\n2 1 0 0 0 0 0 0 1 sub/../../sparse/images.txt\n\n",
       "images.txt:3:", "is not a path inside the images folder"},
      {cam, "1 1 0 0 0 0 0 0 1 /etc/hostname\n\n", "images.txt:1:", "is not a path inside the images folder"},
      // Aliases of one file are one image; a name COLMAP's format cannot hold is refused.
      {cam, "1 1 0 0 0 0 0 0 1 a.png\n\n2 1 0 0 0 0 0 0 1 ./a.png\n\n",
       "images.txt:3:", "image ./a.png listed twice (first on line 1, as a.png)"},
      {cam, "1 1 0 0 0 0 0 0 1 a.png\n\n2 1 0 0 0 0 0 0 1 .//a.png\n\n", "images.txt:3:", "listed twice"},
      {cam, "1 1 0 0 0 0 0 0 1 a\x01.png\n\n", "images.txt:1:", "image name a\\x01.png holds a control character"},
  };
  int index = 0;
  for (const Case& c : cases) {
    SCOPED_TRACE(index);
    TempDir dir;
    const fs::path root = make_colmap_scene(dir, c.cameras, c.images);
    EXPECT_VKDPS_ERROR(load_scene(root.string()), ErrorCode::InvalidInput, c.expected_location, c.expected_detail);
    ++index;
  }
  TempDir dir;
  const fs::path root = make_colmap_scene(dir, cam, kColmapImages);
  fs::remove(root / "sparse" / "images.txt");
  EXPECT_VKDPS_ERROR(load_scene(root.string()), ErrorCode::InvalidInput, "images.txt", "missing");
}

// --- Images ------------------------------------------------------------------

TEST(Image, ReadsTheSamples) {
  const RgbImage jpg = read_image((sample("mvs_test_00000") / "0000.jpg").string());
  EXPECT_EQ(jpg.width, 640);
  EXPECT_EQ(jpg.height, 480);
  ASSERT_EQ(jpg.rgb.size(), 640u * 480 * 3);
  EXPECT_NE(*std::min_element(jpg.rgb.begin(), jpg.rgb.end()), *std::max_element(jpg.rgb.begin(), jpg.rgb.end()));

  const std::string png_path = (sample("hololens_00142") / "images" / "00142.png").string();
  const RgbImage png = read_image(png_path);
  ASSERT_EQ(png.width, 540);
  ASSERT_EQ(png.height, 360);
  // PNG is lossless, so OpenCV's decoder must agree byte for byte (it gives BGR).
  cv::Mat bgr = cv::imread(png_path, cv::IMREAD_COLOR), rgb;
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  ASSERT_TRUE(rgb.isContinuous());
  EXPECT_EQ(std::memcmp(rgb.data, png.rgb.data(), png.rgb.size()), 0);
}

TEST(Image, ConvertsChannelLayouts) {
  TempDir dir;
  cv::Mat gray(3, 5, CV_8UC1);
  for (int i = 0; i < 15; ++i) gray.data[i] = static_cast<uint8_t>(i * 17);
  ASSERT_TRUE(cv::imwrite(dir.file("gray.png"), gray));
  const RgbImage from_gray = read_image(dir.file("gray.png"));
  ASSERT_EQ(from_gray.width, 5);
  ASSERT_EQ(from_gray.height, 3);
  for (int i = 0; i < 15; ++i) {
    for (int c = 0; c < 3; ++c) EXPECT_EQ(from_gray.rgb[3 * i + c], i * 17);
  }

  cv::Mat bgra(2, 2, CV_8UC4);
  for (int i = 0; i < 16; ++i) bgra.data[i] = static_cast<uint8_t>(10 + i * 13);
  ASSERT_TRUE(cv::imwrite(dir.file("rgba.png"), bgra));
  const RgbImage from_rgba = read_image(dir.file("rgba.png"));
  ASSERT_EQ(from_rgba.rgb.size(), 12u);
  for (int i = 0; i < 4; ++i) {
    EXPECT_EQ(from_rgba.rgb[3 * i + 0], bgra.data[4 * i + 2]);
    EXPECT_EQ(from_rgba.rgb[3 * i + 1], bgra.data[4 * i + 1]);
    EXPECT_EQ(from_rgba.rgb[3 * i + 2], bgra.data[4 * i + 0]);
  }

  cv::Mat bgr16(1, 1, CV_16UC3, cv::Scalar(0x1234, 0xABCD, 0xFF00));
  ASSERT_TRUE(cv::imwrite(dir.file("rgb16.png"), bgr16));
  const RgbImage from_16 = read_image(dir.file("rgb16.png"));
  EXPECT_EQ(from_16.rgb, (std::vector<uint8_t>{0xFF, 0xAB, 0x12}));
}

uint32_t png_crc(const uint8_t* bytes, size_t size) {
  uint32_t crc = 0xFFFFFFFFu;
  for (size_t i = 0; i < size; ++i) {
    crc ^= bytes[i];
    for (int k = 0; k < 8; ++k) crc = (crc >> 1) ^ (0xEDB88320u & (0u - (crc & 1u)));
  }
  return crc ^ 0xFFFFFFFFu;
}

// A PNG signature and an IHDR chunk claiming width x height, and no pixel data.
std::vector<uint8_t> png_header(uint32_t width, uint32_t height, uint8_t colour_type) {
  std::vector<uint8_t> bytes = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1A, '\n', 0, 0, 0, 13, 'I', 'H', 'D', 'R'};
  for (const uint32_t v : {width, height}) {
    for (int shift = 24; shift >= 0; shift -= 8) bytes.push_back(static_cast<uint8_t>(v >> shift));
  }
  bytes.insert(bytes.end(), {8, colour_type, 0, 0, 0});
  const uint32_t crc = png_crc(bytes.data() + 12, 17);
  for (int shift = 24; shift >= 0; shift -= 8) bytes.push_back(static_cast<uint8_t>(crc >> shift));
  return bytes;
}

TEST(Image, RejectsBadFiles) {
  TempDir dir;
  EXPECT_VKDPS_ERROR(read_image(dir.file("absent.png")), ErrorCode::InvalidInput, "absent.png", "no such file");
  EXPECT_VKDPS_ERROR(read_image(dir.path().string()), ErrorCode::InvalidInput, "not a regular file");

  write_text(dir.path() / "text.jpg", "this is not an image\n");
  EXPECT_VKDPS_ERROR(read_image(dir.file("text.jpg")), ErrorCode::InvalidInput, "text.jpg", "not a JPEG or PNG");

  const auto png = read_bytes(sample("hololens_00142") / "images" / "00140.png");
  write_bytes(dir.path() / "truncated.png", std::vector<uint8_t>(png.begin(), png.begin() + 2000));
  EXPECT_VKDPS_ERROR(read_image(dir.file("truncated.png")), ErrorCode::InvalidInput, "truncated.png", "cannot decode");
  std::vector<uint8_t> corrupt = png;
  std::fill(corrupt.begin() + 100, corrupt.end(), 0x5A);
  write_bytes(dir.path() / "corrupt.png", corrupt);
  EXPECT_VKDPS_ERROR(read_image(dir.file("corrupt.png")), ErrorCode::InvalidInput, "corrupt.png");

  // Headers only: decoding any of them would fail differently, so the
  // messages show that the header check came first.
  write_bytes(dir.path() / "huge.png", png_header(100000, 100000, 2));
  EXPECT_VKDPS_ERROR(read_image(dir.file("huge.png")), ErrorCode::InvalidInput, "huge.png", "100000x100000",
                     "at most 16384 pixels per side");
  write_bytes(dir.path() / "wide.png", png_header(20000, 10, 0));
  EXPECT_VKDPS_ERROR(read_image(dir.file("wide.png")), ErrorCode::InvalidInput, "20000x10",
                     "at most 16384 pixels per side");
  write_bytes(dir.path() / "big.png", png_header(10000, 8000, 0));
  EXPECT_VKDPS_ERROR(read_image(dir.file("big.png")), ErrorCode::InvalidInput, "10000x8000", "64 Mpixel");
  EXPECT_VKDPS_ERROR(read_gray16_image(dir.file("big.png")), ErrorCode::InvalidInput, "64 Mpixel");

  // A JPEG frame header (SOF0) claiming 30000x20000, after an APP0 segment.
  const std::vector<uint8_t> big_jpeg = {
      0xFF, 0xD8,                                              // SOI
      0xFF, 0xE0, 0,    4,  0xAA, 0xBB,                        // APP0 with 2 payload bytes
      0xFF, 0xC0, 0,    17, 8,    0x4E, 0x20, 0x75, 0x30,      // SOF0: 8-bit, height 20000, width 30000
      3,    1,    0x22, 0,  2,    0x11, 1,    3,    0x11, 1};  // 3 components
  write_bytes(dir.path() / "big.jpg", big_jpeg);
  EXPECT_VKDPS_ERROR(read_image(dir.file("big.jpg")), ErrorCode::InvalidInput, "30000x20000", "16384");
  write_bytes(dir.path() / "no_frame.jpg", {0xFF, 0xD8, 0xFF, 0xE0, 0, 4, 0xAA, 0xBB, 0xFF, 0xD9});
  EXPECT_VKDPS_ERROR(read_image(dir.file("no_frame.jpg")), ErrorCode::InvalidInput, "no frame header");
  write_bytes(dir.path() / "cut.jpg", {0xFF, 0xD8, 0xFF, 0xE0, 0, 40, 0xAA});
  EXPECT_VKDPS_ERROR(read_image(dir.file("cut.jpg")), ErrorCode::InvalidInput, "corrupt JPEG");
}

// The offset just past the first segment with `marker` (0xFF marker, length).
size_t after_segment(const std::vector<uint8_t>& jpeg, uint8_t marker) {
  for (size_t pos = 2; pos + 4 <= jpeg.size();) {
    EXPECT_EQ(jpeg[pos], 0xFF) << "not at a marker at " << pos;
    const size_t length = size_t{jpeg[pos + 2]} << 8 | jpeg[pos + 3];
    if (jpeg[pos + 1] == marker) return pos + 2 + length;
    pos += 2 + length;
  }
  ADD_FAILURE() << "no segment 0xFF 0x" << std::hex << int{marker};
  return 0;
}

TEST(Image, RejectsATruncatedJpeg) {
  // libjpeg only warns on a JPEG that ends early, and OpenCV returns it padded
  // with grey; vkdps requires the end-of-image marker.
  TempDir dir;
  const auto jpg = read_bytes(sample("mvs_test_00000") / "0000.jpg");
  ASSERT_GT(jpg.size(), 10000u);
  write_bytes(dir.path() / "half.jpg", std::vector<uint8_t>(jpg.begin(), jpg.begin() + jpg.size() / 2));
  EXPECT_VKDPS_ERROR(read_image(dir.file("half.jpg")), ErrorCode::InvalidInput, "half.jpg", "truncated JPEG");
  // Only the end-of-image marker missing.
  write_bytes(dir.path() / "no_eoi.jpg", std::vector<uint8_t>(jpg.begin(), jpg.end() - 2));
  EXPECT_VKDPS_ERROR(read_image(dir.file("no_eoi.jpg")), ErrorCode::InvalidInput, "truncated JPEG");
  // Cut inside the frame header itself.
  const size_t frame_end = after_segment(jpg, 0xC0);
  ASSERT_GT(frame_end, 0u);
  write_bytes(dir.path() / "cut_frame.jpg", std::vector<uint8_t>(jpg.begin(), jpg.begin() + frame_end - 2));
  EXPECT_VKDPS_ERROR(read_image(dir.file("cut_frame.jpg")), ErrorCode::InvalidInput, "truncated JPEG");

  // The bytes 0xFF 0xD9 inside a segment after the frame header (a comment
  // here; a quantisation table can hold them too) are no end-of-image marker.
  std::vector<uint8_t> commented(jpg.begin(), jpg.begin() + frame_end);
  commented.insert(commented.end(), {0xFF, 0xFE, 0, 6, 0xFF, 0xD9, 0xFF, 0xD9});  // COM "\xFF\xD9\xFF\xD9"
  commented.insert(commented.end(), jpg.begin() + frame_end, jpg.end());
  write_bytes(dir.path() / "commented.jpg", commented);
  const RgbImage whole = read_image(dir.file("commented.jpg"));
  EXPECT_EQ(whole.rgb, read_image((sample("mvs_test_00000") / "0000.jpg").string()).rgb);
  write_bytes(dir.path() / "commented_half.jpg",
              std::vector<uint8_t>(commented.begin(), commented.begin() + commented.size() / 2));
  EXPECT_VKDPS_ERROR(read_image(dir.file("commented_half.jpg")), ErrorCode::InvalidInput, "truncated JPEG");

  // Cut in half and given a new end-of-image marker: libjpeg only warns, and OpenCV would
  // decode the missing half grey.
  std::vector<uint8_t> patched(jpg.begin(), jpg.begin() + jpg.size() / 2);
  patched.insert(patched.end(), {0xFF, 0xD9});
  write_bytes(dir.path() / "patched.jpg", patched);
  EXPECT_VKDPS_ERROR(read_image(dir.file("patched.jpg")), ErrorCode::InvalidInput, "patched.jpg",
                     "corrupt JPEG, refused (libjpeg: Corrupt JPEG data: premature end of data segment)");

  // Bytes after the end-of-image marker (some cameras append data) are fine.
  std::vector<uint8_t> trailing = jpg;
  trailing.insert(trailing.end(), 100, 0x00);
  write_bytes(dir.path() / "trailing.jpg", trailing);
  EXPECT_EQ(read_image(dir.file("trailing.jpg")).width, 640);
}

TEST(Image, SurvivesAHostileJpegHuffmanTable) {
  // A Huffman table whose 16 code-length counts add up to 4080 symbols (at
  // most 256 are allowed), placed before the frame header: stb_image 2.27
  // writes past a 257-byte array on this inside stbi_info().
  TempDir dir;
  const auto jpg = read_bytes(sample("mvs_test_00000") / "0000.jpg");
  // SOI, then DHT of length 2 + 17 + 200: class 0 / table 0, 16 counts of 255, 200 symbols.
  const uint8_t start[] = {0xFF, 0xD8, 0xFF, 0xC4, 0, 2 + 17 + 200, 0x00};
  std::vector<uint8_t> hostile(sizeof start + 16 + 200, 0);
  std::copy(std::begin(start), std::end(start), hostile.begin());
  std::fill_n(hostile.begin() + sizeof start, 16, 0xFF);
  hostile.insert(hostile.end(), jpg.begin() + 2, jpg.end());
  write_bytes(dir.path() / "hostile.jpg", hostile);
  EXPECT_VKDPS_ERROR(read_image(dir.file("hostile.jpg")), ErrorCode::InvalidInput, "hostile.jpg",
                     "corrupt JPEG, refused (libjpeg: Bogus Huffman table definition)");
  // Depth readers name what is wrong with an image that is no depth PNG.
  write_bytes(dir.path() / "photo.png", jpg);
  EXPECT_VKDPS_ERROR(read_depth(dir.file("photo.png")), ErrorCode::InvalidInput, "is a JPEG image");
}

// Intensity-weighted centroid of the first channel.
std::array<double, 2> centroid(const RgbImage& image) {
  double sum = 0, sx = 0, sy = 0;
  for (int y = 0; y < image.height; ++y) {
    for (int x = 0; x < image.width; ++x) {
      const double w = image.rgb[3 * (size_t(y) * image.width + x)];
      sum += w, sx += w * x, sy += w * y;
    }
  }
  return {sx / sum, sy / sum};
}

TEST(Image, ResizeAndScaledIntrinsicsAgree) {
  // A 3D point rendered as a smooth blob where K projects it; after resizing,
  // the blob must sit where the scaled K projects the same point.
  const std::array<double, 9> K = {60, 0, 31.3, 0, 58, 23.7, 0, 0, 1};
  const double X = 0.1, Y = -0.05, Z = 2;
  const double u = K[0] * X / Z + K[2], v = K[4] * Y / Z + K[5];
  RgbImage image{64, 48, std::vector<uint8_t>(64 * 48 * 3)};
  for (int y = 0; y < 48; ++y) {
    for (int x = 0; x < 64; ++x) {
      const double g = 255 * std::exp(-((x - u) * (x - u) + (y - v) * (y - v)) / (2 * 2.5 * 2.5));
      for (int c = 0; c < 3; ++c) image.rgb[3 * (size_t(y) * 64 + x) + c] = static_cast<uint8_t>(std::lround(g));
    }
  }
  const auto original = centroid(image);
  ASSERT_NEAR(original[0], u, 0.02);
  ASSERT_NEAR(original[1], v, 0.02);
  for (const auto& [width, height] : std::vector<std::pair<int, int>>{{32, 24}, {40, 30}, {128, 96}, {100, 70}}) {
    SCOPED_TRACE(std::to_string(width) + "x" + std::to_string(height));
    const RgbImage resized = resize_image(image, width, height);
    ASSERT_EQ(resized.width, width);
    ASSERT_EQ(resized.height, height);
    ASSERT_EQ(resized.rgb.size(), size_t(width) * height * 3);
    const auto Ks = vkdps::resized_intrinsics(K, 64, 48, width, height);
    const auto found = centroid(resized);
    // The naive cx * sx is off by 0.5 (1 - sx): 0.25 pixel at half size.
    EXPECT_NEAR(found[0], Ks[0] * X / Z + Ks[2], 0.05);
    EXPECT_NEAR(found[1], Ks[4] * Y / Z + Ks[5], 0.05);
  }

  const auto scaled = vkdps::scale_intrinsics({100, 2, 50, 0, 90, 40, 0, 0, 1}, 0.5, 0.25);
  EXPECT_EQ(scaled, (std::array<double, 9>{50, 1, 24.75, 0, 22.5, 9.625, 0, 0, 1}));
  EXPECT_VKDPS_ERROR(vkdps::scale_intrinsics(K, 0, 1), ErrorCode::InvalidArgument, "positive");
  EXPECT_VKDPS_ERROR(vkdps::scale_intrinsics(K, 1, std::nan("")), ErrorCode::InvalidArgument, "positive");
  EXPECT_EQ(vkdps::resized_intrinsics({100, 2, 50, 0, 90, 40, 0, 0, 1}, 640, 480, 320, 120), scaled);
  EXPECT_VKDPS_ERROR(vkdps::resized_intrinsics(K, 64, 0, 32, 24), ErrorCode::InvalidArgument, "64x0 to 32x24");
  EXPECT_VKDPS_ERROR(resize_image(image, 0, 10), ErrorCode::InvalidArgument, "0x10");
  EXPECT_VKDPS_ERROR(resize_image(image, 20000, 10), ErrorCode::InvalidArgument, "20000x10");
  EXPECT_VKDPS_ERROR(resize_image(RgbImage{4, 4, std::vector<uint8_t>(5)}, 2, 2), ErrorCode::InvalidArgument,
                     "malformed");
}

// --- Depth files -------------------------------------------------------------

TEST(DepthIo, NpyRoundTrip) {
  TempDir dir;
  const DepthMap depth = test_depth();
  write_depth_npy(dir.file("d.npy"), depth);
  const NpyArray raw = read_npy(dir.file("d.npy"));
  EXPECT_EQ(raw.dtype, "<f4");
  EXPECT_EQ(raw.shape, (std::vector<size_t>{5, 7}));
  const DepthMap back = read_depth(dir.file("d.npy"));
  EXPECT_EQ(back.width, 7);
  EXPECT_EQ(back.height, 5);
  EXPECT_TRUE(same_values(back.values, depth.values));

  // H x W x 1 and an upper-case extension are fine too.
  write_npy_f32(dir.file("HW1.NPY"), {5, 7, 1}, depth.values.data());
  EXPECT_TRUE(same_values(read_depth(dir.file("HW1.NPY")).values, depth.values));
  std::vector<float> three(5 * 7 * 3);
  write_npy_f32(dir.file("hw3.npy"), {5, 7, 3}, three.data());
  EXPECT_VKDPS_ERROR(read_depth(dir.file("hw3.npy")), ErrorCode::InvalidInput, "hw3.npy", "5 x 7 x 3");
  write_npy_f32(dir.file("flat.npy"), {35}, depth.values.data());
  EXPECT_VKDPS_ERROR(read_depth(dir.file("flat.npy")), ErrorCode::InvalidInput, "expected H x W");
}

// A version 1.0 .npy file of the given dtype and shape holding `data`.
std::vector<uint8_t> npy_file(const std::string& dtype, const std::string& shape, const std::vector<uint8_t>& data) {
  std::string header = "{'descr': '" + dtype + "', 'fortran_order': False, 'shape': " + shape + ", }";
  header.append(63 - (10 + header.size()) % 64, ' ');
  header += '\n';
  const std::string text = std::string("\x93NUMPY\x01\x00", 8) + static_cast<char>(header.size()) + '\0' + header;
  std::vector<uint8_t> bytes(text.begin(), text.end());
  bytes.insert(bytes.end(), data.begin(), data.end());
  return bytes;
}

// A .npy whose header claims more data than vkdps reads is refused before it allocates,
// even when the (sparse) file is that large.
TEST(DepthIo, NpyBeyondItsBudgetIsRefusedBeforeAllocating) {
  TempDir dir;
  const std::string path = dir.file("huge.npy");
  const std::vector<float> one = {1.0f};
  write_npy_f32(path, {1}, one.data());
  std::vector<uint8_t> bytes = read_bytes(path);
  const std::string header(bytes.begin() + 10, bytes.end() - 4);
  std::string huge = header;
  const size_t shape = huge.find("(1,)");
  ASSERT_NE(shape, std::string::npos) << huge;
  huge.replace(shape, 4, "(300000000,)");  // 1.2 GB of <f4, in a header of the same length
  huge.erase(huge.size() - 1 - 8, 8);
  std::copy(huge.begin(), huge.end(), bytes.begin() + 10);
  bytes.resize(10 + huge.size());
  write_bytes(dir.path() / "huge.npy", bytes);
  fs::resize_file(path, bytes.size() + uint64_t{300000000} * 4);
  EXPECT_VKDPS_ERROR(read_npy(path), ErrorCode::InvalidInput, "huge.npy", "more than the 1024 MiB vkdps reads");
}

// The colour range spans the bulk of a map, not the outliers at its ends (15% of its
// pixels here, blobs far nearer than the scene), and leaves out pixels of low confidence.
TEST(DepthIo, ColourRangeIsRobustToOutliers) {
  DepthMap depth{100, 100, {}}, confidence{100, 100, {}};
  std::mt19937 random(3);
  std::uniform_real_distribution<float> scene(4.0f, 6.0f);
  for (int i = 0; i < 10000; ++i) {
    const bool outlier = i % 100 < 15;
    depth.values.push_back(outlier ? 1.0f : scene(random));
    confidence.values.push_back(outlier ? 0.9f : 1.0f);
  }
  const auto [lo, hi] = depth_colour_range(depth, 0.5f, 10.0f);
  EXPECT_GT(lo, 2.5f);
  EXPECT_LT(lo, 4.2f);
  EXPECT_GT(hi, 5.8f);
  EXPECT_LT(hi, 12.0f);
  // Outliers of low confidence do not count at all.
  for (int i = 0; i < 10000; ++i)
    if (i % 100 < 15) depth.values[i] = 0.3f, confidence.values[i] = 0.1f;
  const auto [confident_lo, confident_hi] = depth_colour_range(depth, 0.5f, 10.0f, &confidence);
  EXPECT_GT(confident_lo, 3.0f);
  EXPECT_LT(confident_hi, 9.0f);
  // Fewer than two valid pixels: the fallback.
  const DepthMap empty{2, 1, {0.0f, 0.0f}};
  EXPECT_EQ(depth_colour_range(empty, 0.5f, 10.0f), std::make_pair(0.5f, 10.0f));
}

// Depth a 16-bit PNG of millimetres cannot hold is counted, for the caller's warning.
TEST(DepthIo, PngCountsTheDepthItCannotHold) {
  TempDir dir;
  const DepthMap depth{4, 1, {1.0f, 65.535f, 65.6f, 1000.0f}};
  EXPECT_EQ(write_depth_png_mm(dir.file("d.png"), depth), 2u);
  EXPECT_EQ(read_depth(dir.file("d.png")).values[3], 65.535f);
  EXPECT_NE(png_depth_limit_warning("d.png", 2, "m").find("2 pixels lie beyond the 65.535 m"), std::string::npos);
  EXPECT_EQ(png_depth_limit_warning("d.png", 0, "m"), "");
}

TEST(DepthIo, NpyDtypes) {
  TempDir dir;
  write_bytes(dir.path() / "mm.npy", npy_file("<u2", "(1, 3)", {0, 0, 0xD2, 0x04, 0xFF, 0xFF}));
  const DepthMap mm = read_depth(dir.file("mm.npy"));
  EXPECT_EQ(mm.values, (std::vector<float>{0.0f, 1234 / 1000.0f, 65535 / 1000.0f}));

  std::vector<uint8_t> f8;
  for (const double v : {1.5, -2.25}) {
    const uint64_t bits = std::bit_cast<uint64_t>(v);
    for (int b = 0; b < 8; ++b) f8.push_back(static_cast<uint8_t>(bits >> (8 * b)));
  }
  write_bytes(dir.path() / "f8.npy", npy_file("<f8", "(2, 1)", f8));
  const DepthMap wide = read_depth(dir.file("f8.npy"));
  EXPECT_EQ(wide.width, 1);
  EXPECT_EQ(wide.height, 2);
  EXPECT_EQ(wide.values, (std::vector<float>{1.5f, -2.25f}));

  write_bytes(dir.path() / "u1.npy", npy_file("|u1", "(1, 2)", {1, 2}));
  EXPECT_VKDPS_ERROR(read_depth(dir.file("u1.npy")), ErrorCode::InvalidInput, "u1.npy", "|u1");
  write_bytes(dir.path() / "empty.npy", npy_file("<f4", "(0, 4)", {}));
  EXPECT_VKDPS_ERROR(read_depth(dir.file("empty.npy")), ErrorCode::InvalidInput, "empty.npy");
  write_bytes(dir.path() / "short.npy", npy_file("<f4", "(100000, 100000)", {1, 2, 3, 4}));
  EXPECT_VKDPS_ERROR(read_depth(dir.file("short.npy")), ErrorCode::InvalidInput, "truncated");
}

TEST(DepthIo, PfmRoundTripAndLayout) {
  TempDir dir;
  const DepthMap depth = test_depth();
  write_depth_pfm(dir.file("d.pfm"), depth);
  const auto bytes = read_bytes(dir.file("d.pfm"));
  const std::string header = "Pf\n7 5\n-1.0\n";
  ASSERT_EQ(bytes.size(), header.size() + 7 * 5 * 4);
  EXPECT_EQ(std::string(bytes.begin(), bytes.begin() + header.size()), header);
  // Bottom to top: the file starts with the image's last row.
  float first = 0;
  std::memcpy(&first, &bytes[header.size()], 4);  // the test host is little-endian
  EXPECT_EQ(first, depth.values[4 * 7]);
  const DepthMap back = read_depth(dir.file("d.pfm"));
  EXPECT_EQ(back.width, 7);
  EXPECT_EQ(back.height, 5);
  EXPECT_TRUE(same_values(back.values, depth.values));
}

void append_f32_be(std::vector<uint8_t>& bytes, float value) {
  const uint32_t bits = std::bit_cast<uint32_t>(value);
  for (int shift = 24; shift >= 0; shift -= 8) bytes.push_back(static_cast<uint8_t>(bits >> shift));
}

TEST(DepthIo, PfmVariantsAndDamage) {
  TempDir dir;
  // Big-endian colour PFM, 2x2: the first channel is the depth, rows bottom to top.
  const std::string header = "PF\n2 2\n1.0\n";
  std::vector<uint8_t> colour(header.begin(), header.end());
  for (const float v : {3.0f, 4.0f, 1.0f, 2.0f}) {
    append_f32_be(colour, v);
    append_f32_be(colour, -9.0f);
    append_f32_be(colour, -9.0f);
  }
  write_bytes(dir.path() / "colour.PFM", colour);
  const DepthMap depth = read_depth(dir.file("colour.PFM"));
  EXPECT_EQ(depth.values, (std::vector<float>{1, 2, 3, 4}));

  auto expect_bad = [&](const std::string& name, const std::vector<uint8_t>& bytes, const std::string& detail) {
    write_bytes(dir.path() / name, bytes);
    EXPECT_VKDPS_ERROR(read_depth(dir.file(name)), ErrorCode::InvalidInput, name, detail);
  };
  auto text = [](const std::string& s) { return std::vector<uint8_t>(s.begin(), s.end()); };
  expect_bad("short.pfm", text("Pf\n2 2\n-1.0\n1234"), "needs 4 data bytes per pixel");
  expect_bad("long.pfm", text("Pf\n1 1\n-1.0\n12345"), "the file has 5");
  expect_bad("huge.pfm", text("Pf\n2000000000 2000000000\n-1.0\n1234"), "needs 4 data bytes per pixel");
  expect_bad("negative.pfm", text("Pf\n-2 2\n-1.0\n1234"), "width");
  expect_bad("overflow.pfm", text("Pf\n99999999999 1\n-1.0\n1234"), "width");
  expect_bad("scale.pfm", text("Pf\n1 1\n0\n1234"), "scale");
  expect_bad("nan_scale.pfm", text("Pf\n1 1\nnan\n1234"), "scale");
  expect_bad("p6.pfm", text("P6\n1 1\n255\n123"), "not a PFM file");
  expect_bad("empty.pfm", {}, "malformed PFM header");
  expect_bad("header_only.pfm", text("Pf\n1 1\n-1.0"), "malformed PFM header");
  std::vector<uint8_t> garbage(300);
  for (size_t i = 0; i < garbage.size(); ++i) garbage[i] = static_cast<uint8_t>(i * 7 + 1);
  garbage[0] = 'P', garbage[1] = 'f', garbage[2] = '\n';
  expect_bad("garbage.pfm", garbage, "malformed PFM header");
}

TEST(DepthIo, PngMillimetres) {
  TempDir dir;
  DepthMap depth{8, 1, {1.2344f, 1.2346f, 0.0f, kNaN, -1.0f, 70.0f, 0.0001f, kInf}};
  write_depth_png_mm(dir.file("d.png"), depth);
  const cv::Mat raw = cv::imread(dir.file("d.png"), cv::IMREAD_UNCHANGED);
  ASSERT_EQ(raw.type(), CV_16UC1);
  const std::vector<uint16_t> expected_mm = {1234, 1235, 0, 0, 0, 65535, 1, 0};
  for (int x = 0; x < 8; ++x) EXPECT_EQ(raw.at<uint16_t>(0, x), expected_mm[x]) << x;
  const DepthMap back = read_depth(dir.file("d.png"));
  ASSERT_EQ(back.width, 8);
  ASSERT_EQ(back.height, 1);
  for (int x = 0; x < 8; ++x) EXPECT_EQ(back.values[x], expected_mm[x] / 1000.0f) << x;

  // The bundled ground truth: 16-bit millimetres, plausible indoor depths.
  const DepthMap gt = read_depth((sample("hololens_00142") / "depth" / "00142.png").string());
  EXPECT_EQ(gt.width, 540);
  EXPECT_EQ(gt.height, 360);
  EXPECT_GT(*std::max_element(gt.values.begin(), gt.values.end()), 0.5f);
  EXPECT_LT(*std::max_element(gt.values.begin(), gt.values.end()), 20.0f);
  const DepthMap mvs = read_depth((sample("mvs_test_00000") / "0000.npy").string());
  EXPECT_EQ(mvs.width, 640);
  EXPECT_EQ(mvs.height, 480);

  ASSERT_TRUE(cv::imwrite(dir.file("eight.png"), cv::Mat(2, 2, CV_8UC1, cv::Scalar(7))));
  EXPECT_VKDPS_ERROR(read_depth(dir.file("eight.png")), ErrorCode::InvalidInput, "eight.png", "8-bit");
  ASSERT_TRUE(cv::imwrite(dir.file("rgb16.png"), cv::Mat(2, 2, CV_16UC3, cv::Scalar(7, 8, 9))));
  EXPECT_VKDPS_ERROR(read_depth(dir.file("rgb16.png")), ErrorCode::InvalidInput, "is an RGB image");
  write_text(dir.path() / "d.exr", "x");
  EXPECT_VKDPS_ERROR(read_depth(dir.file("d.exr")), ErrorCode::InvalidInput, "'.exr'");
  EXPECT_VKDPS_ERROR(read_depth(dir.file("absent.pfm")), ErrorCode::InvalidInput, "absent.pfm");
}

TEST(DepthIo, WritersRejectBadArgumentsAndReportIo) {
  TempDir dir;
  const DepthMap depth = test_depth();
  const RgbImage colour{7, 5, std::vector<uint8_t>(7 * 5 * 3, 100)};
  const std::array<double, 9> K = {5, 0, 3, 0, 5, 2, 0, 0, 1};
  const std::array<double, 12> pose = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0};
  const std::vector<std::function<void(const std::string&, const DepthMap&)>> writers = {
      write_depth_npy,
      write_depth_pfm,
      write_depth_png_mm,
      [](const std::string& path, const DepthMap& d) { write_depth_color_png(path, d, 0.5f, 5.0f, "m"); },
      [&](const std::string& path, const DepthMap& d) { write_point_cloud_ply(path, d, K, pose, colour, false); },
  };
  const DepthMap malformed{7, 5, std::vector<float>(34)};
  for (size_t i = 0; i < writers.size(); ++i) {
    SCOPED_TRACE(i);
    const std::string path = dir.file("missing/out" + std::to_string(i));
    EXPECT_VKDPS_ERROR(writers[i](path, depth), ErrorCode::Io, path);
    EXPECT_VKDPS_ERROR(writers[i](dir.file("out"), malformed), ErrorCode::InvalidArgument, "7x5");
  }
  EXPECT_FALSE(fs::exists(dir.path() / "missing"));
  EXPECT_FALSE(fs::exists(dir.path() / "out"));
  EXPECT_VKDPS_ERROR(write_depth_color_png(dir.file("c.png"), depth, 5.0f, 5.0f, "m"), ErrorCode::InvalidArgument,
                     "min_depth < max_depth");
  EXPECT_VKDPS_ERROR(write_depth_color_png(dir.file("c.png"), depth, 0.0f, 5.0f, "m"), ErrorCode::InvalidArgument,
                     "0 < min_depth");
  EXPECT_VKDPS_ERROR(write_point_cloud_ply(dir.file("p.ply"), depth, K, pose, RgbImage{5, 7, colour.rgb}, false),
                     ErrorCode::InvalidArgument, "5x7", "7x5");
  EXPECT_VKDPS_ERROR(write_point_cloud_ply(dir.file("p.ply"), depth, {0, 0, 3, 0, 5, 2, 0, 0, 1}, pose, colour, true),
                     ErrorCode::InvalidArgument, "fx, fy > 0");
}

TEST(DepthIo, ColourPngIsSelfDescribing) {
  TempDir dir;
  DepthMap depth{64, 48, std::vector<float>(64 * 48)};
  for (int y = 0; y < 48; ++y) {
    for (int x = 0; x < 64; ++x) depth.values[size_t(y) * 64 + x] = 0.5f + 9.5f * x / 63.0f;
  }
  depth.values[10 * 64 + 10] = 0;     // invalid
  depth.values[10 * 64 + 11] = kNaN;  // invalid
  write_depth_color_png(dir.file("c.png"), depth, 0.5f, 10.0f, "m");
  const cv::Mat image = cv::imread(dir.file("c.png"), cv::IMREAD_COLOR);
  ASSERT_FALSE(image.empty());
  EXPECT_EQ(image.rows, 48);
  EXPECT_GT(image.cols, 64);
  // The labels carry the unit: "units" (a model not known to be metric) is wider than "m".
  write_depth_color_png(dir.file("units.png"), depth, 0.5f, 10.0f, "units");
  EXPECT_GT(cv::imread(dir.file("units.png"), cv::IMREAD_COLOR).cols, image.cols);
  auto brightness = [&](int x, int y) {
    const cv::Vec3b p = image.at<cv::Vec3b>(y, x);
    return p[0] + p[1] + p[2];
  };
  EXPECT_EQ(brightness(10, 10), 0);
  EXPECT_EQ(brightness(11, 10), 0);
  EXPECT_GT(brightness(0, 20), brightness(63, 20));  // near is bright
  EXPECT_GT(brightness(63, 20), 0);                  // far is dark but not invalid-black
  double low = 0, high = 0;
  cv::minMaxLoc(image.reshape(1), &low, &high);
  EXPECT_LT(low, high);
  // The bar and its labels lie right of the depth map.
  cv::Mat right = image(cv::Rect(64, 0, image.cols - 64, 48)).clone().reshape(1);
  cv::minMaxLoc(right, &low, &high);
  EXPECT_GT(high, 200);
}

struct PlyFile {
  std::vector<std::string> header;
  std::vector<uint8_t> data;
};

PlyFile read_ply(const std::string& path) {
  const auto bytes = read_bytes(path);
  const std::string marker = "end_header\n";
  const std::string text(bytes.begin(), bytes.end());
  const size_t end = text.find(marker);
  PlyFile ply;
  if (end == std::string::npos) return ply;
  std::istringstream lines(text.substr(0, end + marker.size() - 1));
  for (std::string line; std::getline(lines, line);) ply.header.push_back(line);
  ply.data.assign(bytes.begin() + end + marker.size(), bytes.end());
  return ply;
}

float f32_at(const std::vector<uint8_t>& data, size_t offset) {
  uint32_t bits = 0;
  for (int b = 0; b < 4; ++b) bits |= uint32_t{data[offset + b]} << (8 * b);
  return std::bit_cast<float>(bits);
}

TEST(DepthIo, PointCloudPly) {
  TempDir dir;
  DepthMap depth{4, 3, {1, 2, 0, 3, kNaN, 4, 5, -1, 6, 7, kInf, 8}};
  RgbImage colour{4, 3, std::vector<uint8_t>(36)};
  for (size_t i = 0; i < 36; ++i) colour.rgb[i] = static_cast<uint8_t>(i * 7);
  const std::array<double, 9> K = {3, 0.5, 1.5, 0, 2, 1.2, 0, 0, 1};
  // 90 degrees about z, then a translation.
  const std::array<double, 12> pose = {0, -1, 0, 0.5, 1, 0, 0, -1, 0, 0, 1, 2};

  for (const bool world : {false, true}) {
    SCOPED_TRACE(world);
    write_point_cloud_ply(dir.file("p.ply"), depth, K, pose, colour, world);
    const PlyFile ply = read_ply(dir.file("p.ply"));
    ASSERT_GE(ply.header.size(), 10u);
    EXPECT_EQ(ply.header[0], "ply");
    EXPECT_EQ(ply.header[1], "format binary_little_endian 1.0");
    std::vector<std::string> elements;
    for (const std::string& line : ply.header) {
      if (line.rfind("comment", 0) != 0 && line != "ply" && line.rfind("format", 0) != 0) elements.push_back(line);
    }
    EXPECT_EQ(elements, (std::vector<std::string>{"element vertex 8", "property float x", "property float y",
                                                  "property float z", "property uchar red", "property uchar green",
                                                  "property uchar blue", "end_header"}));
    ASSERT_EQ(ply.data.size(), 8u * 15);

    // The fifth valid pixel in row-major order is (u, v) = (2, 1), depth 5.
    const double u = 2, v = 1, d = 5;
    const double yn = (v - K[5]) / K[4];
    const double xc = d * (u - K[2] - K[1] * yn) / K[0], yc = d * yn, zc = d;
    double expected[3] = {xc, yc, zc};
    if (world) {
      // R^T (X - t), written out for this R.
      const double px = xc - pose[3], py = yc - pose[7], pz = zc - pose[11];
      for (int k = 0; k < 3; ++k) expected[k] = pose[k] * px + pose[4 + k] * py + pose[8 + k] * pz;
    }
    const size_t offset = 4 * 15;
    for (int k = 0; k < 3; ++k) EXPECT_FLOAT_EQ(f32_at(ply.data, offset + 4 * k), float(expected[k])) << k;
    for (int k = 0; k < 3; ++k) EXPECT_EQ(ply.data[offset + 12 + k], colour.rgb[3 * 6 + k]);
    if (world) {
      // Mapping back to the camera gives the camera-frame point.
      const float x = f32_at(ply.data, offset), y = f32_at(ply.data, offset + 4), z = f32_at(ply.data, offset + 8);
      EXPECT_NEAR(pose[0] * x + pose[1] * y + pose[2] * z + pose[3], xc, 1e-5);
      EXPECT_NEAR(pose[4] * x + pose[5] * y + pose[6] * z + pose[7], yc, 1e-5);
      EXPECT_NEAR(pose[8] * x + pose[9] * y + pose[10] * z + pose[11], zc, 1e-5);
    } else {
      // Every camera-frame point has z equal to its depth.
      for (int i = 0; i < 8; ++i) EXPECT_EQ(f32_at(ply.data, 15 * size_t(i) + 8), float(i + 1));
    }
  }
}

// --- Metrics -----------------------------------------------------------------

DepthMap map_of(std::vector<float> values) {
  const int width = static_cast<int>(values.size());
  return DepthMap{width, 1, std::move(values)};
}

TEST(Metrics, UniformRelativeError) {
  // Powers of two times 1.125 are exact in float, so the expected values are exact too.
  const DepthMap gt = map_of({1, 2, 4, 8});
  const DepthMap pred = map_of({1.125f, 2.25f, 4.5f, 9.0f});
  const DepthMetrics m = evaluate_depth(pred, gt, 0.5, 10);
  EXPECT_EQ(m.valid_pixels, 4u);
  EXPECT_EQ(m.invalid_predictions, 0u);
  EXPECT_DOUBLE_EQ(m.abs_rel, 0.125);
  EXPECT_DOUBLE_EQ(m.abs_diff, 0.125 * 15 / 4);
  EXPECT_DOUBLE_EQ(m.sq_rel, 0.015625 * 15 / 4);  // mean(0.125^2 gt)
  EXPECT_DOUBLE_EQ(m.rmse, 0.125 * std::sqrt((1 + 4 + 16 + 64) / 4.0));
  EXPECT_NEAR(m.rmse_log, std::log(1.125), 1e-12);
  EXPECT_EQ(m.a1, 1.0);
  EXPECT_EQ(m.a2, 1.0);
  EXPECT_EQ(m.a3, 1.0);

  // The brief's example: 10% too far everywhere.
  DepthMap far = gt;
  for (float& v : far.values) v *= 1.1f;
  EXPECT_NEAR(evaluate_depth(far, gt, 0, 100).abs_rel, 0.1, 1e-6);
}

TEST(Metrics, ThresholdShares) {
  // 6 exact, 2 at 1.5x (r < 1.25^2), 1 at 1.9x (r < 1.25^3 = 1.953125), 1 at 0.5x (r = 2).
  const DepthMap gt = map_of({2, 2, 2, 2, 2, 2, 2, 2, 2, 2});
  const DepthMap pred = map_of({2, 2, 2, 2, 2, 2, 3, 3, 3.8f, 1});
  const DepthMetrics m = evaluate_depth(pred, gt, 0, 10);
  EXPECT_EQ(m.valid_pixels, 10u);
  EXPECT_DOUBLE_EQ(m.a1, 0.6);
  EXPECT_DOUBLE_EQ(m.a2, 0.8);
  EXPECT_DOUBLE_EQ(m.a3, 0.9);
  EXPECT_NEAR(m.abs_rel, (0.5 + 0.5 + double(1.8f) / 2 + 0.5) / 10, 1e-12);
  EXPECT_NEAR(m.abs_diff, (1 + 1 + double(1.8f) + 1) / 10, 1e-12);
}

TEST(Metrics, ExcludesInvalidAndOutOfRangeGroundTruth) {
  // Wildly wrong predictions wherever the ground truth does not count.
  const DepthMap gt = map_of({0, kNaN, kInf, -1, 0.2f, 20, 0.5f, 10, 4});
  const DepthMap pred = map_of({99, 99, 99, 99, 99, 99, 0.5f, 10, 4.5f});
  const DepthMetrics m = evaluate_depth(pred, gt, 0.5, 10);
  EXPECT_EQ(m.valid_pixels, 3u);  // 0.5 and 10 sit on the range's inclusive ends
  EXPECT_DOUBLE_EQ(m.abs_rel, 0.125 / 3);
  EXPECT_DOUBLE_EQ(m.abs_diff, 0.5 / 3);
  EXPECT_DOUBLE_EQ(m.rmse, std::sqrt(0.25 / 3));
  EXPECT_DOUBLE_EQ(m.a1, 1.0);

  EXPECT_VKDPS_ERROR(evaluate_depth(pred, gt, 11, 12), ErrorCode::InvalidArgument, "no ground-truth pixel");
  EXPECT_VKDPS_ERROR(evaluate_depth(pred, gt, 5, 1), ErrorCode::InvalidArgument, "min_depth <= max_depth");
  EXPECT_VKDPS_ERROR(evaluate_depth(pred, gt, -1, 1), ErrorCode::InvalidArgument, "0 <= min_depth");
  EXPECT_EQ(evaluate_depth(pred, gt, 0.5, std::numeric_limits<double>::infinity()).valid_pixels, 4u);
}

TEST(Metrics, InvalidPredictionsCountAgainstTheMethod) {
  const DepthMap gt = map_of({2, 2, 2, 2});
  const DepthMap pred = map_of({2, 0, kNaN, -3});
  const DepthMetrics m = evaluate_depth(pred, gt, 0, 10);
  EXPECT_EQ(m.valid_pixels, 4u);
  EXPECT_EQ(m.invalid_predictions, 3u);
  const double e = kInvalidPredictionDepth;
  EXPECT_DOUBLE_EQ(m.abs_rel, 3 * (2 - e) / 2 / 4);
  EXPECT_DOUBLE_EQ(m.abs_diff, 3 * (2 - e) / 4);
  EXPECT_DOUBLE_EQ(m.rmse, std::sqrt(3 * (2 - e) * (2 - e) / 4));
  EXPECT_NEAR(m.rmse_log, std::sqrt(3 * std::pow(std::log(2 / e), 2) / 4), 1e-12);
  EXPECT_DOUBLE_EQ(m.a1, 0.25);
  EXPECT_DOUBLE_EQ(m.a3, 0.25);
}

TEST(Metrics, SizeMismatch) {
  const DepthMap a{4, 3, std::vector<float>(12, 1)}, b{3, 4, std::vector<float>(12, 1)};
  EXPECT_VKDPS_ERROR(evaluate_depth(a, b, 0, 10), ErrorCode::InvalidArgument, "4x3", "3x4");
  const DepthMap malformed{4, 3, std::vector<float>(11, 1)};
  EXPECT_VKDPS_ERROR(evaluate_depth(malformed, a, 0, 10), ErrorCode::InvalidArgument, "11 values");
}

TEST(Metrics, JsonAndTable) {
  const DepthMetrics m = evaluate_depth(map_of({2, 2, 2, 0}), map_of({2, 2.5f, 2, 2}), 0, 10);
  const auto json = nlohmann::json::parse(metrics_json(m));
  EXPECT_DOUBLE_EQ(json.at("abs_rel").get<double>(), m.abs_rel);
  EXPECT_DOUBLE_EQ(json.at("rmse_log").get<double>(), m.rmse_log);
  EXPECT_DOUBLE_EQ(json.at("a1").get<double>(), m.a1);
  EXPECT_EQ(json.at("valid_pixels").get<size_t>(), 4u);
  EXPECT_EQ(json.at("invalid_predictions").get<size_t>(), 1u);
  EXPECT_EQ(json.size(), 13u);
  EXPECT_EQ(json.at("scale").get<double>(), 1.0);
  // The range scored is part of every result.
  EXPECT_EQ(json.at("min_depth").get<double>(), 0.0);
  EXPECT_EQ(json.at("max_depth").get<double>(), 10.0);

  const std::string table = metrics_table(m);
  std::istringstream lines(table);
  std::vector<std::string> rows;
  for (std::string line; std::getline(lines, line);) rows.push_back(line);
  ASSERT_EQ(rows.size(), 10u);
  EXPECT_EQ(rows[0].rfind("abs_rel", 0), 0u);
  EXPECT_EQ(rows[9].rfind("range", 0), 0u);
  EXPECT_NE(rows[9].find("0-10"), std::string::npos) << rows[9];
  EXPECT_EQ(rows[5].rfind("a1", 0), 0u);
  // Values are right-aligned in one column.
  for (const std::string& row : rows) EXPECT_EQ(row.find("  ", 20), 20u) << row;
}

}  // namespace
}  // namespace vkdps::io
