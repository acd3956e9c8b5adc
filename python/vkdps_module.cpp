// The Python module `vkdps` (its compiled part, vkdps._vkdps): the public C++
// API (include/vkdps/vkdps.hpp) with numpy arrays in and out, the scene
// readers of the CLI, and `vkdps reconstruct` for whole scenes.
//
// Arrays: images are borrowed, not copied, when they are C-contiguous uint8 or
// float32 (H, W, 3); anything else is converted once. Depth and confidence
// come back as float32 arrays that own the result's memory (no copy).
// The GIL is released while the device works, so Python threads run meanwhile
// and two threads can run two estimators at once. A vkdps::Error becomes
// vkdps.Error, whose `code` is a vkdps.ErrorCode.
#include <pybind11/functional.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cmath>
#include <exception>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "vkdps/io/depth_io.hpp"
#include "vkdps/io/image.hpp"
#include "vkdps/io/scene.hpp"
#include "recon/reconstruct.hpp"
#include "vkdps/vkdps.hpp"

namespace py = pybind11;

namespace {

// One heap vector handed to numpy, which frees it with the array.
py::array_t<float> to_array(std::vector<float>&& values, int height, int width) {
  auto* owned = new std::vector<float>(std::move(values));
  py::capsule free_when_done(owned, [](void* p) { delete static_cast<std::vector<float>*>(p); });
  return py::array_t<float>({height, width}, owned->data(), free_when_done);
}

template <size_t N>
py::array_t<double> matrix(const std::array<double, N>& values, int rows, int cols) {
  py::array_t<double> out({rows, cols});
  std::copy(values.begin(), values.end(), out.mutable_data());
  return out;
}

[[noreturn]] void invalid(const std::string& message) {
  throw vkdps::Error(vkdps::ErrorCode::InvalidArgument, message);
}

// The method called `name`, or none when no method is.
std::optional<vkdps::Method> method_named(const std::string& name) {
  for (const vkdps::Method method : {vkdps::Method::Dpsnet, vkdps::Method::Classic, vkdps::Method::PatchMatch})
    if (name == vkdps::method_name(method)) return method;
  return std::nullopt;
}

// The method, checked against whether weights were given.
vkdps::Method checked_method(const std::string& name, bool has_weights) {
  const std::optional<vkdps::Method> method = method_named(name);
  if (!method) invalid("method: 'dpsnet', 'classic' or 'patchmatch', got '" + name + "'");
  if (*method != vkdps::Method::Dpsnet && has_weights) invalid("method='" + name + "' takes no weights");
  if (*method == vkdps::Method::Dpsnet && !has_weights)
    invalid("DPSNet needs weights, or pass method='classic' or 'patchmatch'");
  return *method;
}

// A rows x cols float64 matrix from any array-like, checked for shape and finiteness.
template <size_t N>
std::array<double, N> to_matrix(const py::handle& object, int rows, int cols, const std::string& what) {
  auto a = py::array_t<double, py::array::c_style | py::array::forcecast>::ensure(object);
  if (!a) invalid(what + ": not a numeric array");
  if (a.ndim() != 2 || a.shape(0) != rows || a.shape(1) != cols) {
    std::string shape;
    for (py::ssize_t d = 0; d < a.ndim(); ++d) shape += (d ? ", " : "") + std::to_string(a.shape(d));
    invalid(what + ": expected shape (" + std::to_string(rows) + ", " + std::to_string(cols) + "), got (" + shape +
            ")");
  }
  std::array<double, N> out{};
  for (size_t i = 0; i < N; ++i) {
    out[i] = a.data()[i];
    if (!std::isfinite(out[i])) invalid(what + ": element " + std::to_string(i) + " is not finite");
  }
  return out;
}

// A world-to-camera pose: 3x4 [R | t], or 4x4 with the last row 0 0 0 1.
std::array<double, 12> to_pose(const py::handle& object, const std::string& what) {
  auto a = py::array_t<double, py::array::c_style | py::array::forcecast>::ensure(object);
  if (a && a.ndim() == 2 && a.shape(0) == 4 && a.shape(1) == 4) {
    const double* m = a.data();
    if (m[12] != 0 || m[13] != 0 || m[14] != 0 || m[15] != 1) invalid(what + ": a 4x4 pose must end in 0 0 0 1");
    std::array<double, 12> pose{};
    std::copy(m, m + 12, pose.begin());
    for (double v : pose)
      if (!std::isfinite(v)) invalid(what + ": not finite");
    return pose;
  }
  return to_matrix<12>(object, 3, 4, what);
}

// An image array kept alive for the run, and the vkdps::Image viewing it.
struct BorrowedImage {
  py::array array;
  vkdps::Image image;
};

BorrowedImage borrow_image(const py::handle& object, const std::string& what) {
  BorrowedImage out;
  const py::array any = py::array::ensure(object);
  if (!any) invalid(what + ": not an array");
  if (any.ndim() != 3 || any.shape(2) != 3) invalid(what + ": expected an (H, W, 3) RGB array");
  if (any.shape(0) < 1 || any.shape(1) < 1 || any.shape(0) > vkdps::io::kMaxImageSide ||
      any.shape(1) > vkdps::io::kMaxImageSide) {
    invalid(what + ": " + std::to_string(any.shape(1)) + "x" + std::to_string(any.shape(0)) +
            " is not an image size vkdps takes (1 to " + std::to_string(vkdps::io::kMaxImageSide) + " a side)");
  }
  out.image.width = static_cast<int>(any.shape(1));
  out.image.height = static_cast<int>(any.shape(0));
  const py::dtype dtype = any.dtype();
  if (dtype.is(py::dtype::of<uint8_t>())) {
    auto a = py::array_t<uint8_t, py::array::c_style | py::array::forcecast>::ensure(any);
    out.image.pixels = a.data();
    out.array = a;
  } else if (dtype.kind() == 'f') {
    auto a = py::array_t<float, py::array::c_style | py::array::forcecast>::ensure(any);
    out.image.pixels_f32 = a.data();
    out.array = a;
  } else {
    invalid(what + ": pixels must be uint8 or floating point (0..255), got dtype " +
            py::str(static_cast<py::object>(dtype)).cast<std::string>());
  }
  return out;
}

// What run() returns: numpy arrays and the run's figures.
struct PyDepthResult {
  py::array_t<float> depth, confidence;
  py::object initial_depth = py::none();
  py::object normals = py::none();
  double seconds = 0, pipeline_seconds = 0;
  uint64_t peak_device_bytes = 0;
  int features_reused = 0;
  py::dict stage_seconds;
};

// One K for every image, or one per image.
std::vector<std::array<double, 9>> intrinsics_for(const py::object& K, size_t n) {
  std::vector<std::array<double, 9>> intrinsics;
  const auto k_array = py::array::ensure(K);
  if (k_array && k_array.ndim() == 2) {
    intrinsics.assign(n, to_matrix<9>(K, 3, 3, "K"));
    return intrinsics;
  }
  const py::sequence ks = K.cast<py::sequence>();
  if (py::len(ks) != n) invalid("K: " + std::to_string(py::len(ks)) + " matrices for " + std::to_string(n) + " images");
  for (size_t i = 0; i < n; ++i) intrinsics.push_back(to_matrix<9>(ks[i], 3, 3, "K[" + std::to_string(i) + "]"));
  return intrinsics;
}

// One feature id per image; all 0 (no reuse) when none are given.
std::vector<uint64_t> feature_ids_for(const py::object& feature_ids, size_t n) {
  std::vector<uint64_t> ids(n, 0);
  if (feature_ids.is_none()) return ids;
  ids = feature_ids.cast<std::vector<uint64_t>>();
  if (ids.size() != n) invalid("feature_ids: " + std::to_string(ids.size()) + " for " + std::to_string(n) + " images");
  return ids;
}

// The request's views, the reference first. They view the images' pixels, which `borrowed` keeps
// alive for the run.
void add_views(const py::sequence& images, const std::vector<std::array<double, 9>>& intrinsics,
               const py::sequence& poses, const std::vector<uint64_t>& ids, std::vector<BorrowedImage>& borrowed,
               vkdps::DepthRequest& request) {
  for (size_t i = 0; i < intrinsics.size(); ++i) {
    const std::string name = "images[" + std::to_string(i) + "]";
    borrowed.push_back(borrow_image(images[i], name));
    vkdps::View view{borrowed.back().image, {intrinsics[i], to_pose(poses[i], "poses[" + std::to_string(i) + "]")}};
    view.image.feature_id = ids[i];
    if (i == 0)
      request.reference = view;
    else
      request.sources.push_back(view);
  }
}

// The run, with the GIL released while the device works. A Python callable is called with
// the GIL held; an exception it raises is kept and raised once the run has returned, not
// thrown through vkdps.
vkdps::DepthResult run_without_gil(vkdps::DepthEstimator& estimator, const vkdps::DepthRequest& request,
                                   const py::object& progress) {
  std::exception_ptr callback_error;
  vkdps::ProgressCallback callback;
  if (!progress.is_none()) {
    callback = [&](const std::string& stage, double fraction) {
      if (callback_error) return;
      py::gil_scoped_acquire gil;
      try {
        progress(stage, fraction);
      } catch (...) {
        callback_error = std::current_exception();
      }
    };
  }
  vkdps::DepthResult result;
  {
    py::gil_scoped_release released;
    result = estimator.run(request, callback);
  }
  if (callback_error) std::rethrow_exception(callback_error);
  return result;
}

// The result as numpy arrays, invalid depth masked as the CLI writes it.
PyDepthResult to_python(vkdps::DepthResult&& result, float far_limit, bool initial_depth) {
  const bool with_normals = !result.normals.values.empty();
  vkdps::io::mask_invalid_depth(result.depth, &result.confidence, far_limit, with_normals ? &result.normals : nullptr);
  PyDepthResult out;
  out.depth = to_array(std::move(result.depth.values), result.depth.height, result.depth.width);
  out.confidence = to_array(std::move(result.confidence.values), result.confidence.height, result.confidence.width);
  if (initial_depth) {
    vkdps::io::mask_invalid_depth(result.initial_depth, nullptr, far_limit);
    out.initial_depth =
        to_array(std::move(result.initial_depth.values), result.initial_depth.height, result.initial_depth.width);
  }
  if (with_normals) {
    py::array_t<float> n = to_array(std::move(result.normals.values), 3 * result.depth.height, result.depth.width);
    out.normals = n.reshape({3, result.depth.height, result.depth.width});
  }
  out.seconds = result.seconds;
  out.pipeline_seconds = result.pipeline_seconds;
  out.peak_device_bytes = result.peak_device_bytes;
  out.features_reused = result.features_reused;
  for (const auto& [stage, seconds] : result.stage_seconds) out.stage_seconds[py::str(stage)] = seconds;
  return out;
}

PyDepthResult run_estimator(vkdps::DepthEstimator& estimator, const py::sequence& images, const py::object& K,
                            const py::sequence& poses, int labels, float min_depth, bool initial_depth,
                            const py::object& progress, const py::object& feature_ids) {
  const size_t n = py::len(images);
  if (n < 2) invalid("images: give the reference and at least one source, got " + std::to_string(n) + " image(s)");
  if (py::len(poses) != n) {
    invalid("poses: " + std::to_string(py::len(poses)) + " pose(s) for " + std::to_string(n) + " images");
  }
  const std::vector<std::array<double, 9>> intrinsics = intrinsics_for(K, n);
  const std::vector<uint64_t> ids = feature_ids_for(feature_ids, n);
  std::vector<BorrowedImage> borrowed;
  vkdps::DepthRequest request;
  request.labels = labels;
  request.min_depth = min_depth;
  request.initial_depth = initial_depth;
  add_views(images, intrinsics, poses, ids, borrowed, request);
  vkdps::DepthResult result = run_without_gil(estimator, request, progress);
  return to_python(std::move(result), static_cast<float>(labels) * min_depth, initial_depth);
}

py::array_t<uint8_t> read_image(const std::string& path) {
  vkdps::io::RgbImage image;
  {
    py::gil_scoped_release released;
    image = vkdps::io::read_image(path);
  }
  auto* owned = new std::vector<uint8_t>(std::move(image.rgb));
  py::capsule free_when_done(owned, [](void* p) { delete static_cast<std::vector<uint8_t>*>(p); });
  return py::array_t<uint8_t>({image.height, image.width, 3}, owned->data(), free_when_done);
}

// vkdps.ErrorCode, and vkdps.Error(Exception) with .code; the message is str(error).
void bind_errors(py::module_& m) {
  py::enum_<vkdps::ErrorCode>(m, "ErrorCode", "What kind of failure a vkdps.Error is")
      .value("InvalidArgument", vkdps::ErrorCode::InvalidArgument)
      .value("InvalidInput", vkdps::ErrorCode::InvalidInput)
      .value("NoDevice", vkdps::ErrorCode::NoDevice)
      .value("OutOfMemory", vkdps::ErrorCode::OutOfMemory)
      .value("DeviceLost", vkdps::ErrorCode::DeviceLost)
      .value("LimitExceeded", vkdps::ErrorCode::LimitExceeded)
      .value("Vulkan", vkdps::ErrorCode::Vulkan)
      .value("Validation", vkdps::ErrorCode::Validation)
      .value("Io", vkdps::ErrorCode::Io);

  static py::exception<vkdps::Error> error_type(m, "Error");
  py::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const vkdps::Error& e) {
      py::object error = py::reinterpret_borrow<py::object>(error_type.ptr())(e.what());
      error.attr("code") = py::cast(e.code());
      PyErr_SetObject(error_type.ptr(), error.ptr());
    }
  });
}

