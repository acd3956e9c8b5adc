// vkdps-bench: per-op and end-to-end timings on any Vulkan device.
//
// Every op case is first checked against the CPU reference at the same shape;
// only then is it timed: device time from timestamp queries around each of
// `repeats` back-to-back runs in one submission, after a warm-up submission
// that absorbs pipeline compilation (lavapipe JIT-compiles at first dispatch).
// End-to-end cases time whole forwards (wall clock): the first (cold) run apart
// from the steady-state median, with a per-stage device-time breakdown. The
// cold run's depth is first compared with the CPU reference network on the same
// inputs and weights (median relative depth error <= 1e-4); a configuration
// that fails it prints no time and the benchmark exits 1.
#include <CLI/CLI.hpp>
#include <sys/resource.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <optional>
#include <random>
#include <thread>

#include "cpu_peak.hpp"

#include "vkdps/io/image.hpp"
#include "io/npy.hpp"
#include "vkdps/io/scene.hpp"
#include "net/conv_tuning.hpp"
#include "net/classic_stereo.hpp"
#include "net/patchmatch_stereo.hpp"
#include "ops/patchmatch_fill.hpp"
#include "ops/patchmatch_median.hpp"
#include "net/device_weights.hpp"
#include "net/dpsnet_input.hpp"
#include "net/dpsnet_vulkan.hpp"
#include "net/dpsnet_weights.hpp"
#include "ops/conv2d.hpp"
#include "ops/conv3d.hpp"
#include "ops/depth_regression.hpp"
#include "ops/plane_sweep_warp.hpp"
#include "ops/winograd_oc_lanes.hpp"
#include "reference/classic_reference.hpp"
#include "reference/patchmatch_reference.hpp"
#include "reference/comparison.hpp"
#include "reference/dpsnet_reference.hpp"
#include "reference/reference_ops.hpp"
#include "runtime/gpu_context.hpp"
#include "shaders/mul_add_peak.hpp"
#include "vk/timestamp_query_pool.hpp"
#include "vkdps/error.hpp"
#include "vkdps/vkdps.hpp"
#include "weights/weights_file.hpp"

using namespace vkdps;
using json = nlohmann::json;

namespace {

// CPU seconds this process has used, all threads. On a CPU device (lavapipe)
// this is the work an op costs, and it stays meaningful when other jobs share
// the cores and stretch the device time.
double process_cpu_seconds() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  auto seconds = [](const timeval& t) { return static_cast<double>(t.tv_sec) + 1e-6 * static_cast<double>(t.tv_usec); };
  return seconds(usage.ru_utime) + seconds(usage.ru_stime);
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0 : (v.size() % 2 ? v[v.size() / 2] : 0.5 * (v[v.size() / 2 - 1] + v[v.size() / 2]));
}

std::vector<float> random_values(size_t n, std::mt19937& rng, float lo = -1, float hi = 1) {
  std::uniform_real_distribution<float> d(lo, hi);
  std::vector<float> v(n);
  for (auto& x : v) x = d(rng);
  return v;
}

struct Array {
  vk::Buffer buffer;
  size_t count;
  ops::DeviceSpan span() const { return {buffer.handle(), 0, count}; }
};

Array upload(GpuContext& gpu, const std::vector<float>& v) {
  Array a{gpu.create_buffer(v.size() * 4), v.size()};
  gpu.upload(a.buffer, v.data(), v.size() * 4);
  return a;
}

std::vector<float> download(GpuContext& gpu, const Array& a) {
  std::vector<float> v(a.count);
  gpu.download(a.buffer, v.data(), v.size() * 4);
  return v;
}

// One op case: how to record it, its reference output, and its work counts.
struct OpCase {
  std::string name, shape;
  double flop = 0, bytes = 0;
  double algorithm_flop = 0;  // what the kernel chosen computes (the conv recorders count it), 0 = not a conv
  std::function<void(ops::OpContext&)> record;
  std::function<std::vector<float>()> result;  // downloads the output
  std::vector<float> expected;
  double tolerance = 1e-4;  // on `error` against `expected`
  std::function<double(const std::vector<float>&, const std::vector<float>&)> error = net::max_relative_difference;
  std::vector<std::shared_ptr<void>> keep;  // device arrays the case owns
};

// `packed`: input and output in the Packed4 channel layout, as the network runs its
// activations from the first conv on (see ops::ChannelLayout).
// packed_layout: the input packed four channels per texel where it has a multiple of 4 channels,
// the output too where it has (as the network runs them). shared_residual: a residual of one
// item, shared by the batch, added before the activation (context layer 0's reference part).
OpCase conv2d_case(GpuContext& gpu, const std::string& name, int batch, int in_c, int h, int w, int out_c, int kernel,
                   int stride, int dilation, ops::Activation act, std::mt19937& rng, bool packed_layout = false,
                   bool shared_residual = false, std::optional<ops::ConvKernel> force_kernel = {}) {
  OpCase c;
  const int pad = kernel == 1 ? 0 : dilation;
  const int oh = ops::conv_output_size(h, kernel, stride, dilation, pad),
            ow = ops::conv_output_size(w, kernel, stride, dilation, pad);
  auto weights = random_values(static_cast<size_t>(out_c) * in_c * kernel * kernel, rng, -0.1f, 0.1f);
  auto bias = random_values(out_c, rng);
  auto input = random_values(static_cast<size_t>(batch) * in_c * h * w, rng);
  const ops::ConvKernel conv_kernel =
      force_kernel.value_or(net::ConvKernelChoice(gpu.device()).kernel({in_c, out_c, kernel, stride, dilation, false}));
  auto packed =
      ops::pack_conv(in_c, out_c, kernel * kernel, weights.data(), bias.data(), nullptr, nullptr, conv_kernel.layout);
  const bool packed_in = packed_layout && in_c % 4 == 0, packed_out = packed_layout && out_c % 4 == 0;
  const size_t out_plane = static_cast<size_t>(oh) * ow;
  auto residual = random_values(shared_residual ? out_c * out_plane : 0, rng);
  auto in = std::make_shared<Array>(
           upload(gpu, packed_in ? ops::pack_channels4(input, batch, in_c, static_cast<size_t>(h) * w) : input)),
       pw = std::make_shared<Array>(upload(gpu, packed.weights)),
       pe = std::make_shared<Array>(upload(gpu, packed.epilogue)),
       res = shared_residual ? std::make_shared<Array>(upload(
                                   gpu, packed_out ? ops::pack_channels4(residual, 1, out_c, out_plane) : residual))
                             : nullptr;
  auto out =
      std::make_shared<Array>(upload(gpu, std::vector<float>(static_cast<size_t>(batch) * out_c * out_plane, NAN)));
  c.keep = {in, pw, pe, out};
  if (res) c.keep.push_back(res);
  reference::Epilogue e;
  e.bias = bias.data();
  e.activation = shared_residual ? ops::Activation::None : act;
  c.expected =
      reference::conv2d(input.data(), batch, in_c, h, w, weights.data(), out_c, kernel, stride, dilation, pad, e);
  if (shared_residual)
    c.expected = reference::add_then_activate(std::move(c.expected), residual.data(), residual.size(), act);
  if (packed_out) c.expected = ops::pack_channels4(c.expected, batch, out_c, out_plane);
  c.name = name;
  c.shape = std::to_string(batch) + "x" + std::to_string(in_c) + "x" + std::to_string(h) + "x" + std::to_string(w) +
            " -> " + std::to_string(out_c) + " k" + std::to_string(kernel) + " s" + std::to_string(stride) + " d" +
            std::to_string(dilation);
  c.flop = 2.0 * batch * out_c * oh * ow * in_c * kernel * kernel;
  c.bytes = 4.0 * (input.size() + weights.size() + c.expected.size());
  ops::Conv2dShape shape{in_c, out_c, kernel, stride, dilation, pad, act, shared_residual, shared_residual};
  c.record = [=](ops::OpContext& ctx) {
    ops::Conv2dArgs args;
    args.input = in->span();
    args.output = out->span();
    args.batch = batch;
    args.in_h = h;
    args.in_w = w;
    if (shared_residual) {
      args.residual = res->span();
      args.residual_shared = true;
    }
    if (packed_in) args.input_layout = ops::ChannelLayout::Packed4;
    if (packed_out) args.output_layout = ops::ChannelLayout::Packed4;
    ops::record_conv2d(ctx, shape, {pw->span(), pe->span(), conv_kernel}, args);
  };
  c.result = [&gpu, out] { return download(gpu, *out); };
  return c;
}

