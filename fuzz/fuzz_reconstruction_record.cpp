// OUT/reconstruct.json, the record `vkdps reconstruct` keeps of a run, read
// back by io::read_reconstruction (which fuse, eval-scene and Python's
// read_reconstruction go through).
#include "fuzz_common.hpp"
#include "vkdps/error.hpp"
#include "vkdps/io/reconstruction.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace vkdps;
  fuzz::write_file(fuzz::scratch() / "reconstruct.json", fuzz::as_text(data, size));
  try {
    io::read_reconstruction(fuzz::scratch().string());
  } catch (const Error&) {
  }
  return 0;
}
