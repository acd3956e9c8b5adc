// `vkdps reconstruct` and `vkdps fuse`: the depth of every view of a scene in
// one process (device, pipelines and weights created once, each image decoded
// once while it stays in a bounded cache), with neighbours chosen per view,
// then filtered and fused.
//
// OUT holds, besides what fusion writes (see fuse_output):
//   reconstruct.json          the scene, settings and views (index, name, output stem)
//   pairs.txt                 the neighbours of every view (recon/pairs.hpp)
//   depth/STEM.npy, .png      float32 scene units; uint16 thousandths of them (0 = invalid)
//   depth/STEM_color.png      colour preview
//   confidence/STEM.npy, .png float32 in [0, 1]; 8-bit
//   normal/STEM.npy           PatchMatch: float32 3 x height x width, camera frame
//   patchmatch/STEM.npy       PatchMatch: the photometric pass's depth and
//                             normals (4 x height x width), which the geometric
//                             pass of the view and of its neighbours reads
// STEM is the image name without its extension. A view is complete when all
// its outputs exist (each is written atomically), and a rerun skips complete
// views (and photometric maps already written).
// --shard I/N takes the views at positions I-1, I-1+N, ... of the view list,
// so shards on any number of machines cover every view once.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "recon/fusion.hpp"
#include "vkdps/io/reconstruction.hpp"
#include "vkdps/vkdps.hpp"

namespace vkdps::recon {

// Source views per depth map unless --neighbours says otherwise: DPSNet and
// classic do best with two (README); PatchMatch weighs its sources per pixel
// by how well they match, so it takes more.
constexpr int kDefaultNeighbours = 2;
constexpr int kPatchMatchNeighbours = 8;
constexpr int kPatchMatchMaxSources = 8;  // MAX_SOURCES of shaders/patchmatch.comp; a test checks they agree
inline int default_neighbours(Method method) {
  return method == Method::PatchMatch ? kPatchMatchNeighbours : kDefaultNeighbours;
}
// PatchMatch's continuous depth gains precision from wider triangulation
// angles than a label sweep does (ViewSelectionOptions: 3 and 5 degrees);
// with 8 sources at 6 degrees the nearest views still cover the image borders.
constexpr double kPatchMatchPoseAngleDeg = 6, kPatchMatchPointsAngleDeg = 6;

// The ranges ReconstructOptions and FusionOptions are checked against (the
// CLI's), which its record's reader holds to.
using io::kMaxLabels;
using io::kMaxMinDepth;
using io::kMaxNeighbours;
using io::kMaxScale;

struct ReconstructOptions {
  std::string scene, out;
  std::string weights;  // DPSNet; empty for the weights-free methods
  Method method = Method::Dpsnet;
  std::string device;
  std::vector<std::string> views;  // reference names; empty: all (or every `every`-th)
  int every = 0;
  int neighbours = 0;      // source views per depth map (the best of the pair list); 0: the method's default
  std::string pairs_file;  // --pairs: the neighbours instead of choosing them
  int labels = kDefaultLabels;
  float min_depth = kDefaultMinDepth;
  // Else a COLMAP model's sparse points set each reference's min_depth from
  // the depths of the points it sees (recon::min_depth_for); a reference that
  // sees too few gets the nearest of the others'.
  bool min_depth_given = false;
  // The model's metres per unit (io::rescale): depth maps, cloud and COLMAP
  // workspace in metres; 0 keeps the model's units. fuse and eval-scene take
  // it from reconstruct.json.
  double scale = 0;
  std::string size;  // WIDTHxHEIGHT, empty for native
  int shard_index = 1, shard_count = 1;
  bool quiet = false;
  // DPSNet computes each image's features once and reuses them for every view
  // that takes the image as a source (or reference), and PatchMatch each
  // source's texels, in a bounded cache; this turns the reuse off (the result
  // is bit-identical either way).
  bool no_feature_cache = false;
  FusionOptions fusion;
};

// What fuse_output did: the points fused.ply holds, and the outliers left out of it.
struct FuseReport {
  size_t points = 0, outliers_removed = 0;
};

// What a reconstruct run did, as its summary prints it.
struct ReconstructReport {
  struct Skipped {
    std::string name, reason;
  };
  struct ViewSeconds {
    std::string name;
    double seconds = 0;  // its depth maps computed and written (PatchMatch: the geometric pass)
  };
  size_t done = 0;                        // views whose outputs this run wrote
  size_t already_complete = 0;            // views complete from an earlier run, left as they were
  std::vector<Skipped> skipped;           // views with no usable neighbour
  std::vector<ViewSeconds> view_seconds;  // each view done, in the order done
  size_t images_decoded = 0;
  std::optional<FuseReport> fused;  // none for a shard of several, or when validation reported messages
  double seconds = 0;               // the whole run
  // The Vulkan validation layer's messages: the run stops before fusing and
  // exits 1 when there are any.
  size_t validation_messages = 0;
  int exit_code() const { return validation_messages > 0 ? 1 : 0; }
};

// Runs the reconstruction; fuses when it is not a shard of several, and
// prints the summary on stderr. Every check of the input (scene, images,
// poses, --pairs, arguments) happens before the device is opened and throws
// vkdps::Error(InvalidInput/InvalidArgument) naming the file, line or value;
// so do options out of range (labels < 2, ...) and an output folder that is,
// lies inside or holds the scene folder. The process exits with the report's
// exit_code().
ReconstructReport reconstruct(const ReconstructOptions& options);

// Throws vkdps::Error(InvalidArgument) naming the field when one of `options`
// is outside the range the CLI accepts.
void check_fusion_options(const FusionOptions& options);

// Fuses the depth maps in `out` (written by reconstruct, possibly by several
// shards): writes out/fused.ply, out/masks/STEM.png (255 = kept) and COLMAP's
// dense workspace in out/colmap (recon/colmap_workspace.hpp). Throws
// InvalidInput when a view that has neighbours has no complete outputs yet.
FuseReport fuse_output(const std::string& out, const FusionOptions& options, bool quiet);

// What OUT/reconstruct.json records of a reconstruction (`manifest_path`),
// read by io::read_reconstruction (vkdps/io/reconstruction.hpp), which throws
// InvalidInput naming the file when it is not one that reconstruct wrote.
struct ReconstructionRecord {
  std::string scene;          // absolute path of the scene folder
  int width = 0, height = 0;  // the depth maps' size; 0 for each view's own
  double scale = 0;           // the --scale the scene was read with; 0 for none
  Method method = Method::Dpsnet;
  int neighbours = 0;              // sources per view (the first of each OUT/pairs.txt entry)
  std::vector<std::string> views;  // the references' image names
};
ReconstructionRecord read_reconstruction_record(const std::string& manifest_path);

}  // namespace vkdps::recon