OpCase conv3d_case(GpuContext& gpu, const std::string& name, int depth, int in_c, int h, int w, int out_c,
                   std::mt19937& rng, bool packed_layout = false, std::optional<ops::ConvKernel> force_kernel = {}) {
  OpCase c;
  auto weights = random_values(static_cast<size_t>(out_c) * in_c * 27, rng, -0.05f, 0.05f);
  auto input = random_values(static_cast<size_t>(depth) * in_c * h * w, rng);
  const ops::ConvKernel conv_kernel =
      force_kernel.value_or(net::ConvKernelChoice(gpu.device()).kernel({in_c, out_c, 3, 1, 1, true}));
  auto packed = ops::pack_conv(in_c, out_c, 27, weights.data(), nullptr, nullptr, nullptr, conv_kernel.layout);
  const size_t plane = static_cast<size_t>(h) * w;
  auto in =
           std::make_shared<Array>(upload(gpu, packed_layout ? ops::pack_channels4(input, depth, in_c, plane) : input)),
       pw = std::make_shared<Array>(upload(gpu, packed.weights)),
       pe = std::make_shared<Array>(upload(gpu, packed.epilogue));
  auto out = std::make_shared<Array>(upload(gpu, std::vector<float>(static_cast<size_t>(depth) * out_c * h * w, NAN)));
  c.keep = {in, pw, pe, out};
  reference::Epilogue e;
  e.activation = reference::Activation::ReLU;
  c.expected = reference::conv3d(input.data(), depth, in_c, h, w, weights.data(), out_c, e);
  // A packed case packs its output too where it can (as the network does): classify's 1 channel stays planar.
  const bool packed_out = packed_layout && out_c % 4 == 0;
  if (packed_out) c.expected = ops::pack_channels4(c.expected, depth, out_c, plane);
  c.name = name;
  c.shape = std::to_string(depth) + "x" + std::to_string(in_c) + "x" + std::to_string(h) + "x" + std::to_string(w) +
            " -> " + std::to_string(out_c);
  c.flop = 2.0 * depth * out_c * h * w * in_c * 27;
  c.bytes = 4.0 * (input.size() + weights.size() + c.expected.size());
  c.record = [=](ops::OpContext& ctx) {
    ops::Conv3dArgs args{in->span(), out->span(), {}, depth, h, w};
    if (packed_layout) args.input_layout = ops::ChannelLayout::Packed4;
    if (packed_out) args.output_layout = ops::ChannelLayout::Packed4;
    ops::record_conv3d(ctx, {in_c, out_c, ops::Activation::ReLU, false}, {pw->span(), pe->span(), conv_kernel}, args);
  };
  c.result = [&gpu, out] { return download(gpu, *out); };
  return c;
}

// As the network runs it: only the source view's features warped (the reference half of the
// volume is in dres0's reference maps), packed four channels per texel.
OpCase warp_case(GpuContext& gpu, int labels, int c_feat, int h, int w, std::mt19937& rng) {
  OpCase c;
  const size_t plane = static_cast<size_t>(h) * w;
  auto src = random_values(static_cast<size_t>(c_feat) * plane, rng);
  std::array<double, 9> K = {0.9 * w, 0, w / 2.0, 0, 0.9 * w, h / 2.0, 0, 0, 1};
  std::array<double, 9> R = {0.9998, -0.0175, 0.0087, 0.0174, 0.9998, 0.0087, -0.0088, -0.0085, 0.9999};
  std::array<double, 3> t = {0.2, -0.05, 0.03};
  auto s = std::make_shared<Array>(upload(gpu, ops::pack_channels4(src, 1, c_feat, plane)));
  auto out =
      std::make_shared<Array>(upload(gpu, std::vector<float>(static_cast<size_t>(labels) * c_feat * plane, NAN)));
  c.keep = {s, out};
  c.expected = ops::pack_channels4(
      reference::plane_sweep(nullptr, 0, src.data(), c_feat, h, w, labels, 0.5f, K, K, R, t), labels, c_feat, plane);
  c.name = "plane_sweep_warp";
  c.shape = std::to_string(labels) + " labels x " + std::to_string(c_feat) + "ch x " + std::to_string(h) + "x" +
            std::to_string(w);
  c.flop = 0;
  c.bytes = 4.0 * (4.0 * src.size() * labels + c.expected.size());
  auto geometry = ops::plane_sweep_geometry(K, K, R, t);
  c.record = [=](ops::OpContext& ctx) {
    ops::PlaneSweepArgs a;
    a.source = s->span();
    a.output = out->span();
    a.layout = ops::ChannelLayout::Packed4;
    a.c_src = c_feat;
    a.h = h;
    a.w = w;
    a.labels = a.label_count = labels;
    a.min_depth = kDefaultMinDepth;
    a.geometry = geometry;
    ops::record_plane_sweep(ctx, a);
  };
  c.result = [&gpu, out] { return download(gpu, *out); };
  return c;
}

