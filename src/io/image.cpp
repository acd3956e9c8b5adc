#include "io/image.hpp"

#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <memory>
#include <opencv2/imgproc.hpp>

#include "vkdps/error.hpp"

// Only the formats vkdps reads: less decoder code exposed to hostile files.
#define STB_IMAGE_IMPLEMENTATION
#define STBI_ONLY_JPEG
#define STBI_ONLY_PNG
#include <stb/stb_image.h>

namespace vkdps::io {
namespace {

[[noreturn]] void fail(const std::string& path, const std::string& what) {
  throw Error(ErrorCode::InvalidInput, path + ": " + what);
}

std::string stb_reason() {
  const char* reason = stbi_failure_reason();
  return reason ? reason : "unknown error";
}

struct FileCloser {
  void operator()(FILE* file) const { std::fclose(file); }
};
using File = std::unique_ptr<FILE, FileCloser>;

struct Header {
  int width = 0, height = 0, channels = 0;
  bool sixteen_bit = false;
};

// Opens `path` and checks its header against the bounds before anything is
// decoded. The stb_image *_from_file queries restore the file position, so
// the returned file is ready for decoding.
File open_image(const std::string& path, Header& header) {
  std::error_code error;
  if (!std::filesystem::is_regular_file(path, error)) {
    fail(path, std::filesystem::exists(path, error) ? "not a regular file" : "no such file");
  }
  File file(std::fopen(path.c_str(), "rb"));
  if (!file) fail(path, std::string("cannot open: ") + std::strerror(errno));
  if (!stbi_info_from_file(file.get(), &header.width, &header.height, &header.channels)) {
    // stb_image refuses some huge headers itself, and its final reason is
    // then "unknown image type", so the message has to cover that case too.
    fail(path, "cannot read the image header (not a JPEG or PNG, corrupt, or larger than " +
                   std::to_string(kMaxImageSide) + " pixels per side): " + stb_reason());
  }
  if (header.width <= 0 || header.height <= 0 || header.width > kMaxImageSide ||
      header.height > kMaxImageSide) {
    fail(path, "the image claims to be " + std::to_string(header.width) + "x" +
                   std::to_string(header.height) + " pixels; at most " +
                   std::to_string(kMaxImageSide) + " pixels per side are supported");
  }
  if (int64_t{header.width} * header.height > kMaxImagePixels) {
    fail(path, "the image claims to be " + std::to_string(header.width) + "x" +
                   std::to_string(header.height) + " pixels; at most " +
                   std::to_string(kMaxImagePixels) + " pixels (64 Mpixel) in all are supported");
  }
  header.sixteen_bit = stbi_is_16_bit_from_file(file.get()) != 0;
  return file;
}

template <typename T>
std::vector<T> take_pixels(T* pixels, const Header& header, int width, int height, int channels,
                           const std::string& path) {
  const std::unique_ptr<T, decltype(&stbi_image_free)> owner(pixels, &stbi_image_free);
  if (!pixels) fail(path, "cannot decode the image: " + stb_reason());
  // The header was read from the same file, so only a file changed meanwhile
  // can decode to another size; the bounds were checked for the old one.
  if (width != header.width || height != header.height) {
    fail(path, "the image changed while it was read");
  }
  return std::vector<T>(pixels, pixels + size_t(width) * size_t(height) * size_t(channels));
}

}  // namespace

RgbImage read_image(const std::string& path) {
  Header header;
  const File file = open_image(path, header);
  RgbImage image;
  int channels = 0;
  stbi_uc* pixels = stbi_load_from_file(file.get(), &image.width, &image.height, &channels, 3);
  image.rgb = take_pixels(pixels, header, image.width, image.height, 3, path);
  return image;
}

Gray16Image read_gray16_image(const std::string& path) {
  Header header;
  const File file = open_image(path, header);
  if (!header.sixteen_bit) {
    fail(path, "is an 8-bit image; a depth PNG must be 16-bit single-channel (millimetres)");
  }
  if (header.channels != 1) {
    fail(path, "has " + std::to_string(header.channels) +
                   " channels; a depth PNG must be 16-bit single-channel (millimetres)");
  }
  Gray16Image image;
  int channels = 0;
  stbi_us* values = stbi_load_from_file_16(file.get(), &image.width, &image.height, &channels, 1);
  image.values = take_pixels(values, header, image.width, image.height, 1, path);
  return image;
}

RgbImage resize_image(const RgbImage& image, int width, int height) {
  if (image.width <= 0 || image.height <= 0 ||
      image.rgb.size() != size_t(image.width) * size_t(image.height) * 3) {
    throw Error(ErrorCode::InvalidArgument,
                "resize_image: malformed " + std::to_string(image.width) + "x" +
                    std::to_string(image.height) + " image with " + std::to_string(image.rgb.size()) +
                    " bytes");
  }
  if (width <= 0 || height <= 0 || width > kMaxImageSide || height > kMaxImageSide ||
      int64_t{width} * height > kMaxImagePixels) {
    throw Error(ErrorCode::InvalidArgument,
                "resize_image: target size " + std::to_string(width) + "x" + std::to_string(height) +
                    " is outside 1.." + std::to_string(kMaxImageSide) + " pixels per side");
  }
  RgbImage out{width, height, std::vector<uint8_t>(size_t(width) * size_t(height) * 3)};
  // cv::Mat headers over the vectors: no copies, and cv::resize writes into
  // `target` in place because its size and type already match.
  const cv::Mat source(image.height, image.width, CV_8UC3, const_cast<uint8_t*>(image.rgb.data()));
  cv::Mat target(height, width, CV_8UC3, out.rgb.data());
  const bool shrinking = width <= image.width && height <= image.height;
  cv::resize(source, target, target.size(), 0, 0, shrinking ? cv::INTER_AREA : cv::INTER_LINEAR);
  return out;
}

std::array<double, 9> scale_intrinsics(const std::array<double, 9>& K, double sx, double sy) {
  if (!(std::isfinite(sx) && sx > 0 && std::isfinite(sy) && sy > 0)) {
    throw Error(ErrorCode::InvalidArgument, "scale_intrinsics: scale factors must be finite and "
                                            "positive, got " + std::to_string(sx) + " and " +
                                                std::to_string(sy));
  }
  std::array<double, 9> scaled = K;
  scaled[0] = K[0] * sx;
  scaled[1] = K[1] * sx;
  scaled[2] = (K[2] + 0.5) * sx - 0.5;
  scaled[4] = K[4] * sy;
  scaled[5] = (K[5] + 0.5) * sy - 0.5;
  return scaled;
}

}  // namespace vkdps::io
