// Progress of a submission recorded in segments (vk::CommandRecorder::end_segment), reported as
// the device completes each: the methods whose run() takes a progress callback end a segment
// with each stage, and share this wait.
#pragma once

#include <functional>
#include <string>
#include <vector>

#include "vk/command_recorder.hpp"

namespace vkdps::net {

struct SegmentStage {
  std::string name;
  double work = 0;  // its share of the whole, in any unit common to every stage
};

// Waits for the recorder's submission, whose segment k ends with stages[k], calling
// progress(name, fraction) once per stage as its segment completes, in order. The fraction
// is (work_before + the work of the stages completed) / (work_before + every stage's work),
// where work_before is what the caller did (and reported) before the submission.
void wait_reporting_stages(vk::CommandRecorder& recorder, const std::vector<SegmentStage>& stages, double work_before,
                           const std::function<void(const std::string&, double)>& progress);

}  // namespace vkdps::net
