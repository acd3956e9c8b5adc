// A weights-free PatchMatch multi-view stereo (Gipuma / ACMH / ACMM; see
// shaders/patchmatch.comp): per-pixel slanted planes, random initialisation,
// checkerboard propagation and refinement, a bilateral NCC cost over the best
// of several source views and, given the sources' depth maps, a geometric-
// consistency term. Depth is continuous: no label grid.
#pragma once

#include <array>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "net/dpsnet_input.hpp"
#include "ops/patchmatch.hpp"
#include "runtime/gpu_context.hpp"

namespace vkdps::net {

struct PatchMatchOptions {
  // Coarse to fine (ACMM): from random planes, this many iterations at half
  // the resolution, whose planes start the full-resolution iterations; 0
  // starts those from random planes. Not used from given planes.
  int coarse_iterations = 4;
  int iterations = 3;            // full resolution, both colours once each
  int geometric_iterations = 3;  // from given planes, with the sources' depth maps
  // Updates weigh the sources each pixel's candidate planes show to see it
  // (ACMH's view selection); where none qualifies, and without the selection,
  // the cost is the mean of the best_views lowest source costs (0: half of
  // the sources, rounded up).
  bool view_selection = true;
  int best_views = 0;
  uint32_t seed = 1;
  // The refinement's relative perturbation: halved every iteration from the
  // first value, never below the second.
  float perturbation = 0.1f, min_perturbation = 0.005f;
  // Pixels whose final cost is at least this are returned invalid (depth 0):
  // by default those no source sees (or whose windows are flat), so that the
  // depth is dense and the confidence (1 - cost) is the filter, as DPSNet's
  // and the classic method's are: masking at a lower cost loses more
  // per-view accuracy in the pixels it drops than it removes in outliers
  // (README.md).
  float max_cost = 2.0f;
  // Pixels whose confidence is below this (those no source sees, and the
  // worst matched) take the plane of the nearest pixel at or above it, left,
  // right, up or down within fill_distance pixels, unless the plane puts
  // them more than fill_max_change (relative) from that pixel's depth: their
  // depth is where their ray meets that plane, their normal its normal, their
  // confidence stays their own, so that fusion drops them. It lowers the
  // per-view error (README.md). 0 turns it off.
  float fill_below_confidence = 0.5f;
  int fill_distance = 64;
  float fill_max_change = 0.25f;
  // Then each valid pixel takes the plane of the pixel whose depth is the
  // median of the valid depths in its (2 median_radius + 1)^2 window: its
  // depth where its ray meets that plane, that plane's normal; its
  // confidence stays its own. A median keeps edges and slanted planes, and
  // removes what a per-pixel winner-take-all leaves on weakly textured
  // walls, which raises the per-view accuracy (README.md). It also removes
  // structures narrower than about median_radius pixels. 0 turns it off.
  int median_radius = 4;
  // Where the fill and the median run: on the device (the planes go to the host once, final),
  // or in C++ on the host. Auto: the host where the device is the CPU itself (lavapipe), which
  // runs them faster there than as its compiled shaders (bench/README.md), the device
  // elsewhere. Both give the same planes (tests/test_patchmatch.cpp).
  enum class Finish { Auto, Device, Host } finish = Finish::Auto;
};

// The depth range is that of DPSNet's labels for input.labels and
// input.min_depth: [labels min_depth / (labels - 1), labels min_depth].
struct PatchMatchInput {
  DpsnetInput views;
  // Empty, or one per source: its depth map (the reference's size, 0 =
  // invalid), which turns on the geometric term.
  std::vector<const float*> source_depth;
  // Both or neither: planes to start from (a previous pass's output) instead
  // of random ones; depth h x w, normals 3 x h x w planar.
  const float* initial_depth = nullptr;
  const float* initial_normals = nullptr;
};

struct PatchMatchOutputs {
  int height = 0, width = 0;
  std::vector<float> depth;       // h x w, 0 = invalid
  std::vector<float> normals;     // 3 x h x w planar, unit, camera frame, facing the camera (COLMAP's convention)
  std::vector<float> cost;        // h x w, the multi-view cost of the final plane
  std::vector<float> confidence;  // h x w, 1 - cost clamped to [0, 1]
  size_t peak_device_bytes = 0;
  int sources_reused = 0;  // source images whose texels came from the cache (ViewInput::feature_key), per level
};

// What the shader's bindings hold, as host arrays (ops::PatchMatchArgs).
struct PatchMatchProblem {
  int h = 0, w = 0, sources = 0, best = 1;
  bool geometric = false, view_selection = true;
  uint32_t seed = 0;
  float min_depth = 0, max_depth = 0;
  std::array<float, 8> inverse_intrinsics{};
  std::vector<float> ref_grey, source_quads, source_depth, geometry;
};
// Validates the input (validate_input, the source count, the optional maps'
// finiteness) and prepares the problem, its images and intrinsics at
// 1/downscale of the input's size (the source depth maps at full size only).
// Without source_images, source_quads stays empty (the caller has them).
PatchMatchProblem make_patchmatch_problem(const PatchMatchInput& input, const PatchMatchOptions& options,
                                          int downscale = 1, bool source_images = true);
// A source's texels as the shader samples them at w x h (ops::patchmatch_quads of its grey levels).
std::vector<float> patchmatch_source_quads(const ViewInput& source, int w, int h);

struct PatchMatchStep {
  ops::PatchMatchMode mode;
  int parity, iteration;
  float perturbation;
};

// One resolution of a run: its problem and its passes (a random or scoring
// pass, then each iteration's two colours). A run is its levels in order,
// each after the first starting from the previous one's planes
// (upsample_hypotheses); both the device and the CPU reference run them so.
struct PatchMatchLevel {
  PatchMatchProblem problem;
  std::vector<PatchMatchStep> steps;
};
std::vector<PatchMatchLevel> patchmatch_levels(const PatchMatchInput& input, const PatchMatchOptions& options,
                                               bool source_images = true);

// h x w x 4 (nx, ny, nz, depth) from the input's initial planes.
std::vector<float> initial_hypotheses(const PatchMatchInput& input);
// The planes of `from`'s pixels carried to `to`'s (a finer level of one
// view): each pixel takes its nearest coarse pixel's plane, its depth where
// its own ray meets that plane.
std::vector<float> upsample_hypotheses(const PatchMatchProblem& from, const std::vector<float>& hypotheses,
                                       const PatchMatchProblem& to);
// Fills out's unmatched pixels (PatchMatchOptions::fill_below_confidence).
void fill_unmatched(const PatchMatchProblem& problem, const PatchMatchOptions& options, PatchMatchOutputs& out);
// The median of out's valid depths (PatchMatchOptions::median_radius).
void median_filter(const PatchMatchProblem& problem, int radius, PatchMatchOutputs& out);
// The outputs of final planes (h x w x 4: normal, depth; 0 = invalid) and costs, as they are.
PatchMatchOutputs outputs_from_planes(const PatchMatchProblem& problem, const std::vector<float>& planes,
                                      const std::vector<float>& costs);
// The outputs from the final hypotheses and costs, unmatched pixels filled, then median filtered
// (what PatchMatchStereo::run does on the device).
PatchMatchOutputs patchmatch_outputs(const PatchMatchProblem& problem, const std::vector<float>& hypotheses,
                                     const std::vector<float>& costs, const PatchMatchOptions& options);

class PatchMatchStereo {
 public:
  // Source images given with a nonzero ViewInput::feature_key keep their texels on the device,
  // per size, the most recently used first: a view that is a source of several references (or
  // of both passes of one) is prepared and uploaded once. At most this many images and bytes,
  // so that large images keep the device's memory for the passes.
  static constexpr size_t kSourceCacheImages = 32;
  static constexpr size_t kSourceCacheBytes = size_t{256} << 20;

