#include "vkdps/io/image.hpp"

#include <jpeglib.h>

#include <csetjmp>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "util/bounded_file.hpp"
#include "vkdps/error.hpp"

namespace vkdps::io {
namespace {

// Far above any real JPEG or PNG within the pixel bounds; keeps a huge file
// from being read into memory whole.
constexpr uint64_t kMaxImageFileBytes = uint64_t{1} << 30;

[[noreturn]] void fail(const std::string& path, const std::string& what) {
  throw Error(ErrorCode::InvalidInput, path + ": " + what);
}

uint32_t big_endian(const uint8_t* p, int bytes) {
  uint32_t value = 0;
  for (int i = 0; i < bytes; ++i) value = value << 8 | p[i];
  return value;
}

struct Header {
  bool png = false;
  uint32_t width = 0, height = 0;
  int png_bit_depth = 0, png_colour_type = 0;
  size_t jpeg_frame = 0;  // offset of the JPEG frame header's length field (after its SOFn marker)
};

// PNG: the signature, then the IHDR chunk, always first and 13 bytes long.
Header png_header(const std::vector<uint8_t>& bytes, const std::string& path) {
  if (bytes.size() < 8 + 8 + 13 || big_endian(&bytes[8], 4) != 13 || std::memcmp(&bytes[12], "IHDR", 4) != 0) {
    fail(path, "corrupt PNG: no IHDR header");
  }
  return Header{true, big_endian(&bytes[16], 4), big_endian(&bytes[20], 4), bytes[24], bytes[25]};
}

// JPEG: walks the marker segments after SOI up to the frame header (SOFn).
Header jpeg_header(const std::vector<uint8_t>& bytes, const std::string& path) {
  size_t pos = 2;
  while (true) {
    if (pos >= bytes.size() || bytes[pos] != 0xFF) fail(path, "corrupt JPEG: no frame header");
    while (pos < bytes.size() && bytes[pos] == 0xFF) ++pos;  // fill bytes
    if (pos >= bytes.size()) fail(path, "corrupt JPEG: no frame header");
    const uint8_t marker = bytes[pos++];
    if (marker == 0x01 || (marker >= 0xD0 && marker <= 0xD8)) continue;  // TEM, RSTn, SOI: no length
    if (marker == 0xD9 || marker == 0xDA) fail(path, "corrupt JPEG: no frame header before the image data");
    if (pos + 2 > bytes.size()) fail(path, "corrupt JPEG: truncated header");
    const size_t length = big_endian(&bytes[pos], 2);
    const bool frame = marker >= 0xC0 && marker <= 0xCF && marker != 0xC4 && marker != 0xC8 && marker != 0xCC;
    if (frame) {
      if (length < 8 || pos + 7 > bytes.size()) fail(path, "corrupt JPEG: truncated frame header");
      return Header{false, big_endian(&bytes[pos + 5], 2), big_endian(&bytes[pos + 3], 2), 0, 0, pos};
    }
    if (length < 2) fail(path, "corrupt JPEG: bad segment length");
    pos += length;
  }
}

// The header of a JPEG or PNG file, checked against the bounds.
Header checked_header(const std::vector<uint8_t>& bytes, const std::string& path) {
  constexpr uint8_t kPng[] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1A, '\n'};
  constexpr uint8_t kJpeg[] = {0xFF, 0xD8, 0xFF};  // what OpenCV's JPEG decoder takes
  Header header;
  if (bytes.size() >= sizeof kPng && std::memcmp(bytes.data(), kPng, sizeof kPng) == 0) {
    header = png_header(bytes, path);
  } else if (bytes.size() >= sizeof kJpeg && std::memcmp(bytes.data(), kJpeg, sizeof kJpeg) == 0) {
    header = jpeg_header(bytes, path);
  } else {
    fail(path, "not a JPEG or PNG image");
  }
  const std::string size = std::to_string(header.width) + "x" + std::to_string(header.height);
  if (header.width == 0 || header.height == 0) fail(path, "the image header claims " + size + " pixels");
  if (header.width > uint32_t{kMaxImageSide} || header.height > uint32_t{kMaxImageSide}) {
    fail(path, "the image claims to be " + size + " pixels; at most " + std::to_string(kMaxImageSide) +
                   " pixels per side are supported");
  }
  if (int64_t{header.width} * header.height > kMaxImagePixels) {
    fail(path, "the image claims to be " + size + " pixels; at most " + std::to_string(kMaxImagePixels) +
                   " pixels (64 Mpixel) in all are supported");
  }
  return header;
}

// libjpeg only warns when a JPEG ends early, and OpenCV then returns the
// image padded with grey: a truncated file would silently give a wrong depth
// map. So the segments after the frame header are walked up to the
// end-of-image marker (0xFF 0xD9), skipping each segment by its length and
// the entropy-coded data after each scan header byte by byte (in it, 0xFF is
// only ever followed by a stuffed 0x00 or a restart marker). A file that ends
// first has been cut short. The walk is no stricter than libjpeg: stray bytes
// between segments are skipped as it skips them.
void require_jpeg_end(const std::vector<uint8_t>& bytes, const Header& header, const std::string& path) {
  const size_t size = bytes.size();
  size_t pos = header.jpeg_frame + big_endian(&bytes[header.jpeg_frame], 2);  // past the frame header
  while (pos < size) {
    if (bytes[pos] != 0xFF) {
      ++pos;
      continue;
    }
    size_t next = pos + 1;
    while (next < size && bytes[next] == 0xFF) ++next;  // fill bytes
    if (next >= size) break;
    const uint8_t marker = bytes[next];
    pos = next + 1;
    if (marker == 0xD9) return;
    // A stuffed zero, TEM, RSTn or SOI: no length follows.
    if (marker == 0x00 || marker == 0x01 || (marker >= 0xD0 && marker <= 0xD8)) continue;
    if (pos + 2 > size) break;
    const size_t length = big_endian(&bytes[pos], 2);
    if (length < 2) fail(path, "corrupt JPEG: bad segment length");
    pos += length;
  }
  fail(path, "truncated JPEG: the file ends before its end-of-image marker");
}

// libjpeg reports corrupt entropy-coded data (a file cut short and given a new end
// marker, bytes overwritten) only as warnings, and OpenCV decodes through them with the
// rest of the image grey. So the file is first decoded by libjpeg with every warning an
// error, at 1/8 scale: the entropy decoding, where the damage shows, is the whole of it.
struct StrictJpegErrors {
  jpeg_error_mgr manager;
  std::jmp_buf jump;
  char message[JMSG_LENGTH_MAX];
};

[[noreturn]] void stop_on_jpeg_error(j_common_ptr info) {
  auto* errors = reinterpret_cast<StrictJpegErrors*>(info->err);
  (*info->err->format_message)(info, errors->message);
  std::longjmp(errors->jump, 1);
}

void stop_on_jpeg_warning(j_common_ptr info, int level) {
  if (level < 0) stop_on_jpeg_error(info);  // 0 and above are trace messages
}

// True when libjpeg decodes `bytes` without an error or warning; else its message is in
// `errors`. No C++ object lives across the setjmp: the row is libjpeg's own memory.
bool jpeg_decodes_cleanly(const std::vector<uint8_t>& bytes, StrictJpegErrors& errors) {
  jpeg_decompress_struct info;
  info.err = jpeg_std_error(&errors.manager);
  errors.manager.error_exit = stop_on_jpeg_error;
  errors.manager.emit_message = stop_on_jpeg_warning;
  if (setjmp(errors.jump) != 0) {
    jpeg_destroy_decompress(&info);
    return false;
  }
  jpeg_create_decompress(&info);
  jpeg_mem_src(&info, bytes.data(), static_cast<unsigned long>(bytes.size()));
  jpeg_read_header(&info, TRUE);
  info.scale_num = 1;
  info.scale_denom = 8;
  jpeg_start_decompress(&info);
  JSAMPARRAY row = (*info.mem->alloc_sarray)(reinterpret_cast<j_common_ptr>(&info), JPOOL_IMAGE,
                                             info.output_width * info.output_components, 1);
  while (info.output_scanline < info.output_height) jpeg_read_scanlines(&info, row, 1);
  jpeg_finish_decompress(&info);
  jpeg_destroy_decompress(&info);
  return true;
}

void require_clean_jpeg(const std::vector<uint8_t>& bytes, const std::string& path) {
  StrictJpegErrors errors{};
  if (!jpeg_decodes_cleanly(bytes, errors))
    fail(path, std::string("corrupt JPEG, refused (libjpeg: ") + errors.message + ")");
}

cv::Mat decode(const std::vector<uint8_t>& bytes, const Header& header, int flags, const std::string& path) {
  const cv::Mat image =
      cv::imdecode(cv::Mat(1, static_cast<int>(bytes.size()), CV_8UC1, const_cast<uint8_t*>(bytes.data())), flags);
  if (image.empty())
    fail(path, std::string("cannot decode the ") + (header.png ? "PNG" : "JPEG") + " image: corrupt or truncated data");
  // Only a file that does not match its own header decodes to another size.
  if (uint32_t(image.cols) != header.width || uint32_t(image.rows) != header.height) {
    fail(path, "decoded to another size than its header states");
  }
  return image;
}

}  // namespace

