#include "recon/fusion.hpp"

#include <nanoflann.hpp>
#include <algorithm>

#include <Eigen/Dense>
#include <bit>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <random>
#include <thread>

#include "recon/camera_matrices.hpp"
#include "util/atomic_file.hpp"
#include "util/bounded_file.hpp"
#include "vkdps/error.hpp"

namespace vkdps::recon {
namespace {

struct Camera {
  Eigen::Matrix3d R, K, K_inv;
  Eigen::Vector3d t;
};

Camera camera_of(const FusionView& v) {
  Camera c;
  c.R = rotation_of(v.pose);
  c.K = intrinsics_of(v.K);
  c.t = translation_of(v.pose);
  c.K_inv = c.K.inverse();
  return c;
}

// Normals in the camera frame of the kept pixels, each a least-squares plane fitted to the
// back-projected kept pixels of its 15 x 15 window (every other pixel of it) whose
// depth is within 10% of its own (so a window across an edge fits its own side's surface),
// turned to face the camera: the normal of the points' covariance's smallest eigenvalue.
// COLMAP's stereo_fusion refuses a view's pixel whose normal is too far from the cluster's
// first one, and normals from one-pixel depth differences are too noisy for that check;
// these keep more of a workspace's points through COLMAP's fusion than the methods' own
// normals do (bench/README.md, "The measured rules"). Pixels with fewer than 6 points in
// their window face the camera.
std::vector<float> fitted_normals(const FusionView& v, const Camera& c, const std::vector<uint8_t>& kept) {
  constexpr int radius = 7;
  constexpr double kDepthTolerance = 0.10;
  constexpr int kMinPoints = 6;
  const int W = v.width, H = v.height;
  const size_t plane = static_cast<size_t>(W) * H;
  std::vector<Eigen::Vector3d> points(plane);
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      const size_t i = static_cast<size_t>(y) * W + x;
      points[i] = v.depth[i] * (c.K_inv * Eigen::Vector3d(x, y, 1));
    }
  std::vector<float> normals(3 * plane, 0.0f);
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      const size_t i = static_cast<size_t>(y) * W + x;
      if (!kept[i]) continue;
      const double d = v.depth[i];
      Eigen::Vector3d sum = Eigen::Vector3d::Zero();
      Eigen::Matrix3d products = Eigen::Matrix3d::Zero();
      int n = 0;
      for (int wy = std::max(0, y - radius); wy <= std::min(H - 1, y + radius); wy += 2)
        for (int wx = std::max(0, x - radius); wx <= std::min(W - 1, x + radius); wx += 2) {
          const size_t j = static_cast<size_t>(wy) * W + wx;
          const double dj = v.depth[j];
          if (!kept[j] || std::abs(dj - d) > kDepthTolerance * d) continue;
          const Eigen::Vector3d q = points[j] - points[i];  // centred on the pixel: no cancellation
          sum += q;
          products += q * q.transpose();
          ++n;
        }
      Eigen::Vector3d normal = -points[i];
      if (n >= kMinPoints) {
        const Eigen::Vector3d mean = sum / n;
        const Eigen::Matrix3d covariance = products / n - mean * mean.transpose();
        const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> solver(covariance);
        if (solver.info() == Eigen::Success) normal = solver.eigenvectors().col(0);
      }
      if (!(normal.norm() > 0)) normal = Eigen::Vector3d(0, 0, -1);
      normal.normalize();
      if (normal.dot(points[i]) > 0) normal = -normal;
      for (int k = 0; k < 3; ++k) normals[k * plane + i] = static_cast<float>(normal[k]);
    }
  return normals;
}

void check_view(const FusionView& v) {
  const size_t plane = static_cast<size_t>(v.width) * v.height;
  if (v.width <= 0 || v.height <= 0 || v.depth.size() != plane || v.confidence.size() != plane ||
      v.rgb.size() != 3 * plane)
    throw Error(ErrorCode::InvalidArgument, "fusion: view " + v.name + " has arrays that do not match its size");
}

