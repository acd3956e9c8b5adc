#include "net/dpsnet_vulkan.hpp"

#include <algorithm>
#include <chrono>
#include <list>

#include "ops/conv2d.hpp"
#include "ops/conv3d.hpp"
#include "ops/image_input.hpp"
#include "ops/plane_sweep.hpp"
#include "ops/pooling.hpp"
#include "vk/timestamp_query_pool.hpp"
#include "vkdps/error.hpp"

namespace vkdps::net {
namespace {

using ops::DeviceSpan;

constexpr int kF = Architecture::kFeatureChannels;
// Channels of the split convs' reference parts: dres0's three 32-channel maps
// and context layer 0's 128 channels (see SplitConv).
constexpr int kDres0ReferenceMaps = 3;
constexpr size_t kReferenceMaps = kDres0ReferenceMaps * kF + 128;

// One device buffer per planned tensor; the planner below decides which
// tensors share a buffer because their lifetimes do not overlap.
struct Slab {
  vk::Buffer buffer;
  size_t count = 0;
  DeviceSpan span() const { return {buffer.handle(), 0, count}; }
};

Slab make_slab(GpuContext& gpu, size_t count) { return {gpu.create_buffer(count * 4), count}; }

class Recorder {
 public:
  Recorder(GpuContext& gpu, const DeviceWeights& weights, vk::CommandRecorder& recorder)
      : ctx_{gpu.device(), gpu.pipelines(), recorder}, weights_(weights) {}

  // conv2d with the spec's own stride/dilation/padding, on `batch` items.
  void conv2d(const ConvSpec& spec, DeviceSpan in, int h, int w, DeviceSpan out, const DeviceSpan* residual = nullptr,
              int batch = 1, size_t in_stride = 0, size_t out_stride = 0, size_t res_stride = 0) {
    ops::Conv2dShape shape{spec.in,       spec.out,     spec.kernel,     spec.stride,
                           spec.dilation, spec.padding, spec.activation, residual != nullptr};
    ops::Conv2dArgs args;
    args.input = in;
    args.output = out;
    if (residual) args.residual = *residual;
    args.batch = batch;
    args.in_h = h;
    args.in_w = w;
    args.in_batch_stride = in_stride;
    args.out_batch_stride = out_stride;
    args.res_batch_stride = res_stride;
    ops::record_conv2d(ctx_, shape, weights_.conv(spec), args);
  }

  void conv3d(const ConvSpec& spec, DeviceSpan in, int depth, int h, int w, DeviceSpan out,
              const DeviceSpan* residual = nullptr, const ops::ConvWeights* override_weights = nullptr,
              ops::ChannelLayout in_layout = ops::ChannelLayout::Planar,
              ops::ChannelLayout out_layout = ops::ChannelLayout::Planar) {
    ops::Conv3dArgs args;
    args.input = in;
    args.output = out;
    args.input_layout = in_layout;
    args.output_layout = out_layout;
    if (residual) args.residual = *residual;
    args.depth = depth;
    args.h = h;
    args.w = w;
    ops::record_conv3d(ctx_, {spec.in, spec.out, spec.activation, residual != nullptr},
                       override_weights ? *override_weights : weights_.conv(spec), args);
  }

  // The reference-feature part of a split conv (see SplitConv): one 2D conv of the
  // reference features, with `maps` x spec.out output channels in `layout` (the
  // per-label part's output layout).
  void split_reference(const ConvSpec& spec, int maps, DeviceSpan ref_features, int h, int w, DeviceSpan out,
                       ops::ChannelLayout layout) {
    ops::Conv2dShape shape{kF, maps * spec.out, 3, 1, 1, 1, Activation::None, false};
    ops::Conv2dArgs args;
    args.input = ref_features;
    args.output = out;
    args.in_h = h;
    args.in_w = w;
    args.output_layout = layout;
    ops::record_conv2d(ctx_, shape, weights_.split(spec).reference, args);
  }

