#include "net/patchmatch_stereo.hpp"

#include <algorithm>
#include <cmath>
#include <list>
#include <utility>

#include "net/classic_stereo.hpp"
#include "ops/patchmatch_fill.hpp"
#include "ops/patchmatch_median.hpp"
#include "ops/patchmatch_upsample.hpp"
#include "vkdps/error.hpp"

namespace vkdps::net {
namespace {

void invalid(const std::string& what) { throw Error(ErrorCode::InvalidArgument, "patchmatch: " + what); }

// upsample_hypotheses on the device: from's planes in `coarse` into to's in `fine`.
void record_upsample(ops::OpContext& ctx, const PatchMatchProblem& from, const vk::Buffer& coarse,
                     const PatchMatchProblem& to, const vk::Buffer& fine) {
  ops::PatchMatchUpsampleArgs args;
  args.coarse = {coarse.handle(), 0, 4 * static_cast<size_t>(from.h) * from.w};
  args.fine = {fine.handle(), 0, 4 * static_cast<size_t>(to.h) * to.w};
  args.coarse_inverse_intrinsics = from.inverse_intrinsics;
  args.fine_inverse_intrinsics = to.inverse_intrinsics;
  args.coarse_h = from.h, args.coarse_w = from.w, args.fine_h = to.h, args.fine_w = to.w;
  args.min_depth = to.min_depth, args.max_depth = to.max_depth;
  ops::record_patchmatch_upsample(ctx, args);
}

bool all_finite(const float* values, size_t count) {
  return std::all_of(values, values + count, [](float v) { return std::isfinite(v); });
}

// The input's views (validate_input) and the options a run can use.
void check_patchmatch_request(const PatchMatchInput& input, const PatchMatchOptions& options) {
  const DpsnetInput& views = input.views;
  validate_input(views, "PatchMatch");
  const int sources = static_cast<int>(views.sources.size());
  if (sources > ops::patchmatch_max_sources())
    invalid("at most " + std::to_string(ops::patchmatch_max_sources()) + " source views, got " +
            std::to_string(sources));
  if (options.iterations < 1 || options.geometric_iterations < 1 || options.coarse_iterations < 0)
    invalid("iterations must be at least 1 (coarse ones at least 0)");
  if (options.best_views < 0 || options.best_views > sources)
    invalid("best_views must be 0..sources (" + std::to_string(sources) + "), is " +
            std::to_string(options.best_views));
  if (!(options.perturbation > 0) || !(options.min_perturbation > 0) || !(options.max_cost > 0))
    invalid("perturbation and max_cost must be positive");
  if (!(options.fill_below_confidence >= 0 && options.fill_below_confidence <= 1) || options.fill_distance < 1 ||
      !(options.fill_max_change > 0))
    invalid("fill_below_confidence must be in [0, 1], fill_distance at least 1 and fill_max_change positive");
  if (options.median_radius < 0 || options.median_radius > 32)
    invalid("median_radius must be 0..32, is " + std::to_string(options.median_radius));
  if (!input.source_depth.empty() && input.source_depth.size() != views.sources.size())
    invalid("source depth maps: one per source (" + std::to_string(sources) + "), got " +
            std::to_string(input.source_depth.size()));
  if ((input.initial_depth == nullptr) != (input.initial_normals == nullptr))
    invalid("initial planes need both a depth and a normal map");
}

}  // namespace

std::vector<float> patchmatch_source_quads(const ViewInput& source, int w, int h) {
  const std::vector<float> grey = classic_grey_levels(source, w, h);
  return ops::patchmatch_quads(grey.data(), h, w);
}

PatchMatchProblem make_patchmatch_problem(const PatchMatchInput& input, const PatchMatchOptions& options, int downscale,
                                          bool source_images) {
  check_patchmatch_request(input, options);
  const DpsnetInput& views = input.views;
  const int sources = static_cast<int>(views.sources.size());

  PatchMatchProblem pb;
  const int H = views.reference.height, W = views.reference.width;
  pb.h = std::max(1, H / downscale);
  pb.w = std::max(1, W / downscale);
  const double sx = static_cast<double>(pb.w) / W, sy = static_cast<double>(pb.h) / H;
  const size_t plane = static_cast<size_t>(pb.h) * pb.w;
  pb.sources = sources;
  pb.best = options.best_views > 0 ? options.best_views : (sources + 1) / 2;
  pb.geometric = !input.source_depth.empty() && downscale == 1;
  pb.view_selection = options.view_selection;
  pb.seed = options.seed;
  pb.min_depth = static_cast<float>(views.labels * static_cast<double>(views.min_depth) / (views.labels - 1));
  pb.max_depth = views.labels * views.min_depth;
  const std::array<double, 9> K_ref = scale_intrinsics(views.reference.K, sx, sy);
  pb.inverse_intrinsics = ops::patchmatch_inverse_intrinsics(K_ref);
  pb.ref_grey = classic_grey_levels(views.reference, pb.w, pb.h);
  for (int j = 0; j < sources; ++j) {
    const ViewInput& s = views.sources[j];
    if (source_images) {
      const std::vector<float> quads = patchmatch_source_quads(s, pb.w, pb.h);
      pb.source_quads.insert(pb.source_quads.end(), quads.begin(), quads.end());
    }
    const RelativePose rel = relative_pose(views.reference.pose, s.pose);
    const auto g = ops::patchmatch_source_geometry(K_ref, scale_intrinsics(s.K, sx, sy), rel.R, rel.t);
    pb.geometry.insert(pb.geometry.end(), g.begin(), g.end());
    if (!input.source_depth.empty()) {
      const float* d = input.source_depth[j];
      if (d == nullptr || !all_finite(d, static_cast<size_t>(H) * W))
        invalid("source " + std::to_string(j) + "'s depth map is not finite");
      if (pb.geometric) pb.source_depth.insert(pb.source_depth.end(), d, d + plane);
    }
  }
  const size_t full = static_cast<size_t>(H) * W;
  if (input.initial_depth && (!all_finite(input.initial_depth, full) || !all_finite(input.initial_normals, 3 * full)))
    invalid("the initial planes are not finite");
  return pb;
}

namespace {

// A scoring or random pass, then `iterations` of both colours, the perturbation halved each
// iteration from `perturbation` down to options.min_perturbation.
std::vector<PatchMatchStep> schedule(int iterations, bool from_planes, float perturbation,
                                     const PatchMatchOptions& options) {
  std::vector<PatchMatchStep> steps;
  steps.push_back({from_planes ? ops::PatchMatchMode::Score : ops::PatchMatchMode::RandomInit, 0, 0, 0.0f});
  for (int i = 0; i < iterations; ++i) {
    for (int parity = 0; parity < 2; ++parity)
      steps.push_back({ops::PatchMatchMode::Update, parity, 2 * i + parity + 1, perturbation});
    perturbation = std::max(options.min_perturbation, perturbation * 0.5f);
  }
  return steps;
}

}  // namespace

std::vector<PatchMatchLevel> patchmatch_levels(const PatchMatchInput& input, const PatchMatchOptions& options,
                                               bool source_images) {
  std::vector<PatchMatchLevel> levels;
  if (input.initial_depth != nullptr) {
    // A pass from given planes refines them: it starts where a full schedule ends.
    PatchMatchProblem pb = make_patchmatch_problem(input, options, 1, source_images);
    const int iterations = pb.geometric ? options.geometric_iterations : options.iterations;
    levels.push_back({std::move(pb), schedule(iterations, true, options.min_perturbation, options)});
    return levels;
  }
  float perturbation = options.perturbation;
  if (options.coarse_iterations > 0) {
    levels.push_back({make_patchmatch_problem(input, options, 2, source_images),
                      schedule(options.coarse_iterations, false, perturbation, options)});
    for (int i = 0; i < options.coarse_iterations; ++i)
      perturbation = std::max(options.min_perturbation, perturbation * 0.5f);
  }
  PatchMatchProblem pb = make_patchmatch_problem(input, options, 1, source_images);
  const int iterations = pb.geometric ? options.geometric_iterations : options.iterations;
  levels.push_back({std::move(pb), schedule(iterations, !levels.empty(), perturbation, options)});
  return levels;
}

std::vector<float> initial_hypotheses(const PatchMatchInput& input) {
  const size_t plane = static_cast<size_t>(input.views.reference.height) * input.views.reference.width;
  std::vector<float> hyp(4 * plane);
  for (size_t i = 0; i < plane; ++i) {
    float n[3] = {input.initial_normals[i], input.initial_normals[plane + i], input.initial_normals[2 * plane + i]};
    const float length = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
    // An invalid pixel (no normal) starts fronto-parallel at the farthest depth: the first
    // update replaces it with any neighbour that does better.
    const bool valid = length > 0.5f && input.initial_depth[i] > 0;
    for (int c = 0; c < 3; ++c) hyp[4 * i + c] = valid ? n[c] / length : (c == 2 ? -1.0f : 0.0f);
    hyp[4 * i + 3] = valid ? input.initial_depth[i] : input.views.labels * input.views.min_depth;
  }
  return hyp;
}

std::vector<float> upsample_hypotheses(const PatchMatchProblem& from, const std::vector<float>& hypotheses,
                                       const PatchMatchProblem& to) {
  std::vector<float> out(4 * static_cast<size_t>(to.h) * to.w);
  const auto& kc = from.inverse_intrinsics;
  const auto& kf = to.inverse_intrinsics;
  for (int y = 0; y < to.h; ++y) {
    // The coarse pixel nearest (y + 1/2) from.h / to.h - 1/2, in integers (as the shader has it).
    const int cy = std::min((2 * y + 1) * from.h / (2 * to.h), from.h - 1);
    for (int x = 0; x < to.w; ++x) {
      const int cx = std::min((2 * x + 1) * from.w / (2 * to.w), from.w - 1);
      const float* h = &hypotheses[4 * (static_cast<size_t>(cy) * from.w + cx)];
      // The coarse pixel's point, and where this pixel's ray meets its plane.
      const float px = h[3] * (kc[0] * cx + kc[1] * cy + kc[2]), py = h[3] * (kc[4] * cx + kc[5] * cy + kc[6]);
      const float offset = h[0] * px + h[1] * py + h[2] * h[3];
      const float rx = kf[0] * x + kf[1] * y + kf[2], ry = kf[4] * x + kf[5] * y + kf[6];
      const float along = h[0] * rx + h[1] * ry + h[2];
      float depth = along < 0 ? offset / along : h[3];
      if (!(depth >= to.min_depth && depth <= to.max_depth)) depth = std::clamp(h[3], to.min_depth, to.max_depth);
      float* o = &out[4 * (static_cast<size_t>(y) * to.w + x)];
      o[0] = h[0], o[1] = h[1], o[2] = h[2], o[3] = depth;
    }
  }
  return out;
}

namespace {

// Where pixel (x, y)'s ray meets the plane of out's pixel `from` (its depth and normal); 0 where
// it does not, in front of the camera.
float depth_on_plane(const PatchMatchProblem& problem, const PatchMatchOutputs& out, size_t from, int x, int y) {
  const auto& k = problem.inverse_intrinsics;
  const size_t plane = static_cast<size_t>(problem.h) * problem.w;
  const int fx = static_cast<int>(from % problem.w), fy = static_cast<int>(from / problem.w);
  const float ray[3] = {k[0] * x + k[1] * y + k[2], k[4] * x + k[5] * y + k[6], 1.0f};
  const float from_ray[3] = {k[0] * fx + k[1] * fy + k[2], k[4] * fx + k[5] * fy + k[6], 1.0f};
  float offset = 0, along = 0;
  for (int c = 0; c < 3; ++c) {
    const float normal = out.normals[c * plane + from];
    offset += normal * out.depth[from] * from_ray[c];
    along += normal * ray[c];
  }
  return along < 0 ? offset / along : 0.0f;
}

}  // namespace

void fill_unmatched(const PatchMatchProblem& problem, const PatchMatchOptions& options, PatchMatchOutputs& out) {
  const int h = problem.h, w = problem.w;
  const size_t plane = static_cast<size_t>(h) * w;
  std::vector<uint8_t> matched(plane);
  for (size_t i = 0; i < plane; ++i)
    matched[i] = out.depth[i] > 0 && out.confidence[i] >= options.fill_below_confidence;
  // For each direction (left, right, up, down), the nearest matched pixel along it that is
  // `inset` pixels inside a run of matched ones, -1 for none: the first pixels of a run border
  // what nothing matches, and are matched worst.
  const int inset = ops::patchmatch_fill_inset();
  std::array<std::vector<int>, 4> nearest;
  for (auto& n : nearest) n.assign(plane, -1);
  // Scans a line of `count` pixels from `first`, `stride` apart, writing into `into`.
  auto scan = [&](int first, int stride, int count, std::vector<int>& into) {
    int candidate = -1, run = 0;
    for (int s = 0; s < count; ++s) {
      const int i = first + s * stride;
      run = matched[i] ? run + 1 : 0;
      if (run > inset) candidate = i - inset * stride;
      into[i] = candidate;
    }
  };
  for (int y = 0; y < h; ++y) {
    scan(y * w, 1, w, nearest[0]);
    scan(y * w + w - 1, -1, w, nearest[1]);
  }
  for (int x = 0; x < w; ++x) {
    scan(x, w, h, nearest[2]);
    scan((h - 1) * w + x, -w, h, nearest[3]);
  }
  std::vector<float> depth = out.depth, normals = out.normals;
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      const size_t i = static_cast<size_t>(y) * w + x;
      if (matched[i]) continue;
      int chosen = -1, chosen_distance = options.fill_distance + 1;
      float chosen_depth = 0;
      for (const auto& n : nearest) {
        const int from = n[i];
        if (from < 0) continue;
        const int distance = std::abs(from % w - x) + std::abs(from / w - y);
        if (distance >= chosen_distance) continue;
        const float d = depth_on_plane(problem, out, from, x, y);
        // A plane seen at a grazing angle carries far: beyond the ratio, not at all.
        if (!(d >= problem.min_depth && d <= problem.max_depth) ||
            !(std::abs(d - out.depth[from]) <= options.fill_max_change * out.depth[from]))
          continue;
        chosen = from, chosen_distance = distance, chosen_depth = d;
      }
      if (chosen < 0) continue;
      depth[i] = chosen_depth;
      for (int c = 0; c < 3; ++c) normals[c * plane + i] = out.normals[c * plane + chosen];
    }
  out.depth = std::move(depth);
  out.normals = std::move(normals);
}

