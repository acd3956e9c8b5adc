// Scene reconstruction without a device: pair files, neighbour selection,
// filtering and fusion on synthetic scenes with exact depth, the PLY and
// COLMAP workspace formats, reconstruct.json's reader; and on the device a
// small reconstruction's report and its outputs read back.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <random>
#include <unistd.h>

#include "vkdps/io/depth_io.hpp"
#include "vkdps/io/image.hpp"
#include "vkdps/io/reconstruction.hpp"
#include "vkdps/io/scene.hpp"
#include "recon/colmap_workspace.hpp"
#include "recon/fusion.hpp"
#include "recon/pairs.hpp"
#include "recon/reconstruct.hpp"
#include "recon/view_selection.hpp"
#include "source_dir.hpp"
#include "vkdps/error.hpp"

namespace vkdps::recon {
namespace {

namespace fs = std::filesystem;

class TempDir : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("vkdps_recon_" + std::to_string(::getpid()) + "_" +
                                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  std::string write(const std::string& name, const std::string& text) {
    const std::string path = (dir_ / name).string();
    std::ofstream(path) << text;
    return path;
  }
  fs::path dir_;
};

// ---------------------------------------------------------------- pairs

using PairsTest = TempDir;

TEST_F(PairsTest, RoundTrip) {
  const PairList pairs = {{0, {{2, 10.5}, {1, 3}}}, {2, {}}, {1, {{0, 0.25}}}};
  const std::string path = (dir_ / "pair.txt").string();
  write_pairs(path, pairs);
  const PairList back = read_pairs(path, 3);
  ASSERT_EQ(back.size(), 3u);
  EXPECT_EQ(format_pairs(back), format_pairs(pairs));
  EXPECT_EQ(format_pairs(pairs), "3\n0\n2 2 10.5 1 3\n2\n0\n1\n1 0 0.25\n");
}

void expect_rejected(const std::string& path, size_t views, const std::string& message) {
  try {
    read_pairs(path, views);
    FAIL() << "accepted " << path;
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::InvalidInput);
    EXPECT_NE(std::string(e.what()).find(message), std::string::npos) << e.what();
  }
}

TEST_F(PairsTest, MalformedFilesNameTheLine) {
  expect_rejected(write("a", "2\n0\n1 1 5\n1\n1 x 5\n"), 2, "a:5: expected a non-negative integer");
  expect_rejected(write("b", "1\n0\n1 7 5\n"), 3, "b:3: a neighbour view index 7 is out of range");
  expect_rejected(write("c", "1\n0\n1 0 5\n"), 3, "c:3: view 0 is listed as its own neighbour");
  expect_rejected(write("d", "1\n0\n2 1 5 1 4\n"), 3, "d:3: neighbour 1 listed twice");
  expect_rejected(write("e", "2\n0\n1 1 5\n"), 3, "e:3: expected a reference view index, found the end");
  expect_rejected(write("f", "1\n0\n1 1 5\n2\n"), 3, "f:4: data after the 1 entries");
  expect_rejected(write("g", "1\n0\n1 1 nan\n"), 3, "g:3: expected a finite number");
  expect_rejected(write("h", "2\n0\n1 1 5\n0\n1 2 5\n"), 3, "h:4: reference view 0 has a second entry");
  expect_rejected((dir_ / "missing").string(), 3, "missing: cannot open");
}

// Issue 43: a pair file is bounded by its scene (at most every other view a
// neighbour of each, a few bytes a number) and refused by its size before it is read.
TEST_F(PairsTest, AFileBeyondItsScenesBudgetIsRefusedBySize) {
  const std::string valid = "1\n0\n2 1 5 2 4\n";
  EXPECT_EQ(read_pairs(write("valid", valid + std::string(1000, ' ')), 3).size(), 1u);
  expect_rejected(write("padded", valid + std::string(size_t{1} << 20, ' ')), 3,
                  "a pair file of a scene of 3 views may have");
}

// Issue 43: the library (which the Python module calls) checks the options'
// ranges itself, naming the option, before reading anything or writing OUT.
using ReconstructOptionsTest = TempDir;

TEST_F(ReconstructOptionsTest, OutOfRangeOptionsAreNamedBeforeAnything) {
  const auto expect_refused = [&](const std::function<void(ReconstructOptions&)>& change, const std::string& what) {
    ReconstructOptions o;
    o.scene = (source_dir() / "samples" / "hololens_seq_5").string();
    o.out = (dir_ / "out").string();
    o.method = Method::Classic;
    o.quiet = true;
    change(o);
    try {
      reconstruct(o);
      ADD_FAILURE() << "accepted " << what;
    } catch (const Error& e) {
      EXPECT_EQ(e.code(), ErrorCode::InvalidArgument) << e.what();
      EXPECT_NE(std::string(e.what()).find(what), std::string::npos) << e.what();
    }
    EXPECT_FALSE(fs::exists(dir_ / "out")) << what;
  };
  expect_refused([](ReconstructOptions& o) { o.labels = 0; }, "labels 0: expected 2 to 1024");
  expect_refused([](ReconstructOptions& o) { o.labels = 1; }, "labels 1");
  expect_refused([](ReconstructOptions& o) { o.neighbours = -1; }, "neighbours -1");
  expect_refused([](ReconstructOptions& o) { o.every = -2; }, "every -2");
  expect_refused([](ReconstructOptions& o) { o.min_depth = NAN; }, "min_depth nan");
  expect_refused([](ReconstructOptions& o) { o.min_depth = 0; }, "min_depth 0");
  expect_refused([](ReconstructOptions& o) { o.scale = -1; }, "scale -1");
  expect_refused([](ReconstructOptions& o) { o.fusion.min_confidence = 2; }, "min_confidence 2");
  expect_refused([](ReconstructOptions& o) { o.fusion.max_reprojection_error = 0; }, "max_reprojection_error 0");
  FusionOptions fusion;
  fusion.min_consistent = -1;
  EXPECT_THROW(fuse_output((dir_ / "out").string(), fusion, true), Error);
}

// ---------------------------------------------------------------- synthetic cameras

// A camera at `centre` looking along +z rotated by `yaw` degrees about y.
std::array<double, 12> pose_at(const Eigen::Vector3d& centre, double yaw_deg = 0) {
  const Eigen::Matrix3d R_wc = Eigen::AngleAxisd(yaw_deg * M_PI / 180, Eigen::Vector3d::UnitY()).toRotationMatrix();
  const Eigen::Matrix3d R = R_wc.transpose();  // world to camera
  const Eigen::Vector3d t = -R * centre;
  std::array<double, 12> pose{};
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) pose[4 * r + c] = R(r, c);
    pose[4 * r + 3] = t[r];
  }
  return pose;
}

