#include "net/dpsnet_input.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <string>

#include "vkdps/error.hpp"

namespace vkdps::net {
namespace {

using RowMajor3 = Eigen::Matrix<double, 3, 3, Eigen::RowMajor>;

// Focal lengths from a 179.9-degree fisheye's to a 0.06-degree telephoto's,
// per pixel of the image's larger side.
constexpr double kMinFocalPerPixel = 1e-3, kMaxFocalPerPixel = 1e3;
// Earth's diameter: poses farther out are a unit error, not a scene.
constexpr double kMaxTranslation = 1.3e7;
// Least parallax, in pixels, between the nearest plane and infinity that a
// source must show for the sweep to tell any planes apart.
constexpr double kMinSweepParallax = 0.5;

Eigen::Vector3d camera_centre(const ViewInput& v) {
  Eigen::Matrix3d r;
  Eigen::Vector3d t;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) r(i, j) = v.pose[i * 4 + j];
    t(i) = v.pose[i * 4 + 3];
  }
  return -r.transpose() * t;
}

std::string view_name(size_t index) {
  return index == 0 ? "the reference view" : "source view " + std::to_string(index);
}

void validate_view(const ViewInput& v, size_t index, const char* method) {
  const std::string name = view_name(index);
  const int sources =
      (v.rgb != nullptr) + (v.rgb_f32 != nullptr) + (v.image != VK_NULL_HANDLE) + (v.buffer != VK_NULL_HANDLE);
  if (sources != 1)
    throw Error(ErrorCode::InvalidArgument,
                name + (sources == 0 ? " has no pixels" : " has more than one pixel source"));
  check_image_side(v.width, v.height, method, name);
  for (int i = 0; i < 9; ++i)
    if (!std::isfinite(v.K[i]))
      throw Error(ErrorCode::InvalidArgument,
                  name + ": intrinsic matrix entry " + std::to_string(i) + " is not finite");
  RowMajor3 k = Eigen::Map<const RowMajor3>(v.K.data());
  if (k(2, 0) != 0 || k(2, 1) != 0 || k(2, 2) != 1 || k(1, 0) != 0)
    throw Error(ErrorCode::InvalidArgument, name +
                                                ": intrinsic matrix must have the form "
                                                "[fx s cx; 0 fy cy; 0 0 1]");
  if (!(k(0, 0) > 0) || !(k(1, 1) > 0))
    throw Error(ErrorCode::InvalidArgument, name + ": focal lengths must be positive (fx = " + std::to_string(k(0, 0)) +
                                                ", fy = " + std::to_string(k(1, 1)) + ")");
  // Beyond these a camera is no camera (a focal length of 1e300 or 1e-300
  // pixels, a principal point far outside the image), and the sweep's
  // arithmetic in float32 gives every pixel the same plane.
  const double size = std::max(v.width, v.height);
  for (const double f : {k(0, 0), k(1, 1)}) {
    if (f < kMinFocalPerPixel * size || f > kMaxFocalPerPixel * size) {
      throw Error(ErrorCode::InvalidArgument, name + ": focal length " + std::to_string(f) + " px is outside " +
                                                  std::to_string(kMinFocalPerPixel * size) + ".." +
                                                  std::to_string(kMaxFocalPerPixel * size) + " for a " +
                                                  std::to_string(v.width) + "x" + std::to_string(v.height) + " image");
    }
  }
  if (std::fabs(k(0, 2) - v.width / 2.0) > v.width || std::fabs(k(1, 2) - v.height / 2.0) > v.height) {
    throw Error(ErrorCode::InvalidArgument, name + ": the principal point (" + std::to_string(k(0, 2)) + ", " +
                                                std::to_string(k(1, 2)) +
                                                ") lies more than an image away from its centre");
  }
  for (int i = 0; i < 12; ++i)
    if (!std::isfinite(v.pose[i]))
      throw Error(ErrorCode::InvalidArgument, name + ": pose entry " + std::to_string(i) + " is not finite");
  for (const int i : {3, 7, 11}) {
    if (std::fabs(v.pose[i]) > kMaxTranslation) {
      throw Error(ErrorCode::InvalidArgument, name + ": pose translation " + std::to_string(v.pose[i]) + " is beyond " +
                                                  std::to_string(kMaxTranslation) + " (metres)");
    }
  }
  Eigen::Matrix3d r;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) r(i, j) = v.pose[i * 4 + j];
  double orthogonality = (r * r.transpose() - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
  if (orthogonality > 1e-3 || std::fabs(r.determinant() - 1) > 1e-3)
    throw Error(ErrorCode::InvalidArgument,
                name + ": the pose's 3x3 part is not a rotation (|R R^T - I| = " + std::to_string(orthogonality) +
                    ", det = " + std::to_string(r.determinant()) + ")");
}

}  // namespace