void median_filter(const PatchMatchProblem& problem, int radius, PatchMatchOutputs& out) {
  const int h = out.height, w = out.width;
  const size_t plane = static_cast<size_t>(h) * w;
  std::vector<float> depth = out.depth, normals = out.normals;
  // (depth, pixel): ties broken by the pixel, so that the result does not depend on the sort.
  std::vector<std::pair<float, size_t>> window;
  window.reserve(static_cast<size_t>(2 * radius + 1) * (2 * radius + 1));
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      const size_t i = static_cast<size_t>(y) * w + x;
      if (!(out.depth[i] > 0)) continue;
      window.clear();
      for (int qy = std::max(0, y - radius); qy <= std::min(h - 1, y + radius); ++qy)
        for (int qx = std::max(0, x - radius); qx <= std::min(w - 1, x + radius); ++qx) {
          const size_t j = static_cast<size_t>(qy) * w + qx;
          if (out.depth[j] > 0) window.emplace_back(out.depth[j], j);
        }
      const auto median = window.begin() + (window.size() - 1) / 2;
      std::nth_element(window.begin(), median, window.end());
      // On the median pixel's plane, so that a slanted plane stays exact where the window is not
      // symmetric about the pixel (at borders, beside invalid pixels).
      const float d = depth_on_plane(problem, out, median->second, x, y);
      depth[i] = d >= problem.min_depth && d <= problem.max_depth ? d : median->first;
      for (int c = 0; c < 3; ++c) normals[c * plane + i] = out.normals[c * plane + median->second];
    }
  out.depth = std::move(depth);
  out.normals = std::move(normals);
}