// vkdps.DeviceInfo, vkdps.devices() and vkdps.Context.
void bind_context(py::module_& m) {
  py::class_<vkdps::DeviceInfo>(m, "DeviceInfo", "A Vulkan device")
      .def_readonly("index", &vkdps::DeviceInfo::index)
      .def_readonly("name", &vkdps::DeviceInfo::name)
      .def_readonly("type", &vkdps::DeviceInfo::type, "'discrete', 'integrated', 'virtual', 'cpu' or 'other'")
      .def_readonly("driver", &vkdps::DeviceInfo::driver)
      .def_readonly("memory_bytes", &vkdps::DeviceInfo::memory_bytes, "device-local heap size")
      .def("__repr__", [](const vkdps::DeviceInfo& d) {
        return "DeviceInfo(index=" + std::to_string(d.index) + ", name='" + d.name + "', type='" + d.type + "')";
      });
  m.def("devices", &vkdps::Context::list_devices, "The Vulkan devices vkdps can run on, in Context(device=...) order");

  py::class_<vkdps::Context, std::shared_ptr<vkdps::Context>>(m, "Context",
                                                              "A Vulkan instance and device that estimators run on")
      .def(py::init([](const std::string& device, bool validation, const std::string& method) {
             vkdps::ContextOptions options;
             options.device = device;
             options.validation = validation;
             options.method = vkdps::parse_method(method);
             py::gil_scoped_release released;
             return std::make_shared<vkdps::Context>(options);
           }),
           py::arg("device") = "", py::arg("validation") = false, py::arg("method") = "dpsnet",
           "device: an index ('0') or a case-insensitive name substring ('llvmpipe'); empty: VKDPS_DEVICE, else the "
           "first discrete GPU, then integrated, virtual, CPU. validation: the Khronos validation layer. method: "
           "'dpsnet', 'classic' or 'patchmatch', the method the context will run, for drivers whose best code "
           "generation depends on it (lavapipe takes its vector width from the process's first context); every "
           "method runs on any context.")
      .def_property_readonly("device", &vkdps::Context::device)
      .def_property_readonly("validation_enabled", &vkdps::Context::validation_enabled)
      .def_property_readonly("validation_message_count", &vkdps::Context::validation_message_count);
}