void check_image_side(int width, int height, const char* method, const std::string& view) {
  if (width >= kMinImageSide && height >= kMinImageSide) return;
  throw Error(ErrorCode::InvalidArgument, view + " is " + std::to_string(width) + "x" + std::to_string(height) + "; " +
                                              method + " needs at least " + std::to_string(kMinImageSide) + "x" +
                                              std::to_string(kMinImageSide) +
                                              " (the least side of every vkdps method, which DPSNet's 32x32 "
                                              "pooling on its 1/4-scale features sets)");
}

void validate_input(const DpsnetInput& input, const char* method) {
  if (input.sources.empty())
    throw Error(ErrorCode::InvalidArgument, std::string(method) + " needs at least one source view, got none");
  if (input.labels < 2)
    throw Error(ErrorCode::InvalidArgument, "the label count must be at least 2, got " + std::to_string(input.labels));
  if (!std::isfinite(input.min_depth) || input.min_depth <= 0)
    throw Error(ErrorCode::InvalidArgument,
                "min depth must be positive and finite, got " + std::to_string(input.min_depth));
  validate_view(input.reference, 0, method);
  for (size_t i = 0; i < input.sources.size(); ++i) {
    const auto& s = input.sources[i];
    validate_view(s, i + 1, method);
    if (s.width != input.reference.width || s.height != input.reference.height)
      throw Error(ErrorCode::InvalidArgument,
                  view_name(i + 1) + " is " + std::to_string(s.width) + "x" + std::to_string(s.height) +
                      " but the reference is " + std::to_string(input.reference.width) + "x" +
                      std::to_string(input.reference.height) + "; all views must have one size");
    // A source at the reference's centre (or too near it) sees every plane
    // alike: the cost volume is flat and any depth would be a guess.
    const double baseline = (camera_centre(s) - camera_centre(input.reference)).norm();
    const double focal = std::max(input.reference.K[0], input.reference.K[4]);
    const double parallax = focal * baseline / input.min_depth;
    if (!(parallax >= kMinSweepParallax)) {
      throw Error(ErrorCode::InvalidArgument, view_name(i + 1) + ": its centre is " + std::to_string(baseline) +
                                                  " m from the reference's, so from the nearest plane (" +
                                                  std::to_string(input.min_depth) + " m) to infinity it moves " +
                                                  std::to_string(parallax) + " px, less than " +
                                                  std::to_string(kMinSweepParallax) +
                                                  ": no depth can be told apart (choose a source farther away)");
    }
  }
}

int half_size(int image_size) { return (image_size + 2 - 3) / 2 + 1; }

int feature_size(int image_size) { return half_size(half_size(image_size)); }

std::array<double, 9> feature_intrinsics(const std::array<double, 9>& K) {
  std::array<double, 9> k4 = K;
  for (int i = 0; i < 6; ++i) k4[i] /= 4.0;
  return k4;
}

RelativePose relative_pose(const std::array<double, 12>& reference, const std::array<double, 12>& source) {
  auto to_matrix = [](const std::array<double, 12>& p) {
    Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 4; ++j) m(i, j) = p[i * 4 + j];
    return m;
  };
  Eigen::Matrix4d t = to_matrix(source) * to_matrix(reference).inverse();
  RelativePose rel;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) rel.R[i * 3 + j] = t(i, j);
    rel.t[i] = t(i, 3);
  }
  return rel;
}

std::vector<float> normalize_image(const ViewInput& view) {
  if (view.rgb == nullptr && view.rgb_f32 == nullptr)
    throw Error(ErrorCode::InvalidArgument, "this path reads images from host memory only");
  const size_t plane = static_cast<size_t>(view.width) * view.height;
  std::vector<float> chw(3 * plane);
  for (size_t i = 0; i < plane; ++i)
    for (int c = 0; c < 3; ++c) {
      const float v = view.rgb ? static_cast<float>(view.rgb[i * 3 + c]) : view.rgb_f32[i * 3 + c];
      chw[c * plane + i] = (v / 255.0f - 0.5f) / 0.5f;
    }
  return chw;
}

}  // namespace vkdps::net