PatchMatchOutputs outputs_from_planes(const PatchMatchProblem& problem, const std::vector<float>& planes,
                                      const std::vector<float>& costs) {
  PatchMatchOutputs out;
  out.height = problem.h;
  out.width = problem.w;
  const size_t plane = static_cast<size_t>(problem.h) * problem.w;
  out.depth.resize(plane);
  out.normals.resize(3 * plane);
  out.cost = costs;
  out.confidence.resize(plane);
  for (size_t i = 0; i < plane; ++i) {
    out.depth[i] = planes[4 * i + 3];
    for (int c = 0; c < 3; ++c) out.normals[c * plane + i] = planes[4 * i + c];
    out.confidence[i] = std::clamp(1.0f - costs[i], 0.0f, 1.0f);
  }
  return out;
}

PatchMatchOutputs patchmatch_outputs(const PatchMatchProblem& problem, const std::vector<float>& hypotheses,
                                     const std::vector<float>& costs, const PatchMatchOptions& options) {
  std::vector<float> planes = hypotheses;
  for (size_t i = 0; i < costs.size(); ++i)
    if (!(costs[i] < options.max_cost)) std::fill_n(planes.begin() + 4 * i, 4, 0.0f);
  PatchMatchOutputs out = outputs_from_planes(problem, planes, costs);
  if (options.fill_below_confidence > 0) fill_unmatched(problem, options, out);
  if (options.median_radius > 0) median_filter(problem, options.median_radius, out);
  return out;
}