OpCase regression_case(GpuContext& gpu, int labels, int h, int w, int oh, int ow, std::mt19937& rng) {
  OpCase c;
  auto cost = random_values(static_cast<size_t>(labels) * h * w, rng, -3, 3);
  auto in = std::make_shared<Array>(upload(gpu, cost));
  auto out = std::make_shared<Array>(upload(gpu, std::vector<float>(static_cast<size_t>(oh) * ow, NAN)));
  c.keep = {in, out};
  c.expected = reference::depth_regression(cost.data(), labels, h, w, oh, ow, 0.5f);
  c.name = "upsample_softmax_softargmin";
  c.shape = std::to_string(labels) + "x" + std::to_string(h) + "x" + std::to_string(w) + " -> " + std::to_string(oh) +
            "x" + std::to_string(ow);
  c.flop = 0;
  c.bytes = 4.0 * (2.0 * 4 * labels * oh * ow + oh * ow);  // two passes of four taps per label per pixel
  c.record = [=](ops::OpContext& ctx) {
    ops::record_depth_regression(ctx, {in->span(), out->span(), labels, h, w, oh, ow, kDefaultMinDepth});
  };
  c.result = [&gpu, out] { return download(gpu, *out); };
  return c;
}

// ---------------------------------------------------------------- ceilings

// The device's mul+add ceiling: shaders/mul_add_peak.comp's independent multiply-add
// chains, each shape checked against the same chains on the CPU, then timed (best of
// three dispatches). On lavapipe the rate depends on the shape far more than the arithmetic
// says (how many values stay in registers, how often the loop's own work comes round:
// bench/README.md), so several are tried and the fastest is the ceiling.
struct MulAddCeiling {
  double gflops = 0;
  int chains = 0, unroll = 0;
};

MulAddCeiling measure_mul_add_ceiling(GpuContext& gpu) {
  constexpr int kInvocations = 64 * 512, kSteps = 4096;  // steps of each pair
  constexpr float kC = 0.1f;
  MulAddCeiling best;
  for (auto [chains, unroll] : {std::pair{2, 16}, {3, 16}, {4, 8}, {4, 16}, {6, 8}, {8, 8}}) {
    const shaders::mul_add_peak::Constants constants{.CHAINS = chains, .UNROLL = unroll};
    const auto& pipeline = gpu.pipelines().get<shaders::mul_add_peak>(constants);
    Array out = upload(gpu, std::vector<float>(kInvocations, NAN));
    const ops::DeviceSpan span = out.span();
    const vk::BufferBinding bindings[] = {{span.buffer, 0, span.count * 4, true}};
    const shaders::mul_add_peak::Params params{.iterations = kSteps / unroll, .c = kC};
    vk::CommandRecorder recorder(gpu.device());
    recorder.begin();
    recorder.dispatch(pipeline, bindings, params, kInvocations, 1, 1);
    recorder.submit_and_wait();
    const auto got = download(gpu, out);
    // The values repeat every 64 invocations: those 64 against the CPU, the rest against them.
    for (int i = 0; i < kInvocations; ++i) {
      if (i >= 64) {
        if (got[i] != got[i % 64]) throw std::runtime_error("the mul+add ceiling shader's results differ");
        continue;
      }
      double sum = 0;
      for (int k = 0; k < chains; ++k) {
        const float a0[4] = {0.001f * static_cast<float>(i), 0.01f, 0.02f, 0.03f};
        const float b0[4] = {0.05f, 0.04f, 0.03f, 0.02f};
        for (int j = 0; j < 4; ++j) {
          float a = a0[j] + 0.001f * static_cast<float>(k), b = b0[j] - 0.001f * static_cast<float>(k);
          for (int s = 0; s < kSteps; ++s) {
            a = a * b + kC;
            b = b * a + kC;
          }
          sum += a + b;
        }
      }
      if (!(std::fabs(got[i] - sum) <= 1e-5 * std::fabs(sum)))
        throw std::runtime_error("the mul+add ceiling shader computed " + std::to_string(got[i]) + " instead of " +
                                 std::to_string(sum));
    }
    vk::TimestampQueryPool pool(gpu.device(), 2);
    double seconds = INFINITY;
    for (int r = 0; r < 3; ++r) {
      recorder.begin();
      recorder.reset_queries(pool.handle(), 0, 2);
      recorder.write_timestamp(pool.handle(), 0);
      recorder.dispatch(pipeline, bindings, params, kInvocations, 1, 1);
      recorder.write_timestamp(pool.handle(), 1);
      recorder.submit_and_wait();
      auto t = pool.read_seconds(2);
      seconds = std::min(seconds, t[1] - t[0]);
    }
    // Two multiply-adds (4 FLOP) per pair, step and component.
    const double gflops = 4.0 * 4 * chains * static_cast<double>(kSteps) * kInvocations / seconds * 1e-9;
    if (gflops > best.gflops) best = {gflops, chains, unroll};
  }
  return best;
}

// ---------------------------------------------------------------- end to end

struct SceneImages {
  std::vector<std::vector<uint8_t>> pixels;
  net::DpsnetInput input;
};

// Synthetic views (smooth textures, poses a few degrees apart), or the views
// of a scene folder resized to the configuration's size. `images` counts the
// reference view too, as the issues and docs/dpsnet.md count views: "2 views"
// is a reference and one source.
SceneImages make_input(int w, int h, int images, int labels, const std::string& scene_dir) {
  const int views = images - 1;  // source views
  SceneImages s;
  std::vector<std::array<double, 9>> Ks;
  std::vector<std::array<double, 12>> poses;
  if (!scene_dir.empty()) {
    auto scene = io::load_scene(scene_dir);
    if (static_cast<int>(scene.views.size()) < images)
      throw Error(ErrorCode::InvalidArgument, scene_dir + " has fewer than " + std::to_string(images) + " images");
    for (int v = 0; v <= views; ++v) {
      auto image = io::read_image(scene.views[v].image_path);
      Ks.push_back(resized_intrinsics(scene.views[v].K, image.width, image.height, w, h));
      s.pixels.push_back(io::resize_image(image, w, h).rgb);
      poses.push_back(scene.views[v].pose);
    }
  } else {
    std::mt19937 rng(7);
    for (int v = 0; v <= views; ++v) {
      std::vector<uint8_t> px(static_cast<size_t>(w) * h * 3);
      for (int y = 0; y < h; ++y)
        for (int x = 0; x < w; ++x)
          for (int c = 0; c < 3; ++c)
            px[(static_cast<size_t>(y) * w + x) * 3 + c] =
                static_cast<uint8_t>(128 + 100 * std::sin(0.05 * x + c + v) * std::cos(0.07 * y - c) + rng() % 16);
      s.pixels.push_back(std::move(px));
      Ks.push_back({0.9 * w, 0, w / 2.0, 0, 0.9 * w, h / 2.0, 0, 0, 1});
      double a = 0.02 * v;
      poses.push_back({std::cos(a), 0, std::sin(a), 0.1 * v, 0, 1, 0, 0, -std::sin(a), 0, std::cos(a), 0.02 * v});
    }
  }
  for (int v = 0; v <= views; ++v) {
    net::ViewInput view;
    view.width = w;
    view.height = h;
    view.rgb = s.pixels[v].data();
    view.K = Ks[v];
    view.pose = poses[v];
    if (v == 0)
      s.input.reference = view;
    else
      s.input.sources.push_back(view);
  }
  s.input.labels = labels;
  return s;
}

