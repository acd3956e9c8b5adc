#include "net/segment_progress.hpp"

#include <algorithm>
#include <cstdint>

namespace vkdps::net {

void wait_reporting_stages(vk::CommandRecorder& recorder, const std::vector<SegmentStage>& stages, double work_before,
                           const std::function<void(const std::string&, double)>& progress) {
  std::vector<double> done_after(stages.size());
  double total = work_before;
  for (size_t i = 0; i < stages.size(); ++i) done_after[i] = total += stages[i].work;
  size_t reported = 0;
  auto report_until = [&](size_t completed) {
    for (; reported < completed; ++reported) progress(stages[reported].name, done_after[reported] / total);
  };
  // The fences are polled at a rate a progress bar needs, not more often.
  constexpr uint64_t kPollNs = 20'000'000;
  while (!recorder.wait_for(kPollNs)) report_until(std::min(recorder.segments_completed(), stages.size()));
  report_until(stages.size());
}

}  // namespace vkdps::net
