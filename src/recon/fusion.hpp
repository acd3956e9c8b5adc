// Depth-map filtering and fusion into one point cloud, after MVSNet's filter
// (depthfusion.py / eval.py) and COLMAP's stereo_fusion:
//
// A pixel p of reference view r with depth d is kept when
//  1. its confidence (the softmax mass around the regressed label) is at least
//     min_confidence, and
//  2. it is geometrically consistent with at least min_consistent of r's
//     neighbours s: its 3D point X, projected into s, lands on a pixel q
//     (nearest) with a valid depth; q back-projected with that depth and
//     projected back into r lands within max_reprojection_error pixels of p
//     with a depth within max_relative_depth_error * d of d.
// The fused point is the mean of X and the consistent neighbours' points (it
// averages the views' independent errors), coloured from r's image, with
// r's normal (a plane fitted to the kept depth around the pixel) rotated to
// the world.
// Every view contributes its own kept pixels, so a surface seen by several
// views has several nearby points, as MVSNet's clouds do.
#pragma once

#include <array>
#include <cstdint>
#include <cstdio>
#include <string>
#include <vector>

namespace vkdps::recon {

// Defaults chosen with the classic method (README, "Whole scenes"): one
// agreeing neighbour out of up to ten, within 2% in depth and a pixel, keeps
// far more of the ground truth than two do at nearly the same accuracy
// (COLMAP's stereo_fusion, with many more views, asks for more).
struct FusionOptions {
  float min_confidence = 0.3f;
  int min_consistent = 1;
  double max_relative_depth_error = 0.02;
  double max_reprojection_error = 1.0;  // pixels
  // Statistical outlier removal from the fused cloud (fused.ply only; masks/ and colmap/
  // keep the consistency filter's pixels): a point goes when its mean distance to its
  // `outlier_neighbours` nearest points exceeds the cloud's mean of those by
  // `outlier_std_ratio` standard deviations. 0 neighbours keeps every point. A blob
  // of wrong depth fuses into a far clump whose points are each other's nearest, so
  // the neighbours outnumber such clumps (bench/README.md, "Whole scenes").
  int outlier_neighbours = 32;
  double outlier_std_ratio = 6.0;
};

struct FusionView {
  std::string name;
  int width = 0, height = 0;
  std::array<double, 9> K{};       // for this size, pixel centres at integers
  std::array<double, 12> pose{};   // world-to-camera [R|t]
  std::vector<float> depth;        // metres, 0 = invalid
  std::vector<float> confidence;   // in [0, 1]
  std::vector<uint8_t> rgb;        // height x width x 3
  std::vector<size_t> neighbours;  // indices into the views given to fuse()
};

struct FusedPoint {
  float x, y, z, nx, ny, nz;
  uint8_t r, g, b;
};

struct FusionResult {
  std::vector<FusedPoint> points;          // view by view, pixels row-major
  std::vector<std::vector<uint8_t>> kept;  // per view: 1 where the pixel was kept
  // Per view: unit normals in the camera frame, 3 x height x width planar
  // (COLMAP's normal-map layout), 0 where the pixel was not kept.
  std::vector<std::vector<float>> normals;
};

// Throws InvalidArgument for views whose arrays do not match their size or a
// neighbour index out of range.
FusionResult fuse(const std::vector<FusionView>& views, const FusionOptions& options);

// One reference view's part of fuse(): `view` filtered against `neighbours`
// (view.neighbours is ignored), so a caller can hold only the maps one view
// needs (vkdps fuse loads them on demand). Same checks as fuse().
struct ViewFusion {
  std::vector<FusedPoint> points;  // pixels row-major
  std::vector<uint8_t> kept;
  std::vector<float> normals;  // as FusionResult::normals
};
ViewFusion fuse_view(const FusionView& view, const std::vector<const FusionView*>& neighbours,
                     const FusionOptions& options);

// Binary little-endian PLY: float x y z, float nx ny nz, uchar red green blue
// (the layout Open3D, MeshLab and COLMAP read). Written atomically.
void write_fused_ply(const std::string& path, const std::vector<FusedPoint>& points);
// The same file written piece by piece, so the points need not all be in
// memory: they go to a temporary file next to `path`, and finish() writes the
// header and them to `path` atomically. Without finish() nothing is left behind.
// 1 for each point of `xyz` (x, y, z per point) that statistical outlier removal keeps
// (FusionOptions::outlier_neighbours, outlier_std_ratio): exact nearest neighbours
// (nanoflann), so the same cloud always keeps the same points.
std::vector<uint8_t> statistical_inliers(const std::vector<float>& xyz, int neighbours, double std_ratio);

class FusedPlyWriter {
 public:
  explicit FusedPlyWriter(std::string path);
  ~FusedPlyWriter();
  FusedPlyWriter(const FusedPlyWriter&) = delete;
  FusedPlyWriter& operator=(const FusedPlyWriter&) = delete;
  void add(const std::vector<FusedPoint>& points);
  // Writes the file: the points added, less the outliers when `outlier_neighbours` > 0.
  void finish(int outlier_neighbours = 0, double outlier_std_ratio = 0);
  size_t count() const { return count_; }      // points in the file
  size_t removed() const { return removed_; }  // outliers left out of it

 private:
  std::vector<uint8_t> kept_points(int neighbours, double std_ratio) const;
  std::string path_, body_;
  std::FILE* file_ = nullptr;
  size_t count_ = 0, removed_ = 0;
};
// Reads exactly that layout back; throws InvalidInput naming the file otherwise.
std::vector<FusedPoint> read_fused_ply(const std::string& path);

}  // namespace vkdps::recon
