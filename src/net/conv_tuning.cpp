#include "net/conv_tuning.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <mutex>
#include <nlohmann/json.hpp>
#include <random>
#include <set>

#include "net/device_weights.hpp"
#include "net/dpsnet_input.hpp"
#include "ops/conv2d.hpp"
#include "ops/conv3d.hpp"
#include "util/atomic_file.hpp"
#include "util/bounded_file.hpp"
#include "vkdps/error.hpp"

namespace vkdps::net {
namespace {

using json = nlohmann::json;

constexpr const char* kFormat = "vkdps conv kernels";
constexpr int kFormatVersion = 1;
constexpr uint64_t kMaxCacheBytes = 4 << 20;  // far above any real cache; a bigger file is not one
constexpr double kAgreement = 1e-4;
constexpr double kMargin = 0.05;  // a candidate replaces the default only when 5% faster

// What an entry must match to be used: the device, its driver and version, and the width.
struct DeviceKey {
  std::string uuid;
  uint32_t driver_id = 0, driver_version = 0;
  std::string driver_info;  // the version string: lavapipe's driverVersion stays 1 across releases
  uint32_t subgroup = 0;
  bool operator==(const DeviceKey&) const = default;
};

DeviceKey device_key(const vk::Device& device) {
  const vk::PhysicalDeviceInfo& info = device.info();
  std::string uuid;
  char hex[3];
  for (uint8_t byte : info.device_uuid) {
    std::snprintf(hex, sizeof hex, "%02x", byte);
    uuid += hex;
  }
  return {uuid, static_cast<uint32_t>(info.driver_id), info.driver_version, info.driver_info, device.subgroup_size()};
}

json key_json(const DeviceKey& key) {
  return {{"device_uuid", key.uuid},
          {"driver_id", key.driver_id},
          {"driver_version", key.driver_version},
          {"driver_info", key.driver_info},
          {"subgroup", key.subgroup}};
}

DeviceKey key_of(const json& entry) {
  return {entry.at("device_uuid").get<std::string>(), entry.at("driver_id").get<uint32_t>(),
          entry.at("driver_version").get<uint32_t>(), entry.at("driver_info").get<std::string>(),
          entry.at("subgroup").get<uint32_t>()};
}

void warn_once(const std::string& path, const std::string& why) {
  static std::mutex mutex;
  static std::set<std::string> warned;
  std::lock_guard<std::mutex> lock(mutex);
  if (warned.insert(path).second)
    std::fprintf(stderr, "vkdps: warning: ignoring the conv kernel cache %s: %s; the default kernels run\n",
                 path.c_str(), why.c_str());
}

// The cache's entries, each checked for its fields' types; empty where there is no file.
// Throws Error(InvalidInput) saying what is wrong with a file that is there.
std::vector<json> read_entries(const std::string& path) {
  std::error_code ec;
  if (!std::filesystem::exists(std::filesystem::symlink_status(path, ec))) return {};
  const std::vector<uint8_t> bytes = read_file_bounded(path, kMaxCacheBytes, "a conv kernel cache");
  const json doc = json::parse(bytes.begin(), bytes.end(), nullptr, false);
  if (doc.is_discarded() || !doc.is_object()) throw Error(ErrorCode::InvalidInput, "not a JSON object");
  if (doc.value("format", "") != kFormat || doc.value("version", 0) != kFormatVersion)
    throw Error(ErrorCode::InvalidInput,
                std::string("not a \"") + kFormat + "\" file of version " + std::to_string(kFormatVersion));
  const auto entries = doc.find("entries");
  if (entries == doc.end() || !entries->is_array()) throw Error(ErrorCode::InvalidInput, "no entries array");
  std::vector<json> result;
  for (const json& entry : *entries) {
    try {
      key_of(entry);
      entry.at("problem").get<std::string>();
      entry.at("kernel").get<std::string>();
    } catch (const json::exception&) {
      throw Error(ErrorCode::InvalidInput, "an entry lacks a field or has one of the wrong type");
    }
    result.push_back(entry);
  }
  return result;
}

// Random input and weights for one problem at one map size, run in any of its kernels, in the
// channel layouts the network gives such a conv (packed where the channels allow).
class ProblemBench {
 public:
  ProblemBench(GpuContext& gpu, const ops::ConvProblem& problem, int map_h, int map_w, int items)
      : gpu_(gpu), problem_(problem), h_(map_h), w_(map_w), items_(items) {
    std::mt19937 rng(7);
    const int taps = problem.is_3d ? 27 : problem.kernel * problem.kernel;
    const float bound = 1.0f / std::sqrt(static_cast<float>(problem.in_channels * taps));
    std::uniform_real_distribution<float> weight(-bound, bound), value(-1.0f, 1.0f);
    weights_.resize(static_cast<size_t>(problem.out_channels) * problem.in_channels * taps);
    for (float& v : weights_) v = weight(rng);
    bias_.resize(problem.out_channels);
    for (float& v : bias_) v = value(rng);
    std::vector<float> input(static_cast<size_t>(items) * problem.in_channels * h_ * w_);
    for (float& v : input) v = value(rng);
    input_ = gpu.create_buffer(input.size() * 4);
    gpu.upload(input_, input.data(), input.size() * 4);
    output_count_ = static_cast<size_t>(items) * problem.out_channels * out_h() * out_w();
    output_ = gpu.create_buffer(output_count_ * 4);
  }