constexpr int kW = 64, kH = 48;
const std::array<double, 9> kK = {60, 0, 31.5, 0, 60, 23.5, 0, 0, 1};

io::Scene line_of_cameras(const std::vector<std::array<double, 12>>& poses) {
  io::Scene scene{"synthetic", "demon", {}};
  for (size_t i = 0; i < poses.size(); ++i) {
    std::string name = "v";
    name += std::to_string(i);  // "v" + to_string trips GCC 12's -Wrestrict (a false positive)
    scene.views.push_back({name, "", kK, poses[i], kW, kH, i + 1});
  }
  return scene;
}

TEST(ViewSelection, FromPosesPrefersUsefulBaselinesAndDropsViewsFacingAway) {
  // Cameras 3 cm apart on a line, all looking along +z but view 5, which looks backwards.
  std::vector<std::array<double, 12>> poses;
  for (int i = 0; i < 5; ++i) poses.push_back(pose_at({0.03 * i, 0, 0}));
  poses.push_back(pose_at({0.06, 0, 0}, 180));
  const io::Scene scene = line_of_cameras(poses);
  const std::vector<ViewSize> sizes(scene.views.size(), ViewSize{kW, kH, kK});
  ViewSelectionOptions options;
  options.min_depth = 0.5;
  options.max_depth = 32;
  const PairList pairs = select_neighbours(scene, sizes, {}, {0, 1, 5}, options);
  ASSERT_EQ(pairs.size(), 3u);
  // View 0: every other forward camera is usable, the one facing away is not.
  ASSERT_EQ(pairs[0].neighbours.size(), 4u);
  for (const auto& n : pairs[0].neighbours) EXPECT_NE(n.view, 5u);
  // The triangulation-angle score prefers wider baselines up to ~5 degrees (at
  // the swept depths, mostly 0.5-3 m): from view 1, view 3 or 4 (6 or 9 cm to
  // the right) first; then view 0 (3 cm to the left), on the other side,
  // before the remaining one on the right.
  ASSERT_EQ(pairs[1].neighbours.size(), 4u);
  const size_t first = pairs[1].neighbours[0].view, second = pairs[1].neighbours[1].view;
  EXPECT_TRUE(first == 3 || first == 4) << first;
  EXPECT_EQ(second, 0u) << "after " << first;
  // View 5 has nobody looking its way.
  EXPECT_TRUE(pairs[2].neighbours.empty());
}