// The neighbours that confirm the point `world` of reference pixel (x, y) at
// depth d: each whose depth there, back-projected, reprojects within the
// tolerances of the pixel and its depth; `sum` is the point plus those
// back-projections.
struct Confirmation {
  int consistent = 0;
  Eigen::Vector3d sum;
};

Confirmation confirm(const Eigen::Vector3d& world, int x, int y, double d, const Camera& c,
                     const std::vector<const FusionView*>& neighbours, const std::vector<Camera>& neighbour_cameras,
                     const FusionOptions& options) {
  Confirmation confirmation{0, world};
  for (size_t s = 0; s < neighbours.size(); ++s) {
    const FusionView& n = *neighbours[s];
    const Camera& cn = neighbour_cameras[s];
    const Eigen::Vector3d in_n = cn.R * world + cn.t;
    if (!(in_n.z() > 0)) continue;
    const Eigen::Vector3d q = cn.K * in_n;
    const double u = q.x() / q.z(), w = q.y() / q.z();
    const long qx = std::lround(u), qy = std::lround(w);
    if (qx < 0 || qy < 0 || qx >= n.width || qy >= n.height) continue;
    const double dn = n.depth[static_cast<size_t>(qy) * n.width + qx];
    if (!(dn > 0)) continue;
    const Eigen::Vector3d back = cn.R.transpose() * (dn * (cn.K_inv * Eigen::Vector3d(u, w, 1)) - cn.t);
    const Eigen::Vector3d in_r = c.R * back + c.t;
    if (!(in_r.z() > 0)) continue;
    const Eigen::Vector3d p = c.K * in_r;
    const double ex = p.x() / p.z() - x, ey = p.y() / p.z() - y;
    if (ex * ex + ey * ey > options.max_reprojection_error * options.max_reprojection_error) continue;
    if (std::abs(in_r.z() - d) > options.max_relative_depth_error * d) continue;
    ++confirmation.consistent;
    confirmation.sum += back;
  }
  return confirmation;
}

// Gives the points of the kept pixels (in pixel order) their normals, turned
// from the camera frame (planar `normals`) to the world's.
void set_world_normals(const std::vector<uint8_t>& kept, const std::vector<float>& normals, const Eigen::Matrix3d& R_t,
                       std::vector<FusedPoint>& points) {
  const size_t plane = kept.size();
  size_t k = 0;
  for (size_t i = 0; i < plane; ++i) {
    if (!kept[i]) continue;
    const Eigen::Vector3d normal = R_t * Eigen::Vector3d(normals[i], normals[plane + i], normals[2 * plane + i]);
    points[k].nx = static_cast<float>(normal.x());
    points[k].ny = static_cast<float>(normal.y());
    points[k++].nz = static_cast<float>(normal.z());
  }
}

void fuse_one(const FusionView& v, const std::vector<const FusionView*>& neighbours, const FusionOptions& options,
              ViewFusion& out) {
  const Camera c = camera_of(v);
  std::vector<Camera> neighbour_cameras;
  for (const FusionView* n : neighbours) neighbour_cameras.push_back(camera_of(*n));
  const int W = v.width, H = v.height;
  out.kept.assign(static_cast<size_t>(W) * H, 0);
  const Eigen::Matrix3d R_t = c.R.transpose();
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      const size_t i = static_cast<size_t>(y) * W + x;
      const double d = v.depth[i];
      if (!(d > 0) || !(v.confidence[i] >= options.min_confidence)) continue;
      const Eigen::Vector3d world = R_t * (d * (c.K_inv * Eigen::Vector3d(x, y, 1)) - c.t);
      const Confirmation confirmation = confirm(world, x, y, d, c, neighbours, neighbour_cameras, options);
      if (confirmation.consistent < options.min_consistent) continue;
      out.kept[i] = 1;
      const Eigen::Vector3d mean = confirmation.sum / (confirmation.consistent + 1);
      out.points.push_back({static_cast<float>(mean.x()), static_cast<float>(mean.y()), static_cast<float>(mean.z()), 0,
                            0, 0, v.rgb[3 * i], v.rgb[3 * i + 1], v.rgb[3 * i + 2]});
    }
  // The normals, fitted to the kept pixels only (outliers would tilt them), once all are known.
  out.normals = fitted_normals(v, c, out.kept);
  set_world_normals(out.kept, out.normals, R_t, out.points);
}