  // The kernel's first run (it creates and compiles the pipelines), then `repeats` runs of a
  // submission each, timed on the host; its output.
  CandidateTiming time(const ops::ConvKernel& kernel, int repeats, std::vector<float>& output) {
    const auto packed = ops::pack_conv(problem_.in_channels, problem_.out_channels,
                                       problem_.is_3d ? 27 : problem_.kernel * problem_.kernel, weights_.data(),
                                       bias_.data(), nullptr, nullptr, kernel.layout);
    vk::Buffer weights = gpu_.create_buffer(packed.weights.size() * 4);
    vk::Buffer epilogue = gpu_.create_buffer(packed.epilogue.size() * 4);
    gpu_.upload(weights, packed.weights.data(), packed.weights.size() * 4);
    gpu_.upload(epilogue, packed.epilogue.data(), packed.epilogue.size() * 4);
    const ops::ConvWeights device{
        {weights.handle(), 0, packed.weights.size()}, {epilogue.handle(), 0, packed.epilogue.size()}, kernel};
    CandidateTiming timing;
    timing.kernel = kernel;
    timing.first_seconds = run(device);
    std::vector<double> runs;
    for (int r = 0; r < repeats; ++r) runs.push_back(run(device));
    std::sort(runs.begin(), runs.end());
    timing.steady_ms = runs[runs.size() / 2] * 1e3;
    output.resize(output_count_);
    gpu_.download(output_, output.data(), output_count_ * 4);
    return timing;
  }

 private:
  int out_h() const {
    return problem_.is_3d ? h_ : ops::conv_output_size(h_, problem_.kernel, problem_.stride, problem_.dilation, pad());
  }
  int out_w() const {
    return problem_.is_3d ? w_ : ops::conv_output_size(w_, problem_.kernel, problem_.stride, problem_.dilation, pad());
  }
  int pad() const { return problem_.kernel == 1 ? 0 : problem_.dilation; }
  ops::ChannelLayout layout_of(int channels) const {
    return channels % 4 == 0 ? ops::ChannelLayout::Packed4 : ops::ChannelLayout::Planar;
  }

  // Seconds of one submission of one run.
  double run(const ops::ConvWeights& weights) {
    vk::CommandRecorder recorder(gpu_.device());
    ops::OpContext ctx{gpu_.device(), gpu_.pipelines(), recorder};
    const auto start = std::chrono::steady_clock::now();
    recorder.begin();
    record(ctx, weights);
    recorder.submit_and_wait();
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  }

