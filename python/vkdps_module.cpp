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

#include <algorithm>
#include <cmath>
#include <exception>
#include <filesystem>
#include <limits>
#include <memory>
#include <new>
#include <optional>
#include <string>
#include <vector>

#include "cli/numbers.hpp"
#include "io/metrics.hpp"
#include "util/atomic_file.hpp"
#include "vkdps/io/depth_io.hpp"
#include "vkdps/io/image.hpp"
#include "vkdps/io/scene.hpp"
#include "recon/reconstruct.hpp"
#include "recon/scale_estimate.hpp"
#include "reconstruction.hpp"
#include "vkdps/vkdps.hpp"

namespace py = pybind11;

namespace {

// One heap vector handed to numpy, which frees it with the array. numpy's MemoryError for the
// array's own header is a vkdps.Error (OutOfMemory) as every other exhausted allocation is.
py::array_t<float> to_array(std::vector<float>&& values, int height, int width) {
  auto* owned = new std::vector<float>(std::move(values));
  py::capsule free_when_done(owned, [](void* p) { delete static_cast<std::vector<float>*>(p); });
  try {
    return py::array_t<float>({height, width}, owned->data(), free_when_done);
  } catch (py::error_already_set& e) {
    if (!e.matches(PyExc_MemoryError)) throw;
    throw vkdps::Error(vkdps::ErrorCode::OutOfMemory, "the result's arrays: host memory exhausted");
  }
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

// Arguments arrive as Python objects and are converted here, so that a wrong type or a number
// out of its C++ type's range is a vkdps.Error naming the argument, not pybind11's TypeError.

// repr(value), cut short: a message stays readable whatever was passed.
std::string short_repr(const py::handle& value) {
  std::string text = py::repr(value).cast<std::string>();
  return text.size() > 60 ? text.substr(0, 57) + "..." : text;
}

// An integer within [lowest, highest]: a Python int or anything with __index__ (numpy's
// integers), never a float, which would be truncated.
long long integer_argument(const py::handle& value, const std::string& what, long long lowest, long long highest) {
  PyObject* index = PyNumber_Index(value.ptr());
  if (!index) {
    PyErr_Clear();
    invalid(what + ": expected an integer, got " + short_repr(value));
  }
  int overflow = 0;
  const long long number = PyLong_AsLongLongAndOverflow(index, &overflow);
  Py_DECREF(index);
  if (overflow != 0 || number < lowest || number > highest)
    invalid(what + ": " + short_repr(value) + " is not an integer in [" + std::to_string(lowest) + ", " +
            std::to_string(highest) + "]");
  return number;
}

int int_argument(const py::handle& value, const std::string& what, int lowest = std::numeric_limits<int>::min()) {
  return static_cast<int>(integer_argument(value, what, lowest, std::numeric_limits<int>::max()));
}

// A real number (int, float or anything with __float__; not a string).
double number_argument(const py::handle& value, const std::string& what) {
  if (PyUnicode_Check(value.ptr()) || PyBytes_Check(value.ptr())) invalid(what + ": expected a number, got a string");
  const double number = PyFloat_AsDouble(value.ptr());
  if (number == -1.0 && PyErr_Occurred()) {
    PyErr_Clear();
    invalid(what + ": expected a number, got " + short_repr(value));
  }
  return number;
}

// A file or folder path: a str or an os.PathLike (pathlib.Path), never empty, and without the NUL
// that the file system would silently end it at ("a.png\0x" would open a.png). Empty only
// where `may_be_empty` (an optional path, such as no weights).
std::string path_argument(const py::handle& value, const std::string& what, bool may_be_empty = false) {
  PyObject* fs_path = PyOS_FSPath(value.ptr());
  if (!fs_path) {
    PyErr_Clear();
    invalid(what + ": expected a path (str or os.PathLike), got " + short_repr(value));
  }
  const py::object owned = py::reinterpret_steal<py::object>(fs_path);
  if (!PyUnicode_Check(fs_path)) invalid(what + ": expected a str path, got " + short_repr(value));
  Py_ssize_t size = 0;
  const char* text = PyUnicode_AsUTF8AndSize(fs_path, &size);
  if (!text) {
    PyErr_Clear();
    invalid(what + ": " + short_repr(value) + " cannot be written as UTF-8");
  }
  std::string path(text, static_cast<size_t>(size));
  if (path.empty() && !may_be_empty) invalid(what + ": an empty path names nothing");
  if (path.find('\0') != std::string::npos) invalid(what + ": " + short_repr(value) + " contains a NUL character");
  return path;
}

// A list, tuple or other sequence, not a string (whose characters would pass for items).
py::sequence sequence_argument(const py::handle& value, const std::string& what) {
  if (!PySequence_Check(value.ptr()) || PyUnicode_Check(value.ptr()) || PyBytes_Check(value.ptr()))
    invalid(what + ": expected a list or sequence, got " + short_repr(value));
  return py::reinterpret_borrow<py::sequence>(value);
}

// An array conversion (or copy) of `what`, whose failure is a vkdps.Error: OutOfMemory when it
// needs more memory than the process can have, as the C++ API's own allocations are, and
// InvalidArgument with numpy's reason when the object is no array of numbers.
template <typename F>
auto converted(const std::string& what, F&& f) -> decltype(f()) {
  try {
    return f();
  } catch (const std::bad_alloc&) {
    throw vkdps::Error(vkdps::ErrorCode::OutOfMemory, what + ": host memory exhausted copying it");
  } catch (py::error_already_set& e) {
    if (e.matches(PyExc_MemoryError))
      throw vkdps::Error(vkdps::ErrorCode::OutOfMemory, what + ": host memory exhausted copying it");
    if (!e.matches(PyExc_Exception)) throw;
    invalid(what + ": not an array of numbers (" + std::string(e.what()) + ")");
  }
}

// The object as a numpy array, converted when it is not one (a list) but never copied when it is.
py::array as_array(const py::handle& object, const std::string& what) {
  return converted(what, [&] { return py::array(py::reinterpret_borrow<py::object>(object)); });
}

// A C-contiguous copy of type T, or the array itself when it is one already.
template <typename T>
py::array_t<T, py::array::c_style | py::array::forcecast> contiguous(const py::array& any, const std::string& what) {
  return converted(what, [&] { return py::array_t<T, py::array::c_style | py::array::forcecast>(any); });
}

// The shape of an array, as "(2, 3)".
std::string shape_text(const py::array& a) {
  std::string shape;
  for (py::ssize_t d = 0; d < a.ndim(); ++d) shape += (d ? ", " : "") + std::to_string(a.shape(d));
  return "(" + shape + (a.ndim() == 1 ? ",)" : ")");
}

// A rows x cols float64 matrix from any array-like, its shape checked before anything is
// converted (a broadcast array of any size costs nothing until it is copied), then finiteness.
template <size_t N>
std::array<double, N> to_matrix(const py::handle& object, int rows, int cols, const std::string& what) {
  const py::array any = as_array(object, what);
  if (any.ndim() != 2 || any.shape(0) != rows || any.shape(1) != cols)
    invalid(what + ": expected shape (" + std::to_string(rows) + ", " + std::to_string(cols) + "), got " +
            shape_text(any));
  if (any.dtype().kind() != 'f' && any.dtype().kind() != 'i' && any.dtype().kind() != 'u')
    invalid(what + ": expected real numbers, got dtype " +
            py::str(static_cast<py::object>(any.dtype())).cast<std::string>());
  const auto a = contiguous<double>(any, what);
  std::array<double, N> out{};
  for (size_t i = 0; i < N; ++i) {
    out[i] = a.data()[i];
    if (!std::isfinite(out[i])) invalid(what + ": element " + std::to_string(i) + " is not finite");
  }
  return out;
}

// A world-to-camera pose: 3x4 [R | t], or 4x4 with the last row 0 0 0 1.
std::array<double, 12> to_pose(const py::handle& object, const std::string& what) {
  const py::array any = as_array(object, what);
  if (any.ndim() == 2 && any.shape(0) == 4 && any.shape(1) == 4) {
    const std::array<double, 16> m = to_matrix<16>(any, 4, 4, what);
    if (m[12] != 0 || m[13] != 0 || m[14] != 0 || m[15] != 1) invalid(what + ": a 4x4 pose must end in 0 0 0 1");
    std::array<double, 12> pose{};
    std::copy(m.begin(), m.begin() + 12, pose.begin());
    return pose;
  }
  return to_matrix<12>(any, 3, 4, what);
}

// An image array kept alive for the run, and the vkdps::Image viewing it.
struct BorrowedImage {
  py::array array;
  vkdps::Image image;
};

// The image as numpy sees it, its dtype and shape checked against what vkdps takes before
// any pixel is copied: a broadcast (zero-stride) array declares any size for free.
py::array checked_image(const py::handle& object, const std::string& what) {
  const py::array any = as_array(object, what);
  if (any.ndim() != 3 || any.shape(2) != 3) invalid(what + ": expected an (H, W, 3) RGB array, got " + shape_text(any));
  const py::ssize_t height = any.shape(0), width = any.shape(1);
  if (height < 1 || width < 1 || height > vkdps::io::kMaxImageSide || width > vkdps::io::kMaxImageSide ||
      static_cast<int64_t>(width) * height > vkdps::io::kMaxImagePixels) {
    invalid(what + ": " + std::to_string(width) + "x" + std::to_string(height) +
            " is not an image size vkdps takes (1 to " + std::to_string(vkdps::io::kMaxImageSide) + " a side, " +
            std::to_string(vkdps::io::kMaxImagePixels) + " pixels in all)");
  }
  const py::dtype dtype = any.dtype();
  if (!dtype.is(py::dtype::of<uint8_t>()) && dtype.kind() != 'f')
    invalid(what + ": pixels must be uint8 or floating point (0..255), got dtype " +
            py::str(static_cast<py::object>(dtype)).cast<std::string>());
  return any;
}

// The pixels as vkdps reads them: borrowed when they are C-contiguous uint8 or float32, else
// converted once. A float pixel that is not finite would make every depth it touches garbage.
BorrowedImage borrow_image(const py::array& any, const std::string& what) {
  BorrowedImage out;
  out.image.width = static_cast<int>(any.shape(1));
  out.image.height = static_cast<int>(any.shape(0));
  if (any.dtype().is(py::dtype::of<uint8_t>())) {
    const auto a = contiguous<uint8_t>(any, what);
    out.image.pixels = a.data();
    out.array = a;
    return out;
  }
  const auto a = contiguous<float>(any, what);
  const float* pixels = a.data();
  const size_t count = static_cast<size_t>(a.size());
  float brightest = 0;
  for (size_t i = 0; i < count; ++i) {
    if (!std::isfinite(pixels[i]))
      invalid(what + ": pixel (" + std::to_string(i / 3 % out.image.width) + ", " +
              std::to_string(i / 3 / out.image.width) + ") is not finite");
    brightest = std::max(brightest, pixels[i]);
  }
  // Float images on 0..1 (as many libraries make them) would be near-black on the 0..255 scale.
  if (brightest > 0 && brightest <= 1)
    invalid(what + ": every float pixel lies within 0..1; vkdps takes floats on the 0..255 scale (multiply by 255)");
  out.image.pixels_f32 = pixels;
  out.array = a;
  return out;
}

// A size argument: a (width, height) pair of integers or the text "WIDTHxHEIGHT", each side
// 1 to io::kMaxImageSide.
std::pair<int, int> size_argument(const py::object& size, const std::string& what) {
  int width = 0, height = 0;
  if (PyUnicode_Check(size.ptr())) {
    vkdps::cli::parse_size(size.cast<std::string>(), what, &width, &height);
    return {width, height};
  }
  if (!PySequence_Check(size.ptr()) || py::len(size) != 2)
    invalid(what + ": expected (width, height) or \"WIDTHxHEIGHT\", got " + short_repr(size));
  const py::sequence pair = size.cast<py::sequence>();
  width = static_cast<int>(integer_argument(pair[0], what + "[0] (width)", 1, vkdps::io::kMaxImageSide));
  height = static_cast<int>(integer_argument(pair[1], what + "[1] (height)", 1, vkdps::io::kMaxImageSide));
  return {width, height};
}

// An image resized to width x height and its K to match (io::resize_image and
// vkdps::resized_intrinsics, pixel centres at integer coordinates); unchanged when it is that size.
struct ResizedView {
  py::array image;
  std::array<double, 9> K;
};
ResizedView resized_view(const py::array& image, const std::array<double, 9>& K, int width, int height,
                         const std::string& what) {
  const int own_width = static_cast<int>(image.shape(1)), own_height = static_cast<int>(image.shape(0));
  if (own_width == width && own_height == height) return {image, K};
  if (!image.dtype().is(py::dtype::of<uint8_t>()))
    invalid(what + ": size= resizes uint8 images; resize a float image to " + std::to_string(width) + "x" +
            std::to_string(height) + " first, or pass it as uint8");
  const auto pixels = contiguous<uint8_t>(image, what);
  vkdps::io::RgbImage rgb{own_width, own_height, std::vector<uint8_t>(pixels.data(), pixels.data() + pixels.size())};
  vkdps::io::RgbImage resized;
  {
    py::gil_scoped_release released;
    resized = vkdps::io::resize_image(rgb, width, height);
  }
  py::array_t<uint8_t> out({height, width, 3});
  std::copy(resized.rgb.begin(), resized.rgb.end(), out.mutable_data());
  return {out, vkdps::resized_intrinsics(K, own_width, own_height, width, height)};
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
  if (py::isinstance<py::array>(K) && K.cast<py::array>().ndim() == 2) {
    intrinsics.assign(n, to_matrix<9>(K, 3, 3, "K"));
    return intrinsics;
  }
  if (!py::isinstance<py::array>(K) && PySequence_Check(K.ptr()) && py::len(K) == 3 && !PyUnicode_Check(K.ptr())) {
    // A 3x3 nested list is one K, a list of arrays one per image: numpy tells them apart.
    const py::array nested = converted("K", [&] { return py::array(K); });
    if (nested.ndim() == 2) {
      intrinsics.assign(n, to_matrix<9>(nested, 3, 3, "K"));
      return intrinsics;
    }
  }
  const py::sequence ks = sequence_argument(K, "K");
  if (py::len(ks) != n) invalid("K: " + std::to_string(py::len(ks)) + " matrices for " + std::to_string(n) + " images");
  for (size_t i = 0; i < n; ++i) intrinsics.push_back(to_matrix<9>(ks[i], 3, 3, "K[" + std::to_string(i) + "]"));
  return intrinsics;
}

// One feature id per image, each an integer in [0, 2^64); all 0 (no reuse) when none are given.
std::vector<uint64_t> feature_ids_for(const py::object& feature_ids, size_t n) {
  std::vector<uint64_t> ids(n, 0);
  if (feature_ids.is_none()) return ids;
  const py::sequence given = sequence_argument(feature_ids, "feature_ids");
  if (py::len(given) != n)
    invalid("feature_ids: " + std::to_string(py::len(given)) + " for " + std::to_string(n) + " images");
  for (size_t i = 0; i < n; ++i) {
    const std::string what = "feature_ids[" + std::to_string(i) + "]";
    const py::object item = given[i];
    PyObject* index = PyNumber_Index(item.ptr());
    if (index) {
      ids[i] = PyLong_AsUnsignedLongLong(index);
      Py_DECREF(index);
    }
    if (!index || PyErr_Occurred()) {
      PyErr_Clear();
      invalid(what + ": " + short_repr(item) + " is not an integer in [0, 2**64)");
    }
  }
  return ids;
}

// The request's views, the reference first. They view the images' pixels, which `borrowed` keeps
// alive for the run. Every image is checked (and resized to `size` where one is given, with its K),
// and the request checked to fit the device, before the first is copied.
void add_views(const vkdps::DepthEstimator& estimator, const py::sequence& images,
               std::vector<std::array<double, 9>> intrinsics, const py::sequence& poses,
               const std::vector<uint64_t>& ids, const std::optional<std::pair<int, int>>& size,
               std::vector<BorrowedImage>& borrowed, vkdps::DepthRequest& request) {
  std::vector<py::array> arrays;
  for (size_t i = 0; i < intrinsics.size(); ++i) {
    const std::string what = "images[" + std::to_string(i) + "]";
    arrays.push_back(checked_image(images[i], what));
    if (size) {
      ResizedView resized = resized_view(arrays[i], intrinsics[i], size->first, size->second, what);
      arrays[i] = resized.image;
      intrinsics[i] = resized.K;
    }
    if (arrays[i].shape(0) != arrays[0].shape(0) || arrays[i].shape(1) != arrays[0].shape(1))
      invalid(what + ": " + shape_text(arrays[i]) + ", not the reference's " + shape_text(arrays[0]) +
              "; every image must be one size (or give size=)");
  }
  estimator.check_fits(static_cast<int>(arrays[0].shape(1)), static_cast<int>(arrays[0].shape(0)), request.labels,
                       static_cast<int>(intrinsics.size() - 1));
  for (size_t i = 0; i < intrinsics.size(); ++i) {
    borrowed.push_back(borrow_image(arrays[i], "images[" + std::to_string(i) + "]"));
    vkdps::View view{borrowed.back().image, {intrinsics[i], to_pose(poses[i], "poses[" + std::to_string(i) + "]")}};
    view.image.feature_id = ids[i];
    if (i == 0)
      request.reference = view;
    else
      request.sources.push_back(view);
  }
}

// The estimators whose run() is under way on this thread. DepthEstimator holds a
// non-recursive mutex for the whole run, so a progress callback that calls the same
// estimator again would wait on itself forever: it is refused instead.
thread_local std::vector<const vkdps::DepthEstimator*> running_on_this_thread;

void check_not_running(const vkdps::DepthEstimator& estimator, const std::string& call) {
  if (std::find(running_on_this_thread.begin(), running_on_this_thread.end(), &estimator) !=
      running_on_this_thread.end())
    invalid(call +
            ": called from this estimator's own progress callback, which would wait for the run that called "
            "it; use another DepthEstimator or call it after run() returns");
}

struct RunningHere {
  explicit RunningHere(const vkdps::DepthEstimator& estimator) { running_on_this_thread.push_back(&estimator); }
  ~RunningHere() { running_on_this_thread.pop_back(); }
  RunningHere(const RunningHere&) = delete;
  RunningHere& operator=(const RunningHere&) = delete;
};

// The run, with the GIL released while the device works. A Python callable is called with
// the GIL held; an exception it raises is kept and raised once the run has returned, not
// thrown through vkdps.
vkdps::DepthResult run_without_gil(vkdps::DepthEstimator& estimator, const vkdps::DepthRequest& request,
                                   const py::object& progress) {
  std::exception_ptr callback_error;
  vkdps::ProgressCallback callback;
  if (!progress.is_none()) {
    if (!PyCallable_Check(progress.ptr())) invalid("progress: not callable, got " + short_repr(progress));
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
    RunningHere running(estimator);
    py::gil_scoped_release released;
    result = estimator.run(request, callback);
  }
  if (callback_error) std::rethrow_exception(callback_error);
  return result;
}

// The result as numpy arrays (masked by the estimator unless raw depth was asked for).
PyDepthResult to_python(vkdps::DepthResult&& result, bool initial_depth) {
  const bool with_normals = !result.normals.values.empty();
  PyDepthResult out;
  out.depth = to_array(std::move(result.depth.values), result.depth.height, result.depth.width);
  out.confidence = to_array(std::move(result.confidence.values), result.confidence.height, result.confidence.width);
  if (initial_depth) {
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

// A Python truth value, or InvalidArgument naming `what`.
bool truth_argument(const py::object& value, const char* what) {
  const int truth = PyObject_IsTrue(value.ptr());
  if (truth < 0) {
    PyErr_Clear();
    invalid(std::string(what) + ": not a truth value, got " + short_repr(value));
  }
  return truth == 1;
}

PyDepthResult run_estimator(vkdps::DepthEstimator& estimator, const py::object& images_arg, const py::object& K,
                            const py::object& poses_arg, const py::object& labels_arg, const py::object& min_depth_arg,
                            const py::object& initial_depth, const py::object& progress, const py::object& feature_ids,
                            const py::object& raw_depth, const py::object& size_arg) {
  check_not_running(estimator, "run");
  const py::sequence images = sequence_argument(images_arg, "images");
  const py::sequence poses = sequence_argument(poses_arg, "poses");
  const size_t n = py::len(images);
  if (n < 2) invalid("images: give the reference and at least one source, got " + std::to_string(n) + " image(s)");
  if (py::len(poses) != n) {
    invalid("poses: " + std::to_string(py::len(poses)) + " pose(s) for " + std::to_string(n) + " images");
  }
  const std::vector<std::array<double, 9>> intrinsics = intrinsics_for(K, n);
  const std::vector<uint64_t> ids = feature_ids_for(feature_ids, n);
  std::vector<BorrowedImage> borrowed;
  vkdps::DepthRequest request;
  request.labels = static_cast<int>(integer_argument(labels_arg, "labels", 2, std::numeric_limits<int>::max()));
  request.min_depth = static_cast<float>(number_argument(min_depth_arg, "min_depth"));
  request.initial_depth = truth_argument(initial_depth, "initial_depth");
  request.raw_depth = truth_argument(raw_depth, "raw_depth");
  std::optional<std::pair<int, int>> size;
  if (!size_arg.is_none()) size = size_argument(size_arg, "size");
  add_views(estimator, images, intrinsics, poses, ids, size, borrowed, request);
  vkdps::DepthResult result = run_without_gil(estimator, request, progress);
  return to_python(std::move(result), request.initial_depth);
}

py::array_t<uint8_t> read_image(const py::object& path_arg) {
  const std::string path = path_argument(path_arg, "path");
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
  // Besides vkdps::Error itself: host memory exhausted anywhere (numpy's arrays for the
  // results, a vector) and a folder the file system refuses are vkdps.Errors too, with codes.
  py::register_exception_translator([](std::exception_ptr p) {
    const auto raise = [](vkdps::ErrorCode code, const std::string& message) {
      py::object error = py::reinterpret_borrow<py::object>(error_type.ptr())(message);
      error.attr("code") = py::cast(code);
      PyErr_SetObject(error_type.ptr(), error.ptr());
    };
    try {
      if (p) std::rethrow_exception(p);
    } catch (const vkdps::Error& e) {
      raise(e.code(), e.what());
    } catch (const std::bad_alloc&) {
      raise(vkdps::ErrorCode::OutOfMemory, "host memory exhausted");
    } catch (const std::filesystem::filesystem_error& e) {
      raise(vkdps::ErrorCode::Io, e.path1().string() + ": " + e.code().message());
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
          [](const py::object& path_arg) {
            const std::string path = path_argument(path_arg, "path");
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
           py::arg("raw_depth") = false, py::arg("size") = py::none(),
           "images: the reference first, then the sources, each (H, W, 3) RGB, uint8 or float 0..255, all one size. "
           "K: one 3x3 intrinsic matrix (pixels) for all, or one per image. poses: world-to-camera, 3x4 [R | t] or "
           "4x4, one per image. progress(stage, fraction): called as the forward goes. The depth is 0 where it is "
           "invalid (not finite and positive, or beyond labels * min_depth), as the CLI and C++ return it; "
           "raw_depth=True: as computed. size=(width, height) or \"WxH\": every (uint8) image resized to it and "
           "its K scaled to match, as vkdps.resize() does; the depth is at that size.")
      .def(
          "check_fits",
          [](const vkdps::DepthEstimator& e, const py::object& width, const py::object& height,
             const py::object& labels, const py::object& sources) {
            e.check_fits(int_argument(width, "width"), int_argument(height, "height"), int_argument(labels, "labels"),
                         int_argument(sources, "sources"));
          },
          py::arg("width"), py::arg("height"), py::arg("labels") = vkdps::kDefaultLabels, py::arg("sources") = 1,
          "Raises vkdps.Error (LimitExceeded) when a request of this size could not run on the device")
      .def(
          "warm_up",
          [](vkdps::DepthEstimator& e, const py::object& width, const py::object& height, const py::object& labels,
             const py::object& sources) {
            check_not_running(e, "warm_up");
            const int w = int_argument(width, "width"), h = int_argument(height, "height");
            const int l = int_argument(labels, "labels"), n = int_argument(sources, "sources");
            RunningHere running(e);
            py::gil_scoped_release released;
            e.warm_up(w, h, l, n);
          },
          py::arg("width"), py::arg("height"), py::arg("labels") = vkdps::kDefaultLabels, py::arg("sources") = 1,
          "Runs one forward of this size on blank views, so that the first real one finds its buffers (and the "
          "classic methods' pipelines) made and runs at the steady speed");
}

// vkdps.SceneView, vkdps.Scene, vkdps.load_scene() and vkdps.read_image(): the CLI's readers.
// A scale argument: a number (metres per unit), or the path (str or os.PathLike) of a file
// that `vkdps scale -o` wrote, as the command line's --scale takes it.
double scale_argument(const py::object& scale) {
  if (!PyUnicode_Check(scale.ptr()) && !PyObject_HasAttrString(scale.ptr(), "__fspath__")) {
    const double value = number_argument(scale, "scale");
    if (!(std::isfinite(value) && value > 0 && value <= vkdps::recon::kMaxScale))
      invalid("scale: " + short_repr(scale) + " is not a positive number");
    return value;
  }
  const std::string path = path_argument(scale, "scale");
  py::gil_scoped_release released;
  return vkdps::recon::read_scale_file(path);
}

void bind_scene(py::module_& m) {
  py::class_<vkdps::io::SceneView>(m, "SceneView", "One view of a scene")
      .def_readonly("name", &vkdps::io::SceneView::name)
      .def_readonly("image_path", &vkdps::io::SceneView::image_path)
      .def_property_readonly("K", [](const vkdps::io::SceneView& v) { return matrix(v.K, 3, 3); })
      .def_property_readonly(
          "pose", [](const vkdps::io::SceneView& v) { return matrix(v.pose, 3, 4); }, "world-to-camera [R | t], 3x4")
      .def_readonly("width", &vkdps::io::SceneView::width,
                    "the size its K is for: COLMAP's camera size, a DeMoN image's own")
      .def_readonly("height", &vkdps::io::SceneView::height)
      .def("__repr__", [](const vkdps::io::SceneView& v) {
        return "SceneView('" + v.name + "', " + std::to_string(v.width) + "x" + std::to_string(v.height) + ")";
      });
  py::class_<vkdps::io::Scene>(m, "Scene", "A DeMoN folder or a COLMAP text model")
      .def_readonly("root", &vkdps::io::Scene::root)
      .def_readonly("format", &vkdps::io::Scene::format, "'demon' or 'colmap'")
      .def_readonly("views", &vkdps::io::Scene::views)
      .def_readonly("metres_per_unit", &vkdps::io::Scene::metres_per_unit)
      .def_property_readonly("metric", &vkdps::io::Scene::metric)
      .def(
          "index",
          [](const vkdps::io::Scene& s, const std::string& name) {
            // select_views takes an empty name for the default reference, which is no view's name.
            if (name.empty()) invalid("index: an empty name names no view");
            return vkdps::io::select_views(s, name, {}).reference;
          },
          py::arg("name"), "The position of the view called `name` (vkdps.Error naming the views otherwise)")
      .def("__len__", [](const vkdps::io::Scene& s) { return s.views.size(); })
      .def("__repr__", [](const vkdps::io::Scene& s) {
        return "Scene('" + s.root + "', " + s.format + ", " + std::to_string(s.views.size()) + " views, " +
               (s.metric() ? "metric" : "model units") + ")";
      });
  m.def(
      "load_scene",
      [](const py::object& path_arg, const py::object& scale_arg) {
        const std::string path = path_argument(path_arg, "path");
        const std::optional<double> scale =
            scale_arg.is_none() ? std::nullopt : std::optional<double>(scale_argument(scale_arg));
        py::gil_scoped_release released;
        vkdps::io::Scene scene = vkdps::io::load_scene(path);
        if (scale) vkdps::io::rescale(scene, *scale);
        return scene;
      },
      py::arg("path"), py::arg("scale") = py::none(),
      "A DeMoN folder (images, cam.txt, poses.txt) or a COLMAP text model (sparse/, images/); scale: the "
      "model's metres per unit, applied to its translations, or the path of the file `vkdps scale -o` wrote");
  m.def("read_image", &read_image, py::arg("path"),
        "A JPEG or PNG decoded to (H, W, 3) uint8 RGB, as the command line decodes it");
  m.def(
      "resize",
      [](const py::object& image, const py::object& K, const py::object& size) {
        const auto [width, height] = size_argument(size, "size");
        ResizedView resized =
            resized_view(checked_image(image, "image"), to_matrix<9>(K, 3, 3, "K"), width, height, "image");
        return py::make_tuple(resized.image, matrix(resized.K, 3, 3));
      },
      py::arg("image"), py::arg("K"), py::arg("size"),
      "(image, K) for a (H, W, 3) uint8 image resized to size=(width, height) or \"WxH\" (area averaging when it "
      "shrinks, bilinear when it grows) and its 3x3 K to match: fx and fy scale with the sides, and cx' = (cx + "
      "0.5) sx - 0.5 because pixel centres sit at integer coordinates (pixel (0, 0) covers [-0.5, 0.5)), the "
      "convention of every K vkdps takes and returns");
}

// A depth map from an (H, W) real array, its shape and size checked before it is copied.
vkdps::DepthMap depth_argument(const py::handle& object, const std::string& what) {
  const py::array any = as_array(object, what);
  if (any.ndim() != 2) invalid(what + ": expected an (H, W) depth array, got " + shape_text(any));
  const py::ssize_t height = any.shape(0), width = any.shape(1);
  if (height < 1 || width < 1 || height > vkdps::io::kMaxImageSide || width > vkdps::io::kMaxImageSide ||
      static_cast<int64_t>(width) * height > vkdps::io::kMaxImagePixels)
    invalid(what + ": " + std::to_string(width) + "x" + std::to_string(height) + " is not a map size vkdps takes");
  if (any.dtype().kind() != 'f' && any.dtype().kind() != 'i' && any.dtype().kind() != 'u')
    invalid(what + ": expected real numbers, got dtype " +
            py::str(static_cast<py::object>(any.dtype())).cast<std::string>());
  const auto a = contiguous<float>(any, what);
  return {static_cast<int>(width), static_cast<int>(height), std::vector<float>(a.data(), a.data() + a.size())};
}

py::dict metrics_dict(const vkdps::io::DepthMetrics& m) {
  py::dict d;
  d["abs_rel"] = m.abs_rel, d["abs_diff"] = m.abs_diff, d["sq_rel"] = m.sq_rel, d["rmse"] = m.rmse;
  d["rmse_log"] = m.rmse_log, d["a1"] = m.a1, d["a2"] = m.a2, d["a3"] = m.a3;
  d["valid_pixels"] = m.valid_pixels, d["invalid_predictions"] = m.invalid_predictions, d["scale"] = m.scale;
  d["min_depth"] = m.min_depth, d["max_depth"] = m.max_depth;
  return d;
}

// Depth maps in and out of files, scored and coloured as the command line does it.
void bind_depth_files(py::module_& m) {
  m.def(
      "evaluate",
      [](const py::object& depth, const py::object& gt, const py::object& min_depth, const py::object& max_depth,
         const std::string& align) {
        if (align != "none" && align != "median") invalid("align: 'none' or 'median', got '" + align + "'");
        return metrics_dict(vkdps::io::evaluate_prediction(depth_argument(depth, "depth"), depth_argument(gt, "gt"),
                                                           number_argument(min_depth, "min_depth"),
                                                           number_argument(max_depth, "max_depth"), align == "median"));
      },
      py::arg("depth"), py::arg("gt"), py::arg("min_depth") = vkdps::io::kEvaluatedMinDepth,
      py::arg("max_depth") = vkdps::io::kEvaluatedMaxDepth, py::arg("align") = "none",
      "The DPSNet paper's metrics of `depth` against `gt`, as `vkdps eval` computes them: over the ground truth "
      "within [min_depth, max_depth] (the DeMoN/DPSNet protocol's 0.5 to 10 m; pixels outside are left out), an "
      "invalid prediction (0) counting as a 1 mm one; align='median' first multiplies the depth by median(gt / "
      "depth). A dict, with the range scored.");
  m.def(
      "save_depth",
      [](const py::object& path_arg, const py::object& depth_arg) {
        const std::string path = path_argument(path_arg, "path");
        const vkdps::DepthMap depth = depth_argument(depth_arg, "depth");
        const std::string ext = std::filesystem::path(path).extension().string();
        if (ext == ".npy") return vkdps::io::write_depth_npy(path, depth);
        if (ext == ".pfm") return vkdps::io::write_depth_pfm(path, depth);
        if (ext == ".png") {
          const std::string warning =
              vkdps::io::png_depth_limit_warning(path, vkdps::io::write_depth_png_mm(path, depth), "units");
          if (!warning.empty()) PyErr_WarnEx(PyExc_UserWarning, warning.c_str(), 1);
          return;
        }
        invalid(path + ": save_depth writes .npy (float32), .pfm or .png (uint16 thousandths)");
      },
      py::arg("path"), py::arg("depth"), "Writes a depth map as the command line writes it, by extension");
  m.def(
      "colorize_depth",
      [](const py::object& path_arg, const py::object& depth_arg, const py::object& confidence_arg,
         const std::string& unit) {
        const std::string path = path_argument(path_arg, "path");
        const vkdps::DepthMap depth = depth_argument(depth_arg, "depth");
        std::optional<vkdps::DepthMap> confidence;
        if (!confidence_arg.is_none()) confidence = depth_argument(confidence_arg, "confidence");
        const auto [lo, hi] = vkdps::io::depth_colour_range(depth, 0.5f, 10.0f, confidence ? &*confidence : nullptr);
        vkdps::io::write_depth_color_png(path, depth, lo, hi, unit);
        return py::make_tuple(lo, hi);
      },
      py::arg("path"), py::arg("depth"), py::arg("confidence") = py::none(), py::arg("unit") = "m",
      "Writes depth_color.png as the command line does: magma in inverse depth over a range robust to outliers "
      "(from the confident pixels where a confidence map is given), with a colour bar; returns the range");
  m.def(
      "write_point_cloud",
      [](const py::object& path_arg, const py::object& depth_arg, const py::object& K, const py::object& pose,
         const py::object& image_arg) {
        const std::string path = path_argument(path_arg, "path");
        const vkdps::DepthMap depth = depth_argument(depth_arg, "depth");
        const BorrowedImage colour = borrow_image(checked_image(image_arg, "image"), "image");
        if (colour.image.width != depth.width || colour.image.height != depth.height || !colour.image.pixels)
          invalid("image: expected a uint8 (H, W, 3) image of the depth map's size");
        const vkdps::io::RgbImage rgb{
            depth.width, depth.height,
            std::vector<uint8_t>(colour.image.pixels, colour.image.pixels + 3 * depth.values.size())};
        vkdps::io::write_point_cloud_ply(path, depth, to_matrix<9>(K, 3, 3, "K"), to_pose(pose, "pose"), rgb, true);
      },
      py::arg("path"), py::arg("depth"), py::arg("K"), py::arg("pose"), py::arg("image"),
      "Back-projects the valid pixels of `depth` through K and the world-to-camera pose into a coloured "
      "binary PLY in world coordinates, as the command line's points.ply");
}

// vkdps.reconstruct(): `vkdps reconstruct` for a whole scene.
// The C++ options of vkdps.reconstruct(), every number checked as the command line checks it.
vkdps::recon::ReconstructOptions reconstruct_options(const py::object& scene, const py::object& out,
                                                     const py::object& weights, const std::string& method,
                                                     const std::string& device, const py::object& min_depth,
                                                     const py::object& labels, const py::object& neighbours,
                                                     const std::string& size, const py::object& scale,
                                                     const std::vector<std::string>& views, bool quiet) {
  vkdps::recon::ReconstructOptions o;
  o.scene = path_argument(scene, "scene");
  o.out = path_argument(out, "out");
  o.weights = path_argument(weights, "weights", true);
  o.method = checked_method(method, !o.weights.empty());
  o.device = device;
  if (!min_depth.is_none()) {
    o.min_depth = static_cast<float>(number_argument(min_depth, "min_depth"));
    if (!(o.min_depth > 0 && o.min_depth <= 1e4))
      invalid("min_depth: " + short_repr(min_depth) + " is not in (0, 1e4]");
    o.min_depth_given = true;
  }
  o.labels = static_cast<int>(integer_argument(labels, "labels", 2, 1024));
  o.neighbours = static_cast<int>(integer_argument(neighbours, "neighbours", 0, 64));
  if (!size.empty()) {
    int width = 0, height = 0;
    vkdps::cli::parse_size(size, "size", &width, &height);
    o.size = std::to_string(width) + "x" + std::to_string(height);
  }
  o.scale = scale.is_none() ? 0 : scale_argument(scale);
  o.views = views;
  o.quiet = quiet;
  return o;
}

// vkdps.reconstruct(): `vkdps reconstruct` for a whole scene. The output is checked as the
// command line checks it, before any work: a file where the folder should be, or a folder that
// is, lies in or holds the scene. Returns the folder's vkdps.Reconstruction with the run's report.
py::object reconstruct_scene(const py::object& scene, const py::object& out, const py::object& weights,
                             const std::string& method, const std::string& device, const py::object& min_depth,
                             const py::object& labels, const py::object& neighbours, const std::string& size,
                             const py::object& scale, const std::vector<std::string>& views, bool quiet) {
  const vkdps::recon::ReconstructOptions o = reconstruct_options(scene, out, weights, method, device, min_depth, labels,
                                                                 neighbours, size, scale, views, quiet);
  vkdps::check_output_directory(o.out);
  vkdps::recon::ReconstructReport report;
  {
    py::gil_scoped_release released;
    report = vkdps::recon::reconstruct(o);
  }
  if (report.exit_code() != 0)
    throw vkdps::Error(vkdps::ErrorCode::Validation, "reconstruct: the Vulkan validation layer reported messages");
  return vkdps::python::reconstruction_object(o.out, std::move(report));
}

void bind_reconstruct(py::module_& m) {
  vkdps::python::bind_reconstruction_types(m);
  m.def(
      "read_reconstruction",
      [](const py::object& out) {
        return vkdps::python::reconstruction_object(path_argument(out, "out"), std::nullopt);
      },
      py::arg("out"),
      "What `vkdps reconstruct SCENE -o OUT` left in OUT: its record (scene, method, size, unit, views) and each "
      "view's depth, confidence, normals and mask, and the fused cloud, as numpy arrays");
  m.def("reconstruct", &reconstruct_scene, py::arg("scene"), py::arg("out"), py::arg("weights") = "",
        py::arg("method") = "dpsnet", py::arg("device") = "", py::arg("min_depth") = py::none(),
        py::arg("labels") = vkdps::kDefaultLabels, py::arg("neighbours") = 0, py::arg("size") = "",
        py::arg("scale") = py::none(), py::arg("views") = std::vector<std::string>{}, py::arg("quiet") = true,
        "vkdps reconstruct: every view's depth and confidence under out/, then the fused cloud fused.ply and "
        "COLMAP's dense workspace out/colmap; a rerun skips complete views. Returns out's vkdps.Reconstruction, "
        "whose .report says what the run did");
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
  bind_depth_files(m);
  bind_reconstruct(m);
}