struct PatchMatchStereo::SourceCache {
  struct Entry {
    uint64_t key = 0;
    int h = 0, w = 0;
    vk::Buffer quads;
  };
  std::list<Entry> entries;  // the most recently used first; a list, so that entries stay put

  const Entry* find(uint64_t key, int h, int w) {
    for (auto it = entries.begin(); it != entries.end(); ++it)
      if (it->key == key && it->h == h && it->w == w) {
        entries.splice(entries.begin(), entries, it);
        return &entries.front();
      }
    return nullptr;
  }
  size_t bytes() const {
    size_t total = 0;
    for (const Entry& e : entries) total += 16 * static_cast<size_t>(e.h) * e.w;
    return total;
  }
};

PatchMatchStereo::PatchMatchStereo(GpuContext& gpu, const PatchMatchOptions& options)
    : gpu_(gpu), options_(options), source_cache_(std::make_unique<SourceCache>()) {}

PatchMatchStereo::~PatchMatchStereo() = default;

vk::Buffer PatchMatchStereo::source_texels(const PatchMatchInput& input, const PatchMatchProblem& pb, int& reused) {
  const size_t bytes = 4 * static_cast<size_t>(pb.h) * pb.w * 4;
  vk::Buffer all = gpu_.create_buffer(bytes * pb.sources);
  // Uncached sources go straight into their place; cached ones are copied there on the device.
  std::vector<std::pair<const vk::Buffer*, size_t>> copies;
  for (int j = 0; j < pb.sources; ++j) {
    const ViewInput& source = input.views.sources[j];
    const SourceCache::Entry* entry =
        source.feature_key != 0 ? source_cache_->find(source.feature_key, pb.h, pb.w) : nullptr;
    if (entry != nullptr) {
      ++reused;
      copies.push_back({&entry->quads, j * bytes});
      continue;
    }
    const std::vector<float> quads = patchmatch_source_quads(source, pb.w, pb.h);
    gpu_.upload(all, quads.data(), bytes, j * bytes);
    if (source.feature_key == 0) continue;
    vk::Buffer kept = gpu_.create_buffer(bytes);
    gpu_.upload(kept, quads.data(), bytes);
    source_cache_->entries.push_front({source.feature_key, pb.h, pb.w, std::move(kept)});
  }
  if (!copies.empty()) {
    vk::CommandRecorder recorder(gpu_.device());
    recorder.begin();
    for (const auto& [from, offset] : copies) recorder.copy(from->handle(), 0, all.handle(), offset, bytes);
    recorder.submit_and_wait();
  }
  // Trimmed once the copies are made, the least recently used first.
  while (source_cache_->entries.size() > kSourceCacheImages || source_cache_->bytes() > kSourceCacheBytes)
    source_cache_->entries.pop_back();
  return all;
}

