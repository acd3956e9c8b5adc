// The conv kernels a device runs DPSNet with, and the tuning pass that measures them there.
//
// Without tuning, each conv takes the kernel table's default for its device class
// (ops/conv_kernels.hpp). `vkdps tune` (tune_conv_kernels) times every candidate of every
// distinct DPSNet conv on the user's device, checks that each candidate computes what the
// default computes, and keeps the fastest in the tuning cache, a JSON file:
// $VKDPS_CACHE_DIR, else $XDG_CACHE_HOME/vkdps, else ~/.cache/vkdps, then conv_kernels.json.
// An entry holds for one device (UUID), driver (ID and version) and subgroup size (lavapipe's
// vector width) only: another driver version, a changed width, or another device runs the
// defaults until it is tuned itself. A file that cannot be read or parsed, or that is not the
// format this build writes, is ignored with a warning on stderr, never trusted.
#pragma once

#include <functional>
#include <map>
#include <string>
#include <vector>

#include "ops/conv_kernels.hpp"
#include "runtime/gpu_context.hpp"

namespace vkdps::net {

std::string default_tuning_cache_path();

// max |got - want| / max(1, max |want|), infinite where `got` holds a non-finite value: how far
// a candidate's output is from the default's (and vkdps-bench's check of every op case).
double max_relative_difference(const std::vector<float>& got, const std::vector<float>& want);

// Which kernel each conv runs with on one device: a tuned winner where the cache has one for
// this device, driver and width (and the table still lists it), else the table's default.
class ConvKernelChoice {
 public:
  // Reads the cache at `cache_path` (default_tuning_cache_path() when empty).
  explicit ConvKernelChoice(const vk::Device& device, const std::string& cache_path = {});
  // The table's defaults for a device class, nothing tuned (the network tests run lavapipe
  // with the GPUs' kernels so).
  explicit ConvKernelChoice(const ops::ConvDevice& device);

  ops::ConvKernel kernel(const ops::ConvProblem& problem) const;
  bool is_tuned(const ops::ConvProblem& problem) const { return tuned_.count(ops::problem_name(problem)) > 0; }
  const ops::ConvDevice& device() const { return device_; }

 private:
  ops::ConvDevice device_;
  std::map<std::string, ops::ConvKernel> tuned_;  // by problem_name
};

struct TuningOptions {
  int width = 320, height = 240;  // the image size whose feature maps the convs run on
  int items = 4;                  // labels per timing of a per-label conv (images: 1)
  int repeats = 5;                // timed runs per candidate, after the first (the median counts)
  std::string cache_path;         // empty: default_tuning_cache_path()
};

struct CandidateTiming {
  ops::ConvKernel kernel;
  double first_seconds = 0;   // its first run: pipeline creation and the driver's compilation
  double steady_ms = 0;       // median of the timed runs
  double max_difference = 0;  // max |output - default's output| / max(1, max |default's output|)
  bool agrees = true;         // max_difference within 1e-4
};

struct ProblemTiming {
  ops::ConvProblem problem;
  int map_h = 0, map_w = 0, items = 0;
  std::vector<CandidateTiming> candidates;  // the table's order: the default first
  // The fastest candidate that agrees, where more than 5% faster than the default; else the default.
  ops::ConvKernel winner;
};

struct TuningReport {
  std::vector<ProblemTiming> problems;  // those with more than one candidate
  double seconds = 0;
  std::string cache_path;
  bool all_agree = true;
};

// Tunes and writes the winners into the cache (other devices' and drivers' entries kept).
// `progress` is told each problem as its timing starts. Throws vkdps::Error on a device or
// file failure; a candidate that disagrees is reported (all_agree false) and never chosen.
TuningReport tune_conv_kernels(GpuContext& gpu, const TuningOptions& options,
                               const std::function<void(const std::string&)>& progress = {});

}  // namespace vkdps::net
