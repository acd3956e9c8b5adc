// COLMAP's dense workspace layout, so that COLMAP's CPU tools
// (`colmap stereo_fusion`, `poisson_mesher`, `delaunay_mesher`) can take over
// from vkdps's depth maps:
//
//   DIR/images/NAME                       the image at the depth maps' size
//   DIR/sparse/{cameras,images,points3D}.txt   PINHOLE cameras for that size, the poses, and
//                                         sparse points (kept pixels on a grid, tracked into
//                                         the neighbours): COLMAP's fusion finds overlapping
//                                         images by their shared points
//   DIR/stereo/depth_maps/NAME.geometric.bin   filtered depth (0 = dropped)
//   DIR/stereo/normal_maps/NAME.geometric.bin  unit normals, camera frame
//   DIR/stereo/fusion.cfg                  the image names, one a line
//
// The .bin files are COLMAP's mvs::Mat<float>: the text header
// "WIDTH&HEIGHT&CHANNELS&" then float32 little-endian values, channel planes
// one after the other, each row-major. Run, for example,
//   colmap stereo_fusion --workspace_path DIR --input_type geometric --output_path DIR/fused.ply
#pragma once

#include <string>
#include <vector>

#include "recon/fusion.hpp"

namespace vkdps::recon {

// Writes the workspace for `views` with their filtered depth (depth where
// kept[i], else 0) and normals from `fused`. Every file is written atomically.
void write_colmap_workspace(const std::string& dir, const std::vector<FusionView>& views, const FusionResult& fused);

// The same, a view at a time, so that only one view's maps need be in memory:
// construct with every view's geometry (name, size, K, pose, neighbours; the
// maps may be empty), add() each view once with its maps and its fusion, in
// any order, then finish() writes the sparse model and fusion.cfg.
class ColmapWorkspaceWriter {
 public:
  ColmapWorkspaceWriter(std::string dir, std::vector<FusionView> geometry);
  void add(size_t index, const FusionView& view, const std::vector<uint8_t>& kept, const std::vector<float>& normals);
  void finish();

 private:
  // The view's kept pixels on a grid as sparse points, each with its track.
  void add_sparse_points(size_t index, const FusionView& view, const std::vector<uint8_t>& kept);
  struct Observation {
    double u, v;
    size_t point;
  };
  std::string dir_;
  std::vector<FusionView> geometry_;
  std::vector<std::vector<Observation>> observations_;
  std::vector<std::string> point_lines_;  // per view, in the order of the views
  size_t next_point_ = 1;
};

// COLMAP's mvs::Mat<float> file for a width x height x channels array.
std::vector<uint8_t> colmap_mat_bytes(int width, int height, int channels, const float* planar);

}  // namespace vkdps::recon