TEST(ViewSelection, FromPosesPeaksAtThreeDegrees) {
  // Cameras 2 cm apart on a line, all looking along +z; from view 0 the best
  // is the one whose triangulation angles over the swept depths (0.5-32 m)
  // sit nearest theta0: 3 deg by default for the pose-based choice
  // (view_selection.hpp), a wider baseline with MVSNet's 5 deg.
  std::vector<std::array<double, 12>> poses;
  for (int i = 0; i < 12; ++i) poses.push_back(pose_at({0.02 * i, 0, 0}));
  const io::Scene scene = line_of_cameras(poses);
  const std::vector<ViewSize> sizes(scene.views.size(), ViewSize{kW, kH, kK});
  ViewSelectionOptions options;
  const size_t by_default = select_neighbours(scene, sizes, {}, {0}, options)[0].neighbours.at(0).view;
  options.pose_angle_deg = 5;
  const size_t at_five = select_neighbours(scene, sizes, {}, {0}, options)[0].neighbours.at(0).view;
  EXPECT_EQ(by_default, 4u);  // 8 cm
  EXPECT_EQ(at_five, 7u);     // 14 cm
}

TEST(ViewSelection, FromSparsePointsCountsSharedPointsWeightedByAngle) {
  std::vector<std::array<double, 12>> poses;
  for (int i = 0; i < 4; ++i) poses.push_back(pose_at({0.1 * i, 0, 0}));
  const io::Scene scene = line_of_cameras(poses);
  const std::vector<ViewSize> sizes(scene.views.size(), ViewSize{kW, kH, kK});
  // Views 0 and 3 share many points; 0 and 1 share one.
  std::vector<SparsePoint> points;
  for (int i = 0; i < 20; ++i) points.push_back({{0.1 * i, 0, 2}, {0, 3}});
  points.push_back({{0, 0, 2}, {0, 1}});
  const PairList pairs = select_neighbours(scene, sizes, points, {0}, {});
  ASSERT_EQ(pairs[0].neighbours.size(), 2u);
  EXPECT_EQ(pairs[0].neighbours[0].view, 3u);
  EXPECT_EQ(pairs[0].neighbours[1].view, 1u);
  EXPECT_GT(pairs[0].neighbours[0].score, 10 * pairs[0].neighbours[1].score);
}

// ---------------------------------------------------------------- fusion

// A view of the plane z = 2 (world), depth exact, confidence 1.
FusionView plane_view(const std::string& name, const std::array<double, 12>& pose) {
  FusionView v;
  v.name = name;
  v.width = kW;
  v.height = kH;
  v.K = kK;
  v.pose = pose;
  v.depth.assign(kW * kH, 0.0f);
  v.confidence.assign(kW * kH, 1.0f);
  v.rgb.assign(3 * kW * kH, 128);
  Eigen::Matrix3d R;
  Eigen::Vector3d t;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) R(r, c) = pose[4 * r + c];
    t[r] = pose[4 * r + 3];
  }
  const Eigen::Vector3d centre = -R.transpose() * t;
  for (int y = 0; y < kH; ++y)
    for (int x = 0; x < kW; ++x) {
      const Eigen::Vector3d ray = R.transpose() * Eigen::Vector3d((x - kK[2]) / kK[0], (y - kK[5]) / kK[4], 1);
      const double s = (2 - centre.z()) / ray.z();  // camera-frame z of the hit is s
      v.depth[y * kW + x] = static_cast<float>(s);
    }
  return v;
}

std::vector<FusionView> three_plane_views() {
  std::vector<FusionView> views = {plane_view("a", pose_at({0, 0, 0})), plane_view("b", pose_at({0.1, 0, 0})),
                                   plane_view("c", pose_at({-0.1, 0, 0}))};
  views[0].neighbours = {1, 2};
  views[1].neighbours = {0, 2};
  views[2].neighbours = {0, 1};
  return views;
}