void bind_weights(py::module_& m) {
  py::class_<vkdps::Weights, std::shared_ptr<vkdps::Weights>>(m, "Weights", "DPSNet weights")
      .def_static(
          "load",
          [](const std::string& path) {
            py::gil_scoped_release released;
            return std::const_pointer_cast<vkdps::Weights>(vkdps::Weights::load(path));
          },
          py::arg("path"),
          "A vkdps weights file (vkdps convert) or the PyTorch checkpoint itself (zip or legacy), validated "
          "completely; nothing in a checkpoint is run.");
}

void bind_depth_result(py::module_& m) {
  py::class_<PyDepthResult>(m, "DepthResult", "What DepthEstimator.run returns")
      .def_readonly("depth", &PyDepthResult::depth,
                    "float32 (H, W), the scene's units (metres for metric poses); 0 = invalid, as in depth.npy")
      .def_readonly("confidence", &PyDepthResult::confidence, "float32 (H, W) in [0, 1]; 0 where depth is invalid")
      .def_readonly("initial_depth", &PyDepthResult::initial_depth, "DPSNet's depth before aggregation, or None")
      .def_readonly("normals", &PyDepthResult::normals,
                    "PatchMatch: float32 (3, H, W) unit normals in the camera frame, facing it; else None")
      .def_readonly("seconds", &PyDepthResult::seconds)
      .def_readonly(
          "pipeline_seconds", &PyDepthResult::pipeline_seconds,
          "seconds spent creating pipelines while the forward ran (0 for DPSNet, whose constructor creates them; "
          "0 for the other methods after warm_up of its size)")
      .def_readonly("peak_device_bytes", &PyDepthResult::peak_device_bytes)
      .def_readonly("features_reused", &PyDepthResult::features_reused)
      .def_readonly("stage_seconds", &PyDepthResult::stage_seconds,
                    "device seconds per stage (DPSNet, when run with a progress callback)");
}

