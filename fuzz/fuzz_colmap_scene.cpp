// COLMAP text models: the input is sparse/cameras.txt and sparse/images.txt
// joined by a NUL, loaded with tiny images named as in the bundled
// samples/hololens_00142 (the seed), then the views are selected and each
// camera's size is checked against the images, as `vkdps run` does.
#include "fuzz_common.hpp"
#include "vkdps/io/scene.hpp"
#include "vkdps/error.hpp"

namespace {

const vkdps::fuzz::fs::path& scene_dir() {
  static const vkdps::fuzz::fs::path dir = vkdps::fuzz::colmap_workspace("colmap");
  return dir;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace vkdps;
  const auto [cameras, images] = fuzz::split_at_nul(fuzz::as_text(data, size));
  fuzz::write_file(scene_dir() / "sparse" / "cameras.txt", cameras);
  fuzz::write_file(scene_dir() / "sparse" / "images.txt", images);
  try {
    const io::Scene scene = io::load_scene(scene_dir().string());
    for (const io::SceneView& view : scene.views) {
      try {
        io::check_image_size(view, fuzz::kTinyImageSide, fuzz::kTinyImageSide);
      } catch (const Error&) {
      }
    }
    io::select_views(scene, "", {});
    io::select_views(scene, scene.views.back().name, {scene.views.front().name});
  } catch (const Error&) {
  }
  return 0;
}