  // context[0]'s per-label part: the cost slices (1 channel each, `batch` of them)
  // convolved and added to the shared reference part before the LeakyReLU.
  void context0_per_label(const ConvSpec& spec, DeviceSpan slices, int batch, int h, int w, DeviceSpan reference,
                          DeviceSpan out) {
    ops::Conv2dShape shape{spec.in - kF, spec.out,        spec.kernel, spec.stride, spec.dilation,
                           spec.padding, spec.activation, true,        true};
    ops::Conv2dArgs args;
    args.input = slices;
    args.output = out;
    args.residual = reference;
    args.residual_shared = true;
    args.batch = batch;
    args.in_h = h;
    args.in_w = w;
    args.output_layout = ops::ChannelLayout::Packed4;
    ops::record_conv2d(ctx_, shape, weights_.split(spec).per_label, args);
  }

  // A context layer on `batch` labels with LeakyReLU, in and out in the given layouts.
  void context_layer(const ConvSpec& spec, DeviceSpan in, int batch, int h, int w, DeviceSpan out,
                     ops::ChannelLayout in_layout, ops::ChannelLayout out_layout) {
    ops::Conv2dShape shape{spec.in,       spec.out,     spec.kernel,     spec.stride,
                           spec.dilation, spec.padding, spec.activation, false};
    ops::Conv2dArgs args;
    args.input = in;
    args.output = out;
    args.batch = batch;
    args.in_h = h;
    args.in_w = w;
    args.input_layout = in_layout;
    args.output_layout = out_layout;
    ops::record_conv2d(ctx_, shape, weights_.conv(spec), args);
  }

  // dres0[0]'s per-label part: the warped source features (32 channels) convolved
  // and added to the reference part's three maps before the ReLU, written packed.
  void dres0_per_label(const ConvSpec& spec, DeviceSpan warped, int depth, int h, int w, DeviceSpan reference_maps,
                       DeviceSpan out) {
    ops::Conv3dArgs args;
    args.input = warped;
    args.output = out;
    args.residual = reference_maps;
    args.depth = depth;
    args.h = h;
    args.w = w;
    args.output_layout = ops::ChannelLayout::Packed4;
    ops::record_conv3d(ctx_, {spec.in - kF, spec.out, spec.activation, true, true}, weights_.split(spec).per_label,
                       args);
  }

  ops::OpContext& ctx() { return ctx_; }

