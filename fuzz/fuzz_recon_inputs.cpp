// The whole-scene commands' own inputs: a --pairs file (MVSNet pair.txt) and a
// COLMAP model's sparse/points3D.txt, joined by a NUL. The pairs are read for
// a scene of three views; the points against the bundled hololens_00142 model
// (three images with IDs 1-3), whose cameras.txt and images.txt are fixed here.
#include "fuzz_common.hpp"
#include "vkdps/io/scene.hpp"
#include "recon/pairs.hpp"
#include "recon/view_selection.hpp"
#include "vkdps/error.hpp"

namespace {

const vkdps::fuzz::fs::path& scene_dir() {
  static const vkdps::fuzz::fs::path dir =
      vkdps::fuzz::colmap_workspace("colmap_points", "1 PINHOLE 4 4 4 4 2 2\n",
                                    "1 1 0 0 0 0 0 0 1 00142.png\n\n2 1 0 0 0 -0.1 0 0 1 00140.png\n\n"
                                    "3 1 0 0 0 -0.2 0 0 1 00138.png\n\n");
  return dir;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace vkdps;
  const auto [pairs, points] = fuzz::split_at_nul(fuzz::as_text(data, size));
  const fuzz::fs::path pairs_path = fuzz::scratch() / "pairs.txt";
  fuzz::write_file(pairs_path, pairs);
  try {
    recon::read_pairs(pairs_path.string(), 3);
  } catch (const Error&) {
  }
  fuzz::write_file(scene_dir() / "sparse" / "points3D.txt", points);
  try {
    recon::read_sparse_points(io::load_scene(scene_dir().string()));
  } catch (const Error&) {
  }
  return 0;
}