// Arithmetic of one window sample of patchmatch.comp's plane_cost, counted from its source
// (each multiply, add and divide one operation): the homography (3 rows of 2 multiply-adds, a
// reciprocal and 2 multiplies: 15), the bilinear tap (3 mixes of 3, minus the centre: 10), the
// weighted sums (8).
constexpr double kPatchMatchSampleFlop = 33;

double percentile99_error(const std::vector<float>& got, const std::vector<float>& want) {
  std::vector<double> errors(want.size());
  for (size_t i = 0; i < want.size(); ++i)
    errors[i] = std::isfinite(got[i]) ? std::fabs(static_cast<double>(got[i]) - want[i]) : INFINITY;
  const auto at = errors.begin() + static_cast<std::ptrdiff_t>(errors.size() * 99 / 100);
  std::nth_element(errors.begin(), at, errors.end());
  return *at;
}

// A PatchMatch pass over random planes, checked against the CPU reference's costs. Score: one
// plane per pixel against every source (fronto-parallel, so that every source sees it and no lane
// skips its windows), the kernel every pass runs per hypothesis. Update: one colour's
// propagation and refinement, the pass a run spends its time in, up to 15 planes a pixel (the
// work counted at 15: an upper bound). An update keeps the lowest cost, so the costs it reaches
// do not flip where two planes tie to rounding; the planes may.
OpCase patchmatch_case(GpuContext& gpu, int h, int w, int sources, ops::PatchMatchMode mode) {
  OpCase c;
  auto scene = std::make_shared<SceneImages>(make_input(w, h, sources + 1, 64, ""));
  net::PatchMatchInput input;
  input.views = scene->input;
  const auto pb = std::make_shared<net::PatchMatchProblem>(net::make_patchmatch_problem(input, {}));
  reference::PatchMatchState state;
  reference::patchmatch_pass(*pb, ops::PatchMatchMode::RandomInit, 0, 0, 0, state);
  const bool update = mode == ops::PatchMatchMode::Update;
  if (!update)
    for (size_t i = 0; i < state.costs.size(); ++i)
      state.hypotheses[4 * i] = state.hypotheses[4 * i + 1] = 0, state.hypotheses[4 * i + 2] = -1;
  const std::vector<float> planes = state.hypotheses, start_costs = state.costs;
  constexpr int kIteration = 1;
  constexpr float kPerturbation = 0.05f;
  reference::patchmatch_pass(*pb, mode, 0, kIteration, kPerturbation, state);
  c.expected = state.costs;
  // 1 - NCC divides by the windows' deviations, so a window with little texture magnifies the
  // difference between lavapipe's divide and square root and the host's (tests/test_patchmatch.cpp
  // bounds the same difference). An update's view selection turns on thresholds that rounding can
  // cross, so there the bound is on the 99th percentile of the absolute error, as the tests bound it.
  c.tolerance = 1e-3;
  if (update) c.error = percentile99_error;
  auto grey = std::make_shared<Array>(upload(gpu, pb->ref_grey)),
       quads = std::make_shared<Array>(upload(gpu, pb->source_quads)),
       geo = std::make_shared<Array>(upload(gpu, pb->geometry)), hyp = std::make_shared<Array>(upload(gpu, planes)),
       cost = std::make_shared<Array>(upload(gpu, update ? start_costs : std::vector<float>(start_costs.size(), NAN)));
  c.keep = {scene, pb, grey, quads, geo, hyp, cost};
  c.name = update ? "patchmatch update" : "patchmatch score";
  c.shape = std::to_string(sources) + " sources x " + std::to_string(h) + "x" + std::to_string(w);
  const int side = 2 * 5 / 2 + 1;
  const double planes_scored = update ? 15.0 / 2 : 1.0;  // a pixel's; an update visits half the pixels
  c.flop = kPatchMatchSampleFlop * side * side * sources * planes_scored * h * w;
  c.algorithm_flop = c.flop;
  c.bytes = 4.0 * (4.0 * side * side * sources * planes_scored + 5) * h * w;
  c.record = [=](ops::OpContext& ctx) {
    ops::PatchMatchArgs a{grey->span(), quads->span(), grey->span(), geo->span(), hyp->span(), cost->span()};
    a.inverse_intrinsics = pb->inverse_intrinsics;
    a.h = h, a.w = w, a.sources = sources, a.best = pb->best;
    a.min_depth = pb->min_depth, a.max_depth = pb->max_depth, a.seed = pb->seed;
    a.mode = mode, a.iteration = kIteration, a.perturbation = kPerturbation;
    ops::record_patchmatch(ctx, a);
  };
  c.result = [&gpu, cost] { return download(gpu, *cost); };
  return c;
}

// PatchMatch's outputs as the device's planes: h x w x (nx, ny, nz, depth).
std::vector<float> as_planes(const net::PatchMatchOutputs& out) {
  const size_t plane = out.depth.size();
  std::vector<float> planes(4 * plane);
  for (size_t i = 0; i < plane; ++i) {
    for (int c = 0; c < 3; ++c) planes[4 * i + c] = out.normals[c * plane + i];
    planes[4 * i + 3] = out.depth[i];
  }
  return planes;
}

