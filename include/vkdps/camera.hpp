// vkdps: intrinsics for a resized image, shared by every layer and by applications. A header of
// its own so that the layers below the public API (vkdps.hpp) state the convention once with it.
//
// Pixel convention: the centre of pixel (x, y) is at coordinates (x, y), so pixel (0, 0)
// covers [-0.5, 0.5) and an image W pixels wide spans [-0.5, W - 0.5) (DeMoN, DPSNet and
// OpenCV; io/scene.hpp moves COLMAP's principal point, whose origin is the image corner, by
// -0.5 on load). K is row-major [fx s cx; 0 fy cy; 0 0 1], in pixels.
#pragma once

#include <array>
#include <cmath>
#include <string>

#include "vkdps/error.hpp"

namespace vkdps {

// K for the image scaled by sx horizontally and sy vertically:
//   fx' = fx sx, s' = s sx, fy' = fy sy, cx' = (cx + 0.5) sx - 0.5, cy' = (cy + 0.5) sy - 0.5.
// Resizing scales the continuous image plane whose edge is at -0.5, so a point at x maps to
// (x + 0.5) sx - 0.5, which is also where cv::resize (and io::resize_image) samples. DPSNet's own
// loader scales cx by sx alone, which shifts the image by 0.5 (1 - sx) pixels, a quarter pixel
// at half size. Throws Error(InvalidArgument) unless sx and sy are finite and positive.
inline std::array<double, 9> scale_intrinsics(const std::array<double, 9>& K, double sx, double sy) {
  if (!(std::isfinite(sx) && sx > 0 && std::isfinite(sy) && sy > 0))
    throw Error(ErrorCode::InvalidArgument, "scale_intrinsics: scale factors must be finite and positive, got " +
                                                std::to_string(sx) + " and " + std::to_string(sy));
  std::array<double, 9> scaled = K;
  scaled[0] = K[0] * sx;
  scaled[1] = K[1] * sx;
  scaled[2] = (K[2] + 0.5) * sx - 0.5;
  scaled[4] = K[4] * sy;
  scaled[5] = (K[5] + 0.5) * sy - 0.5;
  return scaled;
}

// K of a width x height image for that image resized to new_width x new_height. Throws
// Error(InvalidArgument) naming the sizes unless all four are positive.
inline std::array<double, 9> resized_intrinsics(const std::array<double, 9>& K, int width, int height, int new_width,
                                                int new_height) {
  if (width < 1 || height < 1 || new_width < 1 || new_height < 1)
    throw Error(ErrorCode::InvalidArgument, "resized_intrinsics: sizes must be positive, got " + std::to_string(width) +
                                                "x" + std::to_string(height) + " to " + std::to_string(new_width) +
                                                "x" + std::to_string(new_height));
  return scale_intrinsics(K, static_cast<double>(new_width) / width, static_cast<double>(new_height) / height);
}

}  // namespace vkdps