 private:
  ops::OpContext ctx_;
  const DeviceWeights& weights_;
};

// Element counts of the forward's buffers, derived from the input size alone,
// so the need can be checked against the device before anything is allocated.
struct MemoryPlan {
  int context_chunk = 1;
  size_t scratch = 0, volume = 0, pingpong = 0;
  size_t total_bytes = 0;
};

MemoryPlan plan_memory(const vk::Device& device, int H, int W, int L, int views, bool initial_depth) {
  const size_t plane2 = static_cast<size_t>(half_size(H)) * half_size(W);
  const size_t plane4 = static_cast<size_t>(feature_size(H)) * feature_size(W);
  const size_t image_plane = static_cast<size_t>(H) * W;
  const size_t limit = ops::max_binding_elements(device);
  MemoryPlan p;
  p.context_chunk =
      static_cast<int>(std::clamp<size_t>(static_cast<size_t>(L / 4), 1, std::max<size_t>(1, limit / (128 * plane4))));
  p.scratch = std::max(kF * plane2, 128 * plane4);
  p.volume = kF * L * plane4;
  p.pingpong = std::max(kF * L * plane4, 128 * p.context_chunk * plane4);
  const size_t floats = image_plane * (views + 1) * 4 + kF * plane4 * (views + 1) + 4 * p.scratch + 320 * plane4 +
                        160 * (plane4 / 16) + p.volume + 2 * p.pingpong + 2 * L * plane4 + kReferenceMaps * plane4 +
                        image_plane * (initial_depth ? 3 : 2);  // depth(s) and confidence
  p.total_bytes = floats * 4;
  return p;
}

uint64_t device_local_heap_bytes(const vk::Device& device) {
  uint64_t largest = 0;
  const auto& m = device.memory_properties();
  for (uint32_t h = 0; h < m.memoryHeapCount; ++h)
    if (m.memoryHeaps[h].flags & VK_MEMORY_HEAP_DEVICE_LOCAL_BIT)
      largest = std::max<uint64_t>(largest, m.memoryHeaps[h].size);
  return largest;
}

// Refuses, before allocating, a forward whose buffers cannot fit the device's
// heap next to what is already allocated, and says what would fit.
void check_fits(GpuContext& gpu, const MemoryPlan& plan, int H, int W, int L, int views, bool initial_depth) {
  const uint64_t heap = device_local_heap_bytes(gpu.device());
  const uint64_t in_use = gpu.allocator().allocated_bytes();
  if (heap == 0 || plan.total_bytes + in_use <= heap) return;
  auto mib = [](uint64_t b) { return std::to_string(b >> 20) + " MiB"; };
  int labels = L;
  while (labels >= 2 && plan_memory(gpu.device(), H, W, labels, views, initial_depth).total_bytes + in_use > heap)
    --labels;
  double scale = 1.0;
  while (scale > 0.05 &&
         plan_memory(gpu.device(), static_cast<int>(H * scale), static_cast<int>(W * scale), L, views, initial_depth)
                     .total_bytes +
                 in_use >
             heap)
    scale *= 0.95;
  throw Error(ErrorCode::LimitExceeded,
              "a " + std::to_string(W) + "x" + std::to_string(H) + " forward with " + std::to_string(L) +
                  " labels and " + std::to_string(views) + " source view(s) needs " + mib(plan.total_bytes) +
                  " of device memory; the " + "device's heap is " + mib(heap) + " with " + mib(in_use) + " in use. " +
                  (labels > 2 ? "At this size at most " + std::to_string(labels) + " labels fit"
                              : std::string("No label count fits at this size")) +
                  "; with " + std::to_string(L) + " labels about " + std::to_string(static_cast<int>(W * scale)) + "x" +
                  std::to_string(static_cast<int>(H * scale)) + " does");
}

}  // namespace

// Every buffer of one forward, alive until the next one is recorded (the
// application may still be executing a command buffer that reads them).
struct DpsnetVulkan::Workspace {
  DpsnetOptions options;
  int H = 0, W = 0, h4 = 0, w4 = 0, labels = 0;
  Slab pixels, images, features, scratch[4], concat, pooled, branch, reference_maps, volume, ping, pong, cost, refined,
      depth, confidence, mean;
  std::unique_ptr<vk::TimestampQueryPool> timestamps;
  std::vector<std::string> marks;
  double transfer_seconds = 0;
  int features_reused = 0;
  std::chrono::steady_clock::time_point start;
};

// Features of images given with a nonzero ViewInput::feature_key, kept across
// forwards: one device buffer per image, most recently used first. An entry
// made by a forward is complete (usable by later ones) once that forward has
// been collected; entries of a forward that failed or was never collected
// are dropped by the next record().
struct DpsnetVulkan::FeatureCache {
  struct Entry {
    uint64_t key = 0;
    int H = 0, W = 0;
    vk::Buffer buffer;
    uint64_t forward = 0;  // the forward that last used it
    bool complete = false;
  };
  std::list<Entry> entries;
  uint64_t forward = 0;

