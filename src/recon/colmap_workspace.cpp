#include "recon/colmap_workspace.hpp"

#include <Eigen/Geometry>
#include <bit>
#include <cstdio>
#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "recon/camera_matrices.hpp"
#include "util/atomic_file.hpp"
#include "vkdps/io/scene.hpp"
#include "vkdps/error.hpp"

namespace vkdps::recon {
namespace {

namespace fs = std::filesystem;

void write_text(const fs::path& path, const std::string& text) {
  fs::create_directories(path.parent_path());
  write_file_atomically(path.string(), std::vector<uint8_t>(text.begin(), text.end()));
}

// Every kSparseGrid-th kept pixel in x and y becomes a sparse point.
constexpr int kSparseGrid = 16;

// The image encoded in the format `extension` names, or empty when OpenCV
// has no encoder for it (or refuses this image).
std::vector<uint8_t> encoded_as(const std::string& extension, const cv::Mat& bgr) {
  std::vector<uint8_t> encoded;
  try {
    if (!extension.empty() && cv::haveImageWriter(extension) && cv::imencode(extension, bgr, encoded)) return encoded;
  } catch (const cv::Exception&) {
  }
  return {};
}

// The view's image as images/NAME, in the format its extension names, or PNG
// where OpenCV cannot write that one (no extension, or an unusual one that the
// scene's image, PNG or JPEG data, had): COLMAP finds the image by NAME and
// reads it by its content, and PNG keeps every pixel.
void write_workspace_image(const fs::path& root, const FusionView& v) {
  const fs::path image_path = root / "images" / v.name;
  fs::create_directories(image_path.parent_path());
  cv::Mat rgb(v.height, v.width, CV_8UC3, const_cast<uint8_t*>(v.rgb.data())), bgr;
  cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
  std::vector<uint8_t> encoded = encoded_as(fs::path(v.name).extension().string(), bgr);
  if (encoded.empty() && !cv::imencode(".png", bgr, encoded))
    throw Error(ErrorCode::Io, image_path.string() + ": cannot encode the image");
  write_file_atomically(image_path.string(), encoded);
}

// The view's filtered depth (0 where not kept) and normals as stereo/depth_maps
// and stereo/normal_maps NAME.geometric.bin.
void write_workspace_maps(const fs::path& root, const FusionView& v, const std::vector<uint8_t>& kept,
                          const std::vector<float>& normals) {
  const size_t plane = static_cast<size_t>(v.width) * v.height;
  std::vector<float> depth(plane);
  for (size_t p = 0; p < plane; ++p) depth[p] = kept[p] ? v.depth[p] : 0.0f;
  const fs::path depth_path = root / "stereo" / "depth_maps" / (v.name + ".geometric.bin");
  const fs::path normal_path = root / "stereo" / "normal_maps" / (v.name + ".geometric.bin");
  fs::create_directories(depth_path.parent_path());
  fs::create_directories(normal_path.parent_path());
  write_file_atomically(depth_path.string(), colmap_mat_bytes(v.width, v.height, 1, depth.data()));
  write_file_atomically(normal_path.string(), colmap_mat_bytes(v.width, v.height, 3, normals.data()));
}

std::string number(double v) {
  char text[32];
  std::snprintf(text, sizeof text, "%.17g", v);
  return text;
}

}  // namespace

std::vector<uint8_t> colmap_mat_bytes(int width, int height, int channels, const float* planar) {
  const std::string header =
      std::to_string(width) + "&" + std::to_string(height) + "&" + std::to_string(channels) + "&";
  std::vector<uint8_t> bytes(header.begin(), header.end());
  const size_t count = static_cast<size_t>(width) * height * channels;
  bytes.reserve(bytes.size() + 4 * count);
  for (size_t i = 0; i < count; ++i) {
    const uint32_t bits = std::bit_cast<uint32_t>(planar[i]);
    for (int b = 0; b < 4; ++b) bytes.push_back(static_cast<uint8_t>(bits >> (8 * b)));
  }
  return bytes;
}

ColmapWorkspaceWriter::ColmapWorkspaceWriter(std::string dir, std::vector<FusionView> geometry)
    : dir_(std::move(dir)),
      geometry_(std::move(geometry)),
      observations_(geometry_.size()),
      point_lines_(geometry_.size()) {}

void ColmapWorkspaceWriter::add(size_t i, const FusionView& v, const std::vector<uint8_t>& kept,
                                const std::vector<float>& normals) {
  add_sparse_points(i, v, kept);
  write_workspace_image(dir_, v);
  write_workspace_maps(dir_, v, kept, normals);
}

void ColmapWorkspaceWriter::add_sparse_points(size_t i, const FusionView& v, const std::vector<uint8_t>& kept) {
  // Sparse points tell COLMAP's fusion which images overlap (it traverses a
  // pixel's consistent pixels in those): kept pixels on a grid, each with a
  // track of its view and the neighbours it projects into. Point ids are
  // numbered in view order by finish(); here they are local to the view.
  const Eigen::Matrix3d R = rotation_of(v.pose), K = intrinsics_of(v.K);
  const Eigen::Vector3d t = translation_of(v.pose);
  std::string& points = point_lines_[i];
  points.clear();
  size_t local = 0;
  for (int y = kSparseGrid / 2; y < v.height; y += kSparseGrid)
    for (int x = kSparseGrid / 2; x < v.width; x += kSparseGrid) {
      const size_t p = static_cast<size_t>(y) * v.width + x;
      if (!kept[p]) continue;
      const Eigen::Vector3d world = R.transpose() * (v.depth[p] * (K.inverse() * Eigen::Vector3d(x, y, 1)) - t);
      std::vector<std::pair<size_t, Eigen::Vector2d>> track = {{i, {x, y}}};
      for (size_t s : geometry_[i].neighbours) {
        const FusionView& n = geometry_[s];
        const Eigen::Vector3d in_n = rotation_of(n.pose) * world + translation_of(n.pose);
        if (!(in_n.z() > 0)) continue;
        const Eigen::Vector3d q = intrinsics_of(n.K) * in_n;
        const double u = q.x() / q.z(), w = q.y() / q.z();
        if (u >= -0.5 && w >= -0.5 && u < n.width - 0.5 && w < n.height - 0.5) track.push_back({s, {u, w}});
      }
      if (track.size() < 2) continue;
      char text[160];
      std::snprintf(text, sizeof text, "%.17g %.17g %.17g %d %d %d 0", world.x(), world.y(), world.z(), v.rgb[3 * p],
                    v.rgb[3 * p + 1], v.rgb[3 * p + 2]);
      points += text;
      for (const auto& [view, uv] : track) {
        std::snprintf(text, sizeof text, " %zu %zu", view + 1, observations_[view].size());
        points += text;
        observations_[view].push_back({uv.x(), uv.y(), (i << 32) | local});
      }
      points += '\n';
      ++local;
    }
}

void ColmapWorkspaceWriter::finish() {
  const fs::path root(dir_);
  // Point ids: 1, 2, ... in view order, then pixel order, whatever order add() saw.
  std::vector<size_t> first_id(geometry_.size() + 1, 1);
  std::string points = "# POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n";
  for (size_t i = 0; i < geometry_.size(); ++i) {
    size_t id = first_id[i];
    const std::string& lines = point_lines_[i];
    for (size_t begin = 0; begin < lines.size();) {
      const size_t end = lines.find('\n', begin);
      points += std::to_string(id++) + " " + lines.substr(begin, end + 1 - begin);
      begin = end + 1;
    }
    first_id[i + 1] = id;
  }
  std::string cameras = "# CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[] (one camera per image, at the depth maps' size)\n";
  std::string images =
      "# IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n#   POINTS2D[] as (X, Y, POINT3D_ID)\n";
  std::string names;
  for (size_t i = 0; i < geometry_.size(); ++i) {
    const FusionView& v = geometry_[i];
    const std::string id = std::to_string(i + 1);
    // vkdps puts pixel centres at integers, COLMAP at +0.5 (io/scene.hpp).
    cameras += id + " PINHOLE " + std::to_string(v.width) + " " + std::to_string(v.height) + " " + number(v.K[0]) +
               " " + number(v.K[4]) + " " + number(v.K[2] + io::kColmapPixelCentre) + " " +
               number(v.K[5] + io::kColmapPixelCentre) + "\n";
    const Eigen::Quaterniond q(rotation_of(v.pose));
    images += id + " " + number(q.w()) + " " + number(q.x()) + " " + number(q.y()) + " " + number(q.z()) + " " +
              number(v.pose[3]) + " " + number(v.pose[7]) + " " + number(v.pose[11]) + " " + id + " " + v.name + "\n";
    for (size_t k = 0; k < observations_[i].size(); ++k) {
      const Observation& o = observations_[i][k];
      const size_t point = first_id[o.point >> 32] + (o.point & 0xffffffffu);
      char text[96];
      std::snprintf(text, sizeof text, "%s%.9g %.9g %zu", k ? " " : "", o.u + io::kColmapPixelCentre,
                    o.v + io::kColmapPixelCentre, point);
      images += text;
    }
    images += '\n';
    names += v.name + "\n";
  }
  write_text(root / "sparse" / "cameras.txt", cameras);
  write_text(root / "sparse" / "images.txt", images);
  write_text(root / "sparse" / "points3D.txt", points);
  write_text(root / "stereo" / "fusion.cfg", names);
}

void write_colmap_workspace(const std::string& dir, const std::vector<FusionView>& views, const FusionResult& fused) {
  std::vector<FusionView> geometry;
  for (const auto& v : views) geometry.push_back({v.name, v.width, v.height, v.K, v.pose, {}, {}, {}, v.neighbours});
  ColmapWorkspaceWriter writer(dir, std::move(geometry));
  for (size_t i = 0; i < views.size(); ++i) writer.add(i, views[i], fused.kept[i], fused.normals[i]);
  writer.finish();
}

}  // namespace vkdps::recon
