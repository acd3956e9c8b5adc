#include "net/dpsnet_vulkan.hpp"

#include <algorithm>
#include <array>
#include <chrono>
#include <list>
#include <numeric>

#include "ops/conv2d.hpp"
#include "ops/conv3d.hpp"
#include "ops/unpack_rgba8.hpp"
#include "ops/copy_strided.hpp"
#include "ops/count_nonfinite.hpp"
#include "ops/depth_regression.hpp"
#include "ops/plane_sweep_warp.hpp"
#include "ops/avgpool2d.hpp"
#include "ops/upsample_bilinear.hpp"
#include "net/segment_progress.hpp"
#include "vk/timestamp_query_pool.hpp"
#include "vkdps/error.hpp"

namespace vkdps::net {
namespace {

using ops::ChannelLayout;
using ops::DeviceSpan;

constexpr int kF = Architecture::kFeatureChannels;
// dres0's reference part is three maps, one for interior labels and one for
// each end label (see SplitConv).
constexpr int kDres0ReferenceMaps = 3;

// The channel counts the forward's buffers are sized and sliced by, read off
// the architecture so that a changed layer resizes them.
struct Channels {
  int half = 0;     // the widest map at 1/2 resolution (firstconv, layer1)
  int quarter = 0;  // the widest feature-extraction map at 1/4 (layer2-4, lastconv0)
  // The lastconv concatenation [layer2 | layer4 | branch4 | branch3 | branch2 | branch1].
  int layer2 = 0, layer4 = 0, branch = 0, concat = 0;
  int min_pool = 0;        // the branches' smallest pooling, which gives their largest maps
  int volume = 0;          // the widest 3D volume: the warped source features or a 3D conv's output
  int context = 0;         // the widest context-network activation
  int reference_maps = 0;  // the split convs' reference parts: dres0's maps, then context layer 0's
};

Channels channels_of(const Architecture& a) {
  Channels c;
  c.half = output_channels(a.layer1);
  for (const auto& s : a.firstconv) c.half = std::max(c.half, s.out);
  c.layer2 = output_channels(a.layer2);
  c.layer4 = output_channels(a.layer4);
  c.quarter = std::max({c.layer2, output_channels(a.layer3), c.layer4, a.lastconv0.out});
  c.branch = a.branches[0].conv.out;
  c.concat = a.lastconv0.in;
  c.min_pool = a.branches[0].pool;
  for (const auto& br : a.branches) c.min_pool = std::min(c.min_pool, br.pool);
  c.volume = std::max({a.dres0[0].in - kF, a.dres0[0].out, a.dres0[1].out, a.classify0.out});
  for (const auto& pair : a.dres) c.volume = std::max({c.volume, pair[0].out, pair[1].out});
  for (const auto& s : a.context) c.context = std::max(c.context, s.out);
  c.reference_maps = kDres0ReferenceMaps * a.dres0[0].out + a.context[0].out;
  return c;
}

const Channels& channels() {
  static const Channels c = channels_of(dpsnet_architecture());
  return c;
}

// The forward's buffers, in the order they are allocated. Tensors whose
// lifetimes do not overlap share one (see the comments at their uses):
//  - the four scratch maps of feature extraction (block input, block temp,
//    block output, downsample) hold the larger of the 1/2- and 1/4-resolution maps;
//  - the reference features' contributions to dres0's first conv and to context
//    layer 0 do not depend on the label: kReferenceMaps holds them, computed once
//    per forward (see SplitConv). So the cost volume is only the warped source
//    features: kVolume holds it, then (dead after dres0's first conv) serves as
//    the temporary of every 3D block; kPing/kPong alternate as the running volume;
//  - the context network reads the cost slices in place and keeps its
//    activations in kPing/kPong, a chunk of labels at a time.
enum Tensor : size_t {
  kPixels,  // RGBA8 words, one a pixel, per view: from the host or the application's VkImage/VkBuffer
  kImages,  // normalised planar RGB per view
  kFeatures,
  kScratch0,
  kScratch1,
  kScratch2,
  kScratch3,
  kConcat,  // lastconv0's input
  kPooled,
  kBranch,
  kReferenceMaps,
  kVolume,
  kPing,
  kPong,
  kCost,
  kRefined,
  kDepth,  // the depth map, then the initial depth when requested
  kConfidence,
  kMeanEpilogue,  // classify2's epilogue scaled by 1 / views (see network_3d)
  kNonFinite,     // uint32 counts of the NaNs and infinities in each checked stage's output
  kTensorCount
};

// The stages whose output the forward checks for NaNs and infinities, in
// order (kNonFinite's slots): the first with any is named when collect()
// refuses the forward. The cost volume only warps the (checked) features with
// validated geometry, so its check is the 3D network's.
constexpr std::array<const char*, 4> kCheckedStages = {"features", "3d network", "aggregation", "regression"};

// The element count (4 bytes each) of every buffer of a forward, from the
// input size alone: check_fits sums it before anything is allocated, and the
// workspace allocates exactly it.
struct MemoryPlan {
  int context_chunk = 1;  // labels per batched context-network conv
  std::array<size_t, kTensorCount> count{};
  size_t total_bytes() const { return std::accumulate(count.begin(), count.end(), size_t{0}) * 4; }
};

MemoryPlan plan_memory(const vk::Device& device, int H, int W, int L, int views, bool initial_depth) {
  const Channels& c = channels();
  const size_t plane2 = static_cast<size_t>(half_size(H)) * half_size(W);
  const size_t plane4 = static_cast<size_t>(feature_size(H)) * feature_size(W);
  const size_t pooled_plane = plane4 / (c.min_pool * c.min_pool);
  const size_t image_plane = static_cast<size_t>(H) * W;
  const size_t images = views + 1;
  const size_t limit = ops::max_binding_elements(device);
  MemoryPlan p;
  p.context_chunk = static_cast<int>(
      std::clamp<size_t>(static_cast<size_t>(L / 4), 1, std::max<size_t>(1, limit / (c.context * plane4))));
  const size_t scratch = std::max(c.half * plane2, c.quarter * plane4);
  const size_t pingpong = std::max(c.volume * L * plane4, c.context * p.context_chunk * plane4);
  auto& n = p.count;
  n[kPixels] = image_plane * images;
  n[kImages] = 3 * image_plane * images;
  n[kFeatures] = kF * plane4 * images;
  n[kScratch0] = n[kScratch1] = n[kScratch2] = n[kScratch3] = scratch;
  n[kConcat] = c.concat * plane4;
  n[kPooled] = c.layer4 * pooled_plane;
  n[kBranch] = c.branch * pooled_plane;
  n[kReferenceMaps] = c.reference_maps * plane4;
  n[kVolume] = c.volume * L * plane4;
  n[kPing] = n[kPong] = pingpong;
  n[kCost] = n[kRefined] = L * plane4;
  n[kDepth] = image_plane * (initial_depth ? 2 : 1);
  n[kConfidence] = image_plane;
  n[kMeanEpilogue] = ops::kOutChannelBlock * 2;
  n[kNonFinite] = kCheckedStages.size();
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
  if (heap == 0 || plan.total_bytes() + in_use <= heap) return;
  auto mib = [](uint64_t b) { return std::to_string(b >> 20) + " MiB"; };
  int labels = L;
  while (labels >= 2 && plan_memory(gpu.device(), H, W, labels, views, initial_depth).total_bytes() + in_use > heap)
    --labels;
  double scale = 1.0;
  while (scale > 0.05 &&
         plan_memory(gpu.device(), static_cast<int>(H * scale), static_cast<int>(W * scale), L, views, initial_depth)
                     .total_bytes() +
                 in_use >
             heap)
    scale *= 0.95;
  throw Error(ErrorCode::LimitExceeded,
              "a " + std::to_string(W) + "x" + std::to_string(H) + " forward with " + std::to_string(L) +
                  " labels and " + std::to_string(views) + " source view(s) needs " + mib(plan.total_bytes()) +
                  " of device memory; the " + "device's heap is " + mib(heap) + " with " + mib(in_use) + " in use. " +
                  (labels > 2 ? "At this size at most " + std::to_string(labels) + " labels fit"
                              : std::string("No label count fits at this size")) +
                  "; with " + std::to_string(L) + " labels about " + std::to_string(static_cast<int>(W * scale)) + "x" +
                  std::to_string(static_cast<int>(H * scale)) + " does");
}

bool has(const DeviceSpan& span) { return span.buffer != VK_NULL_HANDLE; }

}  // namespace

// Every buffer of one forward, alive until the next one is recorded (the
// application may still be executing a command buffer that reads them).
struct DpsnetVulkan::Workspace {
  DpsnetOptions options;
  int H = 0, W = 0, h4 = 0, w4 = 0, labels = 0, context_chunk = 1;
  std::array<vk::Buffer, kTensorCount> buffers;
  std::array<size_t, kTensorCount> counts{};
  std::unique_ptr<vk::TimestampQueryPool> timestamps;
  std::vector<std::string> marks;
  std::vector<ops::ConvWork> mark_work;  // the conv work recorded between a mark and the one before
  double transfer_seconds = 0;
  int features_reused = 0;