// PatchMatch's last steps on random planes and their costs (most of them unmatched, so the fill
// has the most to do), each checked against the host's: the fill (its two passes) or the median
// of the filled planes. No arithmetic is counted: they compare and select.
OpCase patchmatch_finish_case(GpuContext& gpu, int h, int w, bool median) {
  OpCase c;
  auto scene = std::make_shared<SceneImages>(make_input(w, h, 2, 64, ""));
  net::PatchMatchInput input;
  input.views = scene->input;
  const net::PatchMatchOptions options;
  const auto pb = std::make_shared<net::PatchMatchProblem>(net::make_patchmatch_problem(input, options));
  reference::PatchMatchState state;
  reference::patchmatch_pass(*pb, ops::PatchMatchMode::RandomInit, 0, 0, 0, state);
  net::PatchMatchOptions fill_only = options;
  fill_only.median_radius = 0;
  net::PatchMatchOutputs filled = net::patchmatch_outputs(*pb, state.hypotheses, state.costs, fill_only);
  const size_t plane = static_cast<size_t>(h) * w;
  auto in = std::make_shared<Array>(upload(gpu, median ? as_planes(filled) : state.hypotheses));
  auto costs = std::make_shared<Array>(upload(gpu, state.costs));
  auto nearest = std::make_shared<Array>(upload(gpu, std::vector<float>(ops::patchmatch_fill_nearest_elements(h, w))));
  auto out = std::make_shared<Array>(upload(gpu, std::vector<float>(4 * plane, NAN)));
  if (median) net::median_filter(*pb, options.median_radius, filled);
  c.expected = as_planes(filled);
  c.keep = {scene, pb, in, costs, nearest, out};
  c.name = median ? "patchmatch median" : "patchmatch fill";
  c.shape = std::to_string(h) + "x" + std::to_string(w) + (median ? ", 9x9" : "");
  c.bytes = 4.0 * (median ? 2 * 81 + 8 : 4 * 4 + 1 + 4) * plane;
  c.record = [=](ops::OpContext& ctx) {
    if (median) {
      ops::PatchMatchMedianArgs a{in->span(), out->span()};
      a.inverse_intrinsics = pb->inverse_intrinsics, a.h = h, a.w = w, a.radius = options.median_radius;
      a.min_depth = pb->min_depth, a.max_depth = pb->max_depth;
      ops::record_patchmatch_median(ctx, a);
      return;
    }
    ops::PatchMatchFillArgs a{in->span(), costs->span(), nearest->span(), out->span()};
    a.inverse_intrinsics = pb->inverse_intrinsics, a.h = h, a.w = w;
    a.max_cost = options.max_cost, a.below_confidence = options.fill_below_confidence;
    a.max_change = options.fill_max_change, a.distance = options.fill_distance;
    a.min_depth = pb->min_depth, a.max_depth = pb->max_depth;
    ops::record_patchmatch_fill(ctx, a);
  };
  c.result = [&gpu, out] { return download(gpu, *out); };
  return c;
}

struct Config {
  Method method;  // Method::Dpsnet or Method::Classic
  int width, height, views;
};

std::vector<Config> parse_configs(const std::string& text) {
  std::vector<Config> configs;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) {
    Config c{Method::Dpsnet, 0, 0, 0};
    std::string body = item;
    if (body.rfind("classic:", 0) == 0) {
      c.method = Method::Classic;
      body = body.substr(8);
    }
    if (std::sscanf(body.c_str(), "%dx%dx%d", &c.width, &c.height, &c.views) != 3 || c.width <= 0 || c.views < 2)
      throw Error(ErrorCode::InvalidArgument,
                  "bad --e2e configuration '" + item +
                      "' (expected WxHxVIEWS or classic:WxHxVIEWS, VIEWS >= 2 counting the reference)");
    configs.push_back(c);
  }
  return configs;
}

// ---------------------------------------------------------------- the command line

struct BenchOptions {
  std::string device, json_path, filter, weights_path, scene_dir, depth_out;
  std::string e2e = "320x240x2,640x480x2,320x240x3,640x480x3,classic:640x480x2";
  int repeats = 5, labels = kDefaultLabels, e2e_runs = 3;
  bool tiny = false, no_ops = false, no_e2e = false, variants = false;
};

void add_options(CLI::App& app, BenchOptions& o) {
  app.add_option("--device", o.device, "device index or name substring");
  app.add_option("--json", o.json_path, "write every figure to this JSON file");
  app.add_option("--filter", o.filter, "only op cases whose name contains this");
  app.add_option("--repeats", o.repeats, "timed repetitions per op case")->check(CLI::Range(1, 1000));
  app.add_option("--labels", o.labels, "labels for the DPSNet-shaped cases")->check(CLI::Range(2, 512));
  app.add_option("--e2e", o.e2e,
                 "end-to-end configurations WIDTHxHEIGHTxVIEWS, VIEWS counting the reference: 320x240x2 is a reference "
                 "and one source");
  app.add_option("--e2e-runs", o.e2e_runs, "forwards per configuration (the first is the cold run)")
      ->check(CLI::Range(2, 100));
  app.add_option("--weights", o.weights_path, "DPSNet weights file (default: random weights of the right shape)");
  app.add_option("--scene", o.scene_dir, "take end-to-end inputs from this scene folder instead of synthetic views");
  app.add_option("--depth-out", o.depth_out,
                 "write the checked depth of the last end-to-end configuration here (.npy, float32 H x W)");
  app.add_flag("--tiny", o.tiny, "small shapes, for a smoke test of the harness");
  app.add_flag("--variants", o.variants, "also time each Winograd-capable conv in every Winograd kernel");
  app.add_flag("--no-ops", o.no_ops, "skip the per-op cases");
  app.add_flag("--no-e2e", o.no_e2e, "skip the end-to-end cases");
}

// ---------------------------------------------------------------- the ceilings

// The limits every rate below is set against: the device's mul+add ceiling (what a
// conv shader can reach there; on lavapipe no multiply-add is fused) and, on a CPU
// device, the CPU's FMA peak from a C loop on all cores (what oneDNN approaches).
// Printed, added to the report; returns the mul+add ceiling in GFLOP/s.
double report_ceilings(GpuContext& gpu, json& report) {
  const MulAddCeiling ceiling = measure_mul_add_ceiling(gpu);
  std::printf("ceiling: mul+add shader %.1f GFLOP/s (%d pairs of vec4 chains, unrolled %d)", ceiling.gflops,
              ceiling.chains, ceiling.unroll);
  report["mul_add_ceiling"] = {{"gflops", ceiling.gflops}, {"chains", ceiling.chains}, {"unroll", ceiling.unroll}};
  if (gpu.device().info().type == "cpu") {
    const auto peak = bench::measure_cpu_fma_peak(static_cast<int>(std::thread::hardware_concurrency()), 1.0);
    std::printf("; CPU FMA peak %.1f GFLOP/s (%s, %d threads)", peak.gflops, peak.isa.c_str(), peak.threads);
    report["cpu_fma_peak"] = {{"gflops", peak.gflops}, {"isa", peak.isa}, {"threads", peak.threads}};
  }
  std::printf("\n");
  return ceiling.gflops;
}

// ---------------------------------------------------------------- op cases

using Kernel = std::optional<ops::ConvKernel>;

// Makes one op case, in the given kernel or (none given) the one the device gets.
struct Maker {
  std::function<OpCase(Kernel)> make;
  std::optional<ops::ConvProblem> problem;  // a conv: its row of the kernel table
};

Maker conv2d_maker(GpuContext& gpu, std::mt19937& rng, const std::string& name, int batch, int in_c, int h, int w,
                   int out_c, int k, int s, int d, ops::Activation act, bool packed = false,
                   bool shared_residual = false) {
  return Maker{[=, &gpu, &rng](Kernel kernel) {
                 return conv2d_case(gpu, name, batch, in_c, h, w, out_c, k, s, d, act, rng, packed, shared_residual,
                                    kernel);
               },
               ops::ConvProblem{in_c, out_c, k, s, d, false}};
}

Maker conv3d_maker(GpuContext& gpu, std::mt19937& rng, const std::string& name, int depth, int in_c, int h, int w,
                   int out_c, bool packed = false) {
  return Maker{
      [=, &gpu, &rng](Kernel kernel) { return conv3d_case(gpu, name, depth, in_c, h, w, out_c, rng, packed, kernel); },
      ops::ConvProblem{in_c, out_c, 3, 1, 1, true}};
}