void PatchMatchStereo::check_fits(int height, int width, int sources) const {
  const size_t plane = static_cast<size_t>(height) * width;
  if (sources > ops::patchmatch_max_sources())
    throw Error(ErrorCode::LimitExceeded,
                "patchmatch: at most " + std::to_string(ops::patchmatch_max_sources()) + " source views");
  if (4 * plane * sources > ops::max_texel_binding_elements(gpu_.device()) ||
      4 * plane > ops::max_binding_elements(gpu_.device()))
    throw Error(ErrorCode::LimitExceeded, "patchmatch: a " + std::to_string(width) + "x" + std::to_string(height) +
                                              " image with " + std::to_string(sources) +
                                              " sources is too large for one binding of the device");
}

namespace {

using Progress = std::function<void(const std::string&, double)>;

ops::DeviceSpan span(const vk::Buffer& buffer, size_t count) { return ops::DeviceSpan{buffer.handle(), 0, count}; }

// Progress by passes, each weighted by its level's pixel count.
struct PassProgress {
  double full_plane;  // the last level's pixel count
  double total;       // every level's passes, weighted
  double done = 0;
};

PassProgress pass_progress(const std::vector<PatchMatchLevel>& levels) {
  const PatchMatchProblem& last = levels.back().problem;
  const double full_plane = static_cast<double>(last.h) * last.w;
  double total = 0;
  for (const auto& level : levels) total += level.steps.size() * level.problem.h * level.problem.w / full_plane;
  return {full_plane, total};
}

}  // namespace