  void allocate(GpuContext& gpu, const MemoryPlan& plan) {
    context_chunk = plan.context_chunk;
    counts = plan.count;
    for (size_t t = 0; t < kTensorCount; ++t) buffers[t] = gpu.create_buffer(counts[t] * 4);
  }
  VkBuffer buffer(Tensor t) const { return buffers[t].handle(); }
  DeviceSpan span(Tensor t) const { return {buffers[t].handle(), 0, counts[t]}; }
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

// One forward being recorded into the workspace. Its stages are functions
// named as their counterparts in reference/dpsnet_reference.cpp, which
// computes the same forward on the CPU without the Vulkan one's economies
// (split convs, packed layouts, shared buffers).
class DpsnetVulkan::Forward {
 public:
  Forward(DpsnetVulkan& net, const DpsnetInput& input, vk::CommandRecorder& command)
      : gpu_(net.gpu_),
        weights_(net.weights_),
        cache_(*net.feature_cache_),
        ws_(*net.workspace_),
        input_(input),
        command_(command),
        ctx_{gpu_.device(), gpu_.pipelines(), command, &work_},
        H_(ws_.H),
        W_(ws_.W),
        h4_(ws_.h4),
        w4_(ws_.w4),
        L_(ws_.labels),
        views_(static_cast<int>(input.sources.size())),
        plane4_(static_cast<size_t>(h4_) * w4_),
        image_plane_(static_cast<size_t>(H_) * W_) {
    // classify's last conv with its output scaled by 1/N: accumulating it into
    // the cost volume view by view yields the mean over source views with no extra pass.
    std::vector<float> mean_epilogue(ws_.counts[kMeanEpilogue], 0.0f);
    mean_epilogue[0] = 1.0f / views_;
    gpu_.upload(ws_.buffers[kMeanEpilogue], mean_epilogue.data(), mean_epilogue.size() * 4);
    const auto& classify = weights_.conv(arch_.classify2);
    classify_mean_ = {classify.weights, ws_.span(kMeanEpilogue), classify.kernel};
  }

