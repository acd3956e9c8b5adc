// vkdps: DPSNet multi-view stereo on any Vulkan device.
//
//   auto context = std::make_shared<vkdps::Context>();            // picks a device
//   auto weights = vkdps::Weights::load("dpsnet.vkdpsw");          // once, shareable
//   vkdps::DepthEstimator dpsnet(context, weights);
//   vkdps::DepthResult r = dpsnet.run(request);                    // r.depth: scene units
//
// Conventions: images are 8-bit RGB, row-major, height x width x 3. K is the
// 3x3 intrinsic matrix in pixels (row-major) for the image as passed, pixel
// centres at integer coordinates (vkdps/camera.hpp; resized_intrinsics() for a
// resized image); poses are world-to-camera [R | t], row-major 3x4. Lengths
// (translations, min_depth, depth) are in scene units: metres for a metric
// scene, which DPSNet's trained planes assume (depth d_i = labels * min_depth /
// i, min_depth 0.5 m); a COLMAP model is in its own units unless rescaled.
// Depth maps are row-major float32 in those units.
//
// Thread safety: a Context and a Weights may be shared by any number of
// DepthEstimators and threads. One DepthEstimator runs one request at a time;
// use one estimator per thread to run concurrently on one device.
//
// Every failure throws vkdps::Error (vkdps/error.hpp) with an ErrorCode and a
// message naming the value at fault, exhausted host memory included
// (ErrorCode::OutOfMemory): no other exception leaves a vkdps call.
#pragma once

#include <vulkan/vulkan.h>

#include <array>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "vkdps/camera.hpp"
#include "vkdps/defaults.hpp"
#include "vkdps/error.hpp"

namespace vkdps {

class GpuContext;
struct TuneResult;

struct DeviceInfo {
  uint32_t index = 0;
  std::string name;           // e.g. "llvmpipe (LLVM 15.0.6, 256 bits)"
  std::string type;           // "discrete", "integrated", "virtual", "cpu" or "other"
  std::string driver;         // driver name and version
  uint64_t memory_bytes = 0;  // device-local heap size
};

// The depth methods (DepthEstimator's constructors).
enum class Method { Dpsnet, Classic, PatchMatch };
// "dpsnet", "classic" or "patchmatch"; throws Error(InvalidArgument) naming any other.
Method parse_method(const std::string& name);
// parse_method's inverse: the method's name in the CLI, Python and reconstruct.json.
const char* method_name(Method method);

struct ContextOptions {
  // Device index ("0") or case-insensitive name substring ("nvidia", "llvmpipe").
  // Empty: the VKDPS_DEVICE environment variable, else the first discrete GPU,
  // then integrated, virtual, CPU.
  std::string device;
  // Enable the Khronos validation layer (messages go to stderr); VKDPS_VALIDATION=1 does too.
  bool validation = false;
  // The method the context will run, for drivers whose best code generation depends on it:
  // lavapipe (Mesa's CPU driver) takes its vector width from the process's first context, 512
  // bits for DPSNet under Mesa 22 and 256 for the classic and PatchMatch methods
  // (bench/README.md); LP_NATIVE_VECTOR_WIDTH, where set, wins. Every method runs on any context.
  Method method = Method::Dpsnet;
};

// The application's own Vulkan objects, for a Context that runs inside them
// (docs/embedding.md). vkdps never destroys them. Requirements, checked with a
// message naming what is missing: Vulkan 1.1 (the device's API version),
// uniform texel buffers of R32_SFLOAT and R32G32B32A32_SFLOAT, storage buffers
// of at least 16 MiB per binding (maxStorageBufferRange), and a queue family
// with compute. No device feature or extension needs to be enabled.
// The queue must not be used by the application while vkdps submits to it from
// run()/submit(), or hand vkdps a queue of its own (VkQueue access must be
// externally synchronised); vkdps serialises its own submissions.
struct ExternalVulkan {
  VkInstance instance = VK_NULL_HANDLE;
  VkPhysicalDevice physical_device = VK_NULL_HANDLE;
  VkDevice device = VK_NULL_HANDLE;
  VkQueue queue = VK_NULL_HANDLE;
  uint32_t queue_family_index = 0;
  // vkdps calls Vulkan through the system loader (libvulkan.so.1); if given,
  // this must be that loader's vkGetInstanceProcAddr.
  PFN_vkGetInstanceProcAddr get_instance_proc_addr = nullptr;
};

// A Vulkan instance and device that estimators run on.
class Context {
 public:
  explicit Context(const ContextOptions& options = {});
  explicit Context(const ExternalVulkan& external);
  ~Context();
  Context(const Context&) = delete;
  Context& operator=(const Context&) = delete;

