#include "net/patchmatch_stereo.hpp"

#include <algorithm>
#include <cmath>

#include "net/classic_stereo.hpp"
#include "vkdps/error.hpp"

namespace vkdps::net {
namespace {

void invalid(const std::string& what) { throw Error(ErrorCode::InvalidArgument, "patchmatch: " + what); }

bool all_finite(const float* values, size_t count) {
  return std::all_of(values, values + count, [](float v) { return std::isfinite(v); });
}

}  // namespace

PatchMatchProblem make_patchmatch_problem(const PatchMatchInput& input, const PatchMatchOptions& options) {
  const DpsnetInput& views = input.views;
  validate_input(views);
  const int sources = static_cast<int>(views.sources.size());
  if (sources > ops::patchmatch_max_sources())
    invalid("at most " + std::to_string(ops::patchmatch_max_sources()) + " source views, got " +
            std::to_string(sources));
  if (options.iterations < 1 || options.geometric_iterations < 1) invalid("iterations must be at least 1");
  if (options.best_views < 0 || options.best_views > sources)
    invalid("best_views must be 0..sources (" + std::to_string(sources) + "), is " +
            std::to_string(options.best_views));
  if (!(options.perturbation > 0) || !(options.min_perturbation > 0) || !(options.max_cost > 0))
    invalid("perturbation and max_cost must be positive");
  if (!input.source_depth.empty() && input.source_depth.size() != views.sources.size())
    invalid("source depth maps: one per source (" + std::to_string(sources) + "), got " +
            std::to_string(input.source_depth.size()));
  if ((input.initial_depth == nullptr) != (input.initial_normals == nullptr))
    invalid("initial planes need both a depth and a normal map");

  PatchMatchProblem pb;
  pb.h = views.reference.height;
  pb.w = views.reference.width;
  const size_t plane = static_cast<size_t>(pb.h) * pb.w;
  pb.sources = sources;
  pb.best = options.best_views > 0 ? options.best_views : (sources + 1) / 2;
  pb.geometric = !input.source_depth.empty();
  pb.seed = options.seed;
  pb.min_depth = static_cast<float>(views.labels * static_cast<double>(views.min_depth) / (views.labels - 1));
  pb.max_depth = views.labels * views.min_depth;
  pb.inverse_intrinsics = ops::patchmatch_inverse_intrinsics(views.reference.K);
  pb.ref_grey = classic_grey_levels(views.reference, pb.w, pb.h);
  for (int j = 0; j < sources; ++j) {
    const ViewInput& s = views.sources[j];
    const std::vector<float> grey = classic_grey_levels(s, pb.w, pb.h);
    const std::vector<float> quads = ops::patchmatch_quads(grey.data(), pb.h, pb.w);
    pb.source_quads.insert(pb.source_quads.end(), quads.begin(), quads.end());
    const RelativePose rel = relative_pose(views.reference.pose, s.pose);
    const auto g = ops::patchmatch_source_geometry(views.reference.K, s.K, rel.R, rel.t);
    pb.geometry.insert(pb.geometry.end(), g.begin(), g.end());
    if (pb.geometric) {
      const float* d = input.source_depth[j];
      if (d == nullptr || !all_finite(d, plane)) invalid("source " + std::to_string(j) + "'s depth map is not finite");
      pb.source_depth.insert(pb.source_depth.end(), d, d + plane);
    }
  }
  if (input.initial_depth && (!all_finite(input.initial_depth, plane) || !all_finite(input.initial_normals, 3 * plane)))
    invalid("the initial planes are not finite");
  return pb;
}

std::vector<PatchMatchStep> patchmatch_schedule(const PatchMatchOptions& options, bool from_given_planes,
                                                bool geometric) {
  std::vector<PatchMatchStep> steps;
  steps.push_back({from_given_planes ? ops::PatchMatchMode::Score : ops::PatchMatchMode::RandomInit, 0, 0, 0.0f});
  const int iterations = geometric ? options.geometric_iterations : options.iterations;
  // A pass from given planes refines them: it starts where a full schedule ends.
  float perturbation = from_given_planes ? options.min_perturbation : options.perturbation;
  for (int i = 0; i < iterations; ++i) {
    for (int parity = 0; parity < 2; ++parity)
      steps.push_back({ops::PatchMatchMode::Update, parity, 2 * i + parity + 1, perturbation});
    perturbation = std::max(options.min_perturbation, perturbation * 0.5f);
  }
  return steps;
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

PatchMatchOutputs patchmatch_outputs(const PatchMatchProblem& problem, const std::vector<float>& hypotheses,
                                     const std::vector<float>& costs, const PatchMatchOptions& options) {
  PatchMatchOutputs out;
  out.height = problem.h;
  out.width = problem.w;
  const size_t plane = static_cast<size_t>(problem.h) * problem.w;
  out.depth.resize(plane);
  out.normals.resize(3 * plane);
  out.cost = costs;
  out.confidence.resize(plane);
  for (size_t i = 0; i < plane; ++i) {
    const bool valid = costs[i] <= options.max_cost;
    out.depth[i] = valid ? hypotheses[4 * i + 3] : 0.0f;
    for (int c = 0; c < 3; ++c) out.normals[c * plane + i] = valid ? hypotheses[4 * i + c] : 0.0f;
    out.confidence[i] = std::clamp(1.0f - costs[i], 0.0f, 1.0f);
  }
  return out;
}

PatchMatchStereo::PatchMatchStereo(GpuContext& gpu, const PatchMatchOptions& options) : gpu_(gpu), options_(options) {}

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

PatchMatchOutputs PatchMatchStereo::run(const PatchMatchInput& input,
                                        const std::function<void(const std::string&, double)>& progress) {
  const PatchMatchProblem pb = make_patchmatch_problem(input, options_);
  check_fits(pb.h, pb.w, pb.sources);
  const size_t plane = static_cast<size_t>(pb.h) * pb.w;
  gpu_.allocator().reset_peak();
  auto upload = [&](const std::vector<float>& data) {
    vk::Buffer buffer = gpu_.create_buffer(std::max<size_t>(data.size(), 4) * 4);
    if (!data.empty()) gpu_.upload(buffer, data.data(), data.size() * 4);
    return buffer;
  };
  vk::Buffer grey = upload(pb.ref_grey), quads = upload(pb.source_quads), geometry = upload(pb.geometry);
  vk::Buffer depth = upload(pb.source_depth);
  const bool given = input.initial_depth != nullptr;
  vk::Buffer hyp = given ? upload(initial_hypotheses(input)) : gpu_.create_buffer(4 * plane * 4);
  vk::Buffer costs = gpu_.create_buffer(plane * 4);
  auto span = [](const vk::Buffer& b, size_t count) { return ops::DeviceSpan{b.handle(), 0, count}; };
  if (progress) progress("prepare", 0.01);

  ops::PatchMatchArgs args;
  args.ref_grey = span(grey, plane);
  args.source_quads = span(quads, pb.source_quads.size());
  args.source_depth = span(depth, std::max<size_t>(pb.source_depth.size(), 1));
  args.geometry = span(geometry, pb.geometry.size());
  args.hypotheses = span(hyp, 4 * plane);
  args.costs = span(costs, plane);
  args.inverse_intrinsics = pb.inverse_intrinsics;
  args.h = pb.h;
  args.w = pb.w;
  args.sources = pb.sources;
  args.best = pb.best;
  args.geometric = pb.geometric;
  args.seed = pb.seed;
  args.min_depth = pb.min_depth;
  args.max_depth = pb.max_depth;
  const auto steps = patchmatch_schedule(options_, given, pb.geometric);
  // One submission per iteration, so that progress is reported as the device goes.
  for (size_t s = 0; s < steps.size();) {
    vk::CommandRecorder recorder(gpu_.device());
    ops::OpContext ctx{gpu_.device(), gpu_.pipelines(), recorder};
    recorder.begin();
    const size_t end = s == 0 ? 1 : std::min(steps.size(), s + 2);
    for (; s < end; ++s) {
      args.mode = steps[s].mode;
      args.parity = steps[s].parity;
      args.iteration = steps[s].iteration;
      args.perturbation = steps[s].perturbation;
      ops::record_patchmatch(ctx, args);
    }
    recorder.submit_and_wait();
    if (progress) progress(pb.geometric ? "geometric" : "photometric", static_cast<double>(s) / steps.size());
  }
  std::vector<float> hyp_host(4 * plane), cost_host(plane);
  gpu_.download(hyp, hyp_host.data(), hyp_host.size() * 4);
  gpu_.download(costs, cost_host.data(), cost_host.size() * 4);
  PatchMatchOutputs out = patchmatch_outputs(pb, hyp_host, cost_host, options_);
  out.peak_device_bytes = gpu_.allocator().peak_allocated_bytes();
  return out;
}

}  // namespace vkdps::net
