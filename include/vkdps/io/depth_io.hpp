// The io component (find_package(vkdps COMPONENTS io), target vkdps::io; libvkdps_io).
// Depth maps and point clouds to and from files. Every writer encodes the whole
// file in memory, then writes it to a temporary file renamed over the target, so an interrupted
// run never leaves a half-written file; writers throw vkdps::Error(Io) when the
// file cannot be written and InvalidArgument for malformed arguments.
#pragma once

#include <array>
#include <string>
#include <utility>
#include <vector>

#include "vkdps/io/image.hpp"
#include "vkdps/vkdps.hpp"

// Depth maps are the public vkdps::DepthMap (height x width, row-major,
// scene units, metres for a metric scene; 0 or non-finite = invalid).
namespace vkdps::io {

// The library's mask (vkdps.hpp), which every DepthEstimator result has been through
// unless it asked for raw depth.
using vkdps::mask_invalid_depth;

// NumPy float32 array of shape (height, width).
void write_depth_npy(const std::string& path, const DepthMap& depth);

// PFM, greyscale ("Pf"), scale -1.0 (little-endian floats). As the PFM
// specification says, rows are stored bottom to top: the first row in the file
// is the image's last. Values are written unchanged, invalid ones included.
void write_depth_pfm(const std::string& path, const DepthMap& depth);

// 16-bit greyscale PNG in thousandths of a unit (millimetres for a metric scene), rounded to nearest. Invalid and
// negative depths become 0; a valid depth below 0.5 mm becomes 1 so that it
// stays valid; depths beyond 65.535 m, which the format cannot hold, are
// clamped to 65535. Returns how many were: a caller warns with the count.
size_t write_depth_png_mm(const std::string& path, const DepthMap& depth);
// The warning for `clamped` pixels of `path` beyond the PNG's 65.535 `unit`s; empty for 0.
std::string png_depth_limit_warning(const std::string& path, size_t clamped, const std::string& unit);

// An 8-bit colour PNG for people: the depth map coloured with
// cv::COLORMAP_MAGMA, linear in inverse depth (as DPSNet's depth planes are)
// between max_depth (dark purple) and min_depth (bright yellow), depths outside
// the range clamped to its ends, invalid pixels black. A colour bar on the
// right, labelled with min_depth, max_depth and the depth half-way up, makes
// the image self-describing; the image is wider than the depth map by it.
// `unit` follows each label: "m", or "units" for a model whose scale is not
// known to be metric (a COLMAP model). Throws InvalidArgument unless
// 0 < min_depth < max_depth, both finite.
void write_depth_color_png(const std::string& path, const DepthMap& depth, float min_depth, float max_depth,
                           const std::string& unit);

// The colour range write_depth_color_png() is given by the CLI and reconstruct: robust
// to the outliers a depth map has (blobs nearer than anything in the scene), it spans
// the bulk of the depth in the colour map's own scale, inverse depth: the median of
// 1 / depth +- 3 scaled median absolute deviations, within the 1st to 99th percentile.
// Over the confident pixels (confidence >= 0.5) where `confidence` is given and holds
// at least 1% of the valid ones, else over every valid pixel; the fallback with fewer
// than two.
std::pair<float, float> depth_colour_range(const DepthMap& depth, float fallback_min, float fallback_max,
                                           const DepthMap* confidence = nullptr);

// An 8-bit greyscale PNG of a map of values in [0, 1] (confidence): value *
// 255 rounded, clamped, non-finite values 0.
void write_unit_png(const std::string& path, const DepthMap& values);

// Binary little-endian PLY 1.0: one vertex (float x y z, uchar red green blue)
// per valid pixel, in row-major pixel order. Pixel (u, v) with depth d
// unprojects to X = d K^-1 (u, v, 1) in the camera frame (x right, y down, z
// forward, z = d); with world_frame the points are mapped to the world as
// R^T (X - t), with [R|t] = world_to_camera. `colour` must be the depth map's
// size (resize_image() it first).
void write_point_cloud_ply(const std::string& path, const DepthMap& depth, const std::array<double, 9>& K,
                           const std::array<double, 12>& world_to_camera, const RgbImage& colour, bool world_frame);

// Reads a depth map by file extension (any case):
//  .npy  float32, float64 (metres) or uint16 (millimetres), shape H x W or H x W x 1;
//  .pfm  "Pf", or the first channel of "PF", either endianness, rows bottom to top;
//  .png  16-bit single-channel millimetres, 0 = invalid (8-bit PNGs are rejected).
// Throws vkdps::Error(InvalidInput, "<path>: ...") for anything else.
DepthMap read_depth(const std::string& path);

}  // namespace vkdps::io