  static std::vector<DeviceInfo> list_devices();
  const DeviceInfo& device() const;
  // Whether the Khronos validation layer is on for this context (an adopted
  // device's own validation setup is the application's and is not reported).
  bool validation_enabled() const;
  // Validation messages reported so far (0 unless validation is on).
  size_t validation_message_count() const;

 private:
  friend class DepthEstimator;
  friend TuneResult tune_kernels(Context&, int, int);
  std::unique_ptr<GpuContext> gpu_;
  DeviceInfo info_;
};

// DPSNet weights. load() takes vkdps's flat format (weights/FORMAT.md; make
// one from the official checkpoint with `vkdps convert`; it loads fastest) or
// the PyTorch checkpoint itself (zip or legacy format, told apart by content),
// converted in memory without Python and without running anything in it.
// Validated completely on load. Uploaded to a device once per Context,
// however many estimators use them.
class Weights {
 public:
  static std::shared_ptr<const Weights> load(const std::string& path);
  ~Weights();

 private:
  friend class DepthEstimator;
  struct Data;
  explicit Weights(std::unique_ptr<Data> data);
  std::unique_ptr<Data> data_;
};

// Kernel tuning, as `vkdps tune` runs it. Times every candidate kernel of each distinct DPSNet
// conv on the context's device (on the feature maps of a width x height image), checks each
// against the default kernel's output, and keeps the fastest in the tuning cache
// ($VKDPS_CACHE_DIR, else $XDG_CACHE_HOME/vkdps, else ~/.cache/vkdps: conv_kernels.json). DPSNet
// weights uploaded afterwards to a device of the same UUID, driver version and (lavapipe) vector
// width run the winners; anything else runs the kernel table's defaults (docs/embedding.md,
// "Kernels", has what it costs and gains).
struct KernelTiming {
  std::string conv;          // e.g. "2d 128->128 k3 s1 d2", "3d 32->32"
  std::string kernel;        // e.g. "oc-lanes-4x4 weights-first"
  double first_seconds = 0;  // its first run: pipeline creation and the driver's compilation
  double steady_ms = 0;      // the median of its timed runs
  bool agrees = true;        // computed what the default kernel computed (to 1e-4 relative)
  bool chosen = false;       // kept in the cache: the fastest that agrees, if 5% faster than the default
};

struct TuneResult {
  std::vector<KernelTiming> timings;  // per conv, the default kernel first
  std::string cache_path;
  double seconds = 0;
};

TuneResult tune_kernels(Context& context, int width = 320, int height = 240);

struct Camera {
  std::array<double, 9> K{};                 // intrinsics in pixels, row-major
  std::array<double, 12> world_to_camera{};  // [R | t], row-major 3x4
};

// One RGB image from exactly one source: host pixels (8-bit or float), or an
// application VkImage or VkBuffer of RGBA8 pixels. Device images need a
// Context on the application's device (ExternalVulkan) and are supported by
// DPSNet; the classic method reads host pixels only.
struct Image {
  int width = 0, height = 0;
  const uint8_t* pixels = nullptr;    // host: height x width x 3 RGB, row-major; must outlive run()
  const float* pixels_f32 = nullptr;  // or host float RGB, same layout, on the same 0..255 scale
  // Device: VK_FORMAT_R8G8B8A8_UNORM (alpha ignored), 2D, mip 0 / layer 0,
  // usage TRANSFER_SRC, in vk_image_layout (TRANSFER_SRC_OPTIMAL or GENERAL)
  // when vkdps's commands execute, owned by the context's queue family.
  VkImage vk_image = VK_NULL_HANDLE;
  VkImageLayout vk_image_layout = VK_IMAGE_LAYOUT_TRANSFER_SRC_OPTIMAL;
  // Device: tightly packed RGBA8 pixels (4 bytes each, R first), usage TRANSFER_SRC.
  VkBuffer vk_buffer = VK_NULL_HANDLE;
  VkDeviceSize vk_buffer_offset = 0;
  // DPSNet and PatchMatch, optional: a nonzero id promises that every image
  // passed with this id (to this estimator) has the same pixels and size. The
  // estimator then prepares the image once and reuses it while it stays among
  // the most recently used (a bounded cache of device buffers), with a
  // bit-identical result: DPSNet its features (16 images), PatchMatch a
  // source's texels per level (32 images, fewer where they are large). 0: no reuse.
  uint64_t feature_id = 0;
};

struct View {
  Image image;
  Camera camera;
  // PatchMatch only, optional, host memory at the image's size: depth
  // (height x width, scene units, 0 = invalid) and unit normals (3 x height x width
  // planar, camera frame). The reference's pair (both or neither) gives the
  // planes to start from instead of random ones; the sources' depth maps (all
  // or none) add the geometric-consistency term of a second pass.
  const float* depth = nullptr;
  const float* normals = nullptr;
};

struct DepthRequest {
  View reference;
  std::vector<View> sources;  // at least one, all the reference's size
  int labels = kDefaultLabels;
  float min_depth = kDefaultMinDepth;  // scene units (metres for metric scenes)
  bool initial_depth = false;          // DPSNet: also return the depth before cost aggregation
  // The result's maps are masked (mask_invalid_depth, far limit labels * min_depth): 0
  // where a pixel has no valid depth, in the CLI, Python and C++ alike. true: the depth
  // as the method computed it, beyond the far limit included.
  bool raw_depth = false;
  // DPSNet: also copy the depth (float32 scene units, row-major) into the
  // application's buffer (usage TRANSFER_DST, width*height*4 bytes at
  // depth_buffer_offset) and/or R32_SFLOAT image (usage TRANSFER_DST, in
  // depth_image_layout: TRANSFER_DST_OPTIMAL or GENERAL). These device copies
  // equal DepthResult::depth bit for bit: masked (0 = invalid) unless raw_depth.
  VkBuffer depth_buffer = VK_NULL_HANDLE;
  VkDeviceSize depth_buffer_offset = 0;
  VkImage depth_image = VK_NULL_HANDLE;
  VkImageLayout depth_image_layout = VK_IMAGE_LAYOUT_TRANSFER_DST_OPTIMAL;
};

struct DepthMap {
  int width = 0, height = 0;
  std::vector<float> values;  // height x width, row-major, scene units; 0 or non-finite = invalid
};

struct DepthResult {
  DepthMap depth;
  DepthMap initial_depth;  // when requested (DPSNet only)
  // Per pixel, in [0, 1]: the softmax probability mass of the four depth labels
  // around the regressed one (MVSNet's probability map). Near 1 where the
  // matching is unambiguous; a filter for fusion. PatchMatch: 1 - its
  // matching cost (1 - NCC, weighted over the sources that see the pixel),
  // clamped to [0, 1]; below 0.5 its depth and normal are the nearest
  // matched pixel's plane carried over (what no source sees gets a depth too).
  DepthMap confidence;
  // PatchMatch: unit normals, 3 x height x width planar (values holds all
  // three), in the camera frame and facing the camera (COLMAP's convention);
  // 0 where the depth is invalid.
  DepthMap normals;
  double seconds = 0;  // wall time of run()
  // Seconds the driver spent creating pipelines (compiling shaders) while this forward ran,
  // summed over the context's compile threads. DPSNet's estimator creates its pipelines when
  // it is constructed, so its forwards report 0; the classic and PatchMatch methods create
  // theirs in their first forward of a kind, and nothing after DepthEstimator::warm_up().
  double pipeline_seconds = 0;
  uint64_t peak_device_bytes = 0;
  // Images whose preparation came from the cache (Image::feature_id): DPSNet's features;
  // PatchMatch's source texels, counted once per level of the run.
  int features_reused = 0;
  // DPSNet via run() with a progress callback: device seconds per stage
  // ("features", "cost volume", "3d network", "aggregation", "regression"),
  // measured with timestamp queries inside the one submission of the forward.
  std::vector<std::pair<std::string, double>> stage_seconds;
};

// Depth as vkdps returns it: a pixel is invalid (0) where its depth is not finite and
// positive or lies beyond the farthest finite plane, `far_limit` = labels * min_depth
// (there the soft-argmin regresses towards the plane at infinity); `confidence` and
// `normals` (3 x height x width planar), when given, are 0 wherever the depth is.
// DepthEstimator applies it to every result unless DepthRequest::raw_depth.
void mask_invalid_depth(DepthMap& depth, DepthMap* confidence, float far_limit, DepthMap* normals = nullptr);

// Called from run() as each stage of the forward completes on the device, with
// the stage's name and the fraction of the forward done by then (its share of
// the multiply-adds), increasing to 1 at the last call. DPSNet's stages are
// those of DepthResult::stage_seconds, "cost volume" and "3d network" once per
// source view; the classic method's "prepare" (host), "matching" once per source
// view and "filtering" (per chunk of labels), then "regression"; PatchMatch's
// "prepare", then "photometric" or "geometric" after each iteration. With a
// callback, the DPSNet and classic forwards are submitted as one command buffer a
// stage, each with its own fence (docs/embedding.md, "Progress").
using ProgressCallback = std::function<void(const std::string& stage, double fraction)>;

class Submission;

// Three ways to execute, all with the same result:
//  - run(): synchronous;
//  - submit(): returns at once; Submission::wait() blocks and returns the result;
//  - record(cmd): records the forward into the application's command buffer
//    (in the recording state) and returns; the application submits it and,
//    after it has completed (fence or semaphore wait), calls collect() for the
//    host outputs. The recording starts with a barrier that makes all earlier
//    writes (e.g. to the input images) visible to vkdps, and ends with one that
//    makes vkdps's writes (depth_buffer / depth_image) visible to all later
//    commands, so no further barrier is needed in between.
// One estimator runs one forward at a time: its buffers are reused, so a new
// run/submit/record must wait until the previous one has completed.
class DepthEstimator {
 public:
  // DPSNet with `weights`, uploaded once to the context's device. Also creates every
  // pipeline a DPSNet forward binds, whatever its size (on lavapipe about 0.4 s on two
  // cores), so that the first forward runs at the steady speed; a second estimator on the
  // context finds them made. lavapipe's LLVM compilation, several seconds on a machine whose
  // Mesa shader cache lacks it, still happens at the first forward's dispatches.
  DepthEstimator(std::shared_ptr<Context> context, std::shared_ptr<const Weights> weights);
  // The weights-free classical plane sweep (ZNCC + guided-filter aggregation).
  static DepthEstimator classic(std::shared_ptr<Context> context);
  // Weights-free PatchMatch multi-view stereo: per-pixel slanted planes,
  // continuous depth in [labels min_depth / (labels - 1), labels min_depth],
  // up to 8 sources (weighted per pixel by how well they match), normals
  // returned; each pixel ends with the plane of its 9 x 9 window's median
  // depth (which removes structures narrower than about 4 pixels).
  static DepthEstimator patchmatch(std::shared_ptr<Context> context);
  // The estimator of `method`: DPSNet needs `weights`, the weights-free methods refuse them.
  static DepthEstimator create(std::shared_ptr<Context> context, Method method,
                               std::shared_ptr<const Weights> weights = nullptr);
  ~DepthEstimator();
  DepthEstimator(DepthEstimator&&) noexcept;
  DepthEstimator& operator=(DepthEstimator&&) noexcept;