  Entry* find(uint64_t key, int H, int W) {
    for (auto it = entries.begin(); it != entries.end(); ++it)
      if (it->key == key && it->H == H && it->W == W) {
        entries.splice(entries.begin(), entries, it);
        return &entries.front();
      }
    return nullptr;
  }
  void drop_incomplete() {
    entries.remove_if([](const Entry& e) { return !e.complete; });
  }
  // Least recently used first, never one the current forward uses.
  void trim() {
    while (entries.size() > kFeatureCacheImages && entries.back().forward != forward) entries.pop_back();
  }
};

DpsnetVulkan::DpsnetVulkan(GpuContext& gpu, const DeviceWeights& weights)
    : gpu_(gpu), weights_(weights), feature_cache_(std::make_unique<FeatureCache>()) {}
DpsnetVulkan::~DpsnetVulkan() = default;

DpsnetOutputs DpsnetVulkan::run(const DpsnetInput& input, const DpsnetOptions& options) {
  if (!recorder_) recorder_ = std::make_unique<vk::CommandRecorder>(gpu_.device());
  recorder_->begin();
  record(input, options, *recorder_, nullptr);
  recorder_->submit_and_wait();
  return collect();
}

void DpsnetVulkan::record(const DpsnetInput& input, const DpsnetOptions& options, vk::CommandRecorder& command,
                          const DepthTarget* target) {
  try {
    record_into_workspace(input, options, command, target);
  } catch (...) {
    workspace_.reset();  // a failed forward keeps no device memory
    feature_cache_->drop_incomplete();
    throw;
  }
}

void DpsnetVulkan::record_into_workspace(const DpsnetInput& input, const DpsnetOptions& options,
                                         vk::CommandRecorder& command, const DepthTarget* target) {
  validate_input(input);
  workspace_.reset();  // the previous forward's buffers: the caller has waited for it
  feature_cache_->drop_incomplete();
  ++feature_cache_->forward;
  workspace_ = std::make_unique<Workspace>();
  Workspace& ws = *workspace_;
  ws.options = options;
  ws.start = std::chrono::steady_clock::now();
  auto progress = [&](const char* stage) {
    if (options.progress)
      options.progress(stage, std::chrono::duration<double>(std::chrono::steady_clock::now() - ws.start).count());
  };
  const auto& arch = dpsnet_architecture();
  const int H = input.reference.height, W = input.reference.width;
  const int h2 = half_size(H), w2 = half_size(W);
  const int h4 = feature_size(H), w4 = feature_size(W);
  const int L = input.labels;
  const int views = static_cast<int>(input.sources.size());
  const size_t plane4 = static_cast<size_t>(h4) * w4;
  const size_t image_plane = static_cast<size_t>(H) * W;
  ws.H = H;
  ws.W = W;
  ws.h4 = h4;
  ws.w4 = w4;
  ws.labels = L;
  gpu_.allocator().reset_peak();

  // ---- memory plan -------------------------------------------------------
  // Feature extraction: four scratch maps (block input, block temp, block
  // output, downsample) sized for the larger of 32 ch at 1/2 and 128 ch at 1/4,
  // the 320-channel lastconv concatenation, and the pyramid branches.
  // The reference features' contributions to dres0's first conv and to context
  // layer 0 do not depend on the label: `reference_maps` holds them, computed
  // once per forward (see SplitConv). So the cost volume is only the warped
  // source features, 32 channels: `volume` holds it, then (dead after dres0's
  // first conv) serves as the 32-channel temporary of every block; `ping`/`pong`
  // alternate as the running 32-channel volume. The context network reads the
  // cost slices in place and keeps its 128-channel activations in `ping`/`pong`,
  // a chunk of labels at a time.
  const MemoryPlan plan = plan_memory(gpu_.device(), H, W, L, views, options.initial_depth);
  check_fits(gpu_, plan, H, W, L, views, options.initial_depth);
  const int context_chunk = plan.context_chunk;
  const size_t scratch_count = plan.scratch, volume_count = plan.volume, pingpong_count = plan.pingpong;

  // Images arrive as RGBA8 words (one per pixel), from the host or the application's VkImage/VkBuffer.
  ws.pixels = make_slab(gpu_, image_plane * (views + 1));
  ws.images = make_slab(gpu_, 3 * image_plane * (views + 1));
  ws.features = make_slab(gpu_, kF * plane4 * (views + 1));
  for (auto& s : ws.scratch) s = make_slab(gpu_, scratch_count);
  ws.concat = make_slab(gpu_, 320 * plane4);
  ws.pooled = make_slab(gpu_, 128 * (plane4 / 16));
  ws.branch = make_slab(gpu_, kF * (plane4 / 16));
  ws.reference_maps = make_slab(gpu_, kReferenceMaps * plane4);
  ws.volume = make_slab(gpu_, volume_count);
  ws.ping = make_slab(gpu_, pingpong_count);
  ws.pong = make_slab(gpu_, pingpong_count);
  ws.cost = make_slab(gpu_, L * plane4);
  ws.refined = make_slab(gpu_, L * plane4);
  ws.depth = make_slab(gpu_, image_plane * (options.initial_depth ? 2 : 1));
  ws.confidence = make_slab(gpu_, image_plane);
  Slab* scratch = ws.scratch;
  const Slab &images = ws.images, &features = ws.features, &concat = ws.concat, &pooled = ws.pooled,
             &branch = ws.branch, &reference_maps = ws.reference_maps, &volume = ws.volume, &ping = ws.ping,
             &pong = ws.pong, &cost = ws.cost, &refined = ws.refined, &depth = ws.depth;

  // classify's last conv with its output scaled by 1/N: accumulating it into
  // `cost` view by view yields the mean over source views with no extra pass.
  const auto& classify_w = weights_.conv(arch.classify2);
  std::vector<float> mean_epilogue(ops::kOutChannelBlock * 2, 0.0f);
  mean_epilogue[0] = 1.0f / views;
  ws.mean = make_slab(gpu_, mean_epilogue.size());
  gpu_.upload(ws.mean.buffer, mean_epilogue.data(), mean_epilogue.size() * 4);
  const ops::ConvWeights classify_mean{classify_w.weights, ws.mean.span(), classify_w.layout};

  Recorder rec(gpu_, weights_, command);
  // Stage boundaries: a timestamp after each stage; stage i spans marks i-1..i.
  const uint32_t max_marks = 4 + 2 * views;
  if (options.stage_timings) {
    ws.timestamps = std::make_unique<vk::TimestampQueryPool>(gpu_.device(), max_marks + 1);
    command.reset_queries(ws.timestamps->handle(), 0, max_marks + 1);
    command.write_timestamp(ws.timestamps->handle(), 0);
  }
  auto mark = [&](const char* stage) {
    if (!ws.timestamps) return;
    ws.marks.push_back(stage);
    command.write_timestamp(ws.timestamps->handle(), static_cast<uint32_t>(ws.marks.size()));
  };

  // ---- the feature cache: which views' features are copied from it (and need
  // no pixels), which are computed and copied into it --------------------------
  FeatureCache& cache = *feature_cache_;
  std::vector<FeatureCache::Entry*> cached(views + 1, nullptr), fill(views + 1, nullptr);
  for (int v = 0; v <= views; ++v) {
    const ViewInput& view = v == 0 ? input.reference : input.sources[v - 1];
    if (view.feature_key == 0) continue;
    FeatureCache::Entry* entry = cache.find(view.feature_key, H, W);
    if (entry && (entry->complete || entry->forward == cache.forward)) {
      // Complete, or filled earlier in this forward (the same image twice).
      if (entry->complete) command.written_before(entry->buffer.handle());
      cached[v] = entry;
    } else {
      cache.entries.push_front({view.feature_key, H, W, gpu_.create_buffer(kF * plane4 * 4), cache.forward, false});
      fill[v] = &cache.entries.front();
    }
    (cached[v] ? cached[v] : fill[v])->forward = cache.forward;
  }
  cache.trim();

  // ---- inputs: RGBA8 pixels -> normalised planar RGB -----------------------
  const auto upload_start = std::chrono::steady_clock::now();
  for (int v = 0; v <= views; ++v) {
    if (cached[v]) continue;  // its features come from the cache
    const ViewInput& view = v == 0 ? input.reference : input.sources[v - 1];
    const VkDeviceSize offset = v * image_plane * 4;
    if (view.rgb) {
      auto words = ops::pack_rgba8(view.rgb, image_plane);
      gpu_.upload(ws.pixels.buffer, words.data(), words.size() * 4, offset);
    } else if (view.rgb_f32) {
      // Float pixels skip the RGBA8 unpack: normalised here with the same operations.
      auto chw = normalize_image(view);
      gpu_.upload(ws.images.buffer, chw.data(), chw.size() * 4, v * 3 * image_plane * 4);
    } else if (view.image != VK_NULL_HANDLE) {
      command.copy_image_to_buffer(view.image, view.image_layout, W, H, ws.pixels.buffer.handle(), offset);
    } else {
      command.copy(view.buffer, view.buffer_offset, ws.pixels.buffer.handle(), offset, image_plane * 4);
    }
  }
  ws.transfer_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - upload_start).count();
  for (int v = 0; v <= views; ++v) {
    const ViewInput& view = v == 0 ? input.reference : input.sources[v - 1];
    if (view.rgb_f32 || cached[v]) continue;  // normalised on the host above, or not needed
    ops::record_unpack_rgba8(rec.ctx(), ws.pixels.span().sub(v * image_plane, image_plane),
                             images.span().sub(v * 3 * image_plane, 3 * image_plane), image_plane);
  }
  progress("upload");

