// PatchMatch multi-view stereo: its pass against the CPU reference, and the
// whole method on exactly rendered planar scenes (a slanted plane, an
// occluder), against the scenes' true depth and normals.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>

#include "gpu_test.hpp"
#include "net/patchmatch_stereo.hpp"
#include "ops/patchmatch_fill.hpp"
#include "ops/patchmatch_median.hpp"
#include "ops/patchmatch_upsample.hpp"
#include "reference/patchmatch_reference.hpp"
#include "rendered_planes.hpp"
#include "vkdps/error.hpp"

namespace vkdps::testing {
namespace {

// A plane through (0, 0, 3) tilted 35 degrees about the vertical axis, textured.
PlanarPatch slanted_plane() {
  const double a = 35 * M_PI / 180;
  return {{0, 0, 3}, {std::cos(a), 0, std::sin(a)}, {0, 1, 0}, 1e9, 1e9, 3};
}

struct Scene {
  std::vector<RenderedView> views;  // [0] is the reference
  net::PatchMatchInput input(int labels = 32, float min_depth = 1.0f) const {
    net::PatchMatchInput in;
    in.views.reference = views[0].input();
    for (size_t k = 1; k < views.size(); ++k) in.views.sources.push_back(views[k].input());
    in.views.labels = labels;
    in.views.min_depth = min_depth;
    return in;
  }
};

// The reference at the origin, sources on a ring around it, all looking at `target`.
Scene render(const std::vector<PlanarPatch>& patches, int w, int h, int sources, double baseline,
             std::array<double, 3> target = {0, 0, 3}) {
  Scene s;
  s.views.push_back(render_view(patches, w, h, 0.9 * w, {0, 0, 0}, target));
  for (int k = 0; k < sources; ++k) {
    const double a = 2 * M_PI * k / sources + 0.3;
    s.views.push_back(
        render_view(patches, w, h, 0.9 * w, {baseline * std::cos(a), 0.6 * baseline * std::sin(a), 0}, target));
  }
  return s;
}

struct DepthAccuracy {
  double median = 0;         // median |d - d_true| / d_true over the pixels checked
  double within_1 = 0;       // share of the pixels checked within 1%
  double normal_median = 0;  // degrees
};

// Over the pixels `mask` selects (all with true depth when empty), inside a border of `margin`.
DepthAccuracy accuracy(const net::PatchMatchOutputs& got, const RenderedView& truth, int margin,
                       const std::vector<uint8_t>& mask = {}) {
  std::vector<double> errors, angles;
  const size_t plane = static_cast<size_t>(truth.width) * truth.height;
  for (int y = margin; y < truth.height - margin; ++y)
    for (int x = margin; x < truth.width - margin; ++x) {
      const size_t i = static_cast<size_t>(y) * truth.width + x;
      if (truth.depth[i] <= 0 || (!mask.empty() && !mask[i])) continue;
      errors.push_back(got.depth[i] > 0 ? std::abs(got.depth[i] - truth.depth[i]) / truth.depth[i] : 1.0);
      double dot = 0;
      for (int c = 0; c < 3; ++c) dot += got.normals[c * plane + i] * truth.normals[c * plane + i];
      angles.push_back(std::acos(std::clamp(dot, -1.0, 1.0)) * 180 / M_PI);
    }
  DepthAccuracy a;
  if (errors.empty()) return a;
  std::nth_element(errors.begin(), errors.begin() + errors.size() / 2, errors.end());
  a.median = errors[errors.size() / 2];
  a.within_1 = std::count_if(errors.begin(), errors.end(), [](double e) { return e <= 0.01; }) /
               static_cast<double>(errors.size());
  std::nth_element(angles.begin(), angles.begin() + angles.size() / 2, angles.end());
  a.normal_median = angles[angles.size() / 2];
  return a;
}

net::PatchMatchOutputs run_gpu(const net::PatchMatchInput& input, const net::PatchMatchOptions& options = {}) {
  net::PatchMatchStereo pm(gpu(), options);
  return pm.run(input);
}

// ---------------------------------------------------------------- the pass against its reference

// Costs agree to rounding: lavapipe's division and square root are not the host's, and a window
// with little texture amplifies that, so all within `worst` and 99% within 1e-4.
::testing::AssertionResult costs_agree(const std::vector<float>& got, const std::vector<float>& want, double worst) {
  size_t close = 0;
  double max_error = 0;
  for (size_t i = 0; i < want.size(); ++i) {
    const double e = std::abs(static_cast<double>(got[i]) - want[i]);
    if (!std::isfinite(got[i])) return ::testing::AssertionFailure() << "cost " << i << " is not finite";
    max_error = std::max(max_error, e);
    close += e <= 1e-4;
  }
  std::printf("[error] costs: max %.3g, %.4f within 1e-4\n", max_error, close / static_cast<double>(want.size()));
  if (max_error <= worst && close >= want.size() * 99 / 100) return ::testing::AssertionSuccess();
  return ::testing::AssertionFailure() << "max error " << max_error << ", " << close << " of " << want.size()
                                       << " within 1e-4";
}

void upload_state(const reference::PatchMatchState& s, DeviceArray& hyp, DeviceArray& cost) {
  hyp = upload(s.hypotheses);
  cost = upload(s.costs);
}

TEST_F(GpuTest, PatchMatchPassMatchesReference) {
  const Scene scene = render({slanted_plane()}, 128, 128, 3, 0.3);
  for (const bool geometric : {false, true}) {
    net::PatchMatchInput input = scene.input();
    std::vector<const float*> depths;
    if (geometric)
      for (size_t k = 1; k < scene.views.size(); ++k) input.source_depth.push_back(scene.views[k].depth.data());
    const net::PatchMatchProblem pb = net::make_patchmatch_problem(input, {});
    const size_t plane = static_cast<size_t>(pb.h) * pb.w;
    DeviceArray grey = upload(pb.ref_grey), quads = upload(pb.source_quads), geo = upload(pb.geometry);
    DeviceArray depth = upload(geometric ? pb.source_depth : std::vector<float>(1, 0.0f));
    DeviceArray hyp = poisoned(4 * plane), cost = poisoned(plane);
    ops::PatchMatchArgs args{grey.span(), quads.span(), depth.span(), geo.span(), hyp.span(), cost.span()};
    args.inverse_intrinsics = pb.inverse_intrinsics;
    args.h = pb.h, args.w = pb.w, args.sources = pb.sources, args.best = pb.best, args.geometric = geometric;
    args.seed = 7, args.min_depth = pb.min_depth, args.max_depth = pb.max_depth;
    net::PatchMatchProblem cpu_pb = pb;
    cpu_pb.seed = 7;

    // Random initialisation: the same planes (integer hashing) and costs.
    reference::PatchMatchState state;
    reference::patchmatch_pass(cpu_pb, ops::PatchMatchMode::RandomInit, 0, 0, 0, state);
    run_ops([&](ops::OpContext& ctx) { ops::record_patchmatch(ctx, args); });
    EXPECT_TRUE(matches_reference(download(hyp), state.hypotheses, "random planes", 1e-5));
    EXPECT_TRUE(costs_agree(download(cost), state.costs, 5e-3));

    // Two updates (both colours) from the same state. Where two candidates' costs tie to rounding
    // the two may keep different planes, so the check is on the costs reached, which do not flip.
    for (int parity = 0; parity < 2; ++parity) {
      upload_state(state, hyp, cost);
      args.hypotheses = hyp.span(), args.costs = cost.span();
      args.mode = ops::PatchMatchMode::Update, args.parity = parity, args.iteration = 1 + parity;
      args.perturbation = 0.05f;
      run_ops([&](ops::OpContext& ctx) { ops::record_patchmatch(ctx, args); });
      reference::patchmatch_pass(cpu_pb, args.mode, parity, args.iteration, args.perturbation, state);
      const std::vector<float> got_cost = download(cost), got_hyp = download(hyp);
      EXPECT_TRUE(costs_agree(got_cost, state.costs, 5e-3)) << "geometric " << geometric;
      size_t same = 0;
      for (size_t i = 0; i < plane; ++i)
        same += std::abs(got_hyp[4 * i + 3] - state.hypotheses[4 * i + 3]) <= 1e-4f * state.hypotheses[4 * i + 3];
      EXPECT_GE(same, plane * 99 / 100) << "geometric " << geometric;
      state.costs = got_cost;  // continue from the device's state
      state.hypotheses = got_hyp;
    }
  }
}

// The device's upsampling of planes between levels against net::upsample_hypotheses: random
// planes (some edge-on to the rays, so that both fallbacks run) at even and odd sizes.
TEST_F(GpuTest, PatchMatchUpsampleMatchesReference) {
  const Scene scene = render({slanted_plane()}, 163, 131, 2, 0.3);
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> unit(-1.0f, 1.0f), depth(0.3f, 12.0f);
  for (const int downscale : {2, 3}) {
    const net::PatchMatchProblem fine = net::make_patchmatch_problem(scene.input(), {});
    const net::PatchMatchProblem coarse = net::make_patchmatch_problem(scene.input(), {}, downscale);
    std::vector<float> planes(4 * static_cast<size_t>(coarse.h) * coarse.w);
    for (size_t i = 0; i < planes.size(); i += 4) {
      float n[3] = {unit(rng), unit(rng), -std::abs(unit(rng))};
      const float length = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
      for (int c = 0; c < 3; ++c) planes[i + c] = n[c] / length;
      planes[i + 3] = depth(rng);
    }
    const std::vector<float> want = net::upsample_hypotheses(coarse, planes, fine);
    DeviceArray from = upload(planes), to = poisoned(want.size());
    ops::PatchMatchUpsampleArgs args;
    args.coarse = from.span(), args.fine = to.span();
    args.coarse_inverse_intrinsics = coarse.inverse_intrinsics, args.fine_inverse_intrinsics = fine.inverse_intrinsics;
    args.coarse_h = coarse.h, args.coarse_w = coarse.w, args.fine_h = fine.h, args.fine_w = fine.w;
    args.min_depth = fine.min_depth, args.max_depth = fine.max_depth;
    run_ops([&](ops::OpContext& ctx) { ops::record_patchmatch_upsample(ctx, args); });
    // A plane nearly edge-on to a ray divides by nearly 0, magnifying the last bit of either side.
    EXPECT_TRUE(matches_reference(download(to), want, "upsampled planes", 1e-4)) << "downscale " << downscale;
  }
}

// The device's fill and median against net::fill_unmatched and net::median_filter, on the
// planes of two slanted surfaces meeting at a step, with noise, pixels whose cost is too high or
// whose confidence is low (lines of them, so that the fill carries planes far and the inset
// matters), and depths clamped to the range's ends (ties for the median's order).
TEST_F(GpuTest, PatchMatchFillAndMedianMatchReference) {
  const Scene scene = render({slanted_plane()}, 173, 131, 2, 0.3);
  const net::PatchMatchProblem pb = net::make_patchmatch_problem(scene.input(), {});
  const size_t plane = static_cast<size_t>(pb.h) * pb.w;
  std::mt19937 rng(5);
  std::uniform_real_distribution<float> unit(0.0f, 1.0f);
  std::vector<float> hyp(4 * plane), costs(plane);
  for (int y = 0; y < pb.h; ++y)
    for (int x = 0; x < pb.w; ++x) {
      const size_t i = static_cast<size_t>(y) * pb.w + x;
      const bool right = x > pb.w / 2;
      float n[3] = {right ? 0.4f : -0.2f, 0.1f * (unit(rng) - 0.5f), -1.0f};
      const float length = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
      for (int c = 0; c < 3; ++c) hyp[4 * i + c] = n[c] / length;
      const float depth = (right ? 6.0f : 3.0f) + 0.02f * x + 0.3f * (unit(rng) - 0.5f);
      hyp[4 * i + 3] = unit(rng) < 0.05f ? pb.max_depth : unit(rng) < 0.05f ? pb.min_depth : depth;
      const float r = unit(rng);
      costs[i] = r < 0.1f ? 2.0f : r < 0.3f ? 0.6f + 0.4f * unit(rng) : 0.4f * unit(rng);
      if (y % 23 < 2 || x % 31 == 0) costs[i] = 0.8f;  // lines the fill must cross
    }
  net::PatchMatchOptions options;
  DeviceArray hyp_in = upload(hyp), cost_in = upload(costs);
  DeviceArray nearest = poisoned(ops::patchmatch_fill_nearest_elements(pb.h, pb.w));
  DeviceArray filled = poisoned(4 * plane), filtered = poisoned(4 * plane);
  ops::PatchMatchFillArgs fill{hyp_in.span(), cost_in.span(), nearest.span(), filled.span()};
  fill.inverse_intrinsics = pb.inverse_intrinsics, fill.h = pb.h, fill.w = pb.w;
  fill.max_cost = options.max_cost, fill.below_confidence = options.fill_below_confidence;
  fill.max_change = options.fill_max_change, fill.distance = options.fill_distance;
  fill.min_depth = pb.min_depth, fill.max_depth = pb.max_depth;
  ops::PatchMatchMedianArgs median{filled.span(), filtered.span()};
  median.inverse_intrinsics = pb.inverse_intrinsics, median.h = pb.h, median.w = pb.w;
  median.radius = options.median_radius, median.min_depth = pb.min_depth, median.max_depth = pb.max_depth;
  run_ops([&](ops::OpContext& ctx) {
    ops::record_patchmatch_fill(ctx, fill);
    ops::record_patchmatch_median(ctx, median);
  });
  net::PatchMatchOptions fill_only = options;
  fill_only.median_radius = 0;
  net::PatchMatchOutputs want = net::patchmatch_outputs(pb, hyp, costs, fill_only);
  const net::PatchMatchOutputs got_filled = net::outputs_from_planes(pb, download(filled), costs);
  size_t unmatched = 0, carried = 0;
  for (size_t i = 0; i < plane; ++i) {
    unmatched += costs[i] > 1.0f - options.fill_below_confidence;
    carried += want.depth[i] != (costs[i] < options.max_cost ? hyp[4 * i + 3] : 0.0f);
  }
  EXPECT_GE(carried, unmatched / 2) << "the fill has too little to do";
  EXPECT_TRUE(matches_reference(got_filled.depth, want.depth, "filled depth", 1e-5));
  EXPECT_TRUE(matches_reference(got_filled.normals, want.normals, "filled normals", 1e-5));
  net::median_filter(pb, options.median_radius, want);
  const net::PatchMatchOutputs got = net::outputs_from_planes(pb, download(filtered), costs);
  EXPECT_TRUE(matches_reference(got.depth, want.depth, "median depth", 1e-5));
  EXPECT_TRUE(matches_reference(got.normals, want.normals, "median normals", 1e-5));
}

// ---------------------------------------------------------------- the method on rendered scenes

TEST_F(GpuTest, PatchMatchRecoversASlantedPlaneAndItsNormal) {
  const Scene scene = render({slanted_plane()}, 160, 128, 4, 0.35);
  const auto out = run_gpu(scene.input());
  const DepthAccuracy a = accuracy(out, scene.views[0], 6);
  std::printf("[accuracy] slanted plane: median relative error %.2e, within 1%% %.3f, normal median %.2f deg\n",
              a.median, a.within_1, a.normal_median);
  EXPECT_LE(a.median, 2e-3);
  EXPECT_GE(a.within_1, 0.95);
  EXPECT_LE(a.normal_median, 3.0);
}

// A box-like occluder in front of the plane: around it, the background is hidden from some
// sources. The view selection keeps that band right, where counting every source spoils it.
TEST_F(GpuTest, PatchMatchHandlesOcclusion) {
  const PlanarPatch background{{0, 0, 4}, {1, 0, 0}, {0, 1, 0}, 1e9, 1e9, 5};
  const PlanarPatch occluder{{0.1, 0.05, 2.2}, {1, 0, 0.2}, {0, 1, 0}, 0.35, 0.3, 9};
  const Scene scene = render({background, occluder}, 160, 128, 6, 0.45, {0, 0, 4});
  const auto out = run_gpu(scene.input(32, 1.0f));
  // The background pixels hidden from at least one source: within 12 pixels of the occluder.
  const RenderedView& ref = scene.views[0];
  std::vector<uint8_t> band(ref.depth.size(), 0), occluder_mask(ref.depth.size(), 0);
  for (int y = 0; y < ref.height; ++y)
    for (int x = 0; x < ref.width; ++x) {
      const size_t i = static_cast<size_t>(y) * ref.width + x;
      occluder_mask[i] = ref.depth[i] < 3;
      if (ref.depth[i] < 3) continue;
      for (int dy = -12; dy <= 12 && !band[i]; ++dy)
        for (int dx = -12; dx <= 12; ++dx) {
          const int xx = x + dx, yy = y + dy;
          if (xx >= 0 && yy >= 0 && xx < ref.width && yy < ref.height && ref.depth[yy * ref.width + xx] < 3) {
            band[i] = 1;
            break;
          }
        }
    }
  const DepthAccuracy near_edge = accuracy(out, ref, 6, band), on_occluder = accuracy(out, ref, 6, occluder_mask);
  // The same with every source counted: occluded sources then spoil the band.
  net::PatchMatchOptions all_views;
  all_views.view_selection = false;
  all_views.best_views = 6;
  const DepthAccuracy near_edge_all = accuracy(run_gpu(scene.input(32, 1.0f), all_views), ref, 6, band);
  std::printf(
      "[accuracy] occlusion band: median %.2e, within 1%% %.3f (every source counted: %.2e, %.3f); "
      "occluder: median %.2e, within 1%% %.3f\n",
      near_edge.median, near_edge.within_1, near_edge_all.median, near_edge_all.within_1, on_occluder.median,
      on_occluder.within_1);
  EXPECT_GE(std::count(band.begin(), band.end(), 1), 1000);
  EXPECT_LE(near_edge.median, 2.5e-3);
  EXPECT_GE(near_edge.within_1, 0.80);
  EXPECT_LE(near_edge.median, 0.7 * near_edge_all.median);
  EXPECT_GE(near_edge.within_1, near_edge_all.within_1 + 0.02);
  EXPECT_LE(on_occluder.median, 2.5e-3);
  EXPECT_GE(on_occluder.within_1, 0.75);
}

// A plane tilted 20 degrees (so that the depth changes less than the fill's 25% across a
// band), seen by a reference with a wider field of view (f = 0.6 w) than its 4 sources
// (0.9 w), from which its left and right bands are hidden; the first source looks at
// `first_target`, the others ahead.
Scene wide_reference(int w, int h, std::array<double, 3> first_target) {
  const double a = 20 * M_PI / 180;
  const PlanarPatch tilted{{0, 0, 3}, {std::cos(a), 0, std::sin(a)}, {0, 1, 0}, 1e9, 1e9, 3};
  Scene scene;
  scene.views.push_back(render_view({tilted}, w, h, 0.6 * w, {0, 0, 0}, {0, 0, 3}));
  for (int k = 0; k < 4; ++k) {
    const double turn = 2 * M_PI * k / 4 + 0.3;
    scene.views.push_back(render_view({tilted}, w, h, 0.9 * w, {0.3 * std::cos(turn), 0.2 * std::sin(turn), 0},
                                      k == 0 ? first_target : std::array<double, 3>{0, 0, 3}));
  }
  return scene;
}

// A reference with a wider field of view than its sources: its left and right bands are seen by
// no source. They cannot be matched, only filled: with the plane of the nearest matched pixel
// they are nearly right (the scene is one plane), with low confidence; without the fill, empty.
TEST_F(GpuTest, PatchMatchFillsWhatNoSourceSees) {
  const int w = 160, h = 128;
  const Scene scene = wide_reference(w, h, {0, 0, 3});
  std::vector<uint8_t> band(static_cast<size_t>(w) * h, 0);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) band[static_cast<size_t>(y) * w + x] = x < 14 || x >= w - 14;
  net::PatchMatchOptions unfilled;
  unfilled.fill_below_confidence = 0;
  const auto raw = run_gpu(scene.input(), unfilled), filled = run_gpu(scene.input());
  const DepthAccuracy before = accuracy(raw, scene.views[0], 0, band),
                      after = accuracy(filled, scene.views[0], 0, band);
  double confidence = 0;
  size_t count = 0;
  for (size_t i = 0; i < band.size(); ++i)
    if (band[i]) confidence += filled.confidence[i], ++count;
  std::printf("[accuracy] unseen bands: median %.2e within 1%% %.3f, unfilled %.2e %.3f; mean confidence %.3f\n",
              after.median, after.within_1, before.median, before.within_1, confidence / count);
  // Measured: median 1.4e-2 (extrapolated over about 25 pixels from planes whose normals are a
  // degree or two off); unfilled, most of the bands have no depth.
  EXPECT_GE(before.median, 0.5);
  EXPECT_LE(after.median, 0.05);
  EXPECT_LE(confidence / count, 0.5);
  // Where the sources see the plane, the fill changes nothing.
  std::vector<uint8_t> seen(band.size());
  for (size_t i = 0; i < band.size(); ++i) seen[i] = !band[i] && (i % w) > 40 && (i % w) < w - 40;
  const DepthAccuracy centre = accuracy(filled, scene.views[0], 6, seen);
  EXPECT_LE(centre.median, 2e-3);
}

// A reference whose left band one source alone sees (it turns left; the other three look
// ahead with a narrower field): the view selection matches the band in that source, where the
// mean of the best two sources does worse (where a wrong depth lands in a second source, it
// beats the right one, seen in one only). Fill and median off, so that the band's depth is its
// own match.
TEST_F(GpuTest, PatchMatchMatchesWhatOneSourceSees) {
  const int w = 160, h = 128;
  const Scene scene = wide_reference(w, h, {-1.2, 0, 3});
  std::vector<uint8_t> band(static_cast<size_t>(w) * h, 0);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < 14; ++x) band[static_cast<size_t>(y) * w + x] = 1;
  net::PatchMatchOptions selected;
  selected.fill_below_confidence = 0;
  selected.median_radius = 0;
  net::PatchMatchOptions best_two = selected;
  best_two.view_selection = false;
  const DepthAccuracy with = accuracy(run_gpu(scene.input(), selected), scene.views[0], 6, band),
                      without = accuracy(run_gpu(scene.input(), best_two), scene.views[0], 6, band);
  std::printf("[accuracy] band one source sees: median %.2e within 1%% %.3f (best two sources: %.2e, %.3f)\n",
              with.median, with.within_1, without.median, without.within_1);
  // Measured: median 3.9e-3, 85% within 1% (best two: 4.6e-3, 77%).
  EXPECT_LE(with.median, 5e-3);
  EXPECT_LE(with.median, without.median);
  EXPECT_GE(with.within_1, without.within_1 + 0.05);
}

