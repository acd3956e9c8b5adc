// io::read_image on arbitrary bytes: io/image.cpp's own JPEG and PNG header
// parsing and bounds, then OpenCV's decoders. Every scene image is hostile
// input; the 16-bit depth PNG path is fuzz_depth_readers' job.
#include "fuzz_common.hpp"
#include "vkdps/io/image.hpp"
#include "vkdps/error.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace vkdps;
  const fuzz::fs::path path = fuzz::scratch() / "image";
  fuzz::write_file(path, fuzz::as_text(data, size));
  try {
    io::read_image(path.string());
  } catch (const Error&) {
  }
  return 0;
}