  // Stage boundaries: a timestamp after each stage; stage i spans marks i-1..i.
  void start_timestamps() {
    const uint32_t max_marks = 4 + 2 * views_;
    ws_.timestamps = std::make_unique<vk::TimestampQueryPool>(gpu_.device(), max_marks + 1);
    command_.reset_queries(ws_.timestamps->handle(), 0, max_marks + 1);
    command_.write_timestamp(ws_.timestamps->handle(), 0);
  }
  // The end of a stage: its timestamp (with stage timings), and with a
  // progress callback the end of a segment of the submission, whose fence
  // tells DpsnetVulkan::wait that the stage has completed.
  void mark(const char* stage) {
    ws_.marks.push_back(stage);
    ws_.mark_work.push_back(work_);
    work_ = {};
    if (ws_.timestamps) command_.write_timestamp(ws_.timestamps->handle(), static_cast<uint32_t>(ws_.marks.size()));
    if (ws_.options.progress) command_.end_segment();
  }

  // Which views' features are copied from the feature cache (and need no
  // pixels), which are computed and copied into it.
  void look_up_feature_cache() {
    cached_.assign(views_ + 1, nullptr);
    fill_.assign(views_ + 1, nullptr);
    for (int v = 0; v <= views_; ++v) {
      const ViewInput& in = view(v);
      if (in.feature_key == 0) continue;
      FeatureCache::Entry* entry = cache_.find(in.feature_key, H_, W_);
      if (entry && (entry->complete || entry->forward == cache_.forward)) {
        // Complete, or filled earlier in this forward (the same image twice).
        if (entry->complete) command_.written_before(entry->buffer.handle());
        cached_[v] = entry;
      } else {
        cache_.entries.push_front(
            {in.feature_key, H_, W_, gpu_.create_buffer(kF * plane4_ * 4), cache_.forward, false});
        fill_[v] = &cache_.entries.front();
      }
      (cached_[v] ? cached_[v] : fill_[v])->forward = cache_.forward;
    }
    cache_.trim();
  }

  // Counts the NaNs and infinities of `t` into the check slot of `stage` (kCheckedStages).
  void check_finite(Tensor t, size_t stage) {
    ops::record_count_nonfinite(ctx_, ws_.span(t), ws_.span(kNonFinite), stage);
  }

