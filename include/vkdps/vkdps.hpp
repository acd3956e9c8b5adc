// vkdps: DPSNet multi-view stereo on any Vulkan device.
//
//   auto context = std::make_shared<vkdps::Context>();            // picks a device
//   auto weights = vkdps::Weights::load("dpsnet.vkdpsw");          // once, shareable
//   vkdps::DepthEstimator dpsnet(context, weights);
//   vkdps::DepthResult r = dpsnet.run(request);                    // r.depth: metres
//
// Conventions: images are 8-bit RGB, row-major, height x width x 3. K is the
// 3x3 intrinsic matrix in pixels (row-major) for the image as passed; poses are
// world-to-camera [R | t], row-major 3x4, in metres (DPSNet's labels are
// metric: depth d_i = labels * min_depth / i). Depth maps are row-major
// float32 metres.
//
// Thread safety: a Context and a Weights may be shared by any number of
// DepthEstimators and threads. One DepthEstimator runs one request at a time;
// use one estimator per thread to run concurrently on one device.
//
// Every failure throws vkdps::Error (vkdps/error.hpp) with an ErrorCode and a
// message naming the value at fault.
#pragma once

#include <array>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "vkdps/error.hpp"

namespace vkdps {

class GpuContext;

struct DeviceInfo {
  uint32_t index = 0;
  std::string name;        // e.g. "llvmpipe (LLVM 15.0.6, 256 bits)"
  std::string type;        // "discrete", "integrated", "virtual", "cpu" or "other"
  std::string driver;      // driver name and version
  uint64_t memory_bytes = 0;  // device-local heap size
};

struct ContextOptions {
  // Device index ("0") or case-insensitive name substring ("nvidia", "llvmpipe").
  // Empty: the VKDPS_DEVICE environment variable, else the first discrete GPU,
  // then integrated, virtual, CPU.
  std::string device;
  // Enable the Khronos validation layer (messages go to stderr); VKDPS_VALIDATION=1 does too.
  bool validation = false;
};

// A Vulkan instance and device that estimators run on.
class Context {
 public:
  explicit Context(const ContextOptions& options = {});
  ~Context();
  Context(const Context&) = delete;
  Context& operator=(const Context&) = delete;

  static std::vector<DeviceInfo> list_devices();
  const DeviceInfo& device() const;
  // Validation messages reported so far (0 unless validation is on).
  size_t validation_message_count() const;
  GpuContext& gpu();  // internal

 private:
  std::unique_ptr<GpuContext> gpu_;
  DeviceInfo info_;
};

// DPSNet weights in vkdps's flat format (weights/FORMAT.md; make one from the
// official checkpoint with `vkdps convert`). Validated completely on load.
class Weights {
 public:
  static std::shared_ptr<const Weights> load(const std::string& path);
  ~Weights();
  struct Data;
  const Data& data() const { return *data_; }  // internal

 private:
  explicit Weights(std::unique_ptr<Data> data);
  std::unique_ptr<Data> data_;
};

struct Camera {
  std::array<double, 9> K{};                // intrinsics in pixels, row-major
  std::array<double, 12> world_to_camera{};  // [R | t], row-major 3x4
};

struct ImageRGB8 {
  int width = 0, height = 0;
  const uint8_t* pixels = nullptr;  // height x width x 3, row-major; must outlive run()
};

struct View {
  ImageRGB8 image;
  Camera camera;
};

struct DepthRequest {
  View reference;
  std::vector<View> sources;  // at least one, all the reference's size
  int labels = 64;            // the released model was trained with 64
  float min_depth = 0.5f;     // metres; the released model was trained with 0.5
  bool initial_depth = false; // DPSNet: also return the depth before cost aggregation
};

struct DepthMap {
  int width = 0, height = 0;
  std::vector<float> values;  // row-major metres
};

struct DepthResult {
  DepthMap depth;
  DepthMap initial_depth;  // when requested (DPSNet only)
  double seconds = 0;      // wall time of run()
  uint64_t peak_device_bytes = 0;
};

// Called from run() with a stage name and the seconds since run() started.
using ProgressCallback = std::function<void(const std::string& stage, double seconds)>;

class DepthEstimator {
 public:
  // DPSNet with `weights`, uploaded once to the context's device.
  DepthEstimator(std::shared_ptr<Context> context, std::shared_ptr<const Weights> weights);
  // The weights-free classical plane sweep (ZNCC + guided-filter aggregation).
  static DepthEstimator classic(std::shared_ptr<Context> context);
  ~DepthEstimator();
  DepthEstimator(DepthEstimator&&) noexcept;
  DepthEstimator& operator=(DepthEstimator&&) noexcept;

  DepthResult run(const DepthRequest& request, const ProgressCallback& progress = {});
  // "dpsnet" or "classic".
  const char* method() const;

 private:
  struct Impl;
  explicit DepthEstimator(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace vkdps
