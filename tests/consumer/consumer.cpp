// Uses only the installed public header: lists devices, then runs the classic
// method on a synthetic two-view scene and checks the depth is plausible.
#include <vkdps/vkdps.hpp>

#include <cmath>
#include <cstdio>
#include <memory>
#include <vector>

int main() {
  try {
    for (const auto& d : vkdps::Context::list_devices())
      std::printf("device %u: %s (%s)\n", d.index, d.name.c_str(), d.type.c_str());
    auto context = std::make_shared<vkdps::Context>();
    const int w = 160, h = 128;
    std::vector<uint8_t> ref(w * h * 3), src(w * h * 3);
    // A fronto-parallel textured plane at 2 m seen by two cameras 10 cm apart: src shifted by f * b / z pixels.
    const double f = 150, baseline = 0.1, z = 2.0, shift = f * baseline / z;
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x)
        for (int c = 0; c < 3; ++c) {
          // Incommensurate frequencies: no repetition that the matcher could confuse.
          auto texture = [&](double u) {
            return 128 + 40 * std::sin(0.37 * u + c) * std::cos(0.23 * y) + 30 * std::sin(0.113 * u + 0.071 * y + 1) +
                   25 * std::sin(0.71 * u - 0.53 * y + 2 * c);
          };
          ref[(y * w + x) * 3 + c] = static_cast<uint8_t>(texture(x));
          src[(y * w + x) * 3 + c] = static_cast<uint8_t>(texture(x + shift));
        }
    vkdps::DepthRequest request;
    request.reference = {{w, h, ref.data()},
                         {{f, 0, w / 2.0, 0, f, h / 2.0, 0, 0, 1}, {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0}}};
    request.sources.push_back(
        {{w, h, src.data()}, {request.reference.camera.K, {1, 0, 0, -baseline, 0, 1, 0, 0, 0, 0, 1, 0}}});
    auto estimator = vkdps::DepthEstimator::classic(context);
    auto result = estimator.run(request);
    std::vector<float> centre;
    for (int y = h / 4; y < 3 * h / 4; ++y)
      for (int x = w / 4; x < 3 * w / 4; ++x) centre.push_back(result.depth.values[y * w + x]);
    std::nth_element(centre.begin(), centre.begin() + centre.size() / 2, centre.end());
    const float median = centre[centre.size() / 2];
    std::printf("median depth %.3f m (true %.1f m) on %s\n", median, z, context->device().name.c_str());
    return std::fabs(median - z) < 0.25 * z ? 0 : 1;
  } catch (const vkdps::Error& e) {
    std::fprintf(stderr, "consumer: %s\n", e.what());
    return 1;
  }
}