TEST_F(GpuTest, PatchMatchIsDeterministicAndMatchesTheCpuMethod) {
  const Scene scene = render({slanted_plane()}, 128, 128, 2, 0.3);
  net::PatchMatchOptions options;
  options.iterations = 3;
  const auto a = run_gpu(scene.input(), options), b = run_gpu(scene.input(), options);
  EXPECT_EQ(0, std::memcmp(a.depth.data(), b.depth.data(), a.depth.size() * 4)) << "two runs differ";
  EXPECT_EQ(0, std::memcmp(a.normals.data(), b.normals.data(), a.normals.size() * 4));
  options.seed = 2;
  const auto c = run_gpu(scene.input(), options);
  EXPECT_NE(0, std::memcmp(a.depth.data(), c.depth.data(), a.depth.size() * 4)) << "the seed changes nothing";
  options.seed = 1;
  const auto cpu = reference::patchmatch_forward(scene.input(), options);
  size_t close = 0, valid = 0;
  for (size_t i = 0; i < a.depth.size(); ++i) {
    if (cpu.depth[i] <= 0) continue;
    ++valid;
    close += std::abs(a.depth[i] - cpu.depth[i]) <= 1e-3f * cpu.depth[i];
  }
  std::printf("[parity] whole method: %zu of %zu valid pixels within 0.1%% of the CPU reference\n", close, valid);
  EXPECT_GE(close, valid * 95 / 100);
}

