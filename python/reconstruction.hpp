// vkdps.Reconstruction: what `vkdps reconstruct` left in a folder, read back
// (io::read_reconstruction) with its maps and cloud as numpy arrays, and the
// report of the run that wrote it when vkdps.reconstruct() returns it.
#pragma once

#include <pybind11/pybind11.h>

#include <optional>
#include <string>

#include "recon/reconstruct.hpp"

namespace vkdps::python {

// Binds vkdps.ReconstructReport, vkdps.ReconstructionView and vkdps.Reconstruction.
void bind_reconstruction_types(pybind11::module_& m);

// The vkdps.Reconstruction of the folder `out`; `report` is its .report (None for the reader).
pybind11::object reconstruction_object(const std::string& out, std::optional<recon::ReconstructReport> report);

}  // namespace vkdps::python