void append_f32(std::vector<uint8_t>& bytes, float value) {
  const uint32_t bits = std::bit_cast<uint32_t>(value);
  for (int b = 0; b < 4; ++b) bytes.push_back(static_cast<uint8_t>(bits >> (8 * b)));
}

float read_f32(const uint8_t* p) {
  uint32_t bits = 0;
  for (int b = 0; b < 4; ++b) bits |= static_cast<uint32_t>(p[b]) << (8 * b);
  return std::bit_cast<float>(bits);
}

constexpr const char* kPlyProperties =
    "property float x\nproperty float y\nproperty float z\n"
    "property float nx\nproperty float ny\nproperty float nz\n"
    "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n";
constexpr size_t kPlyVertexBytes = 27;

}  // namespace

ViewFusion fuse_view(const FusionView& view, const std::vector<const FusionView*>& neighbours,
                     const FusionOptions& options) {
  check_view(view);
  for (const FusionView* n : neighbours) check_view(*n);
  ViewFusion out;
  fuse_one(view, neighbours, options, out);
  return out;
}

FusionResult fuse(const std::vector<FusionView>& views, const FusionOptions& options) {
  std::vector<std::vector<const FusionView*>> neighbours(views.size());
  for (size_t r = 0; r < views.size(); ++r) {
    check_view(views[r]);
    for (size_t s : views[r].neighbours) {
      if (s >= views.size()) throw Error(ErrorCode::InvalidArgument, "fusion: neighbour index out of range");
      neighbours[r].push_back(&views[s]);
    }
  }
  // Views are independent: two workers take alternate views, and the points
  // are concatenated in view order, so the output does not depend on timing.
  std::vector<ViewFusion> per_view(views.size());
  const size_t workers = std::max(1u, std::min(2u, std::thread::hardware_concurrency()));
  std::vector<std::thread> threads;
  std::exception_ptr failure;
  for (size_t w = 0; w < workers; ++w)
    threads.emplace_back([&, w] {
      try {
        for (size_t r = w; r < views.size(); r += workers) fuse_one(views[r], neighbours[r], options, per_view[r]);
      } catch (...) {
        failure = std::current_exception();
      }
    });
  for (auto& t : threads) t.join();
  if (failure) std::rethrow_exception(failure);
  FusionResult result;
  for (auto& v : per_view) {
    result.points.insert(result.points.end(), v.points.begin(), v.points.end());
    result.kept.push_back(std::move(v.kept));
    result.normals.push_back(std::move(v.normals));
  }
  return result;
}

FusedPlyWriter::FusedPlyWriter(std::string path)
    : path_(std::move(path)), body_(path_ + ".points-" + std::to_string(std::random_device{}())) {
  file_ = std::fopen(body_.c_str(), "wb");
  if (!file_) throw Error(ErrorCode::Io, path_ + ": cannot create " + body_ + ": " + std::strerror(errno));
}

FusedPlyWriter::~FusedPlyWriter() {
  if (file_) std::fclose(file_);
  std::error_code ignored;
  std::filesystem::remove(body_, ignored);
}

void FusedPlyWriter::add(const std::vector<FusedPoint>& points) {
  if (!file_) throw Error(ErrorCode::InvalidArgument, path_ + ": points added after finish()");
  if (points.empty()) return;  // fwrite of an empty vector's data() would pass it a null pointer
  std::vector<uint8_t> bytes;
  bytes.reserve(points.size() * kPlyVertexBytes);
  for (const auto& p : points) {
    for (float v : {p.x, p.y, p.z, p.nx, p.ny, p.nz}) append_f32(bytes, v);
    bytes.push_back(p.r);
    bytes.push_back(p.g);
    bytes.push_back(p.b);
  }
  if (std::fwrite(bytes.data(), 1, bytes.size(), file_) != bytes.size())
    throw Error(ErrorCode::Io, path_ + ": writing " + body_ + " failed");
  count_ += points.size();
}