ImageSize read_image_size(const std::string& path) {
  const Header header = checked_header(read_file_bounded(path, kMaxImageFileBytes, "an image file"), path);
  return {static_cast<int>(header.width), static_cast<int>(header.height)};
}

RgbImage read_image(const std::string& path) {
  const std::vector<uint8_t> bytes = read_file_bounded(path, kMaxImageFileBytes, "an image file");
  const Header header = checked_header(bytes, path);
  if (!header.png) {
    require_jpeg_end(bytes, header, path);
    require_clean_jpeg(bytes, path);
  }
  const cv::Mat bgr = decode(bytes, header, cv::IMREAD_COLOR | cv::IMREAD_IGNORE_ORIENTATION, path);
  RgbImage image{bgr.cols, bgr.rows, std::vector<uint8_t>(bgr.total() * 3)};
  cv::Mat rgb(bgr.rows, bgr.cols, CV_8UC3, image.rgb.data());
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  return image;
}

Gray16Image read_gray16_image(const std::string& path) {
  const std::vector<uint8_t> bytes = read_file_bounded(path, kMaxImageFileBytes, "an image file");
  const Header header = checked_header(bytes, path);
  constexpr const char* kNeed = "a depth PNG must be 16-bit single-channel (millimetres)";
  if (!header.png) fail(path, std::string("is a JPEG image; ") + kNeed);
  if (header.png_bit_depth != 16) {
    fail(path, "is a " + std::to_string(header.png_bit_depth) + "-bit image; " + kNeed);
  }
  if (header.png_colour_type != 0) {  // 0 is greyscale
    const char* const kinds[] = {"", "", "an RGB", "a palette", "a grey + alpha", "", "an RGBA"};
    const int type = header.png_colour_type;
    fail(path,
         std::string("is ") + (type < 7 && *kinds[type] ? kinds[type] : "an unknown kind of") + " image; " + kNeed);
  }
  const cv::Mat values = decode(bytes, header, cv::IMREAD_UNCHANGED, path);
  if (values.type() != CV_16UC1) fail(path, std::string("did not decode to 16-bit greyscale; ") + kNeed);
  Gray16Image image{values.cols, values.rows, std::vector<uint16_t>(values.total())};
  cv::Mat target(values.rows, values.cols, CV_16UC1, image.values.data());
  values.copyTo(target);
  return image;
}