  // RGBA8 pixels -> normalised planar RGB, for the views whose features are computed
  // (and the finiteness counters zeroed).
  void upload_inputs() {
    command_.fill(ws_.buffer(kNonFinite), 0, kCheckedStages.size() * 4, 0);
    const auto upload_start = std::chrono::steady_clock::now();
    for (int v = 0; v <= views_; ++v) {
      if (cached_[v]) continue;
      const ViewInput& in = view(v);
      const VkDeviceSize offset = v * image_plane_ * 4;
      if (in.rgb) {
        auto words = ops::pack_rgba8(in.rgb, image_plane_);
        gpu_.upload(ws_.buffers[kPixels], words.data(), words.size() * 4, offset);
      } else if (in.rgb_f32) {
        // Float pixels skip the RGBA8 unpack: normalised here with the same operations.
        auto chw = normalize_image(in);
        gpu_.upload(ws_.buffers[kImages], chw.data(), chw.size() * 4, v * 3 * image_plane_ * 4);
      } else if (in.image != VK_NULL_HANDLE) {
        command_.copy_image_to_buffer(in.image, in.image_layout, W_, H_, ws_.buffer(kPixels), offset);
      } else {
        command_.copy(in.buffer, in.buffer_offset, ws_.buffer(kPixels), offset, image_plane_ * 4);
      }
    }
    ws_.transfer_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - upload_start).count();
    for (int v = 0; v <= views_; ++v) {
      if (view(v).rgb_f32 || cached_[v]) continue;  // normalised on the host above, or not needed
      ops::record_unpack_rgba8(ctx_, ws_.span(kPixels).sub(v * image_plane_, image_plane_), image(v), image_plane_);
    }
  }

  // View v's features (the same weights for every image) into its slot of
  // kFeatures, from the feature cache where it has them.
  void extract_features(int v) {
    const VkDeviceSize slot_bytes = kF * plane4_ * 4;
    if (cached_[v]) {
      command_.copy(cached_[v]->buffer.handle(), 0, ws_.buffer(kFeatures), v * slot_bytes, slot_bytes);
      ++ws_.features_reused;
      return;
    }
    // From the planar image on, every activation is packed four channels a texel (see
    // ops::ChannelLayout), the features too.
    const Channels& c = channels();
    const int h2 = half_size(H_), w2 = half_size(W_);
    conv2d(arch_.firstconv[0], {.input = image(v), .output = scratch(0), .in_h = H_, .in_w = W_},
           ChannelLayout::Planar);
    conv2d(arch_.firstconv[1], {.input = scratch(0), .output = scratch(1), .in_h = h2, .in_w = w2});
    conv2d(arch_.firstconv[2], {.input = scratch(1), .output = scratch(0), .in_h = h2, .in_w = w2});
    int cur = 0, h = h2, w = w2;
    run_layer(arch_.layer1, cur, h, w, {});
    // layer2's and layer4's outputs are written straight into their slots of the
    // lastconv concatenation.
    const DeviceSpan concat = ws_.span(kConcat);
    const DeviceSpan layer2 = concat.sub(0, c.layer2 * plane4_), layer4 = concat.sub(layer2.count, c.layer4 * plane4_);
    run_layer(arch_.layer2, cur, h, w, layer2);
    // layer3 reads layer2's output from the concatenation: copy it into a scratch slot.
    ops::record_copy_strided(ctx_, layer2, scratch(cur), layer2.count, 1, 0, 0);
    run_layer(arch_.layer3, cur, h, w, {});
    run_layer(arch_.layer4, cur, h, w, layer4);
    const size_t branches = arch_.branches.size();
    // The concatenation holds the branches after layer4 in reverse: branch4 first, branch1 last.
    for (size_t b = 0; b < branches; ++b) {
      const auto& br = arch_.branches[b];
      const int ph = h4_ / br.pool, pw = w4_ / br.pool;
      const DeviceSpan pooled = ws_.span(kPooled), branch = ws_.span(kBranch);
      ops::record_avgpool2d(ctx_, layer4, pooled, br.conv.in, h4_, w4_, br.pool, ChannelLayout::Packed4);
      conv2d(br.conv, {.input = pooled, .output = branch, .in_h = ph, .in_w = pw});
      const size_t slot = c.layer2 + c.layer4 + br.conv.out * (branches - 1 - b);
      ops::record_upsample_bilinear(ctx_, branch, concat.sub(slot * plane4_, br.conv.out * plane4_), br.conv.out, ph,
                                    pw, h4_, w4_, ChannelLayout::Packed4);
    }
    conv2d(arch_.lastconv0, {.input = concat, .output = scratch(0), .in_h = h4_, .in_w = w4_});
    conv2d(arch_.lastconv2, {.input = scratch(0), .output = features(v), .in_h = h4_, .in_w = w4_});
    if (fill_[v]) command_.copy(ws_.buffer(kFeatures), v * slot_bytes, fill_[v]->buffer.handle(), 0, slot_bytes);
  }

  // The reference features' parts of dres0's first conv and of context layer 0,
  // which do not depend on the label (see SplitConv), into kReferenceMaps.
  void split_reference_parts() {
    split_reference(arch_.dres0[0], kDres0ReferenceMaps, dres0_reference());
    split_reference(arch_.context[0], 1, context_reference());
  }