  // ---- feature extraction, the same weights for every image ---------------
  auto run_layer = [&](const std::vector<BlockSpec>& blocks, int& cur, int& h, int& w, DeviceSpan final_out) {
    for (size_t b = 0; b < blocks.size(); ++b) {
      const auto& block = blocks[b];
      const int in_h = h, in_w = w;
      h = ops::conv_output_size(in_h, 3, block.conv1.stride, block.conv1.dilation, block.conv1.padding);
      w = ops::conv_output_size(in_w, 3, block.conv1.stride, block.conv1.dilation, block.conv1.padding);
      int tmp = (cur + 1) % 4, out = (cur + 2) % 4, ds = (cur + 3) % 4;
      DeviceSpan shortcut = scratch[cur].span();
      if (block.downsample) {
        rec.conv2d(*block.downsample, scratch[cur].span(), in_h, in_w, scratch[ds].span());
        shortcut = scratch[ds].span();
      }
      rec.conv2d(block.conv1, scratch[cur].span(), in_h, in_w, scratch[tmp].span());
      DeviceSpan target = b + 1 == blocks.size() && final_out.buffer ? final_out : scratch[out].span();
      rec.conv2d(block.conv2, scratch[tmp].span(), h, w, target, &shortcut);
      cur = out;
    }
  };
  for (int v = 0; v <= views; ++v) {
    const VkDeviceSize slot_bytes = kF * plane4 * 4;
    if (cached[v]) {
      command.copy(cached[v]->buffer.handle(), 0, features.buffer.handle(), v * slot_bytes, slot_bytes);
      ++ws.features_reused;
      continue;
    }
    DeviceSpan image = images.span().sub(v * 3 * image_plane, 3 * image_plane);
    rec.conv2d(arch.firstconv[0], image, H, W, scratch[0].span());
    rec.conv2d(arch.firstconv[1], scratch[0].span(), h2, w2, scratch[1].span());
    rec.conv2d(arch.firstconv[2], scratch[1].span(), h2, w2, scratch[0].span());
    int cur = 0, h = h2, w = w2;
    run_layer(arch.layer1, cur, h, w, {});
    // layer2's and layer4's outputs are written straight into their slots of the
    // lastconv concatenation [layer2 64 | layer4 128 | branch4 | branch3 | branch2 | branch1].
    DeviceSpan layer2_out = concat.span().sub(0, 64 * plane4);
    DeviceSpan layer4_out = concat.span().sub(64 * plane4, 128 * plane4);
    run_layer(arch.layer2, cur, h, w, layer2_out);
    // layer3 reads layer2's output from the concatenation: copy it into a scratch slot.
    ops::record_copy_strided(rec.ctx(), layer2_out, scratch[cur].span(), 64 * plane4, 1, 0, 0);
    run_layer(arch.layer3, cur, h, w, {});
    run_layer(arch.layer4, cur, h, w, layer4_out);
    for (int b = 0; b < 4; ++b) {
      const auto& br = arch.branches[b];
      const int ph = h4 / br.pool, pw = w4 / br.pool;
      ops::record_avgpool2d(rec.ctx(), layer4_out, pooled.span(), 128, h4, w4, br.pool);
      rec.conv2d(br.conv, pooled.span(), ph, pw, branch.span());
      ops::record_upsample_bilinear(rec.ctx(), branch.span(),
                                    concat.span().sub((192 + kF * (3 - b)) * plane4, kF * plane4), kF, ph, pw, h4, w4);
    }
    rec.conv2d(arch.lastconv0, concat.span(), h4, w4, scratch[0].span());
    rec.conv2d(arch.lastconv2, scratch[0].span(), h4, w4, features.span().sub(v * kF * plane4, kF * plane4));
    if (fill[v]) command.copy(features.buffer.handle(), v * slot_bytes, fill[v]->buffer.handle(), 0, slot_bytes);
  }
  mark("features");

