// Uses only the installed io headers and calls only libvkdps_io (so that the
// loader finds libvkdps through libvkdps_io's own rpath): reads back a folder
// `vkdps reconstruct` wrote (argv[1]) and its first view's depth map, which
// must be of the recorded size.
#include <vkdps/io/depth_io.hpp>
#include <vkdps/io/reconstruction.hpp>

#include <cstdio>

int main(int argc, char** argv) {
  if (argc != 2) return 2;
  try {
    const vkdps::io::Reconstruction r = vkdps::io::read_reconstruction(argv[1]);
    if (r.views.empty() || !r.views[0].complete) return 1;
    const vkdps::DepthMap depth = vkdps::io::read_depth(r.views[0].depth);
    std::printf("%s: %s first, %zu views, %dx%d %s\n", argv[1], r.views[0].name.c_str(), r.views.size(), depth.width,
                depth.height, r.unit.c_str());
    return depth.width == r.width && depth.height == r.height ? 0 : 1;
  } catch (const vkdps::Error& e) {
    std::fprintf(stderr, "read_reconstruction: %s\n", e.what());
    return 1;
  }
}