// DepthEstimator(context, weights=None, method='dpsnet').
vkdps::DepthEstimator make_estimator(std::shared_ptr<vkdps::Context> context, std::shared_ptr<vkdps::Weights> weights,
                                     const std::string& method) {
  const vkdps::Method checked = checked_method(method, weights != nullptr);
  py::gil_scoped_release released;
  return vkdps::DepthEstimator::create(std::move(context), checked, std::move(weights));
}

void bind_estimator(py::module_& m) {
  py::class_<vkdps::DepthEstimator>(m, "DepthEstimator", "DPSNet, the classic plane sweep or PatchMatch on one context")
      .def(py::init(&make_estimator), py::arg("context"), py::arg("weights") = nullptr, py::arg("method") = "dpsnet")
      .def_property_readonly("method", &vkdps::DepthEstimator::method)
      .def("run", &run_estimator, py::arg("images"), py::arg("K"), py::arg("poses"),
           py::arg("labels") = vkdps::kDefaultLabels, py::arg("min_depth") = vkdps::kDefaultMinDepth,
           py::arg("initial_depth") = false, py::arg("progress") = py::none(), py::arg("feature_ids") = py::none(),
           "images: the reference first, then the sources, each (H, W, 3) RGB, uint8 or float 0..255, all one size. "
           "K: one 3x3 intrinsic matrix (pixels) for all, or one per image. poses: world-to-camera, 3x4 [R | t] or "
           "4x4, one per image. progress(stage, fraction): called as the forward goes.")
      .def(
          "check_fits",
          [](const vkdps::DepthEstimator& e, int width, int height, int labels, int sources) {
            e.check_fits(width, height, labels, sources);
          },
          py::arg("width"), py::arg("height"), py::arg("labels") = vkdps::kDefaultLabels, py::arg("sources") = 1,
          "Raises vkdps.Error (LimitExceeded) when a request of this size could not run on the device")
      .def(
          "warm_up",
          [](vkdps::DepthEstimator& e, int width, int height, int labels, int sources) {
            py::gil_scoped_release released;
            e.warm_up(width, height, labels, sources);
          },
          py::arg("width"), py::arg("height"), py::arg("labels") = vkdps::kDefaultLabels, py::arg("sources") = 1,
          "Runs one forward of this size on blank views, so that the first real one finds its buffers (and the "
          "classic methods' pipelines) made and runs at the steady speed");
}