  PatchMatchStereo(GpuContext& gpu, const PatchMatchOptions& options = {});
  ~PatchMatchStereo();
  PatchMatchOutputs run(const PatchMatchInput& input,
                        const std::function<void(const std::string&, double)>& progress = {});
  // Throws LimitExceeded when a reference of this size with this many sources cannot run on the device.
  void check_fits(int height, int width, int sources) const;
  const PatchMatchOptions& options() const { return options_; }

 private:
  bool finish_on_device() const;
  // The fill and the median of the last level's planes on the device: the final planes.
  vk::Buffer record_finish(const PatchMatchProblem& pb, const vk::Buffer& hypotheses, const vk::Buffer& costs);

  struct SourceCache;
  // One buffer of the sources' texels for the shader ([source][h][w] quads), from the cache
  // where it holds them, copied on the device; counts the reuses in `reused`.
  vk::Buffer source_texels(const PatchMatchInput& input, const PatchMatchProblem& pb, int& reused);

  struct LevelBuffers;
  // One level's buffers, its inputs uploaded; the hypotheses from `initial`
  // where given, else left for the upsampling or the first pass to write.
  LevelBuffers create_level_buffers(const PatchMatchInput& input, const PatchMatchProblem& pb,
                                    const std::vector<float>* initial, int& reused);
  // The last level's final planes and costs, to the host.
  void download_planes(const PatchMatchProblem& pb, const LevelBuffers& buffers, std::vector<float>& hypotheses,
                       std::vector<float>& costs);

  GpuContext& gpu_;
  PatchMatchOptions options_;
  std::unique_ptr<SourceCache> source_cache_;
};

}  // namespace vkdps::net