  // ---- the label-independent parts of dres0 and context layer 0 -------------
  const DeviceSpan ref_features = features.span().sub(0, kF * plane4);
  const DeviceSpan dres0_reference = reference_maps.span().sub(0, kDres0ReferenceMaps * kF * plane4);
  const DeviceSpan context_reference = reference_maps.span().sub(kDres0ReferenceMaps * kF * plane4,
                                                                 (kReferenceMaps - kDres0ReferenceMaps * kF) * plane4);
  rec.split_reference(arch.dres0[0], kDres0ReferenceMaps, ref_features, h4, w4, dres0_reference,
                      ops::ChannelLayout::Packed4);
  rec.split_reference(arch.context[0], 1, ref_features, h4, w4, context_reference, ops::ChannelLayout::Packed4);

  // ---- cost volume and 3D network, per source view -------------------------
  const auto K_ref = feature_intrinsics(input.reference.K);
  DeviceSpan cost_span = cost.span();
  for (int j = 0; j < views; ++j) {
    const auto rel = relative_pose(input.reference.pose, input.sources[j].pose);
    ops::PlaneSweepArgs sweep;
    sweep.source = features.span().sub((j + 1) * kF * plane4, kF * plane4);
    sweep.output = volume.span();
    sweep.c_ref = 0;  // the reference half of the volume is in dres0_reference
    sweep.c_src = kF;
    sweep.h = h4;
    sweep.w = w4;
    sweep.labels = L;
    sweep.min_depth = input.min_depth;
    sweep.first_label = 0;
    sweep.label_count = L;
    sweep.geometry = ops::plane_sweep_geometry(K_ref, feature_intrinsics(input.sources[j].K), rel.R, rel.t);
    ops::record_plane_sweep(rec.ctx(), sweep);
    mark("cost volume");

    DeviceSpan tmp = volume.span();
    DeviceSpan c = ping.span(), next = pong.span();
    rec.dres0_per_label(arch.dres0[0], volume.span(), L, h4, w4, dres0_reference, next);
    // The 32-channel volumes between dres0 and classify0 are packed four channels
    // per texel (cheaper input loads, see ops::ChannelLayout); classify0 writes
    // planar for classify's last, direct, conv.
    constexpr auto kPacked = ops::ChannelLayout::Packed4, kPlanar = ops::ChannelLayout::Planar;
    rec.conv3d(arch.dres0[1], next, L, h4, w4, c, nullptr, nullptr, kPacked, kPacked);
    for (const auto& pair : arch.dres) {
      rec.conv3d(pair[0], c, L, h4, w4, tmp, nullptr, nullptr, kPacked, kPacked);
      rec.conv3d(pair[1], tmp, L, h4, w4, next, &c, nullptr, kPacked, kPacked);
      std::swap(c, next);
    }
    rec.conv3d(arch.classify0, c, L, h4, w4, tmp, nullptr, nullptr, kPacked, kPlanar);
    rec.conv3d(arch.classify2, tmp, L, h4, w4, cost_span, j > 0 ? &cost_span : nullptr, &classify_mean);
    mark("3d network");
  }