  // Source view j's features warped onto the planes of every label: kVolume.
  void cost_volume(int j) {
    const auto rel = relative_pose(input_.reference.pose, input_.sources[j].pose);
    ops::record_plane_sweep(
        ctx_, {.source = features(j + 1),
               .output = ws_.span(kVolume),
               .layout = ChannelLayout::Packed4,
               .c_ref = 0,  // the reference half of the volume is in dres0_reference()
               .c_src = kF,
               .h = h4_,
               .w = w4_,
               .labels = L_,
               .min_depth = input_.min_depth,
               .first_label = 0,
               .label_count = L_,
               .geometry = ops::plane_sweep_geometry(feature_intrinsics(input_.reference.K),
                                                     feature_intrinsics(input_.sources[j].K), rel.R, rel.t)});
  }

  // dres0 .. classify on source view j's volume, its mean share accumulated into kCost.
  void network_3d(int j) {
    // The volumes from the warp to classify0's output are packed four channels per
    // texel (cheaper input loads, see ops::ChannelLayout); classify's last, direct,
    // conv reads them packed and writes the planar 1-channel cost.
    constexpr auto kPacked = ChannelLayout::Packed4, kPlanar = ChannelLayout::Planar;
    const DeviceSpan tmp = ws_.span(kVolume), cost = ws_.span(kCost);
    DeviceSpan c = ws_.span(kPing), next = ws_.span(kPong);
    const ConvSpec& dres0 = arch_.dres0[0];
    // dres0[0]'s per-label part: the warped source features convolved and added
    // to the reference part's maps before the ReLU.
    ops::record_conv3d(ctx_, {dres0.in - kF, dres0.out, dres0.activation, true, true}, weights_.split(dres0).per_label,
                       {.input = ws_.span(kVolume),
                        .output = next,
                        .residual = dres0_reference(),
                        .depth = L_,
                        .h = h4_,
                        .w = w4_,
                        .input_layout = kPacked,
                        .output_layout = kPacked});
    conv3d(arch_.dres0[1], next, c, kPacked, kPacked);
    for (const auto& pair : arch_.dres) {
      conv3d(pair[0], c, tmp, kPacked, kPacked);
      conv3d(pair[1], tmp, next, kPacked, kPacked, c);
      std::swap(c, next);
    }
    conv3d(arch_.classify0, c, tmp, kPacked, kPacked);
    conv3d(arch_.classify2, tmp, cost, kPacked, kPlanar, j > 0 ? cost : DeviceSpan{}, &classify_mean_);
  }

  // The context network on the cost slices, a chunk of labels per batched conv: kRefined.
  void context_network() {
    const ConvSpec& first = arch_.context[0];
    const size_t last = arch_.context.size() - 1;
    for (int l0 = 0; l0 < L_; l0 += ws_.context_chunk) {
      const int n = std::min(ws_.context_chunk, L_ - l0);
      const DeviceSpan slices = ws_.span(kCost).sub(l0 * plane4_, n * plane4_);
      DeviceSpan a = ws_.span(kPing), b = ws_.span(kPong);
      // Layer 0's per-label part: the cost slices (1 channel each) convolved and
      // added to the shared reference part before the LeakyReLU.
      ops::record_conv2d(ctx_,
                         {first.in - kF, first.out, first.kernel, first.stride, first.dilation, first.padding,
                          first.activation, true, true},
                         weights_.split(first).per_label,
                         {.input = slices,
                          .output = a,
                          .residual = context_reference(),
                          .batch = n,
                          .in_h = h4_,
                          .in_w = w4_,
                          .residual_shared = true,
                          .output_layout = ChannelLayout::Packed4});
      // The layers keep their activations packed four channels per texel (cheaper
      // input loads, see ops::ChannelLayout) up to the last one's 1-channel output.
      for (size_t i = 1; i < last; ++i) {
        conv2d(arch_.context[i], {.input = a, .output = b, .batch = n, .in_h = h4_, .in_w = w4_});
        std::swap(a, b);
      }
      // refined_i = convs(...) + s_i, the last conv's LeakyReLU before the add.
      conv2d(arch_.context[last],
             {.input = a,
              .output = ws_.span(kRefined).sub(l0 * plane4_, n * plane4_),
              .residual = slices,
              .batch = n,
              .in_h = h4_,
              .in_w = w4_,
              .out_batch_stride = plane4_,
              .res_batch_stride = plane4_},
             ChannelLayout::Packed4, ChannelLayout::Planar);
    }
  }

  // Depth (and confidence) from the refined volume; the initial depth from the
  // cost volume when requested.
  void regression() {
    const DeviceSpan depth = ws_.span(kDepth);
    ops::DepthRegressionArgs args{ws_.span(kRefined), depth.sub(0, image_plane_), L_, h4_, w4_, H_, W_,
                                  input_.min_depth};
    args.confidence = ws_.span(kConfidence);
    args.far_limit = ws_.options.far_limit;
    ops::record_depth_regression(ctx_, args);
    if (ws_.options.initial_depth) {
      args.confidence = {};
      args.cost = ws_.span(kCost);
      args.depth = depth.sub(image_plane_, image_plane_);
      ops::record_depth_regression(ctx_, args);
    }
  }