  void record(ops::OpContext& ctx, const ops::ConvWeights& weights) {
    const ops::DeviceSpan in{input_.handle(), 0, static_cast<size_t>(items_) * problem_.in_channels * h_ * w_};
    const ops::DeviceSpan out{output_.handle(), 0, output_count_};
    const ops::ChannelLayout in_layout = layout_of(problem_.in_channels);
    // The 3D direct kernel writes planar outputs only (classify's 1 channel, as in the network).
    const ops::ChannelLayout out_layout = layout_of(problem_.out_channels);
    if (problem_.is_3d) {
      ops::Conv3dArgs args{in, out, {}, items_, h_, w_};
      args.input_layout = in_layout;
      args.output_layout = out_layout;
      ops::record_conv3d(ctx, {problem_.in_channels, problem_.out_channels, ops::Activation::ReLU, false}, weights,
                         args);
      return;
    }
    ops::Conv2dArgs args{in, out, {}, items_, h_, w_};
    args.input_layout = in_layout;
    args.output_layout = out_layout;
    ops::record_conv2d(ctx,
                       {problem_.in_channels, problem_.out_channels, problem_.kernel, problem_.stride,
                        problem_.dilation, pad(), ops::Activation::ReLU, false},
                       weights, args);
  }

  GpuContext& gpu_;
  ops::ConvProblem problem_;
  int h_, w_, items_;
  std::vector<float> weights_, bias_;
  vk::Buffer input_, output_;
  size_t output_count_ = 0;
};

// Writes this device's winners into the cache at `path`, keeping the other devices' entries
// of a valid file (an invalid one is replaced whole).
void write_winners(const std::string& path, const DeviceKey& key, const std::string& device_name,
                   const TuningOptions& options, const std::vector<ProblemTiming>& problems) {
  std::vector<json> kept;
  try {
    for (json& entry : read_entries(path))
      if (!(key_of(entry) == key)) kept.push_back(std::move(entry));
  } catch (const Error&) {
  }
  for (const ProblemTiming& timing : problems) {
    json entry = key_json(key);
    entry["device"] = device_name;
    entry["problem"] = ops::problem_name(timing.problem);
    entry["kernel"] = ops::kernel_name(timing.winner);
    entry["tuned_at"] = {{"width", options.width}, {"height", options.height}};
    json times = json::object();
    for (const CandidateTiming& c : timing.candidates) times[ops::kernel_name(c.kernel)] = c.steady_ms;
    entry["steady_ms"] = times;
    kept.push_back(std::move(entry));
  }
  const json doc = {{"format", kFormat}, {"version", kFormatVersion}, {"entries", kept}};
  const std::string text = doc.dump(1) + "\n";
  std::error_code ec;
  const std::filesystem::path parent = std::filesystem::path(path).parent_path();
  if (!parent.empty()) std::filesystem::create_directories(parent, ec);
  write_file_atomically(path, std::vector<uint8_t>(text.begin(), text.end()));
}

}  // namespace

double max_relative_difference(const std::vector<float>& got, const std::vector<float>& want) {
  double err = 0, ref = 1;
  for (size_t i = 0; i < want.size(); ++i) {
    if (!std::isfinite(got[i])) return INFINITY;
    err = std::max(err, std::fabs(static_cast<double>(got[i]) - want[i]));
    ref = std::max(ref, std::fabs(static_cast<double>(want[i])));
  }
  return err / ref;
}

std::string default_tuning_cache_path() {
  std::string folder;
  if (const char* dir = std::getenv("VKDPS_CACHE_DIR"); dir != nullptr && dir[0] != '\0')
    folder = dir;
  else if (const char* xdg = std::getenv("XDG_CACHE_HOME"); xdg != nullptr && xdg[0] != '\0')
    folder = std::string(xdg) + "/vkdps";
  else if (const char* home = std::getenv("HOME"); home != nullptr && home[0] != '\0')
    folder = std::string(home) + "/.cache/vkdps";
  else
    folder = ".";
  return folder + "/conv_kernels.json";
}

ConvKernelChoice::ConvKernelChoice(const ops::ConvDevice& device) : device_(device) {}

ConvKernelChoice::ConvKernelChoice(const vk::Device& device, const std::string& cache_path)
    : device_(ops::conv_device(device)) {
  const std::string path = cache_path.empty() ? default_tuning_cache_path() : cache_path;
  std::vector<json> entries;
  try {
    entries = read_entries(path);
  } catch (const Error& e) {
    warn_once(path, e.what());
    return;
  }
  const DeviceKey key = device_key(device);
  for (const json& entry : entries) {
    if (!(key_of(entry) == key)) continue;
    const auto kernel = ops::parse_kernel_name(entry.at("kernel").get<std::string>());
    if (kernel) tuned_[entry.at("problem").get<std::string>()] = *kernel;
  }
}

ops::ConvKernel ConvKernelChoice::kernel(const ops::ConvProblem& problem) const {
  const std::vector<ops::ConvKernel> candidates = ops::conv_candidates(problem, device_);
  const auto tuned = tuned_.find(ops::problem_name(problem));
  // A tuned kernel the table no longer lists for the problem (another build) is not used.
  if (tuned != tuned_.end() && std::find(candidates.begin(), candidates.end(), tuned->second) != candidates.end())
    return tuned->second;
  return candidates.front();
}

TuningReport tune_conv_kernels(GpuContext& gpu, const TuningOptions& options,
                               const std::function<void(const std::string&)>& progress) {
  if (options.width < kMinImageSide || options.height < kMinImageSide)
    throw Error(ErrorCode::InvalidArgument, "tune: " + std::to_string(options.width) + "x" +
                                                std::to_string(options.height) + " is smaller than DPSNet's " +
                                                std::to_string(kMinImageSide) + "x" + std::to_string(kMinImageSide));
  if (options.items < 1 || options.repeats < 1)
    throw Error(ErrorCode::InvalidArgument, "tune: items and repeats must be at least 1");
  const auto start = std::chrono::steady_clock::now();
  const ops::ConvDevice device = ops::conv_device(gpu.device());
  TuningReport report;
  report.cache_path = options.cache_path.empty() ? default_tuning_cache_path() : options.cache_path;
  std::set<std::string> seen;
  for (const PlannedConv& planned : dpsnet_conv_plan()) {
    const std::vector<ops::ConvKernel> candidates = ops::conv_candidates(planned.problem, device);
    if (candidates.size() < 2 || !seen.insert(ops::problem_name(planned.problem)).second) continue;
    ProblemTiming timing;
    timing.problem = planned.problem;
    timing.map_h = (options.height + planned.scale - 1) / planned.scale;
    timing.map_w = (options.width + planned.scale - 1) / planned.scale;
    timing.items = planned.per_label ? options.items : 1;
    if (progress) progress(ops::problem_name(planned.problem));
    ProblemBench bench(gpu, planned.problem, timing.map_h, timing.map_w, timing.items);
    std::vector<float> reference, output;
    for (const ops::ConvKernel& kernel : candidates) {
      CandidateTiming c = bench.time(kernel, options.repeats, reference.empty() ? reference : output);
      if (&kernel != &candidates.front()) {
        c.max_difference = max_relative_difference(output, reference);
        c.agrees = c.max_difference <= kAgreement;
      }
      report.all_agree = report.all_agree && c.agrees;
      timing.candidates.push_back(c);
    }
    // The default stays unless a candidate that agrees beats it by more than the noise of a
    // few runs on a shared machine.
    timing.winner = candidates.front();
    double best = timing.candidates.front().steady_ms * (1.0 - kMargin);
    for (const CandidateTiming& c : timing.candidates)
      if (c.agrees && c.steady_ms < best) best = c.steady_ms, timing.winner = c.kernel;
    report.problems.push_back(timing);
  }
  write_winners(report.cache_path, device_key(gpu.device()), gpu.device().info().name, options, report.problems);
  report.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return report;
}

}  // namespace vkdps::net