// Every op case, in the order they run; they draw their values from `rng` as they are made.
std::vector<Maker> op_makers(GpuContext& gpu, std::mt19937& rng, bool tiny, int labels) {
  // DPSNet's shapes for a 320 x 240 input at 1/2 and 1/4 scale, or small ones.
  const int H2 = tiny ? 20 : 120, W2 = tiny ? 24 : 160, H4 = tiny ? 10 : 60, W4 = tiny ? 12 : 80;
  const int L = tiny ? 4 : labels, batch = tiny ? 2 : 16;
  const int pm_h = tiny ? 128 : 360, pm_w = tiny ? 128 : 540, pm_sources = tiny ? 2 : 8;
  using A = ops::Activation;
  auto conv2d = [&](auto... args) { return conv2d_maker(gpu, rng, args...); };
  auto conv3d = [&](auto... args) { return conv3d_maker(gpu, rng, args...); };
  return {
      conv2d("conv2d firstconv 3->32 s2", 1, 3, 2 * H2, 2 * W2, 32, 3, 2, 1, A::ReLU, true),
      conv2d("conv2d layer1 32->32 (1/2)", 1, 32, H2, W2, 32, 3, 1, 1, A::ReLU, true),
      conv2d("conv2d layer2 s2 32->64", 1, 32, H2, W2, 64, 3, 2, 1, A::ReLU, true),
      conv2d("conv2d layer2 64->64 (1/4)", 1, 64, H4, W4, 64, 3, 1, 1, A::ReLU, true),
      conv2d("conv2d layer4 128->128 d2", 1, 128, H4, W4, 128, 3, 1, 2, A::ReLU, true),
      conv2d("conv2d lastconv 320->128", 1, 320, H4, W4, 128, 3, 1, 1, A::ReLU, true),
      conv2d("conv2d lastconv 1x1 128->32", 1, 128, H4, W4, 32, 1, 1, 1, A::None, true),
      // Context layer 0 as the network splits it: the reference features' part once, the
      // cost slices' part (1 channel, planar) per label, adding the first before its activation.
      conv2d("conv2d context0 ref 32->128", 1, 32, H4, W4, 128, 3, 1, 1, A::None, true),
      conv2d("conv2d context0 label 1->128", batch, 1, H4, W4, 128, 3, 1, 1, A::LeakyReLU, true, true),
      conv2d("conv2d context1 128->128 d2", batch, 128, H4, W4, 128, 3, 1, 2, A::LeakyReLU, true),
      conv2d("conv2d context1 planar", batch, 128, H4, W4, 128, 3, 1, 2, A::LeakyReLU),
      conv2d("conv2d context2 128->128 d4", batch, 128, H4, W4, 128, 3, 1, 4, A::LeakyReLU, true),
      conv2d("conv2d context3 128->96 d8", batch, 128, H4, W4, 96, 3, 1, 8, A::LeakyReLU, true),
      conv2d("conv2d context4 96->64 d16", batch, 96, H4, W4, 64, 3, 1, 16, A::LeakyReLU, true),
      conv2d("conv2d context5 64->32 d1", batch, 64, H4, W4, 32, 3, 1, 1, A::LeakyReLU, true),
      conv2d("conv2d context6 32->1 d1", batch, 32, H4, W4, 1, 3, 1, 1, A::LeakyReLU, true),
      conv3d("conv3d dres0 64->32", L, 64, H4, W4, 32, true),
      conv3d("conv3d dres 32->32", L, 32, H4, W4, 32, true),
      conv3d("conv3d dres planar", L, 32, H4, W4, 32),
      conv3d("conv3d classify 32->1", L, 32, H4, W4, 1, true),
      {[=, &gpu, &rng](Kernel) { return warp_case(gpu, L, 32, H4, W4, rng); }},
      {[=, &gpu, &rng](Kernel) { return regression_case(gpu, L, H4, W4, 4 * H4, 4 * W4, rng); }},
      {[=, &gpu](Kernel) { return patchmatch_case(gpu, pm_h, pm_w, pm_sources, ops::PatchMatchMode::Score); }},
      {[=, &gpu](Kernel) { return patchmatch_case(gpu, pm_h, pm_w, pm_sources, ops::PatchMatchMode::Update); }},
      {[=, &gpu](Kernel) { return patchmatch_finish_case(gpu, pm_h, pm_w, false); }},
      {[=, &gpu](Kernel) { return patchmatch_finish_case(gpu, pm_h, pm_w, true); }},
  };
}

// Each case in the kernel the device gets (net::ConvKernelChoice), and with --variants each
// conv in every other candidate of its row of the kernel table, named by kernel.
std::vector<std::pair<const Maker*, Kernel>> op_cases(const std::vector<Maker>& makers,
                                                      const net::ConvKernelChoice& choice, bool variants) {
  std::vector<std::pair<const Maker*, Kernel>> cases;
  for (const auto& m : makers) {
    cases.push_back({&m, Kernel{}});
    if (variants && m.problem)
      for (const ops::ConvKernel& kernel : ops::conv_candidates(*m.problem, choice.device()))
        if (!(kernel == choice.kernel(*m.problem))) cases.push_back({&m, kernel});
  }
  return cases;
}

struct OpTiming {
  double first_ms = 0, error = 0, cpu_ms = 0;
  std::vector<double> seconds;  // device time of each repetition
};

// Checks the case first (that submission also JIT-compiles its pipeline), then times
// `repeats` runs of it in one submission. std::nullopt, with the failure printed, when
// the check fails: the case is not timed.
std::optional<OpTiming> check_and_time(GpuContext& gpu, OpCase& c, int repeats) {
  OpTiming timing;
  vk::CommandRecorder recorder(gpu.device());
  ops::ConvWork work;
  ops::OpContext ctx{gpu.device(), gpu.pipelines(), recorder, &work};
  auto first_start = std::chrono::steady_clock::now();
  recorder.begin();
  c.record(ctx);
  recorder.submit_and_wait();
  ctx.work = nullptr;
  if (work.algorithm_macs > 0) c.algorithm_flop = 2 * work.algorithm_macs;  // a conv counts its own
  timing.first_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - first_start).count();
  timing.error = c.error(c.result(), c.expected);
  if (!(timing.error <= c.tolerance)) {
    std::fprintf(stderr, "vkdps-bench: %s failed its check (max relative error %.3g, bound %.3g); not timing it\n",
                 c.name.c_str(), timing.error, c.tolerance);
    return std::nullopt;
  }
  vk::TimestampQueryPool pool(gpu.device(), repeats + 1);
  recorder.begin();
  recorder.reset_queries(pool.handle(), 0, repeats + 1);
  recorder.write_timestamp(pool.handle(), 0);
  for (int r = 0; r < repeats; ++r) {
    c.record(ctx);
    recorder.write_timestamp(pool.handle(), r + 1);
  }
  const double cpu_start = process_cpu_seconds();
  recorder.submit_and_wait();
  timing.cpu_ms = (process_cpu_seconds() - cpu_start) * 1e3 / repeats;
  auto t = pool.read_seconds(repeats + 1);
  for (int r = 0; r < repeats; ++r) timing.seconds.push_back(t[r + 1] - t[r]);
  return timing;
}