  void copy_depth_to(const DepthTarget& target) {
    if (target.buffer != VK_NULL_HANDLE)
      command_.copy(ws_.buffer(kDepth), 0, target.buffer, target.buffer_offset, image_plane_ * 4);
    if (target.image != VK_NULL_HANDLE)
      command_.copy_buffer_to_image(ws_.buffer(kDepth), 0, target.image, target.image_layout, W_, H_);
  }

 private:
  const ViewInput& view(int v) const { return v == 0 ? input_.reference : input_.sources[v - 1]; }
  DeviceSpan image(int v) const { return ws_.span(kImages).sub(v * 3 * image_plane_, 3 * image_plane_); }
  DeviceSpan features(int v) const { return ws_.span(kFeatures).sub(v * kF * plane4_, kF * plane4_); }
  DeviceSpan scratch(int i) const { return ws_.span(static_cast<Tensor>(kScratch0 + i)); }
  DeviceSpan dres0_reference() const {
    return ws_.span(kReferenceMaps).sub(0, kDres0ReferenceMaps * arch_.dres0[0].out * plane4_);
  }
  DeviceSpan context_reference() const {
    return ws_.span(kReferenceMaps).sub(dres0_reference().count, arch_.context[0].out * plane4_);
  }

  // `spec`'s conv2d with its own weights, by default from packed activations to packed ones;
  // a residual in `args` (in the output's layout) is added after the activation.
  void conv2d(const ConvSpec& spec, ops::Conv2dArgs args, ChannelLayout input_layout = ChannelLayout::Packed4,
              ChannelLayout output_layout = ChannelLayout::Packed4) {
    args.input_layout = input_layout;
    args.output_layout = output_layout;
    ops::record_conv2d(
        ctx_,
        {spec.in, spec.out, spec.kernel, spec.stride, spec.dilation, spec.padding, spec.activation, has(args.residual)},
        weights_.conv(spec), args);
  }

  // `spec`'s conv3d over the labels x h4 x w4 volume, plus `residual` when given.
  void conv3d(const ConvSpec& spec, DeviceSpan in, DeviceSpan out, ChannelLayout in_layout, ChannelLayout out_layout,
              DeviceSpan residual = {}, const ops::ConvWeights* weights = nullptr) {
    ops::record_conv3d(ctx_, {spec.in, spec.out, spec.activation, has(residual)},
                       weights ? *weights : weights_.conv(spec),
                       {.input = in,
                        .output = out,
                        .residual = residual,
                        .depth = L_,
                        .h = h4_,
                        .w = w4_,
                        .input_layout = in_layout,
                        .output_layout = out_layout});
  }

  // The reference-feature part of a split conv (see SplitConv): one 2D conv of
  // the reference features into `maps` x spec.out channels, packed as the
  // per-label part's output is.
  void split_reference(const ConvSpec& spec, int maps, DeviceSpan out) {
    ops::record_conv2d(
        ctx_, {kF, maps * spec.out, spec.kernel, spec.stride, spec.dilation, spec.padding, Activation::None, false},
        weights_.split(spec).reference,
        {.input = features(0),
         .output = out,
         .in_h = h4_,
         .in_w = w4_,
         .input_layout = ChannelLayout::Packed4,
         .output_layout = ChannelLayout::Packed4});
  }

  // A layer of residual blocks through the scratch maps, from scratch(cur) and
  // into `final_out` when given; cur, h and w follow it.
  void run_layer(const std::vector<BlockSpec>& blocks, int& cur, int& h, int& w, DeviceSpan final_out) {
    for (size_t b = 0; b < blocks.size(); ++b) {
      const auto& block = blocks[b];
      const int in_h = h, in_w = w;
      h = ops::conv_output_size(in_h, block.conv1.kernel, block.conv1.stride, block.conv1.dilation,
                                block.conv1.padding);
      w = ops::conv_output_size(in_w, block.conv1.kernel, block.conv1.stride, block.conv1.dilation,
                                block.conv1.padding);
      const int tmp = (cur + 1) % 4, out = (cur + 2) % 4, ds = (cur + 3) % 4;
      DeviceSpan shortcut = scratch(cur);
      if (block.downsample) {
        conv2d(*block.downsample, {.input = scratch(cur), .output = scratch(ds), .in_h = in_h, .in_w = in_w});
        shortcut = scratch(ds);
      }
      conv2d(block.conv1, {.input = scratch(cur), .output = scratch(tmp), .in_h = in_h, .in_w = in_w});
      const DeviceSpan target = b + 1 == blocks.size() && has(final_out) ? final_out : scratch(out);
      conv2d(block.conv2, {.input = scratch(tmp), .output = target, .residual = shortcut, .in_h = h, .in_w = w});
      cur = out;
    }
  }

