// The plane-sweep stage's ops, for the forwards that use all three: the warp
// that builds the cost volume, the depth regression and the strided copy.
// Each op's own header is named after its shader.
#pragma once

#include "ops/copy_strided.hpp"
#include "ops/depth_regression.hpp"
#include "ops/plane_sweep_warp.hpp"