// Prints the case's row of the table and returns its row of the report.
json report_op_case(const OpCase& c, const OpTiming& timing, double mul_add_ceiling) {
  const std::vector<double>& times = timing.seconds;
  double med = median(times), best = *std::min_element(times.begin(), times.end());
  double gflops = c.flop / med * 1e-9, gbps = c.bytes / med * 1e-9;
  // The rate of the arithmetic the kernel does, as a share of the mul+add ceiling.
  const double ceiling_share = c.algorithm_flop / med * 1e-9 / mul_add_ceiling;
  std::printf("%-32s %-34s %10.2f %10.2f %9.1f %7s %8.1f %9.2g %10.1f %9.1f\n", c.name.c_str(), c.shape.c_str(),
              med * 1e3, best * 1e3, gflops,
              c.algorithm_flop > 0 ? std::to_string(static_cast<int>(std::lround(100 * ceiling_share))).c_str() : "",
              gbps, timing.error, timing.first_ms, timing.cpu_ms);
  std::fflush(stdout);
  return {{"op", c.name},
          {"shape", c.shape},
          {"median_ms", med * 1e3},
          {"min_ms", best * 1e3},
          {"gflop", c.flop * 1e-9},
          {"gflops", gflops},
          {"algorithm_gflop", c.algorithm_flop * 1e-9},
          {"ceiling_share", ceiling_share},
          {"gbps", gbps},
          {"max_rel_error", timing.error},
          {"first_run_ms", timing.first_ms},
          {"cpu_ms", timing.cpu_ms}};
}

// The op table, each row also in report["ops"]; false when a case failed its check.
bool run_op_cases(GpuContext& gpu, const BenchOptions& o, double mul_add_ceiling, json& report) {
  std::mt19937 rng(1);
  const std::vector<Maker> makers = op_makers(gpu, rng, o.tiny, o.labels);
  const net::ConvKernelChoice choice(gpu.device());
  std::printf("\n%-32s %-34s %10s %10s %9s %7s %8s %9s %10s %9s\n", "op", "shape", "median ms", "min ms", "GFLOP/s",
              "ceil %", "GB/s", "max err", "first ms", "cpu ms");
  json op_rows = json::array();
  for (const auto& [maker, kernel] : op_cases(makers, choice, o.variants)) {
    OpCase c = maker->make(kernel);
    if (maker->problem) c.name += " [" + ops::kernel_name(kernel.value_or(choice.kernel(*maker->problem))) + "]";
    if (!o.filter.empty() && c.name.find(o.filter) == std::string::npos) continue;
    const std::optional<OpTiming> timing = check_and_time(gpu, c, o.repeats);
    if (!timing) return false;
    op_rows.push_back(report_op_case(c, *timing, mul_add_ceiling));
  }
  report["ops"] = op_rows;
  return true;
}

// ---------------------------------------------------------------- end-to-end configurations

// The weights file, or random weights of DPSNet's shapes: the timing does not depend on their values.
std::unique_ptr<WeightsFile> bench_weights(const std::string& path) {
  if (!path.empty()) return std::make_unique<WeightsFile>(WeightsFile::load(path));
  std::vector<WeightTensor> tensors;
  std::mt19937 rng(3);
  for (const auto& [name, shape] : net::dpsnet_weight_schema()) {
    size_t n = 1;
    for (auto d : shape) n *= static_cast<size_t>(d);
    tensors.push_back({name, shape, random_values(n, rng, -0.05f, 0.05f)});
  }
  return std::make_unique<WeightsFile>(WeightsFile::parse(WeightsFile::serialize({}, tensors, false), "random"));
}

// The estimators the configurations run, and the weights DPSNet's reference forward uses.
struct Estimators {
  const WeightsFile& weights;
  net::DpsnetVulkan& dpsnet;
  net::ClassicStereo& classic;
};

// A configuration's forwards: the wall-clock seconds of each (the first is the cold run), the
// cold run's depth, and the last DPSNet run's outputs (its stage times; empty for the classic).
struct ForwardRuns {
  std::vector<double> seconds;
  std::vector<float> cold_depth;
  net::DpsnetOutputs last;
  size_t peak = 0;
};

ForwardRuns run_forwards(const Config& c, const net::DpsnetInput& input, const Estimators& estimators, int runs) {
  ForwardRuns out;
  for (int r = 0; r < runs; ++r) {
    auto start = std::chrono::steady_clock::now();
    if (c.method == Method::Dpsnet) {
      net::DpsnetOptions o;
      o.stage_timings = true;
      out.last = estimators.dpsnet.run(input, o);
      out.peak = out.last.peak_device_bytes;
      if (r == 0) out.cold_depth = out.last.depth;
    } else {
      auto classic = estimators.classic.run(input);
      out.peak = classic.peak_device_bytes;
      if (r == 0) out.cold_depth = std::move(classic.depth);
    }
    out.seconds.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
  }
  return out;
}

// The cold run's depth against the CPU reference network's, and how long the reference took.
struct ReferenceCheck {
  reference::RelativeDepthError error;
  double cpu_seconds = 0;
};

ReferenceCheck check_against_reference(const Config& c, const net::DpsnetInput& input, const WeightsFile& weights,
                                       const std::vector<float>& cold_depth) {
  const auto cpu_start = std::chrono::steady_clock::now();
  const auto want =
      c.method == Method::Dpsnet ? reference::dpsnet_forward(weights, input).depth : reference::classic_forward(input);
  const auto error = reference::relative_depth_error(cold_depth, want);
  const double cpu_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - cpu_start).count();
  return {error, cpu_s};
}

// The per-stage breakdown: the table's text and the report's two objects.
struct StageReport {
  std::string text;
  json seconds = json::object(), work = json::object();
};