  GpuContext& gpu_;
  const DeviceWeights& weights_;
  FeatureCache& cache_;
  Workspace& ws_;
  const DpsnetInput& input_;
  vk::CommandRecorder& command_;
  ops::ConvWork work_;  // since the last mark
  ops::OpContext ctx_;
  const Architecture& arch_ = dpsnet_architecture();
  const int H_, W_, h4_, w4_, L_, views_;
  const size_t plane4_, image_plane_;
  ops::ConvWeights classify_mean_;
  std::vector<FeatureCache::Entry*> cached_, fill_;  // per view: its cache entry to read, or to fill
};

DpsnetVulkan::DpsnetVulkan(GpuContext& gpu, const DeviceWeights& weights)
    : gpu_(gpu), weights_(weights), feature_cache_(std::make_unique<FeatureCache>()) {
  create_pipelines();
}

// Records a forward of the smallest size DPSNet takes (128 x 128, host pixels, the initial
// depth too, two sources: a later source's cost is added to the earlier ones' in its last
// conv) into a recorder of its own, waits for the pipelines it binds and discards it
// unsubmitted. The pipelines a forward binds depend on the device and the weights' layouts,
// not on the size, labels, views, poses or where the pixels come from (device images are
// copied, then unpacked as host pixels are; float pixels skip the unpack), so later forwards
// create none (ApiTest.PipelinesExistBeforeTheFirstForward). On lavapipe that is the driver's
// shader compilation, paid once in every process (bench/README.md), which the first forward
// would otherwise wait for: compiling here, on the pipeline cache's threads with no forward
// running beside them, costs no more, and the first request runs at the steady speed, as
// ncnn's load_model and ONNX Runtime's session creation do their preparation up front.
// (LLVM's part, on a machine whose Mesa cache lacks it, still comes at the first dispatch.)
void DpsnetVulkan::create_pipelines() {
  constexpr int kSize = 128;
  const std::vector<uint8_t> grey(static_cast<size_t>(kSize) * kSize * 3, 128);
  DpsnetInput input;
  input.reference = {.width = kSize,
                     .height = kSize,
                     .rgb = grey.data(),
                     .K = {kSize, 0, kSize / 2.0, 0, kSize, kSize / 2.0, 0, 0, 1},
                     .pose = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0}};
  for (double shift : {-0.1, 0.1}) {
    ViewInput source = input.reference;
    source.pose[3] = shift;
    input.sources.push_back(source);
  }
  DpsnetOptions options;
  options.initial_depth = true;
  try {
    vk::CommandRecorder recorder(gpu_.device());  // destroyed before the buffers it refers to
    recorder.begin();
    record(input, options, recorder, nullptr);
    recorder.wait_for_pipelines();
  } catch (...) {
    discard();
    throw;
  }
  discard();
}
DpsnetVulkan::~DpsnetVulkan() = default;

void DpsnetVulkan::check_fits(int height, int width, int labels, int source_views, bool initial_depth) const {
  net::check_fits(gpu_, plan_memory(gpu_.device(), height, width, labels, source_views, initial_depth), height, width,
                  labels, source_views, initial_depth);
}

DpsnetOutputs DpsnetVulkan::run(const DpsnetInput& input, const DpsnetOptions& options) {
  if (!recorder_) recorder_ = std::make_unique<vk::CommandRecorder>(gpu_.device());
  recorder_->begin();
  record(input, options, *recorder_, nullptr);
  try {
    recorder_->submit();
    wait(*recorder_);
  } catch (...) {
    discard();
    throw;
  }
  return collect();
}

void DpsnetVulkan::wait(vk::CommandRecorder& recorder) {
  if (!workspace_) throw Error(ErrorCode::InvalidArgument, "wait() before any forward was recorded");
  const Workspace& ws = *workspace_;
  const auto& progress = ws.options.progress;
  if (!progress) {
    recorder.wait();
    return;
  }
  // Each stage's share: its multiply-adds, and one more so that stages
  // without convolutions count too. Segment k of the submission ends with stage k (Forward::mark).
  std::vector<SegmentStage> stages;
  for (size_t i = 0; i < ws.marks.size(); ++i) stages.push_back({ws.marks[i], ws.mark_work[i].algorithm_macs + 1.0});
  wait_reporting_stages(recorder, stages, 0, progress);
}

void DpsnetVulkan::discard() {
  workspace_.reset();  // a failed forward keeps no device memory
  feature_cache_->drop_incomplete();
}

