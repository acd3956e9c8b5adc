#include "vkdps/io/depth_io.hpp"
#include "io/png.hpp"

#include <Eigen/Core>
#include <algorithm>
#include <bit>
#include <cctype>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <string_view>

#include "util/atomic_file.hpp"
#include "util/bounded_file.hpp"
#include "io/npy.hpp"
#include "vkdps/error.hpp"

namespace vkdps::io {
namespace {

[[noreturn]] void fail(const std::string& path, const std::string& what) {
  throw Error(ErrorCode::InvalidInput, path + ": " + what);
}

[[noreturn]] void invalid_argument(const std::string& what) { throw Error(ErrorCode::InvalidArgument, what); }

std::string size_string(int width, int height) { return std::to_string(width) + "x" + std::to_string(height); }

void check_depth(const DepthMap& depth, const std::string& path) {
  if (depth.width <= 0 || depth.height <= 0 || depth.values.size() != size_t(depth.width) * size_t(depth.height)) {
    invalid_argument(path + ": malformed " + size_string(depth.width, depth.height) + " depth map with " +
                     std::to_string(depth.values.size()) + " values");
  }
}

bool valid_depth(float d) { return std::isfinite(d) && d > 0; }

void append_f32(std::vector<uint8_t>& bytes, float value) {
  const uint32_t bits = std::bit_cast<uint32_t>(value);
  for (int b = 0; b < 4; ++b) bytes.push_back(static_cast<uint8_t>(bits >> (8 * b)));
}

void append_text(std::vector<uint8_t>& bytes, std::string_view text) {
  bytes.insert(bytes.end(), text.begin(), text.end());
}

std::string lowercase_extension(const std::string& path) {
  std::string extension = std::filesystem::path(path).extension().string();
  std::transform(extension.begin(), extension.end(), extension.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return extension;
}

// --- Readers -----------------------------------------------------------------

DepthMap read_depth_npy(const std::string& path) {
  const NpyArray array = read_npy(path);
  const bool millimetres = array.dtype == "<u2";
  if (array.dtype != "<f4" && array.dtype != "<f8" && !millimetres) {
    fail(path, "dtype " + array.dtype + " is no depth map (expected float32 or float64 metres, or uint16 millimetres)");
  }
  const auto& shape = array.shape;
  if (!(shape.size() == 2 || (shape.size() == 3 && shape[2] == 1))) {
    std::string dims;
    for (const size_t dim : shape) dims += (dims.empty() ? "" : " x ") + std::to_string(dim);
    fail(path, "shape (" + dims + ") is no depth map (expected H x W or H x W x 1)");
  }
  constexpr size_t kMaxSide = std::numeric_limits<int>::max();
  if (shape[0] == 0 || shape[1] == 0 || shape[0] > kMaxSide || shape[1] > kMaxSide) {
    fail(path,
         "a depth map of " + std::to_string(shape[0]) + " x " + std::to_string(shape[1]) + " pixels is not supported");
  }
  DepthMap depth{static_cast<int>(shape[1]), static_cast<int>(shape[0]), npy_as_float(array)};
  if (millimetres) {
    for (float& value : depth.values) value /= 1000.0f;
  }
  return depth;
}

namespace {

struct PfmHeader {
  int channels;  // 1 (Pf) or 3 (PF)
  int width, height;
  bool little_endian;
  size_t data_start;  // the byte after the header
};

// The three header fields (type, size, scale) from the file's first bytes.
PfmHeader parse_pfm_header(const std::string& header, const std::string& path) {
  size_t pos = 0;
  auto is_space = [](char c) { return c == ' ' || c == '\t' || c == '\n' || c == '\r'; };
  auto next_token = [&](const char* what) {
    while (pos < header.size() && is_space(header[pos])) ++pos;
    const size_t start = pos;
    while (pos < header.size() && !is_space(header[pos])) ++pos;
    if (pos == start || pos == header.size()) fail(path, std::string("malformed PFM header: no ") + what);
    return std::string_view(header).substr(start, pos - start);
  };
  const std::string_view type = next_token("type");
  if (type != "Pf" && type != "PF") fail(path, "not a PFM file (it does not start with Pf or PF)");
  PfmHeader result;
  result.channels = type == "PF" ? 3 : 1;
  auto parse_size = [&](std::string_view token, const char* what) {
    int value = 0;
    const auto [end, status] = std::from_chars(token.data(), token.data() + token.size(), value);
    if (status != std::errc() || end != token.data() + token.size() || value <= 0) {
      fail(path, std::string("malformed PFM header: bad ") + what);
    }
    return value;
  };
  result.width = parse_size(next_token("width"), "width");
  result.height = parse_size(next_token("height"), "height");
  const std::string_view scale_token = next_token("scale");
  double scale = 0;
  const auto [end, status] = std::from_chars(scale_token.data(), scale_token.data() + scale_token.size(), scale);
  if (status != std::errc() || end != scale_token.data() + scale_token.size() || !std::isfinite(scale) || scale == 0) {
    fail(path, "malformed PFM header: the scale must be a non-zero number");
  }
  // Exactly one whitespace byte ends the header (next_token() saw it).
  result.data_start = pos + 1;
  // The sign of the scale gives the byte order; its magnitude is a brightness
  // hint for radiance images that depth writers leave at 1, so it is ignored.
  result.little_endian = scale < 0;
  return result;
}

// The first channel of each pixel; PFM stores the rows bottom to top.
DepthMap decode_pfm(const std::vector<uint8_t>& data, const PfmHeader& header) {
  const int width = header.width, height = header.height, channels = header.channels;
  DepthMap depth{width, height, std::vector<float>(size_t(width) * size_t(height))};
  for (int file_row = 0; file_row < height; ++file_row) {
    float* row = &depth.values[size_t(height - 1 - file_row) * size_t(width)];
    for (int x = 0; x < width; ++x) {
      const uint8_t* p = &data[(size_t(file_row) * size_t(width) + size_t(x)) * channels * 4];
      const uint32_t bits = header.little_endian
                                ? uint32_t{p[0]} | uint32_t{p[1]} << 8 | uint32_t{p[2]} << 16 | uint32_t{p[3]} << 24
                                : uint32_t{p[3]} | uint32_t{p[2]} << 8 | uint32_t{p[1]} << 16 | uint32_t{p[0]} << 24;
      row[x] = std::bit_cast<float>(bits);
    }
  }
  return depth;
}

}  // namespace

DepthMap read_depth_pfm(const std::string& path) {
  const uint64_t file_size = regular_file_size(path);
  std::ifstream in(path, std::ios::binary);
  if (!in) fail(path, std::string("cannot open: ") + std::strerror(errno));

  // The header is three short text fields; a valid one fits easily.
  constexpr size_t kMaxHeaderBytes = 256;
  std::string header_bytes(static_cast<size_t>(std::min<uintmax_t>(file_size, kMaxHeaderBytes)), '\0');
  in.read(header_bytes.data(), static_cast<std::streamsize>(header_bytes.size()));
  if (static_cast<size_t>(in.gcount()) != header_bytes.size()) fail(path, "read failed");
  const PfmHeader header = parse_pfm_header(header_bytes, path);

  const int channels = header.channels;
  const uint64_t pixels = uint64_t(header.width) * uint64_t(header.height);
  const uintmax_t available = file_size - header.data_start;
  if (pixels > available / (4 * channels) || pixels * 4 * channels != available) {
    fail(path, "a " + size_string(header.width, header.height) + " PFM needs " + std::to_string(4 * channels) +
                   " data bytes per pixel, the file has " + std::to_string(available) + " after the header");
  }
  std::vector<uint8_t> data(static_cast<size_t>(available));
  in.seekg(static_cast<std::streamoff>(header.data_start));
  in.read(reinterpret_cast<char*>(data.data()), static_cast<std::streamsize>(data.size()));
  if (static_cast<size_t>(in.gcount()) != data.size()) fail(path, "read failed");
  return decode_pfm(data, header);
}

DepthMap read_depth_png(const std::string& path) {
  const Gray16Image image = read_gray16_image(path);
  DepthMap depth{image.width, image.height, std::vector<float>(image.values.size())};
  for (size_t i = 0; i < image.values.size(); ++i) depth.values[i] = image.values[i] / 1000.0f;
  return depth;
}

// --- The colour bar ----------------------------------------------------------

// Colour map index for an inverse-depth fraction t in [0, 1] (0 = far). The
// lowest indices of MAGMA are near-black, so far depths start above them to
// stay distinguishable from invalid pixels, which are pure black.
uint8_t colour_index(double t) {
  constexpr double kFirstIndex = 24;
  return static_cast<uint8_t>(std::lround(kFirstIndex + std::clamp(t, 0.0, 1.0) * (255 - kFirstIndex)));
}

std::string depth_label(double depth, const std::string& unit) {
  char text[32];
  std::snprintf(text, sizeof text, "%.3g ", depth);
  return text + unit;
}

}  // namespace

void write_depth_npy(const std::string& path, const DepthMap& depth) {
  check_depth(depth, path);
  write_npy_f32(path, {size_t(depth.height), size_t(depth.width)}, depth.values.data());
}

void write_depth_pfm(const std::string& path, const DepthMap& depth) {
  check_depth(depth, path);
  std::vector<uint8_t> bytes;
  append_text(bytes, "Pf\n" + std::to_string(depth.width) + " " + std::to_string(depth.height) + "\n-1.0\n");
  bytes.reserve(bytes.size() + depth.values.size() * 4);
  for (int y = depth.height - 1; y >= 0; --y) {
    for (int x = 0; x < depth.width; ++x) append_f32(bytes, depth.values[size_t(y) * depth.width + x]);
  }
  write_file_atomically(path, bytes);
}

void write_png(const std::string& path, const cv::Mat& image) {
  std::vector<uint8_t> bytes;
  if (!cv::imencode(".png", image, bytes)) throw Error(ErrorCode::Io, path + ": PNG encoding failed");
  write_file_atomically(path, bytes);
}

size_t write_depth_png_mm(const std::string& path, const DepthMap& depth) {
  check_depth(depth, path);
  cv::Mat image(depth.height, depth.width, CV_16UC1);
  auto* out = image.ptr<uint16_t>();  // freshly allocated, hence continuous
  size_t clamped = 0;
  for (size_t i = 0; i < depth.values.size(); ++i) {
    const float d = depth.values[i];
    const double thousandths = std::round(double(d) * 1000.0);
    clamped += valid_depth(d) && thousandths > 65535.0;
    out[i] = valid_depth(d) ? static_cast<uint16_t>(std::clamp(thousandths, 1.0, 65535.0)) : 0;
  }
  write_png(path, image);
  return clamped;
}

std::string png_depth_limit_warning(const std::string& path, size_t clamped, const std::string& unit) {
  if (clamped == 0) return "";
  return path + ": " + std::to_string(clamped) + " pixels lie beyond the 65.535 " + unit +
         " a 16-bit PNG of thousandths holds and are written as 65535; the .npy and .pfm hold their depth";
}

namespace {

// The inverse depths the colour range is taken from (depth_colour_range).
std::vector<double> colour_range_samples(const DepthMap& depth, const DepthMap* confidence) {
  std::vector<double> all, confident;
  const bool weighed = confidence && confidence->values.size() == depth.values.size();
  for (size_t i = 0; i < depth.values.size(); ++i) {
    const float d = depth.values[i];
    if (!valid_depth(d)) continue;
    all.push_back(1.0 / d);
    if (weighed && confidence->values[i] >= 0.5f) confident.push_back(1.0 / d);
  }
  return confident.size() >= std::max<size_t>(2, all.size() / 100) ? confident : all;
}

double quantile(std::vector<double>& values, double q) {
  const size_t k = std::min(values.size() - 1, static_cast<size_t>(q * (values.size() - 1) + 0.5));
  std::nth_element(values.begin(), values.begin() + static_cast<std::ptrdiff_t>(k), values.end());
  return values[k];
}

}  // namespace

std::pair<float, float> depth_colour_range(const DepthMap& depth, float fallback_min, float fallback_max,
                                           const DepthMap* confidence) {
  std::vector<double> inverse = colour_range_samples(depth, confidence);
  if (inverse.size() < 2) return {fallback_min, fallback_max};
  const double median = quantile(inverse, 0.5), low = quantile(inverse, 0.01), high = quantile(inverse, 0.99);
  std::vector<double> deviation(inverse.size());
  std::transform(inverse.begin(), inverse.end(), deviation.begin(), [&](double v) { return std::abs(v - median); });
  const double spread = 3 * 1.4826 * quantile(deviation, 0.5);
  const double near = std::min(high, median + spread), far = std::max(low, median - spread);
  float lo = static_cast<float>(1.0 / near), hi = far > 0 ? static_cast<float>(1.0 / far) : fallback_max;
  if (!(hi > lo)) hi = lo * 1.01f + 1e-3f;
  return {lo, hi};
}

void write_unit_png(const std::string& path, const DepthMap& values) {
  check_depth(values, path);
  cv::Mat image(values.height, values.width, CV_8UC1);
  for (size_t i = 0; i < values.values.size(); ++i) {
    const float v = values.values[i];
    image.data[i] = std::isfinite(v) ? static_cast<uint8_t>(std::lround(std::clamp(v, 0.0f, 1.0f) * 255)) : 0;
  }
  write_png(path, image);
}

void write_depth_color_png(const std::string& path, const DepthMap& depth, float min_depth, float max_depth,
                           const std::string& unit) {
  check_depth(depth, path);
  if (!(std::isfinite(min_depth) && std::isfinite(max_depth) && min_depth > 0 && min_depth < max_depth)) {
    invalid_argument(path + ": the colour range needs 0 < min_depth < max_depth, got " + std::to_string(min_depth) +
                     " and " + std::to_string(max_depth));
  }
  const double near_inverse = 1.0 / min_depth, far_inverse = 1.0 / max_depth;
  auto fraction = [&](double d) { return (1.0 / d - far_inverse) / (near_inverse - far_inverse); };

  const int height = depth.height, width = depth.width;
  cv::Mat index(height, width, CV_8UC1), valid(height, width, CV_8UC1);
  for (size_t i = 0; i < depth.values.size(); ++i) {
    const bool ok = valid_depth(depth.values[i]);
    index.data[i] = ok ? colour_index(fraction(depth.values[i])) : 0;
    valid.data[i] = ok ? 255 : 0;
  }
  cv::Mat coloured;
  cv::applyColorMap(index, coloured, cv::COLORMAP_MAGMA);
  coloured.setTo(cv::Scalar::all(0), valid == 0);

  // The bar runs from near (top) to far (bottom), linear in inverse depth
  // like the image, so its midpoint is the harmonic mean of the two ends.
  const double font_scale = std::clamp(height / 800.0, 0.35, 1.2);
  constexpr int kFont = cv::FONT_HERSHEY_SIMPLEX;
  const std::string labels[3] = {depth_label(min_depth, unit), depth_label(2.0 / (near_inverse + far_inverse), unit),
                                 depth_label(max_depth, unit)};
  int label_width = 0, baseline = 0, text_height = 0;
  for (const std::string& label : labels) {
    const cv::Size size = cv::getTextSize(label, kFont, font_scale, 1, &baseline);
    label_width = std::max(label_width, size.width);
    text_height = std::max(text_height, size.height);
  }
  const int gap = std::max(2, height / 100);
  const int bar_width = std::max(8, height / 25);
  cv::Mat canvas(height, width + gap + bar_width + gap + label_width + gap, CV_8UC3, cv::Scalar::all(0));
  cv::Mat image_area = canvas(cv::Rect(0, 0, width, height));
  coloured.copyTo(image_area);

  cv::Mat bar_index(height, 1, CV_8UC1);
  for (int y = 0; y < height; ++y) {
    bar_index.at<uint8_t>(y) = colour_index(height > 1 ? 1.0 - double(y) / (height - 1) : 1.0);
  }
  cv::Mat bar_colour;
  cv::applyColorMap(bar_index, bar_colour, cv::COLORMAP_MAGMA);
  cv::Mat bar_area = canvas(cv::Rect(width + gap, 0, bar_width, height));
  cv::repeat(bar_colour, 1, bar_width, bar_area);

  const int text_x = width + gap + bar_width + gap;
  const int baselines[3] = {text_height + 1, (height + text_height) / 2, height - baseline - 1};
  for (int i = 0; i < 3; ++i) {
    cv::putText(canvas, labels[i], cv::Point(text_x, baselines[i]), kFont, font_scale, cv::Scalar::all(255), 1,
                cv::LINE_AA);
  }
  write_png(path, canvas);
}

void write_point_cloud_ply(const std::string& path, const DepthMap& depth, const std::array<double, 9>& K,
                           const std::array<double, 12>& world_to_camera, const RgbImage& colour, bool world_frame) {
  check_depth(depth, path);
  if (colour.width != depth.width || colour.height != depth.height ||
      colour.rgb.size() != size_t(colour.width) * size_t(colour.height) * 3) {
    invalid_argument(path + ": the colour image is " + size_string(colour.width, colour.height) +
                     " but the depth map is " + size_string(depth.width, depth.height));
  }
  const bool finite =
      std::all_of(K.begin(), K.end(), [](double v) { return std::isfinite(v); }) &&
      std::all_of(world_to_camera.begin(), world_to_camera.end(), [](double v) { return std::isfinite(v); });
  if (!finite || !(K[0] > 0) || !(K[4] > 0) || K[3] != 0 || K[6] != 0 || K[7] != 0 || K[8] != 1) {
    invalid_argument(path + ": K must be [fx s cx; 0 fy cy; 0 0 1] with fx, fy > 0 and the pose finite");
  }
  const double fx = K[0], s = K[1], cx = K[2], fy = K[4], cy = K[5];
  const Eigen::Map<const Eigen::Matrix<double, 3, 4, Eigen::RowMajor>> pose(world_to_camera.data());
  const Eigen::Matrix3d R_transposed = pose.leftCols<3>().transpose();
  const Eigen::Vector3d t = pose.col(3);

  const size_t count = static_cast<size_t>(std::count_if(depth.values.begin(), depth.values.end(), valid_depth));
  std::vector<uint8_t> bytes;
  append_text(bytes, "ply\nformat binary_little_endian 1.0\ncomment written by vkdps, " +
                         std::string(world_frame ? "world frame" : "camera frame (x right, y down, z forward)") +
                         "\nelement vertex " + std::to_string(count) +
                         "\nproperty float x\nproperty float y\nproperty float z\n"
                         "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n");
  bytes.reserve(bytes.size() + count * 15);
  for (int v = 0; v < depth.height; ++v) {
    for (int u = 0; u < depth.width; ++u) {
      const size_t i = size_t(v) * depth.width + u;
      if (!valid_depth(depth.values[i])) continue;
      const double d = depth.values[i];
      const double y = (v - cy) / fy;
      Eigen::Vector3d point(d * (u - cx - s * y) / fx, d * y, d);
      if (world_frame) point = R_transposed * (point - t);
      for (int k = 0; k < 3; ++k) append_f32(bytes, static_cast<float>(point[k]));
      bytes.insert(bytes.end(), &colour.rgb[3 * i], &colour.rgb[3 * i] + 3);
    }
  }
  write_file_atomically(path, bytes);
}

DepthMap read_depth(const std::string& path) {
  const std::string extension = lowercase_extension(path);
  if (extension == ".npy") return read_depth_npy(path);
  if (extension == ".pfm") return read_depth_pfm(path);
  if (extension == ".png") return read_depth_png(path);
  fail(path, "unknown depth file type '" + extension + "' (expected .npy, .pfm or .png)");
}

}  // namespace vkdps::io
