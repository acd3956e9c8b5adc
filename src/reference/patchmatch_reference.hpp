// patchmatch.comp on the CPU, statement for statement: the oracle its passes
// are checked against, and (through net::patchmatch_schedule) of the whole
// PatchMatch method.
#pragma once

#include <array>
#include <cstdint>
#include <vector>

#include "net/patchmatch_stereo.hpp"
#include "ops/patchmatch.hpp"

namespace vkdps::reference {

struct PatchMatchState {
  std::vector<float> hypotheses;  // h x w x 4
  std::vector<float> costs;       // h x w
};

// One pass, as record_patchmatch records it (state is updated in place).
void patchmatch_pass(const net::PatchMatchProblem& problem, ops::PatchMatchMode mode, int parity, int iteration,
                     float perturbation, PatchMatchState& state);

// The whole method (net::PatchMatchStereo::run) on the CPU.
net::PatchMatchOutputs patchmatch_forward(const net::PatchMatchInput& input, const net::PatchMatchOptions& options);

}  // namespace vkdps::reference