namespace {

// x, y, z of every point as nanoflann's dataset.
struct PointCloudAdaptor {
  const std::vector<float>& xyz;
  size_t kdtree_get_point_count() const { return xyz.size() / 3; }
  float kdtree_get_pt(size_t index, size_t dim) const { return xyz[3 * index + dim]; }
  template <class Box>
  bool kdtree_get_bbox(Box&) const {
    return false;
  }
};
using PointTree = nanoflann::KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<float, PointCloudAdaptor>,
                                                      PointCloudAdaptor, 3, size_t>;

// Each point's mean distance to its `neighbours` nearest others, over two threads.
std::vector<double> mean_neighbour_distances(const std::vector<float>& xyz, int neighbours) {
  const PointCloudAdaptor cloud{xyz};
  PointTree tree(3, cloud, nanoflann::KDTreeSingleIndexAdaptorParams(16));
  tree.buildIndex();
  const size_t count = xyz.size() / 3, k = static_cast<size_t>(neighbours) + 1;  // the point itself first
  std::vector<double> means(count);
  auto search = [&](size_t begin, size_t end) {
    std::vector<size_t> index(k);
    std::vector<float> squared(k);
    for (size_t i = begin; i < end; ++i) {
      const size_t found = tree.knnSearch(&xyz[3 * i], k, index.data(), squared.data());
      double sum = 0;
      for (size_t j = 1; j < found; ++j) sum += std::sqrt(static_cast<double>(squared[j]));
      means[i] = found > 1 ? sum / static_cast<double>(found - 1) : 0;
    }
  };
  std::thread other(search, count / 2, count);
  search(0, count / 2);
  other.join();
  return means;
}

}  // namespace

std::vector<uint8_t> statistical_inliers(const std::vector<float>& xyz, int neighbours, double std_ratio) {
  const size_t count = xyz.size() / 3;
  std::vector<uint8_t> kept(count, 1);
  if (neighbours <= 0 || count <= static_cast<size_t>(neighbours)) return kept;
  const std::vector<double> means = mean_neighbour_distances(xyz, neighbours);
  double sum = 0, squares = 0;
  for (double m : means) sum += m, squares += m * m;
  const double mean = sum / static_cast<double>(count);
  const double deviation = std::sqrt(std::max(0.0, squares / static_cast<double>(count) - mean * mean));
  const double limit = mean + std_ratio * deviation;
  for (size_t i = 0; i < count; ++i) kept[i] = means[i] <= limit;
  return kept;
}

// The points the file keeps, reading the positions back from the body.
std::vector<uint8_t> FusedPlyWriter::kept_points(int neighbours, double std_ratio) const {
  if (neighbours <= 0) return std::vector<uint8_t>(count_, 1);
  std::vector<float> xyz(3 * count_);
  std::ifstream in(body_, std::ios::binary);
  char vertex[kPlyVertexBytes];
  for (size_t i = 0; i < count_; ++i) {
    if (!in.read(vertex, sizeof vertex))
      throw Error(ErrorCode::Io, path_ + ": reading back " + body_ + " failed at point " + std::to_string(i) + " of " +
                                     std::to_string(count_));
    std::memcpy(&xyz[3 * i], vertex, 12);
  }
  return statistical_inliers(xyz, neighbours, std_ratio);
}

