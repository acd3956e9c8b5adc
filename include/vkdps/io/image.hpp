// The io component (find_package(vkdps COMPONENTS io), target vkdps::io; libvkdps_io).
// Image files in and out of memory, and the intrinsics that go with resizing.
//
// Decoding goes through OpenCV (libjpeg-turbo and libpng), not stb_image: the
// stb_image 2.27 in Debian 12 corrupts memory on crafted JPEG Huffman tables,
// already inside stbi_info(). Only JPEG and PNG files get that far: their
// headers are read here first and checked against the bounds below, so other
// decoders never see hostile bytes and no header can make a decoder allocate
// gigabytes.
//
// Pixel convention (shared with io/scene.hpp): the centre of pixel (x, y) is
// at coordinates (x, y), so pixel (0, 0) covers [-0.5, 0.5) and an image W
// pixels wide spans [-0.5, W - 0.5).
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

namespace vkdps::io {

// Bounds checked on the header before any pixel is decoded.
inline constexpr int kMaxImageSide = 16384;
inline constexpr int64_t kMaxImagePixels = int64_t{1} << 26;  // 64 Mpixel

struct RgbImage {
  int width = 0, height = 0;
  std::vector<uint8_t> rgb;  // height x width x 3, row-major
};

struct Gray16Image {
  int width = 0, height = 0;
  std::vector<uint16_t> values;  // height x width, row-major
};

// Decodes a JPEG or PNG to 8-bit RGB: grey is replicated, alpha dropped, 16-bit
// channels reduced to 8 bits, and EXIF orientation ignored (as COLMAP and
// DPSNet's loader ignore it, so the intrinsics keep fitting). Throws
// vkdps::Error(InvalidInput, "<path>: ...") for unreadable, corrupt or
// oversized (see the bounds above) files.
RgbImage read_image(const std::string& path);

// The size a JPEG or PNG declares, checked against the bounds above, without
// decoding its pixels. Throws InvalidInput as read_image does.
struct ImageSize {
  int width = 0, height = 0;
};
ImageSize read_image_size(const std::string& path);

// Decodes a single-channel 16-bit PNG (depth maps) without loss. Throws
// InvalidInput as read_image does, and for 8-bit or multi-channel images.
Gray16Image read_gray16_image(const std::string& path);

// Resamples with OpenCV: cv::INTER_AREA when neither side grows (it averages
// every source pixel, avoiding aliasing), cv::INTER_LINEAR otherwise. Both
// align pixel centres, so the intrinsics scale as fx * s, cx' = (cx + 0.5) * s - 0.5. Throws InvalidArgument
// for a malformed image or a target size outside 1..kMaxImageSide.
RgbImage resize_image(const RgbImage& image, int width, int height);

// Parses a --size argument "WIDTHxHEIGHT" (or "WIDTHXHEIGHT"). Throws
// InvalidArgument naming the text otherwise.
void parse_size_argument(const std::string& text, int* width, int* height);

}  // namespace vkdps::io