size_t kept_count(const std::vector<uint8_t>& kept) {
  size_t n = 0;
  for (uint8_t k : kept) n += k;
  return n;
}

TEST(Fusion, ExactDepthIsKeptWhereTheNeighboursSeeIt) {
  const auto views = three_plane_views();
  const FusionResult result = fuse(views, {});
  // View a sees the plane's middle, which both others see too, except near the
  // left and right edges (each neighbour is shifted by 0.1 m = 3 px at 2 m).
  EXPECT_GT(kept_count(result.kept[0]), size_t(0.85 * kW * kH));
  EXPECT_EQ(result.points.size(), kept_count(result.kept[0]) + kept_count(result.kept[1]) + kept_count(result.kept[2]));
  for (const auto& p : result.points) {
    ASSERT_NEAR(p.z, 2.0f, 1e-4f);
    // The plane faces the cameras, which look along +z: its normal is -z.
    ASSERT_NEAR(p.nz, -1.0f, 1e-3f);
    ASSERT_EQ(p.r, 128);
  }
  // Normal maps, camera frame: also -z, unit length.
  const size_t plane = kW * kH;
  EXPECT_NEAR(result.normals[0][2 * plane + 10 * kW + 10], -1.0f, 1e-3f);
}

TEST(Fusion, InconsistentOrUnconfidentPixelsAreDropped) {
  auto views = three_plane_views();
  // View a is 3% too far on its left half (beyond the 2% relative depth error),
  // and unconfident on its bottom rows.
  for (int y = 0; y < kH; ++y)
    for (int x = 0; x < kW / 2; ++x) views[0].depth[y * kW + x] *= 1.03f;
  for (int y = kH - 8; y < kH; ++y)
    for (int x = 0; x < kW; ++x) views[0].confidence[y * kW + x] = 0.1f;
  const FusionResult result = fuse(views, {});
  for (int y = 0; y < kH; ++y)
    for (int x = 0; x < kW; ++x) {
      const bool kept = result.kept[0][y * kW + x];
      if (x < kW / 2 || y >= kH - 8) {
        ASSERT_FALSE(kept) << x << "," << y;
      }
    }
  EXPECT_GT(kept_count(result.kept[0]), size_t(0.3 * kW * kH));
  // With two consistent neighbours required instead of one, b and c lose the
  // pixels where they agree with each other but not with a.
  FusionOptions strict;
  strict.min_consistent = 2;
  EXPECT_LT(kept_count(fuse(views, strict).kept[1]), kept_count(result.kept[1]));
}

// Normals on noisy depth, as real methods give it: two slanted planes meeting in a step at
// x = 32 (the right one 30% farther), depth with 1% noise, every pixel kept (no neighbour
// needed). The fitted normals stay within 5 degrees of each pixel's own plane, beside the step
// too; one-pixel differences of the same depth are tens of degrees off.
TEST(Fusion, NormalsFitTheSurfaceThroughNoiseAndKeepEdges) {
  FusionView v = plane_view("a", pose_at({0, 0, 0}));
  const Eigen::Vector3d left = Eigen::Vector3d(0.5, 0.2, -1).normalized();
  const Eigen::Vector3d right = Eigen::Vector3d(-0.4, 0.3, -1).normalized();
  std::mt19937 rng(3);
  std::normal_distribution<double> noise(0.0, 0.01);
  for (int y = 0; y < kH; ++y)
    for (int x = 0; x < kW; ++x) {
      // Plane n . X = n . (0, 0, distance) through the ray (x, y): X = s (ray), s its depth.
      const Eigen::Vector3d ray((x - kK[2]) / kK[0], (y - kK[5]) / kK[4], 1);
      const Eigen::Vector3d& n = x < kW / 2 ? left : right;
      const double distance = x < kW / 2 ? 2.0 : 2.6;
      v.depth[y * kW + x] = static_cast<float>(n.z() * distance / n.dot(ray) * (1 + noise(rng)));
    }
  FusionOptions all;
  all.min_consistent = 0;
  const ViewFusion fused = fuse_view(v, {}, all);
  const size_t plane = kW * kH;
  int near = 0, total = 0, step_near = 0, step_total = 0;
  for (int y = 0; y < kH; ++y)
    for (int x = 0; x < kW; ++x) {
      const size_t i = y * kW + x;
      ASSERT_TRUE(fused.kept[i]);
      const Eigen::Vector3d n(fused.normals[i], fused.normals[plane + i], fused.normals[2 * plane + i]);
      ASSERT_NEAR(n.norm(), 1.0, 1e-5);
      const double angle = std::acos(std::min(1.0, n.dot(x < kW / 2 ? left : right))) * 180 / M_PI;
      ++total;
      near += angle < 5;
      if (std::abs(x - kW / 2) <= 2) ++step_total, step_near += angle < 5;  // the 5 columns around the step
    }
  EXPECT_GT(near, 0.95 * total);
  EXPECT_GT(step_near, 0.9 * step_total);
  std::printf("normals within 5 degrees: %d of %d, beside the step %d of %d\n", near, total, step_near, step_total);
}