void FusedPlyWriter::finish(int outlier_neighbours, double outlier_std_ratio) {
  if (!file_) throw Error(ErrorCode::InvalidArgument, path_ + ": finish() twice");
  const bool flushed = std::fclose(file_) == 0;
  file_ = nullptr;
  if (!flushed) throw Error(ErrorCode::Io, path_ + ": writing " + body_ + " failed");
  const std::vector<uint8_t> kept = kept_points(outlier_neighbours, outlier_std_ratio);
  const size_t written = static_cast<size_t>(std::count(kept.begin(), kept.end(), 1));
  const std::string header =
      "ply\nformat binary_little_endian 1.0\nelement vertex " + std::to_string(written) + "\n" + kPlyProperties;
  // The header, then the kept points copied over, to a temporary renamed over path.
  const std::string temp = path_ + ".tmp-" + std::to_string(std::random_device{}());
  std::error_code ignored;
  {
    std::ofstream out(temp, std::ios::binary | std::ios::trunc);
    std::ifstream in(body_, std::ios::binary);
    if (!out || !in) throw Error(ErrorCode::Io, path_ + ": cannot create " + temp);
    out.write(header.data(), static_cast<std::streamsize>(header.size()));
    // Every point's bytes must come back: a read that fails or ends early (EIO,
    // a file cut short under us) would leave a header announcing points the
    // body does not hold.
    const uint64_t expected = static_cast<uint64_t>(count_) * kPlyVertexBytes;
    uint64_t copied = 0;
    std::vector<char> block(kPlyVertexBytes * 40000);
    size_t point = 0;
    while (in) {
      in.read(block.data(), static_cast<std::streamsize>(block.size()));
      const size_t got = static_cast<size_t>(in.gcount());
      copied += got;
      for (size_t offset = 0; offset + kPlyVertexBytes <= got && point < kept.size(); offset += kPlyVertexBytes)
        if (kept[point++]) out.write(block.data() + offset, kPlyVertexBytes);
    }
    const bool read_whole = !in.bad() && in.eof() && copied == expected;
    out.close();
    if (!read_whole || !out) {
      std::filesystem::remove(temp, ignored);
      throw Error(ErrorCode::Io, read_whole ? path_ + ": writing " + temp + " failed"
                                            : path_ + ": reading back " + body_ + " gave " + std::to_string(copied) +
                                                  " of the " + std::to_string(expected) + " bytes written");
    }
  }
  std::error_code error;
  std::filesystem::rename(temp, path_, error);
  if (error) {
    std::filesystem::remove(temp, ignored);
    throw Error(ErrorCode::Io, path_ + ": cannot rename " + temp + " to it: " + error.message());
  }
  std::filesystem::remove(body_, ignored);
  removed_ = count_ - written;
  count_ = written;
}

void write_fused_ply(const std::string& path, const std::vector<FusedPoint>& points) {
  FusedPlyWriter writer(path);
  writer.add(points);
  writer.finish();
}

// The largest cloud read: far above what fuse writes for a scene, and small
// enough to hold in memory.
constexpr uint64_t kMaxFusedPlyBytes = uint64_t{16} << 30;

std::vector<FusedPoint> read_fused_ply(const std::string& path) {
  const std::vector<uint8_t> bytes = read_file_bounded(path, kMaxFusedPlyBytes, "a fused point cloud");
  const std::string prefix = "ply\nformat binary_little_endian 1.0\nelement vertex ";
  auto fail = [&](const std::string& what) -> std::vector<FusedPoint> {
    throw Error(ErrorCode::InvalidInput, path + ": " + what);
  };
  if (bytes.size() < prefix.size() || std::memcmp(bytes.data(), prefix.data(), prefix.size()) != 0)
    return fail("not a binary little-endian PLY written by vkdps fuse");
  size_t pos = prefix.size(), count = 0;
  for (; pos < bytes.size() && bytes[pos] != '\n'; ++pos) {
    if (bytes[pos] < '0' || bytes[pos] > '9' || count > (size_t{1} << 40)) return fail("bad vertex count");
    count = count * 10 + (bytes[pos] - '0');
  }
  ++pos;
  const std::string properties = kPlyProperties;
  if (bytes.size() < pos + properties.size() ||
      std::memcmp(bytes.data() + pos, properties.data(), properties.size()) != 0)
    return fail("unexpected vertex properties (expected x y z nx ny nz red green blue)");
  pos += properties.size();
  if (bytes.size() - pos != count * kPlyVertexBytes)
    return fail(std::to_string(count) + " vertices announced but the data has " + std::to_string(bytes.size() - pos) +
                " bytes");
  std::vector<FusedPoint> points(count);
  for (size_t i = 0; i < count; ++i) {
    const uint8_t* p = bytes.data() + pos + i * kPlyVertexBytes;
    points[i] = {read_f32(p),
                 read_f32(p + 4),
                 read_f32(p + 8),
                 read_f32(p + 12),
                 read_f32(p + 16),
                 read_f32(p + 20),
                 p[24],
                 p[25],
                 p[26]};
  }
  return points;
}

}  // namespace vkdps::recon