// The whole method with the fill and the median on the device and on the host: the same maps.
TEST_F(GpuTest, PatchMatchFinishesAlikeOnDeviceAndHost) {
  const Scene scene = render({slanted_plane()}, 160, 128, 3, 0.3);
  net::PatchMatchOptions options;
  options.finish = net::PatchMatchOptions::Finish::Device;
  const auto device = run_gpu(scene.input(), options);
  options.finish = net::PatchMatchOptions::Finish::Host;
  const auto host = run_gpu(scene.input(), options);
  EXPECT_TRUE(matches_reference(device.depth, host.depth, "depth", 1e-5));
  EXPECT_TRUE(matches_reference(device.normals, host.normals, "normals", 1e-5));
  EXPECT_EQ(device.confidence, host.confidence);
}

TEST_F(GpuTest, PatchMatchGeometricPassKeepsAndSharpensTheDepth) {
  const Scene scene = render({slanted_plane()}, 160, 128, 4, 0.35);
  // The photometric depth of every view, then the reference's geometric pass from its own.
  std::vector<net::PatchMatchOutputs> photometric;
  for (size_t v = 0; v < scene.views.size(); ++v) {
    Scene around{{scene.views[v]}};
    for (size_t k = 0; k < scene.views.size(); ++k)
      if (k != v) around.views.push_back(scene.views[k]);
    photometric.push_back(run_gpu(around.input()));
  }
  net::PatchMatchInput input = scene.input();
  for (size_t k = 1; k < scene.views.size(); ++k) input.source_depth.push_back(photometric[k].depth.data());
  input.initial_depth = photometric[0].depth.data();
  input.initial_normals = photometric[0].normals.data();
  const auto geometric = run_gpu(input);
  const DepthAccuracy before = accuracy(photometric[0], scene.views[0], 6),
                      after = accuracy(geometric, scene.views[0], 6);
  std::printf("[accuracy] photometric median %.2e within 1%% %.3f; geometric median %.2e within 1%% %.3f\n",
              before.median, before.within_1, after.median, after.within_1);
  EXPECT_LE(after.median, before.median * 1.1);
  EXPECT_GE(after.within_1, before.within_1 - 0.005);
}