TEST(Fusion, RejectsMismatchedArrays) {
  auto views = three_plane_views();
  views[1].confidence.pop_back();
  EXPECT_THROW(fuse(views, {}), Error);
  views = three_plane_views();
  views[0].neighbours.push_back(7);
  EXPECT_THROW(fuse(views, {}), Error);
}

using FusedPlyTest = TempDir;

// Statistical outlier removal keeps a surface's points and drops the few far from
// everything, the same ones every time; the writer leaves them out of the file.
TEST_F(FusedPlyTest, OutliersFarFromTheSurfaceAreRemoved) {
  std::vector<FusedPoint> points;
  std::mt19937 random(7);
  std::uniform_real_distribution<float> jitter(-0.01f, 0.01f);
  for (int y = 0; y < 40; ++y)
    for (int x = 0; x < 40; ++x)
      points.push_back({0.05f * x + jitter(random), 0.05f * y, 5 + jitter(random), 0, 0, -1, 1, 2, 3});
  for (int i = 0; i < 6; ++i) points.push_back({10.0f * i - 20, 40, 160, 0, 0, -1, 9, 9, 9});
  // A clump of 12 far points, each with its nearest 8 within the clump (as a blob of wrong
  // depth fuses): only neighbours beyond the clump tell them from the surface.
  for (int i = 0; i < 12; ++i) points.push_back({30 + 0.05f * (i % 4), 30 + 0.05f * (i / 4), 120, 0, 0, -1, 9, 9, 9});
  std::vector<float> xyz;
  for (const auto& p : points) xyz.insert(xyz.end(), {p.x, p.y, p.z});
  const FusionOptions defaults;
  const std::vector<uint8_t> kept = statistical_inliers(xyz, defaults.outlier_neighbours, defaults.outlier_std_ratio);
  ASSERT_EQ(kept.size(), points.size());
  for (size_t i = 0; i < 1600; ++i) EXPECT_EQ(kept[i], 1) << "surface point " << i;
  for (size_t i = 1600; i < points.size(); ++i) EXPECT_EQ(kept[i], 0) << "outlier " << i;
  EXPECT_EQ(statistical_inliers(xyz, defaults.outlier_neighbours, defaults.outlier_std_ratio), kept);
  EXPECT_EQ(statistical_inliers(xyz, 0, 6.0), std::vector<uint8_t>(points.size(), 1)) << "0 neighbours: off";
  const std::vector<uint8_t> eight = statistical_inliers(xyz, 8, 6.0);
  EXPECT_EQ(std::count(eight.begin() + 1606, eight.end(), 1), 12) << "8 neighbours keep the clump";

  FusedPlyWriter writer((dir_ / "fused.ply").string());
  writer.add(points);
  writer.finish(defaults.outlier_neighbours, defaults.outlier_std_ratio);
  EXPECT_EQ(writer.count(), 1600u);
  EXPECT_EQ(writer.removed(), 18u);
  const auto back = read_fused_ply((dir_ / "fused.ply").string());
  ASSERT_EQ(back.size(), 1600u);
  EXPECT_EQ(back.back().x, points[1599].x);
}