  // ---- context-aware aggregation, a chunk of labels per batched conv -------
  for (int l0 = 0; l0 < L; l0 += context_chunk) {
    const int n = std::min(context_chunk, L - l0);
    DeviceSpan slices = cost_span.sub(l0 * plane4, n * plane4);
    DeviceSpan a = ping.span(), b = pong.span();
    rec.context0_per_label(arch.context[0], slices, n, h4, w4, context_reference, a);
    // Layers 0-5 keep their activations packed four channels per texel (cheaper
    // input loads, see ops::ChannelLayout); layer 5 writes planar for layer 6's
    // direct kernel.
    for (int i = 1; i < 6; ++i) {
      rec.context_layer(arch.context[i], a, n, h4, w4, b, ops::ChannelLayout::Packed4,
                        i < 5 ? ops::ChannelLayout::Packed4 : ops::ChannelLayout::Planar);
      std::swap(a, b);
    }
    // refined_i = convs(...) + s_i, the last conv's LeakyReLU before the add.
    DeviceSpan out = refined.span().sub(l0 * plane4, n * plane4);
    rec.conv2d(arch.context[6], a, h4, w4, out, &slices, n, 0, plane4, plane4);
  }
  mark("aggregation");

  // ---- depth regression ----------------------------------------------------
  ops::DepthRegressionArgs regression{refined.span(), depth.span().sub(0, image_plane), L, h4, w4, H, W,
                                      input.min_depth};
  regression.confidence = ws.confidence.span();
  ops::record_depth_regression(rec.ctx(), regression);
  if (options.initial_depth) {
    regression.confidence = {};
    regression.cost = cost.span();
    regression.depth = depth.span().sub(image_plane, image_plane);
    ops::record_depth_regression(rec.ctx(), regression);
  }
  mark("regression");
  if (target && target->buffer != VK_NULL_HANDLE)
    command.copy(depth.buffer.handle(), 0, target->buffer, target->buffer_offset, image_plane * 4);
  if (target && target->image != VK_NULL_HANDLE)
    command.copy_buffer_to_image(depth.buffer.handle(), 0, target->image, target->image_layout, W, H);
  progress("recorded");
}