// vkdps.SceneView, vkdps.Scene, vkdps.load_scene() and vkdps.read_image(): the CLI's readers.
void bind_scene(py::module_& m) {
  py::class_<vkdps::io::SceneView>(m, "SceneView", "One view of a scene")
      .def_readonly("name", &vkdps::io::SceneView::name)
      .def_readonly("image_path", &vkdps::io::SceneView::image_path)
      .def_property_readonly("K", [](const vkdps::io::SceneView& v) { return matrix(v.K, 3, 3); })
      .def_property_readonly(
          "pose", [](const vkdps::io::SceneView& v) { return matrix(v.pose, 3, 4); }, "world-to-camera [R | t], 3x4")
      .def_readonly("width", &vkdps::io::SceneView::width, "the size the camera was calibrated for; 0: unknown")
      .def_readonly("height", &vkdps::io::SceneView::height)
      .def("__repr__", [](const vkdps::io::SceneView& v) { return "SceneView('" + v.name + "')"; });
  py::class_<vkdps::io::Scene>(m, "Scene", "A DeMoN folder or a COLMAP text model")
      .def_readonly("root", &vkdps::io::Scene::root)
      .def_readonly("format", &vkdps::io::Scene::format, "'demon' or 'colmap'")
      .def_readonly("views", &vkdps::io::Scene::views)
      .def_readonly("metres_per_unit", &vkdps::io::Scene::metres_per_unit)
      .def_property_readonly("metric", &vkdps::io::Scene::metric)
      .def(
          "index",
          [](const vkdps::io::Scene& s, const std::string& name) {
            return vkdps::io::select_views(s, name, {}).reference;
          },
          py::arg("name"), "The position of the view called `name` (vkdps.Error naming the views otherwise)")
      .def("__len__", [](const vkdps::io::Scene& s) { return s.views.size(); });
  m.def(
      "load_scene",
      [](const std::string& path, std::optional<double> scale) {
        py::gil_scoped_release released;
        vkdps::io::Scene scene = vkdps::io::load_scene(path);
        if (scale) vkdps::io::rescale(scene, *scale);
        return scene;
      },
      py::arg("path"), py::arg("scale") = py::none(),
      "A DeMoN folder (images, cam.txt, poses.txt) or a COLMAP text model (sparse/, images/); scale: the "
      "model's metres per unit, applied to its translations");
  m.def("read_image", &read_image, py::arg("path"),
        "A JPEG or PNG decoded to (H, W, 3) uint8 RGB, as the command line decodes it");
}

