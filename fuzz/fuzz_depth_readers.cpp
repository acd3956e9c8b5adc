// io::read_depth on the input written as a .npy, a .pfm and a .png file: the
// three formats `vkdps eval` accepts, dispatched by extension.
#include "fuzz_common.hpp"
#include "vkdps/io/depth_io.hpp"
#include "vkdps/error.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace vkdps;
  for (const char* name : {"depth.npy", "depth.pfm", "depth.png"}) {
    const fuzz::fs::path path = fuzz::scratch() / name;
    fuzz::write_file(path, fuzz::as_text(data, size));
    try {
      io::read_depth(path.string());
    } catch (const Error&) {
    }
  }
  return 0;
}
