// read_npy on arbitrary bytes, then both element conversions of whatever it
// accepts.
#include "fuzz_common.hpp"
#include "io/npy.hpp"
#include "vkdps/error.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace vkdps;
  const fuzz::fs::path path = fuzz::scratch() / "array.npy";
  fuzz::write_file(path, fuzz::as_text(data, size));
  try {
    const NpyArray array = read_npy(path.string());
    npy_as_float(array);
    npy_as_double(array);
  } catch (const Error&) {
  }
  return 0;
}