void DpsnetVulkan::record(const DpsnetInput& input, const DpsnetOptions& options, vk::CommandRecorder& command,
                          const DepthTarget* target) {
  try {
    record_into_workspace(input, options, command, target);
  } catch (...) {
    discard();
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
  ws.H = input.reference.height;
  ws.W = input.reference.width;
  ws.h4 = feature_size(ws.H);
  ws.w4 = feature_size(ws.W);
  ws.labels = input.labels;
  const int views = static_cast<int>(input.sources.size());
  gpu_.allocator().reset_peak();
  const MemoryPlan plan = plan_memory(gpu_.device(), ws.H, ws.W, ws.labels, views, options.initial_depth);
  net::check_fits(gpu_, plan, ws.H, ws.W, ws.labels, views, options.initial_depth);
  ws.allocate(gpu_, plan);

  Forward forward(*this, input, command);
  if (options.stage_timings) forward.start_timestamps();
  forward.look_up_feature_cache();
  forward.upload_inputs();
  for (int v = 0; v <= views; ++v) forward.extract_features(v);
  forward.check_finite(kFeatures, 0);
  forward.mark("features");
  forward.split_reference_parts();
  for (int j = 0; j < views; ++j) {
    forward.cost_volume(j);
    forward.mark("cost volume");
    forward.network_3d(j);
    if (j + 1 == views) forward.check_finite(kCost, 1);  // the mean over the views
    forward.mark("3d network");
  }
  forward.context_network();
  forward.check_finite(kRefined, 2);
  forward.mark("aggregation");
  forward.regression();
  forward.check_finite(kDepth, 3);
  forward.mark("regression");
  if (target) forward.copy_depth_to(*target);
}

DpsnetOutputs DpsnetVulkan::collect() {
  if (!workspace_) throw Error(ErrorCode::InvalidArgument, "collect() before any forward was recorded");
  Workspace& ws = *workspace_;
  const auto download_start = std::chrono::steady_clock::now();
  const size_t image_plane = static_cast<size_t>(ws.H) * ws.W, plane4 = static_cast<size_t>(ws.h4) * ws.w4;
  std::array<uint32_t, kCheckedStages.size()> nonfinite{};
  gpu_.download(ws.buffers[kNonFinite], nonfinite.data(), sizeof(nonfinite));
  for (size_t stage = 0; stage < nonfinite.size(); ++stage) {
    if (nonfinite[stage] == 0) continue;
    const std::string message = "the forward's values went non-finite in its " + std::string(kCheckedStages[stage]) +
                                " stage (" + std::to_string(nonfinite[stage]) +
                                " NaN or infinite values at its end): float32 overflowed with these weights, which a "
                                "trained DPSNet's keep within range";
    discard();
    throw Error(ErrorCode::InvalidInput, message);
  }
  DpsnetOutputs out;
  if (ws.timestamps) {
    auto t = ws.timestamps->read_seconds(static_cast<uint32_t>(ws.marks.size() + 1));
    for (size_t i = 0; i < ws.marks.size(); ++i) {
      auto it = std::find_if(out.stage_seconds.begin(), out.stage_seconds.end(),
                             [&](const StageTime& s) { return s.stage == ws.marks[i]; });
      if (it == out.stage_seconds.end()) it = out.stage_seconds.insert(out.stage_seconds.end(), {ws.marks[i]});
      it->seconds += t[i + 1] - t[i];
      it->work.direct_macs += ws.mark_work[i].direct_macs;
      it->work.algorithm_macs += ws.mark_work[i].algorithm_macs;
    }
  }
  out.height = ws.H;
  out.width = ws.W;
  out.feature_height = ws.h4;
  out.feature_width = ws.w4;
  out.depth.resize(image_plane);
  gpu_.download(ws.buffers[kDepth], out.depth.data(), image_plane * 4);
  out.confidence.resize(image_plane);
  gpu_.download(ws.buffers[kConfidence], out.confidence.data(), image_plane * 4);
  if (ws.options.initial_depth) {
    out.initial_depth.resize(image_plane);
    gpu_.download(ws.buffers[kDepth], out.initial_depth.data(), image_plane * 4, image_plane * 4);
  }
  if (ws.options.volumes) {
    out.cost.resize(ws.labels * plane4);
    out.refined.resize(ws.labels * plane4);
    gpu_.download(ws.buffers[kCost], out.cost.data(), out.cost.size() * 4);
    gpu_.download(ws.buffers[kRefined], out.refined.data(), out.refined.size() * 4);
  }
  out.peak_device_bytes = gpu_.allocator().peak_allocated_bytes();
  out.features_reused = ws.features_reused;
  // The forward has completed: the features it put in the cache are there.
  for (auto& e : feature_cache_->entries)
    if (e.forward == feature_cache_->forward) e.complete = true;
  out.transfer_seconds =
      ws.transfer_seconds + std::chrono::duration<double>(std::chrono::steady_clock::now() - download_start).count();
  workspace_.reset();  // the forward is complete: give its device memory back
  return out;
}

}  // namespace vkdps::net