struct PatchMatchStereo::LevelBuffers {
  vk::Buffer grey, geometry, quads, depth, hypotheses, costs;
};

PatchMatchStereo::LevelBuffers PatchMatchStereo::create_level_buffers(const PatchMatchInput& input,
                                                                      const PatchMatchProblem& pb,
                                                                      const std::vector<float>* initial, int& reused) {
  auto upload = [&](const std::vector<float>& data) {
    vk::Buffer buffer = gpu_.create_buffer(std::max<size_t>(data.size(), 4) * 4);
    if (!data.empty()) gpu_.upload(buffer, data.data(), data.size() * 4);
    return buffer;
  };
  const size_t plane = static_cast<size_t>(pb.h) * pb.w;
  LevelBuffers buffers;
  buffers.grey = upload(pb.ref_grey);
  buffers.geometry = upload(pb.geometry);
  buffers.quads = source_texels(input, pb, reused);
  buffers.depth = upload(pb.source_depth);
  buffers.hypotheses = initial == nullptr ? gpu_.create_buffer(4 * plane * 4) : upload(*initial);
  buffers.costs = gpu_.create_buffer(plane * 4);
  return buffers;
}

namespace {

// The arguments of a level's passes, all but the step's own.
ops::PatchMatchArgs patchmatch_args(const PatchMatchProblem& pb, const vk::Buffer& grey, const vk::Buffer& quads,
                                    const vk::Buffer& depth, const vk::Buffer& geometry, const vk::Buffer& hypotheses,
                                    const vk::Buffer& costs) {
  const size_t plane = static_cast<size_t>(pb.h) * pb.w;
  ops::PatchMatchArgs args;
  args.ref_grey = span(grey, plane);
  args.source_quads = span(quads, 4 * plane * pb.sources);
  args.source_depth = span(depth, std::max<size_t>(pb.source_depth.size(), 1));
  args.geometry = span(geometry, pb.geometry.size());
  args.hypotheses = span(hypotheses, 4 * plane);
  args.costs = span(costs, plane);
  args.inverse_intrinsics = pb.inverse_intrinsics;
  args.h = pb.h;
  args.w = pb.w;
  args.sources = pb.sources;
  args.best = pb.best;
  args.geometric = pb.geometric;
  args.view_selection = pb.view_selection;
  args.seed = pb.seed;
  args.min_depth = pb.min_depth;
  args.max_depth = pb.max_depth;
  return args;
}

// A level's passes, one submission per iteration so that progress is reported
// as the device goes; a level after the first starts from `previous`'s planes
// in `coarse`, upsampled into `args.hypotheses`.
void run_level_passes(GpuContext& gpu, const PatchMatchLevel& level, const PatchMatchProblem* previous,
                      const vk::Buffer& coarse, const vk::Buffer& hypotheses, ops::PatchMatchArgs args,
                      const Progress& progress, PassProgress& passes) {
  const PatchMatchProblem& pb = level.problem;
  const size_t plane = static_cast<size_t>(pb.h) * pb.w;
  const auto& steps = level.steps;
  for (size_t s = 0; s < steps.size();) {
    vk::CommandRecorder recorder(gpu.device());
    ops::OpContext ctx{gpu.device(), gpu.pipelines(), recorder};
    recorder.begin();
    if (s == 0 && previous != nullptr) record_upsample(ctx, *previous, coarse, pb, hypotheses);
    const size_t end = s == 0 ? 1 : std::min(steps.size(), s + 2);
    for (; s < end; ++s) {
      args.mode = steps[s].mode;
      args.parity = steps[s].parity;
      args.iteration = steps[s].iteration;
      args.perturbation = steps[s].perturbation;
      ops::record_patchmatch(ctx, args);
      passes.done += plane / passes.full_plane;
    }
    recorder.submit_and_wait();
    if (progress) progress(pb.geometric ? "geometric" : "photometric", passes.done / passes.total);
  }
}

}  // namespace

