// The io component (find_package(vkdps COMPONENTS io), target vkdps::io; libvkdps_io).
// What `vkdps reconstruct SCENE -o OUT` left in OUT, read back: the record
// OUT/reconstruct.json keeps of the run (scene, method, size, scale,
// neighbours, views) and the paths of each view's files, which the readers of
// io/depth_io.hpp and io/image.hpp then read:
//   depth/STEM.npy       float32 (H, W), metres (model units without a scale); 0 = invalid
//   confidence/STEM.npy  float32 (H, W) in [0, 1]
//   normal/STEM.npy      PatchMatch: float32 (3, H, W), unit normals in the camera frame
//   masks/STEM.png       8-bit, 255 where fusion kept the pixel
//   fused.ply            the fused cloud (binary PLY: x y z, nx ny nz, red green blue)
//   pairs.txt            each reference's neighbours (MVSNet's pair.txt, scene view indices)
//   colmap/              COLMAP's dense workspace
// STEM is the image name without its extension.
#pragma once

#include <cstddef>
#include <string>
#include <vector>

#include "vkdps/vkdps.hpp"

namespace vkdps::io {

// The ranges `vkdps reconstruct` checks its options against, so a record beyond them is not
// one it wrote: the farthest finite plane is labels times min_depth, so these keep every
// plane finite.
inline constexpr int kMaxLabels = 1024;
inline constexpr int kMaxNeighbours = 64;
inline constexpr float kMaxMinDepth = 1e4f;
inline constexpr double kMaxScale = 1e30;

struct ReconstructionView {
  std::string name;     // the image's name in the scene
  std::string stem;     // its outputs' file name stem
  size_t index = 0;     // its position in the scene's views (pairs.txt numbers views so)
  float min_depth = 0;  // its sweep's nearest-plane parameter (DepthRequest::min_depth)
  // Whether each of its depth and confidence files (and for PatchMatch its
  // normals) is there; every one is written atomically, so one that is there
  // is whole.
  bool complete = false;
  std::string depth, confidence;  // depth/STEM.npy, confidence/STEM.npy
  std::string normals;            // normal/STEM.npy for PatchMatch, else empty
  std::string mask;               // masks/STEM.png (written by fusion)
};

struct Reconstruction {
  std::string folder;  // OUT, as given
  std::string scene;   // the scene folder's absolute path
  Method method = Method::Dpsnet;
  int width = 0, height = 0;  // the depth maps' size (--size); 0 for each view's own
  double scale = 0;           // the --scale the scene was read with (metres per unit); 0 for none
  // The depth maps' unit: "m" with a scale or for a DeMoN scene, "units" for a
  // COLMAP model in its own units, "" when the scene folder is not there to tell.
  std::string unit;
  int labels = 0;                         // depth planes per sweep
  float min_depth = 0;                    // the nearest-plane parameter of views the sparse points set none for
  int neighbours = 0;                     // sources per depth map (the first of each pairs.txt entry)
  std::vector<ReconstructionView> views;  // the references, in scene order
  std::string pairs, fused_ply, colmap;   // OUT/pairs.txt, OUT/fused.ply, OUT/colmap
};

// Reads OUT/reconstruct.json and lists what OUT holds. Throws
// vkdps::Error(InvalidInput) naming the file when it is not one that
// reconstruct wrote: missing, not a regular file, over 64 MiB, not JSON,
// nested deeper or holding more values than such a file does, a field missing
// or mistyped or out of range, a stem other than its name's.
Reconstruction read_reconstruction(const std::string& out);

}  // namespace vkdps::io
