// DeMoN/DPSNet scene folders: the input is cam.txt and poses.txt joined by a
// NUL, loaded next to two tiny images, then the views are selected as
// `vkdps run` does by default and with explicit names.
#include "fuzz_common.hpp"
#include "vkdps/io/scene.hpp"
#include "vkdps/error.hpp"

namespace {

const vkdps::fuzz::fs::path& scene_dir() {
  static const vkdps::fuzz::fs::path dir = [] {
    const auto path = vkdps::fuzz::scratch() / "demon";
    vkdps::fuzz::fs::create_directories(path);
    vkdps::fuzz::write_tiny_image(path / "0000.png");
    vkdps::fuzz::write_tiny_image(path / "0001.png");
    return path;
  }();
  return dir;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace vkdps;
  const auto [cam, poses] = fuzz::split_at_nul(fuzz::as_text(data, size));
  fuzz::write_file(scene_dir() / "cam.txt", cam);
  fuzz::write_file(scene_dir() / "poses.txt", poses);
  try {
    const io::Scene scene = io::load_scene(scene_dir().string());
    io::select_views(scene, "", {});
    io::select_views(scene, scene.views.back().name, {scene.views.front().name});
  } catch (const Error&) {
  }
  return 0;
}