TEST_F(FusedPlyTest, RoundTripAndRejectsOtherFiles) {
  const std::vector<FusedPoint> points = {{1, 2, 3, 0, 0, -1, 10, 20, 30}, {-1.5f, 0, 7, 1, 0, 0, 255, 0, 1}};
  const std::string path = (dir_ / "fused.ply").string();
  write_fused_ply(path, points);
  const auto back = read_fused_ply(path);
  ASSERT_EQ(back.size(), 2u);
  for (size_t i = 0; i < 2; ++i) {
    const auto &a = back[i], &b = points[i];
    EXPECT_TRUE(a.x == b.x && a.y == b.y && a.z == b.z && a.nx == b.nx && a.ny == b.ny && a.nz == b.nz && a.r == b.r &&
                a.g == b.g && a.b == b.b)
        << i;
  }
  std::string text;
  {
    std::ifstream in(path, std::ios::binary);
    text.assign(std::istreambuf_iterator<char>(in), {});
  }
  write("truncated.ply", text.substr(0, text.size() - 1));
  EXPECT_THROW(read_fused_ply((dir_ / "truncated.ply").string()), Error);
  write("ascii.ply", "ply\nformat ascii 1.0\nelement vertex 0\nend_header\n");
  EXPECT_THROW(read_fused_ply((dir_ / "ascii.ply").string()), Error);
}