// vkdps.reconstruct(): `vkdps reconstruct` for a whole scene.
void reconstruct_scene(const std::string& scene, const std::string& out, const std::string& weights,
                       const std::string& method, const std::string& device, std::optional<float> min_depth, int labels,
                       int neighbours, const std::string& size, std::optional<double> scale,
                       const std::vector<std::string>& views, bool quiet) {
  vkdps::recon::ReconstructOptions o;
  o.scene = scene;
  o.out = out;
  o.method = checked_method(method, !weights.empty());
  o.weights = weights;
  o.device = device;
  if (min_depth) {
    o.min_depth = *min_depth;
    o.min_depth_given = true;
  }
  o.labels = labels;
  o.neighbours = neighbours;
  o.size = size;
  o.scale = scale.value_or(0);
  o.views = views;
  o.quiet = quiet;
  py::gil_scoped_release released;
  if (vkdps::recon::reconstruct(o) != 0)
    throw vkdps::Error(vkdps::ErrorCode::Validation, "reconstruct: the Vulkan validation layer reported messages");
}

void bind_reconstruct(py::module_& m) {
  m.def("reconstruct", &reconstruct_scene, py::arg("scene"), py::arg("out"), py::arg("weights") = "",
        py::arg("method") = "dpsnet", py::arg("device") = "", py::arg("min_depth") = py::none(),
        py::arg("labels") = vkdps::kDefaultLabels, py::arg("neighbours") = 0, py::arg("size") = "",
        py::arg("scale") = py::none(), py::arg("views") = std::vector<std::string>{}, py::arg("quiet") = true,
        "vkdps reconstruct: every view's depth and confidence under out/, then the fused cloud fused.ply and "
        "COLMAP's dense workspace out/colmap; a rerun skips complete views");
}

}  // namespace

// Types are bound before the signatures that name them, so that pybind11 names them there.
PYBIND11_MODULE(_vkdps, m) {
  m.doc() = "DPSNet multi-view stereo on any Vulkan device (the compiled part of the vkdps package)";
  bind_errors(m);
  bind_context(m);
  bind_weights(m);
  bind_depth_result(m);
  bind_estimator(m);
  bind_scene(m);
  bind_reconstruct(m);
}
