#include "reconstruction.hpp"

#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include <new>
#include <utility>
#include <vector>

#include "io/npy.hpp"
#include "recon/fusion.hpp"
#include "vkdps/io/depth_io.hpp"
#include "vkdps/io/image.hpp"
#include "vkdps/io/reconstruction.hpp"

namespace py = pybind11;

namespace vkdps::python {
namespace {

[[noreturn]] void invalid(const std::string& message) { throw Error(ErrorCode::InvalidArgument, message); }
[[noreturn]] void bad_input(const std::string& message) { throw Error(ErrorCode::InvalidInput, message); }

// A reconstruction folder's record, and the report of the run when it just wrote it.
struct PyReconstruction {
  io::Reconstruction record;
  std::optional<recon::ReconstructReport> report;
};

// One heap vector handed to numpy, which frees it with the array; numpy's MemoryError for the
// array's header is a vkdps.Error (OutOfMemory), as every other exhausted allocation is.
template <typename T>
py::array_t<T> owned_array(std::vector<T>&& values, const std::vector<py::ssize_t>& shape) {
  auto* owned = new std::vector<T>(std::move(values));
  py::capsule free_when_done(owned, [](void* p) { delete static_cast<std::vector<T>*>(p); });
  try {
    return py::array_t<T>(shape, owned->data(), free_when_done);
  } catch (py::error_already_set& e) {
    if (!e.matches(PyExc_MemoryError)) throw;
    throw Error(ErrorCode::OutOfMemory, "the reconstruction's arrays: host memory exhausted");
  }
}

// The view called `name`, or InvalidArgument naming the folder and a few of its views.
const io::ReconstructionView& view_named(const io::Reconstruction& r, const py::handle& name_arg) {
  if (!py::isinstance<py::str>(name_arg)) invalid("name: expected a view's image name (str)");
  const std::string name = name_arg.cast<std::string>();
  for (const io::ReconstructionView& v : r.views)
    if (v.name == name) return v;
  std::string some;
  for (size_t i = 0; i < r.views.size() && i < 8; ++i) some += (i ? ", " : "") + r.views[i].name;
  if (r.views.size() > 8) some += ", ...";
  invalid("no view '" + name + "' in the reconstruction " + r.folder + " (its views: " + some + ")");
}

py::array_t<float> map_array(const std::string& path) {
  DepthMap map;
  {
    py::gil_scoped_release released;
    map = io::read_depth(path);
  }
  return owned_array(std::move(map.values), {map.height, map.width});
}

// PatchMatch's normal/STEM.npy: float32 (3, H, W), within the npy reader's bounds.
py::array_t<float> normals_array(const io::Reconstruction& r, const io::ReconstructionView& v) {
  if (v.normals.empty())
    invalid("normals: the " + std::string(method_name(r.method)) + " method writes no normal maps (PatchMatch does)");
  NpyArray a;
  {
    py::gil_scoped_release released;
    a = read_npy(v.normals);
  }
  if (a.dtype != "<f4" || a.shape.size() != 3 || a.shape[0] != 3)
    bad_input(v.normals + ": not a float32 3 x height x width array");
  const std::vector<py::ssize_t> shape = {3, static_cast<py::ssize_t>(a.shape[1]),
                                          static_cast<py::ssize_t>(a.shape[2])};
  return owned_array(npy_as_float(a), shape);
}

// masks/STEM.png as uint8 (H, W), 255 where fusion kept the pixel.
py::array_t<uint8_t> mask_array(const io::ReconstructionView& v) {
  io::RgbImage image;
  {
    py::gil_scoped_release released;
    image = io::read_image(v.mask);
  }
  std::vector<uint8_t> mask(image.rgb.size() / 3);
  for (size_t p = 0; p < mask.size(); ++p) {
    const uint8_t* rgb = &image.rgb[3 * p];
    if (rgb[1] != rgb[0] || rgb[2] != rgb[0]) bad_input(v.mask + ": not a greyscale mask");
    mask[p] = rgb[0];
  }
  return owned_array(std::move(mask), {image.height, image.width});
}

// fused.ply as {"xyz": float32 (N, 3), "normals": float32 (N, 3), "rgb": uint8 (N, 3)}.
py::dict points_dict(const io::Reconstruction& r) {
  std::vector<float> xyz, normals;
  std::vector<uint8_t> rgb;
  {
    py::gil_scoped_release released;
    const std::vector<recon::FusedPoint> points = recon::read_fused_ply(r.fused_ply);
    xyz.reserve(3 * points.size());
    normals.reserve(3 * points.size());
    rgb.reserve(3 * points.size());
    for (const recon::FusedPoint& p : points) {
      xyz.insert(xyz.end(), {p.x, p.y, p.z});
      normals.insert(normals.end(), {p.nx, p.ny, p.nz});
      rgb.insert(rgb.end(), {p.r, p.g, p.b});
    }
  }
  const auto n = static_cast<py::ssize_t>(xyz.size() / 3);
  py::dict points;
  points["xyz"] = owned_array(std::move(xyz), {n, 3});
  points["normals"] = owned_array(std::move(normals), {n, 3});
  points["rgb"] = owned_array(std::move(rgb), {n, 3});
  return points;
}

std::string report_repr(const recon::ReconstructReport& r) {
  char text[200];
  std::snprintf(text, sizeof text, "ReconstructReport(%zu done, %zu already complete, %zu skipped, ", r.done,
                r.already_complete, r.skipped.size());
  std::string repr = text;
  repr += r.fused ? std::to_string(r.fused->points) + " points fused" : std::string("not fused");
  std::snprintf(text, sizeof text, ", %.1f s)", r.seconds);
  return repr + text;
}

std::string reconstruction_repr(const PyReconstruction& p) {
  const io::Reconstruction& r = p.record;
  size_t complete = 0;
  for (const io::ReconstructionView& v : r.views) complete += v.complete;
  const std::string size = r.width > 0 ? std::to_string(r.width) + "x" + std::to_string(r.height) : "native size";
  std::string repr = "Reconstruction('" + r.folder + "', " + method_name(r.method) + ", " +
                     std::to_string(r.views.size()) + " views (" + std::to_string(complete) + " complete), " + size +
                     ", " + (r.unit.empty() ? "unit unknown" : r.unit);
  if (p.report) repr += ", " + report_repr(*p.report);
  return repr + ")";
}

void bind_report(py::module_& m) {
  using Report = recon::ReconstructReport;
  py::class_<Report>(m, "ReconstructReport", "What a vkdps.reconstruct() run did, as its summary prints it")
      .def_readonly("done", &Report::done, "views whose outputs this run wrote")
      .def_readonly("already_complete", &Report::already_complete,
                    "views complete from an earlier run, left as they were")
      .def_property_readonly(
          "skipped",
          [](const Report& r) {
            py::dict skipped;
            for (const auto& s : r.skipped) skipped[py::str(s.name)] = s.reason;
            return skipped;
          },
          "{name: reason} of the views left out (no usable neighbour)")
      .def_property_readonly(
          "view_seconds",
          [](const Report& r) {
            py::dict seconds;
            for (const auto& v : r.view_seconds) seconds[py::str(v.name)] = v.seconds;
            return seconds;
          },
          "{name: seconds} of each view done (its depth maps computed and written)")
      .def_readonly("images_decoded", &Report::images_decoded)
      .def_property_readonly(
          "fused_points", [](const Report& r) { return r.fused ? py::cast(r.fused->points) : py::none(); },
          "the points of fused.ply, or None when it did not fuse")
      .def_property_readonly(
          "outliers_removed",
          [](const Report& r) { return r.fused ? py::cast(r.fused->outliers_removed) : py::none(); },
          "the outliers left out of fused.ply, or None when it did not fuse")
      .def_readonly("seconds", &Report::seconds, "the whole run")
      .def_readonly("validation_messages", &Report::validation_messages)
      .def("__repr__", &report_repr);
}

void bind_view(py::module_& m) {
  using View = io::ReconstructionView;
  const auto path_or_none = [](const std::string& path) { return path.empty() ? py::none() : py::cast(path); };
  py::class_<View>(m, "ReconstructionView", "One reference view of a reconstruction and its files")
      .def_readonly("name", &View::name, "the image's name in the scene")
      .def_readonly("stem", &View::stem, "its files' name stem (the name without its extension)")
      .def_readonly("index", &View::index, "its position in the scene's views (pairs.txt numbers views so)")
      .def_readonly("min_depth", &View::min_depth, "its sweep's nearest-plane parameter")
      .def_readonly("complete", &View::complete, "whether its depth and confidence (and normal) files are there")
      .def_readonly("depth_path", &View::depth)
      .def_readonly("confidence_path", &View::confidence)
      .def_property_readonly(
          "normals_path", [=](const View& v) { return path_or_none(v.normals); }, "PatchMatch's; else None")
      .def_readonly("mask_path", &View::mask, "written by fusion")
      .def("__repr__", [](const View& v) {
        return "ReconstructionView('" + v.name + "', " + (v.complete ? "complete" : "incomplete") + ")";
      });
}

void bind_reconstruction(py::module_& m) {
  py::class_<PyReconstruction>(m, "Reconstruction",
                               "What vkdps reconstruct left in a folder (vkdps.read_reconstruction, vkdps.reconstruct)")
      .def_property_readonly("folder", [](const PyReconstruction& p) { return p.record.folder; })
      .def_property_readonly(
          "scene", [](const PyReconstruction& p) { return p.record.scene; }, "the scene folder's absolute path")
      .def_property_readonly("method", [](const PyReconstruction& p) { return method_name(p.record.method); })
      .def_property_readonly(
          "unit", [](const PyReconstruction& p) { return p.record.unit; },
          "the depth maps' unit: 'm', 'units' (a COLMAP model in its own units), '' when the scene is gone")
      .def_property_readonly(
          "scale", [](const PyReconstruction& p) { return p.record.scale > 0 ? py::cast(p.record.scale) : py::none(); },
          "the metres per unit the scene was read with, or None")
      .def_property_readonly(
          "size",
          [](const PyReconstruction& p) {
            return p.record.width > 0 ? py::make_tuple(p.record.width, p.record.height) : py::object(py::none());
          },
          "(width, height) of the depth maps, or None for each view's own")
      .def_property_readonly("labels", [](const PyReconstruction& p) { return p.record.labels; })
      .def_property_readonly(
          "neighbours", [](const PyReconstruction& p) { return p.record.neighbours; }, "sources per depth map")
      .def_property_readonly("views", [](const PyReconstruction& p) { return p.record.views; })
      .def_property_readonly("pairs_path", [](const PyReconstruction& p) { return p.record.pairs; })
      .def_property_readonly("fused_ply_path", [](const PyReconstruction& p) { return p.record.fused_ply; })
      .def_property_readonly("colmap_path", [](const PyReconstruction& p) { return p.record.colmap; })
      .def_readonly("report", &PyReconstruction::report,
                    "the run's ReconstructReport from vkdps.reconstruct(); None from read_reconstruction()")
      .def(
          "view", [](const PyReconstruction& p, const py::object& name) { return view_named(p.record, name); },
          py::arg("name"))
      .def(
          "depth",
          [](const PyReconstruction& p, const py::object& name) { return map_array(view_named(p.record, name).depth); },
          py::arg("name"), "depth/STEM.npy: float32 (H, W) in the reconstruction's unit; 0 = invalid")
      .def(
          "confidence",
          [](const PyReconstruction& p, const py::object& name) {
            return map_array(view_named(p.record, name).confidence);
          },
          py::arg("name"), "confidence/STEM.npy: float32 (H, W) in [0, 1]")
      .def(
          "normals",
          [](const PyReconstruction& p, const py::object& name) {
            return normals_array(p.record, view_named(p.record, name));
          },
          py::arg("name"), "PatchMatch's normal/STEM.npy: float32 (3, H, W) unit normals in the camera frame")
      .def(
          "mask",
          [](const PyReconstruction& p, const py::object& name) { return mask_array(view_named(p.record, name)); },
          py::arg("name"), "masks/STEM.png: uint8 (H, W), 255 where fusion kept the pixel")
      .def(
          "points", [](const PyReconstruction& p) { return points_dict(p.record); },
          "fused.ply as {'xyz': float32 (N, 3), 'normals': float32 (N, 3), 'rgb': uint8 (N, 3)}")
      .def("__len__", [](const PyReconstruction& p) { return p.record.views.size(); })
      .def("__repr__", &reconstruction_repr);
}

}  // namespace

void bind_reconstruction_types(py::module_& m) {
  bind_report(m);
  bind_view(m);
  bind_reconstruction(m);
}

py::object reconstruction_object(const std::string& out, std::optional<recon::ReconstructReport> report) {
  PyReconstruction reconstruction;
  {
    py::gil_scoped_release released;
    reconstruction.record = io::read_reconstruction(out);
  }
  reconstruction.report = std::move(report);
  return py::cast(std::move(reconstruction));
}

}  // namespace vkdps::python