  DepthResult run(const DepthRequest& request, const ProgressCallback& progress = {});
  Submission submit(const DepthRequest& request);
  void record(VkCommandBuffer command_buffer, const DepthRequest& request);  // DPSNet only
  DepthResult collect();
  // Throws Error(LimitExceeded), saying what would fit, when a request of this
  // size could not run on the device (its buffers exceed the heap next to what
  // is allocated, or a binding), and Error(InvalidArgument) when the image is
  // below 128 x 128 (every method's least side); allocates nothing. A size it
  // passes, run() does not refuse for its size, labels or source count. For
  // checking a batch of views before decoding any of their images.
  void check_fits(int width, int height, int labels, int source_views) const;
  // Runs one forward of this size on blank views and discards it, so that the buffers it
  // needs (and the classic and PatchMatch methods' pipelines, which DPSNet's constructor
  // makes) exist before the first real request, which then runs at the steady speed. For
  // applications that start the estimator ahead of their first frame. Throws as check_fits().
  void warm_up(int width, int height, int labels, int source_views);
  // "dpsnet", "classic" or "patchmatch" (method_name(kind())).
  const char* method() const;
  Method kind() const;

 private:
  friend class Submission;
  struct Impl;
  explicit DepthEstimator(std::shared_ptr<Impl> impl);
  // Submissions refer to it weakly: they follow the estimator when it is
  // moved, and report its destruction (which waits for the device) as an Error.
  std::shared_ptr<Impl> impl_;
};

// A forward submitted with DepthEstimator::submit(), running on the device.
// It stays valid when its estimator is moved; once the estimator is destroyed,
// ready() and wait() throw InvalidArgument.
class Submission {
 public:
  bool ready() const;  // has the device finished?
  DepthResult wait();  // blocks until finished, then returns the result (once)

 private:
  friend class DepthEstimator;
  explicit Submission(std::weak_ptr<DepthEstimator::Impl> estimator) : estimator_(std::move(estimator)) {}
  std::weak_ptr<DepthEstimator::Impl> estimator_;
};

}  // namespace vkdps