RgbImage resize_image(const RgbImage& image, int width, int height) {
  if (image.width <= 0 || image.height <= 0 || image.rgb.size() != size_t(image.width) * size_t(image.height) * 3) {
    throw Error(ErrorCode::InvalidArgument, "resize_image: malformed " + std::to_string(image.width) + "x" +
                                                std::to_string(image.height) + " image with " +
                                                std::to_string(image.rgb.size()) + " bytes");
  }
  if (width <= 0 || height <= 0 || width > kMaxImageSide || height > kMaxImageSide ||
      int64_t{width} * height > kMaxImagePixels) {
    throw Error(ErrorCode::InvalidArgument, "resize_image: target size " + std::to_string(width) + "x" +
                                                std::to_string(height) + " is outside 1.." +
                                                std::to_string(kMaxImageSide) + " pixels per side");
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

void parse_size_argument(const std::string& text, int* width, int* height) {
  char x = 0, extra = 0;
  if (std::sscanf(text.c_str(), "%d%c%d%c", width, &x, height, &extra) != 3 || (x != 'x' && x != 'X') || *width <= 0 ||
      *height <= 0 || *width > kMaxImageSide || *height > kMaxImageSide)
    throw Error(ErrorCode::InvalidArgument, "--size " + text + ": expected WIDTHxHEIGHT, e.g. 640x480");
}

}  // namespace vkdps::io