void PatchMatchStereo::download_planes(const PatchMatchProblem& pb, const LevelBuffers& buffers,
                                       std::vector<float>& hypotheses, std::vector<float>& costs) {
  const size_t plane = static_cast<size_t>(pb.h) * pb.w;
  hypotheses.resize(4 * plane);
  costs.resize(plane);
  if (finish_on_device())
    gpu_.download(record_finish(pb, buffers.hypotheses, buffers.costs), hypotheses.data(), hypotheses.size() * 4);
  else
    gpu_.download(buffers.hypotheses, hypotheses.data(), hypotheses.size() * 4);
  gpu_.download(buffers.costs, costs.data(), costs.size() * 4);
}

PatchMatchOutputs PatchMatchStereo::run(const PatchMatchInput& input, const Progress& progress) {
  const std::vector<PatchMatchLevel> levels = patchmatch_levels(input, options_, false);
  const PatchMatchProblem& last = levels.back().problem;
  check_fits(last.h, last.w, last.sources);
  gpu_.allocator().reset_peak();
  if (progress) progress("prepare", 0.01);
  PassProgress passes = pass_progress(levels);
  std::vector<float> hyp = input.initial_depth ? initial_hypotheses(input) : std::vector<float>{};
  std::vector<float> costs;
  int reused = 0;
  vk::Buffer coarse_hyp;  // the previous level's planes, upsampled on the device into the next's
  for (size_t l = 0; l < levels.size(); ++l) {
    const PatchMatchProblem& pb = levels[l].problem;
    const std::vector<float>* initial = hyp.empty() || l > 0 ? nullptr : &hyp;
    LevelBuffers b = create_level_buffers(input, pb, initial, reused);
    const ops::PatchMatchArgs args = patchmatch_args(pb, b.grey, b.quads, b.depth, b.geometry, b.hypotheses, b.costs);
    const PatchMatchProblem* previous = l > 0 ? &levels[l - 1].problem : nullptr;
    run_level_passes(gpu_, levels[l], previous, coarse_hyp, b.hypotheses, args, progress, passes);
    if (l + 1 < levels.size())
      coarse_hyp = std::move(b.hypotheses);
    else
      download_planes(pb, b, hyp, costs);
  }
  PatchMatchOutputs out =
      finish_on_device() ? outputs_from_planes(last, hyp, costs) : patchmatch_outputs(last, hyp, costs, options_);
  out.peak_device_bytes = gpu_.allocator().peak_allocated_bytes();
  out.sources_reused = reused;
  return out;
}