// A read of the writer's own point file that comes back short (EIO,
// the file cut short) must fail, not give a PLY whose header announces points
// its body lacks.
TEST_F(FusedPlyTest, APointFileThatReadsBackShortFailsTheCloud) {
  const std::string path = (dir_ / "fused.ply").string();
  FusedPlyWriter writer(path);
  writer.add(std::vector<FusedPoint>(1000, {1, 2, 3, 0, 0, -1, 10, 20, 30}));
  std::vector<fs::path> bodies;
  for (const auto& entry : fs::directory_iterator(dir_))
    if (entry.path().filename().string().rfind("fused.ply.points-", 0) == 0) bodies.push_back(entry.path());
  ASSERT_EQ(bodies.size(), 1u);
  // finish() reads the file back by its name: a shorter file put in its place
  // reads back as one cut short would (the writer's stream still holds the old one).
  write("short", std::string(100, 'x'));
  fs::rename(dir_ / "short", bodies[0]);
  try {
    writer.finish();
    ADD_FAILURE() << "finish() accepted a point file that read back short";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("reading back"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(path));
}

// ---------------------------------------------------------------- COLMAP workspace

using ColmapWorkspaceTest = TempDir;

TEST_F(ColmapWorkspaceTest, MatFormatAndLayout) {
  const float values[6] = {1, 2, 3, 4, 5, 6};
  const auto bytes = colmap_mat_bytes(3, 1, 2, values);
  const std::string header = "3&1&2&";
  ASSERT_EQ(bytes.size(), header.size() + 24);
  EXPECT_EQ(std::string(bytes.begin(), bytes.begin() + header.size()), header);
  float second;
  std::memcpy(&second, bytes.data() + header.size() + 4, 4);
  EXPECT_EQ(second, 2.0f);

  const auto views = three_plane_views();
  const FusionResult fused = fuse(views, {});
  write_colmap_workspace(dir_.string(), views, fused);
  for (const char* file : {"sparse/cameras.txt", "sparse/images.txt", "sparse/points3D.txt", "stereo/fusion.cfg",
                           "images/a", "stereo/depth_maps/a.geometric.bin", "stereo/normal_maps/c.geometric.bin"})
    EXPECT_TRUE(fs::is_regular_file(dir_ / file)) << file;
  EXPECT_EQ(fs::file_size(dir_ / "stereo/depth_maps/b.geometric.bin"), std::string("64&48&1&").size() + 4 * kW * kH);
  // The sparse model reads back as the same cameras (vkdps's own COLMAP loader).
  fs::create_directories(dir_ / "images");
  const io::Scene scene = io::load_scene(dir_.string());
  ASSERT_EQ(scene.views.size(), 3u);
  for (int k = 0; k < 9; ++k) EXPECT_NEAR(scene.views[1].K[k], kK[k], 1e-12);
  for (int k = 0; k < 12; ++k) EXPECT_NEAR(scene.views[1].pose[k], views[1].pose[k], 1e-9);
}

// Issue 43: a COLMAP image name with an extension OpenCV cannot write (its
// data PNG or JPEG) is written under its name as PNG, not refused after every
// view was computed; a JPEG name stays JPEG.
TEST_F(ColmapWorkspaceTest, ImagesWithExtensionsOpenCvCannotWriteAreWrittenAsPng) {
  auto views = three_plane_views();
  views[0].name = "a.weird";
  views[1].name = "b.JPG";
  views[2].name = "c.png.v2";
  write_colmap_workspace(dir_.string(), views, fuse(views, {}));
  const auto head = [&](const char* name) {
    std::ifstream in(dir_ / "images" / name, std::ios::binary);
    std::string bytes(4, '\0');
    in.read(bytes.data(), 4);
    return bytes;
  };
  EXPECT_EQ(head("a.weird"), "\x89PNG");
  EXPECT_EQ(head("c.png.v2"), "\x89PNG");
  EXPECT_EQ(head("b.JPG").substr(0, 2), "\xff\xd8");
}

// ---------------------------------------------------------------- the report and the reader

using ReconstructReportTest = TempDir;

ReconstructOptions small_classic_run(const fs::path& out) {
  ReconstructOptions o;
  o.scene = (source_dir() / "samples" / "hololens_seq_5").string();
  o.out = out.string();
  o.method = Method::Classic;
  o.size = "160x128";
  o.labels = 8;
  o.quiet = true;
  return o;
}

// Issue 44: reconstruct() returns what it did, a first run and a rerun alike.
TEST_F(ReconstructReportTest, CountsTheViewsOfAFirstRunAndOfReruns) {
  const ReconstructOptions o = small_classic_run(dir_ / "out");
  const ReconstructReport first = reconstruct(o);
  EXPECT_EQ(first.exit_code(), 0);
  EXPECT_EQ(first.validation_messages, 0u);
  EXPECT_EQ(first.done, 5u);
  EXPECT_EQ(first.already_complete, 0u);
  EXPECT_TRUE(first.skipped.empty());
  EXPECT_EQ(first.images_decoded, 5u);
  ASSERT_EQ(first.view_seconds.size(), 5u);
  double view_total = 0;
  for (const auto& v : first.view_seconds) {
    EXPECT_GT(v.seconds, 0) << v.name;
    view_total += v.seconds;
  }
  EXPECT_EQ(first.view_seconds[0].name, "00150.png");
  EXPECT_GE(first.seconds, view_total);
  ASSERT_TRUE(first.fused.has_value());
  EXPECT_EQ(first.fused->points, read_fused_ply((dir_ / "out" / "fused.ply").string()).size());
  EXPECT_GT(first.fused->points, 1000u);

  const ReconstructReport rerun = reconstruct(o);
  EXPECT_EQ(rerun.done, 0u);
  EXPECT_EQ(rerun.already_complete, 5u);
  EXPECT_TRUE(rerun.view_seconds.empty());
  ASSERT_TRUE(rerun.fused.has_value());
  EXPECT_EQ(rerun.fused->points, first.fused->points);  // fusion does not depend on timing

  fs::remove(dir_ / "out" / "depth" / "00154.npy");
  const ReconstructReport resumed = reconstruct(o);
  EXPECT_EQ(resumed.done, 1u);
  EXPECT_EQ(resumed.already_complete, 4u);
  ASSERT_EQ(resumed.view_seconds.size(), 1u);
  EXPECT_EQ(resumed.view_seconds[0].name, "00154.png");
  const FuseReport fused = fuse_output(o.out, o.fusion, true);
  EXPECT_EQ(fused.points, resumed.fused->points);
  EXPECT_EQ(fused.outliers_removed, resumed.fused->outliers_removed);
}

using ReconstructionReaderTest = TempDir;

// Issue 44: io::read_reconstruction lists what reconstruct wrote, and the
// paths it gives hold the maps.
TEST_F(ReconstructionReaderTest, ReadsWhatReconstructWrote) {
  const ReconstructOptions o = small_classic_run(dir_ / "out");
  reconstruct(o);
  fs::remove(dir_ / "out" / "confidence" / "00156.npy");
  const io::Reconstruction r = io::read_reconstruction(o.out);
  EXPECT_EQ(r.folder, o.out);
  EXPECT_EQ(fs::path(r.scene), fs::absolute(o.scene).lexically_normal());
  EXPECT_EQ(r.method, Method::Classic);
  EXPECT_EQ(r.width, 160);
  EXPECT_EQ(r.height, 128);
  EXPECT_EQ(r.scale, 0);
  EXPECT_EQ(r.unit, "units");  // a COLMAP model without a scale
  EXPECT_EQ(r.labels, 8);
  EXPECT_EQ(r.neighbours, kDefaultNeighbours);
  ASSERT_EQ(r.views.size(), 5u);
  for (size_t i = 0; i < r.views.size(); ++i) {
    const io::ReconstructionView& v = r.views[i];
    EXPECT_EQ(v.index, i);
    EXPECT_EQ(v.stem, fs::path(v.name).stem().string());
    EXPECT_EQ(v.complete, v.name != "00156.png") << v.name;
    EXPECT_GT(v.min_depth, 0) << v.name;
    EXPECT_TRUE(v.normals.empty());
    EXPECT_EQ(v.depth, (dir_ / "out" / "depth" / (v.stem + ".npy")).string());
    const DepthMap depth = io::read_depth(v.depth);
    EXPECT_EQ(depth.width, 160);
    EXPECT_EQ(depth.height, 128);
    const io::ImageSize mask = io::read_image_size(v.mask);
    EXPECT_EQ(mask.width, 160);
  }
  EXPECT_EQ(r.views[0].name, "00150.png");
  EXPECT_EQ(read_pairs(r.pairs, 5).size(), 5u);
  EXPECT_TRUE(fs::is_regular_file(r.fused_ply));
  EXPECT_TRUE(fs::is_directory(r.colmap));
  EXPECT_EQ(read_reconstruction_record((dir_ / "out" / "reconstruct.json").string()).views.size(), 5u);
}

// Issue 44: a reconstruct.json that vkdps did not write is refused, naming
// the file and what is wrong, before any path of it is used.
TEST_F(ReconstructionReaderTest, RefusesMalformedRecords) {
  const std::string scene = (source_dir() / "samples" / "hololens_seq_5").string();
  const std::string head = "{\"scene\": \"" + scene + "\", \"method\": \"classic\", \"width\": 0, \"height\": 0, ";
  const auto expect_refused = [&](const std::string& text, const std::string& what) {
    fs::remove_all(dir_ / "out");
    fs::create_directories(dir_ / "out");
    if (!text.empty()) write("out/reconstruct.json", text);
    try {
      io::read_reconstruction((dir_ / "out").string());
      ADD_FAILURE() << "accepted " << text;
    } catch (const Error& e) {
      EXPECT_EQ(e.code(), ErrorCode::InvalidInput) << e.what();
      EXPECT_NE(std::string(e.what()).find((dir_ / "out" / "reconstruct.json").string()), std::string::npos)
          << e.what();
      EXPECT_NE(std::string(e.what()).find(what), std::string::npos) << e.what();
    }
  };
  expect_refused("", "no such file");
  expect_refused("{\"scene\": ", "not a reconstruct.json written by vkdps reconstruct");
  expect_refused(std::string(64, '['), "nested deeper than 8 levels");
  expect_refused(head + "\"views\": 3}", "not a reconstruct.json");
  expect_refused(head + "\"views\": [{\"name\": \"a.png\"}]}", "not a reconstruct.json");  // no index
  expect_refused(head + "\"views\": [{\"index\": 0, \"name\": \"a.png\", \"stem\": \"../../a\"}]}",
                 "view a.png has the stem '../../a', not 'a'");
  expect_refused(head + "\"views\": [{\"index\": -1, \"name\": \"a.png\"}]}", "the index of view a.png -1");
  expect_refused(head + "\"views\": [{\"index\": 1e300, \"name\": \"a.png\"}]}", "the index of view a.png 1e+300");
  expect_refused(head + "\"views\": [{\"index\": 0.5, \"name\": \"a.png\"}]}", "is not an integer");
  expect_refused(head + "\"labels\": 1e20, \"views\": []}", "labels 1e+20 is not an integer from 0 to 1024");
  expect_refused("{\"scene\": \"" + scene + "\", \"width\": 1e20, \"height\": 0, \"views\": []}", "width 1e+20");
  expect_refused(head + "\"scale\": -1, \"views\": []}", "scale -1 is not a number from 0 to 1e30");
  expect_refused("{\"scene\": \"" + scene + "\", \"method\": \"nope\", \"width\": 0, \"height\": 0, \"views\": []}",
                 "nope");
  // What a hand-written record of the required fields gives: no views, the defaults.
  write("out/reconstruct.json", head + "\"views\": []}");
  const io::Reconstruction r = io::read_reconstruction((dir_ / "out").string());
  EXPECT_TRUE(r.views.empty());
  EXPECT_EQ(r.unit, "units");
  EXPECT_EQ(r.neighbours, 0);
}

}  // namespace
}  // namespace vkdps::recon
