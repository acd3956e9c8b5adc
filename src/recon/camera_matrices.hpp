// A view's camera as Eigen matrices, from the row-major arrays that scenes,
// sizes and fusion views hold it in.
#pragma once

#include <Eigen/Core>
#include <array>

namespace vkdps::recon {

// R of a world-to-camera pose [R|t], 3 x 4 row-major.
inline Eigen::Matrix3d rotation_of(const std::array<double, 12>& pose) {
  Eigen::Matrix3d R;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) R(r, c) = pose[4 * r + c];
  return R;
}

// t of a world-to-camera pose [R|t], 3 x 4 row-major.
inline Eigen::Vector3d translation_of(const std::array<double, 12>& pose) { return {pose[3], pose[7], pose[11]}; }

// Intrinsics K, 3 x 3 row-major.
inline Eigen::Matrix3d intrinsics_of(const std::array<double, 9>& K) {
  Eigen::Matrix3d matrix;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) matrix(r, c) = K[3 * r + c];
  return matrix;
}

}  // namespace vkdps::recon