StageReport stage_report(const Config& c, const net::DpsnetOutputs& last, double mul_add_ceiling) {
  StageReport out;
  for (const auto& s : last.stage_seconds) {
    char text[96];
    // A conv stage's rate: direct-convolution GFLOP/s, and its kernels' arithmetic
    // as a share of the mul+add ceiling.
    const double share = 2 * s.work.algorithm_macs / s.seconds * 1e-9 / mul_add_ceiling;
    if (s.work.direct_macs > 0)
      std::snprintf(text, sizeof(text), "%s %.2f (%.0f GFLOP/s, %.0f%% ceil), ", s.stage.c_str(), s.seconds,
                    2 * s.work.direct_macs / s.seconds * 1e-9, 100 * share);
    else
      std::snprintf(text, sizeof(text), "%s %.2f, ", s.stage.c_str(), s.seconds);
    out.text += text;
    out.seconds[s.stage] = s.seconds;
    if (s.work.direct_macs > 0)
      out.work[s.stage] = {{"seconds", s.seconds},
                           {"direct_gflop", 2 * s.work.direct_macs * 1e-9},
                           {"algorithm_gflop", 2 * s.work.algorithm_macs * 1e-9},
                           {"ceiling_share", share}};
  }
  if (c.method == Method::Dpsnet) {
    char text[48];
    std::snprintf(text, sizeof(text), "transfers %.3f", last.transfer_seconds);
    out.text += text;
    out.seconds["transfers"] = last.transfer_seconds;
  }
  return out;
}

std::string config_label(const Config& c) {
  return std::string(method_name(c.method)) + " " + std::to_string(c.width) + "x" + std::to_string(c.height) + " " +
         std::to_string(c.views) + " views";
}

// Prints the configuration's row of the table and returns its row of the report.
json report_config(const Config& c, int labels, const ForwardRuns& runs, const ReferenceCheck& check,
                   const StageReport& stages, double pipeline_seconds) {
  const std::vector<double>& times = runs.seconds;
  std::vector<double> warm(times.begin() + 1, times.end());
  const std::string label = config_label(c);
  std::printf("%-28s %9.2f %9.2f %9.2f %10.0f  %s%svs CPU reference (%.0f s): depth median %.2g, max %.2g\n",
              label.c_str(), times[0], median(warm), *std::min_element(warm.begin(), warm.end()), runs.peak / 1048576.0,
              stages.text.c_str(), stages.text.empty() ? "" : "; ", check.cpu_seconds, check.error.median,
              check.error.max);
  std::fflush(stdout);
  return {{"config", label},
          {"method", method_name(c.method)},
          {"width", c.width},
          {"height", c.height},
          {"views", c.views},
          {"labels", labels},
          {"cold_s", times[0]},
          {"median_s", median(warm)},
          {"min_s", *std::min_element(warm.begin(), warm.end())},
          {"runs_s", times},
          {"pipeline_creation_s", pipeline_seconds},
          {"first_run_overhead_s", times[0] - median(warm)},
          {"peak_device_mib", runs.peak / 1048576.0},
          {"depth_median_rel_error_vs_cpu", check.error.median},
          {"depth_max_rel_error_vs_cpu", check.error.max},
          {"stages_s", stages.seconds},
          {"stage_work", stages.work}};
}

// The end-to-end table, each row also in report["end_to_end"]; false when a configuration's
// depth differs from the CPU reference's (checked before any of its times is printed).
bool run_end_to_end(GpuContext& gpu, const BenchOptions& o, double mul_add_ceiling, json& report) {
  const auto configs = parse_configs(o.tiny ? "128x128x2,classic:128x128x2" : o.e2e);
  const int e2e_labels = o.tiny ? 4 : o.labels;
  const std::unique_ptr<WeightsFile> weights = bench_weights(o.weights_path);
  net::DeviceWeights device_weights(gpu, *weights);
  net::DpsnetVulkan dpsnet(gpu, device_weights);
  net::ClassicStereo classic(gpu);
  const Estimators estimators{*weights, dpsnet, classic};
  std::printf("\n%-28s %9s %9s %9s %10s  %s\n", "end to end", "cold s", "median s", "min s", "peak MiB",
              "device seconds per stage (steady state)");
  json rows = json::array();
  for (const auto& c : configs) {
    auto scene = make_input(c.width, c.height, c.views, e2e_labels, o.scene_dir);
    const double pipelines_before = gpu.pipelines().creation_seconds();
    const ForwardRuns runs = run_forwards(c, scene.input, estimators, o.e2e_runs);
    const ReferenceCheck check = check_against_reference(c, scene.input, *weights, runs.cold_depth);
    if (!(check.error.median <= 1e-4)) {
      std::fprintf(stderr,
                   "vkdps-bench: %s: the depth differs from the CPU reference (median relative error %.3g, max "
                   "%.3g; the bound is 1e-4); no time is reported\n",
                   config_label(c).c_str(), check.error.median, check.error.max);
      return false;
    }
    if (!o.depth_out.empty())
      write_npy_f32(o.depth_out, {static_cast<size_t>(c.height), static_cast<size_t>(c.width)}, runs.cold_depth.data());
    const StageReport stages = stage_report(c, runs.last, mul_add_ceiling);
    rows.push_back(
        report_config(c, e2e_labels, runs, check, stages, gpu.pipelines().creation_seconds() - pipelines_before));
  }
  report["end_to_end"] = rows;
  return true;
}

// ---------------------------------------------------------------- the benchmark

GpuContextOptions context_options(const std::string& device) {
  GpuContextOptions options;
  options.device = device;
  const char* validation = std::getenv("VKDPS_VALIDATION");
  options.validation = validation && std::string(validation) == "1";
  return options;
}

// The exit code: 1 when a check failed or the validation layer reported anything.
int run_benchmark(const BenchOptions& o) {
  GpuContext gpu(context_options(o.device));
  const auto& info = gpu.device().info();
  const char* threads = std::getenv("LP_NUM_THREADS");
  json report = {{"device", info.name},  {"driver", info.driver}, {"LP_NUM_THREADS", threads ? threads : ""},
                 {"repeats", o.repeats}, {"labels", o.labels},    {"tiny", o.tiny}};
  std::printf("device: %s (%s), LP_NUM_THREADS=%s\n", info.name.c_str(), info.driver.c_str(),
              threads ? threads : "unset");
  const double mul_add_ceiling = report_ceilings(gpu, report);
  if (!o.no_ops && !run_op_cases(gpu, o, mul_add_ceiling, report)) return 1;
  if (!o.no_e2e && !run_end_to_end(gpu, o, mul_add_ceiling, report)) return 1;
  if (gpu.validation_message_count() > 0) {
    std::fprintf(stderr, "vkdps-bench: the validation layer reported %zu message(s)\n", gpu.validation_message_count());
    return 1;
  }
  if (!o.json_path.empty()) {
    std::ofstream(o.json_path) << report.dump(1) << "\n";
    std::printf("\nwrote %s\n", o.json_path.c_str());
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"vkdps-bench: per-op and end-to-end timings"};
  BenchOptions options;
  add_options(app, options);
  CLI11_PARSE(app, argc, argv);
  try {
    return run_benchmark(options);
  } catch (const Error& e) {
    std::fprintf(stderr, "vkdps-bench: %s\n", e.what());
    return e.code() == ErrorCode::InvalidArgument || e.code() == ErrorCode::InvalidInput ? 2 : 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "vkdps-bench: %s\n", e.what());
    return 1;
  }
}