bool PatchMatchStereo::finish_on_device() const {
  if (options_.finish != PatchMatchOptions::Finish::Auto) return options_.finish == PatchMatchOptions::Finish::Device;
  return gpu_.device().info().type != "cpu";
}

vk::Buffer PatchMatchStereo::record_finish(const PatchMatchProblem& pb, const vk::Buffer& hypotheses,
                                           const vk::Buffer& costs) {
  const size_t plane = static_cast<size_t>(pb.h) * pb.w;
  vk::Buffer nearest = gpu_.create_buffer(ops::patchmatch_fill_nearest_elements(pb.h, pb.w) * 4);
  vk::Buffer filled = gpu_.create_buffer(4 * plane * 4), filtered = gpu_.create_buffer(4 * plane * 4);
  auto span = [](const vk::Buffer& b, size_t count) { return ops::DeviceSpan{b.handle(), 0, count}; };
  vk::CommandRecorder recorder(gpu_.device());
  ops::OpContext ctx{gpu_.device(), gpu_.pipelines(), recorder};
  recorder.begin();
  ops::PatchMatchFillArgs fill;
  fill.planes = span(hypotheses, 4 * plane), fill.costs = span(costs, plane);
  fill.nearest = span(nearest, ops::patchmatch_fill_nearest_elements(pb.h, pb.w));
  fill.filled = span(filled, 4 * plane);
  fill.inverse_intrinsics = pb.inverse_intrinsics;
  fill.h = pb.h, fill.w = pb.w;
  fill.max_cost = options_.max_cost, fill.below_confidence = options_.fill_below_confidence;
  fill.max_change = options_.fill_max_change, fill.distance = options_.fill_distance;
  fill.min_depth = pb.min_depth, fill.max_depth = pb.max_depth;
  ops::record_patchmatch_fill(ctx, fill);
  if (options_.median_radius > 0) {
    ops::PatchMatchMedianArgs median;
    median.planes = span(filled, 4 * plane), median.filtered = span(filtered, 4 * plane);
    median.inverse_intrinsics = pb.inverse_intrinsics;
    median.h = pb.h, median.w = pb.w, median.radius = options_.median_radius;
    median.min_depth = pb.min_depth, median.max_depth = pb.max_depth;
    ops::record_patchmatch_median(ctx, median);
  }
  recorder.submit_and_wait();
  return options_.median_radius > 0 ? std::move(filtered) : std::move(filled);
}

}  // namespace vkdps::net
