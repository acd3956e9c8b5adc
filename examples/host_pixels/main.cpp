// host_pixels SCENE OUT.npy [WEIGHTS]: the depth of a scene's first view (classic without weights).
#include <vkdps/io/depth_io.hpp>
#include <vkdps/io/image.hpp>
#include <vkdps/io/scene.hpp>
#include <vkdps/vkdps.hpp>

#include <cstdio>
#include <memory>
#include <vector>

int main(int argc, char** argv) {
  if (argc < 3 || argc > 4) {
    const bool help = argc == 2 && argv[1][0] == '-';  // -h, --help
    std::fprintf(help ? stdout : stderr, "usage: host_pixels SCENE OUT.npy [WEIGHTS]\n");
    return help ? 0 : 2;
  }
  try {
    const vkdps::io::Scene scene = vkdps::io::load_scene(argv[1]);
    auto context = std::make_shared<vkdps::Context>();
    auto estimator = argc == 4 ? vkdps::DepthEstimator(context, vkdps::Weights::load(argv[3]))
                               : vkdps::DepthEstimator::classic(context);
    // The reference, then up to two sources; each one's pixels stay put as the vector grows.
    std::vector<vkdps::io::RgbImage> images;
    vkdps::DepthRequest request;
    for (size_t i = 0; i < scene.views.size() && i < 3; ++i) {
      const auto& image = images.emplace_back(vkdps::io::read_image(scene.views[i].image_path));
      const vkdps::View view{{image.width, image.height, image.rgb.data()}, {scene.views[i].K, scene.views[i].pose}};
      (i == 0 ? request.reference : request.sources.emplace_back()) = view;
    }
    vkdps::DepthResult result = estimator.run(request);
    vkdps::io::mask_invalid_depth(result.depth, nullptr, request.labels * request.min_depth);
    vkdps::io::write_depth_npy(argv[2], result.depth);
    std::printf("%s: depth of %s by %s in %.2f s\n", argv[2], scene.views[0].name.c_str(), estimator.method(),
                result.seconds);
  } catch (const vkdps::Error& e) {
    std::fprintf(stderr, "host_pixels: %s\n", e.what());
    return e.code() == vkdps::ErrorCode::InvalidInput || e.code() == vkdps::ErrorCode::InvalidArgument ? 2 : 1;
  }
}