DpsnetOutputs DpsnetVulkan::collect() {
  if (!workspace_) throw Error(ErrorCode::InvalidArgument, "collect() before any forward was recorded");
  Workspace& ws = *workspace_;
  const auto download_start = std::chrono::steady_clock::now();
  const size_t image_plane = static_cast<size_t>(ws.H) * ws.W, plane4 = static_cast<size_t>(ws.h4) * ws.w4;
  DpsnetOutputs out;
  if (ws.timestamps) {
    auto t = ws.timestamps->read_seconds(static_cast<uint32_t>(ws.marks.size() + 1));
    for (size_t i = 0; i < ws.marks.size(); ++i) {
      auto it = std::find_if(out.stage_seconds.begin(), out.stage_seconds.end(),
                             [&](const StageTime& s) { return s.stage == ws.marks[i]; });
      if (it == out.stage_seconds.end()) it = out.stage_seconds.insert(out.stage_seconds.end(), {ws.marks[i], 0.0});
      it->seconds += t[i + 1] - t[i];
    }
  }
  out.height = ws.H;
  out.width = ws.W;
  out.feature_height = ws.h4;
  out.feature_width = ws.w4;
  out.depth.resize(image_plane);
  gpu_.download(ws.depth.buffer, out.depth.data(), image_plane * 4);
  out.confidence.resize(image_plane);
  gpu_.download(ws.confidence.buffer, out.confidence.data(), image_plane * 4);
  if (ws.options.initial_depth) {
    out.initial_depth.resize(image_plane);
    gpu_.download(ws.depth.buffer, out.initial_depth.data(), image_plane * 4, image_plane * 4);
  }
  if (ws.options.volumes) {
    out.cost.resize(ws.labels * plane4);
    out.refined.resize(ws.labels * plane4);
    gpu_.download(ws.cost.buffer, out.cost.data(), out.cost.size() * 4);
    gpu_.download(ws.refined.buffer, out.refined.data(), out.refined.size() * 4);
  }
  out.peak_device_bytes = gpu_.allocator().peak_allocated_bytes();
  out.features_reused = ws.features_reused;
  // The forward has completed: the features it put in the cache are there.
  for (auto& e : feature_cache_->entries)
    if (e.forward == feature_cache_->forward) e.complete = true;
  out.transfer_seconds =
      ws.transfer_seconds + std::chrono::duration<double>(std::chrono::steady_clock::now() - download_start).count();
  if (ws.options.progress)
    ws.options.progress("download", std::chrono::duration<double>(std::chrono::steady_clock::now() - ws.start).count());
  workspace_.reset();  // the forward is complete: give its device memory back
  return out;
}

}  // namespace vkdps::net