// The median after the fill, on two slanted planes meeting in a step, a tenth of the pixels
// outliers (depth 0.6 or 1.6 times, normal turned), a twentieth invalid: every pixel ends on its
// own plane with its normal, however asymmetric its window (borders, invalid and outlying
// neighbours), but for a few beside the step; invalid pixels stay so.
TEST(PatchMatchMedian, RemovesOutliersAndKeepsPlanesAndEdges) {
  const int w = 64, h = 48;
  net::PatchMatchProblem problem;
  problem.h = h, problem.w = w;
  problem.min_depth = 0.5f, problem.max_depth = 20.0f;
  const float f = 60, cx = 31.5f, cy = 23.5f;
  problem.inverse_intrinsics = {1 / f, 0, -cx / f, 0, 0, 1 / f, -cy / f, 0};
  // Unit normals facing the camera, and the planes n . X = offset.
  const std::array<std::array<float, 3>, 2> normal = {{{0.5f, 0.1f, -0.86f}, {-0.4f, 0.3f, -0.866f}}};
  const std::array<float, 2> offset = {-2.5f, -4.0f};
  auto depth_on = [&](size_t i, int p) {
    const float ray[3] = {(static_cast<float>(i % w) - cx) / f, (static_cast<float>(i / w) - cy) / f, 1};
    const auto& n = normal[p];
    return offset[p] / (n[0] * ray[0] + n[1] * ray[1] + n[2] * ray[2]);
  };
  net::PatchMatchOutputs out;
  out.height = h, out.width = w;
  const size_t plane = static_cast<size_t>(w) * h;
  out.depth.resize(plane);
  out.normals.resize(3 * plane);
  std::vector<uint8_t> outlier(plane, 0), side(plane);
  uint32_t state = 12345;
  auto next = [&] { return (state = state * 1664525u + 1013904223u) >> 8; };
  for (size_t i = 0; i < plane; ++i) {
    const int p = side[i] = i % w >= 32;
    const float truth = depth_on(i, p);
    outlier[i] = next() % 10 == 0;
    const bool invalid = next() % 20 == 0;
    out.depth[i] = invalid ? 0.0f : outlier[i] ? truth * (next() % 2 ? 1.6f : 0.6f) : truth;
    for (int c = 0; c < 3; ++c) out.normals[c * plane + i] = outlier[i] ? (c == 2 ? -1.0f : 0.0f) : normal[p][c];
  }
  const std::vector<float> before = out.depth;
  net::median_filter(problem, 3, out);
  auto on_plane = [&](size_t i, int p) {
    const float d = depth_on(i, p);
    return std::abs(out.depth[i] - d) <= 1e-5f * d && out.normals[2 * plane + i] == normal[p][2];
  };
  size_t checked = 0, off = 0, outliers = 0, at_step = 0, off_at_step = 0;
  for (size_t i = 0; i < plane; ++i) {
    if (before[i] == 0) {
      EXPECT_EQ(out.depth[i], 0.0f) << "an invalid pixel got a depth";
      continue;
    }
    ++checked;
    outliers += outlier[i];
    // Beside the step (x = 31, 32) a window is half the other plane's, and the two planes'
    // outliers interleave: its median may come from either plane or from an outlier.
    const bool step = i % w == 31 || i % w == 32;
    at_step += step;
    (step ? off_at_step : off) += !on_plane(i, side[i]);
  }
  std::printf("[median] %zu pixels (%zu outliers): %zu off their plane; beside the step %zu of %zu\n", checked,
              outliers, off, off_at_step, at_step);
  EXPECT_GE(outliers, checked / 15);
  EXPECT_EQ(off, 0u);
  EXPECT_LE(off_at_step, at_step / 20);
}

TEST_F(GpuTest, PatchMatchRefusesBadInput) {
  const Scene scene = render({slanted_plane()}, 128, 128, 2, 0.3);
  net::PatchMatchInput input = scene.input();
  input.source_depth = {scene.views[1].depth.data()};  // one map for two sources
  EXPECT_THROW(run_gpu(input), Error);
  input = scene.input();
  input.initial_depth = scene.views[0].depth.data();  // depth without normals
  EXPECT_THROW(run_gpu(input), Error);
  net::PatchMatchOptions options;
  options.best_views = 3;
  EXPECT_THROW(run_gpu(scene.input(), options), Error);
  options = {};
  options.median_radius = -1;
  EXPECT_THROW(run_gpu(scene.input(), options), Error);
}

}  // namespace
}  // namespace vkdps::testing
