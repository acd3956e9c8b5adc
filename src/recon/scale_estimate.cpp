#include "recon/scale_estimate.hpp"

#include <Eigen/Geometry>
#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>

#include "recon/camera_matrices.hpp"
#include "recon/reconstruct.hpp"
#include "recon/view_selection.hpp"
#include "util/atomic_file.hpp"
#include "util/bounded_file.hpp"
#include "util/paths.hpp"
#include "util/text.hpp"
#include "util/text_file.hpp"
#include "vkdps/io/depth_io.hpp"
#include "vkdps/io/image.hpp"
#include "vkdps/io/reconstruction.hpp"

namespace vkdps::recon {
namespace fs = std::filesystem;
namespace {

[[noreturn]] void bad_input(const std::string& what) { throw Error(ErrorCode::InvalidInput, what); }
[[noreturn]] void bad_argument(const std::string& what) { throw Error(ErrorCode::InvalidArgument, what); }

std::string number_text(double value) {
  char text[32];
  std::snprintf(text, sizeof text, "%.9g", value);
  return text;
}

std::string point_text(const ImagePoint& p) {
  char text[64];
  std::snprintf(text, sizeof text, "(%.9g, %.9g)", p.u, p.v);
  return text;
}

// The median of the valid depths (finite, positive) within kDepthWindowRadius
// pixels of (x, y), a position in the depth map's pixels; 0 samples when none.
MeasuredPoint window_depth(const DepthMap& depth, double x, double y) {
  const long cx = std::lround(x), cy = std::lround(y);
  std::vector<float> valid;
  for (long row = cy - kDepthWindowRadius; row <= cy + kDepthWindowRadius; ++row)
    for (long col = cx - kDepthWindowRadius; col <= cx + kDepthWindowRadius; ++col) {
      if (row < 0 || col < 0 || row >= depth.height || col >= depth.width) continue;
      const float z = depth.values[static_cast<size_t>(row) * depth.width + col];
      if (std::isfinite(z) && z > 0) valid.push_back(z);
    }
  MeasuredPoint point;
  point.samples = valid.size();
  if (valid.empty()) return point;
  const auto middle = valid.begin() + static_cast<std::ptrdiff_t>(valid.size() / 2);
  std::nth_element(valid.begin(), middle, valid.end());
  point.depth = *middle;
  if (valid.size() % 2 == 0) point.depth = 0.5 * (point.depth + *std::max_element(valid.begin(), middle));
  return point;
}

// The view `name` of a reconstruction, after checking it was reconstructed.
const io::ReconstructionView& reconstructed_view(const io::Reconstruction& reconstruction, const std::string& name) {
  for (const io::ReconstructionView& view : reconstruction.views)
    if (view.name == name) return view;
  std::vector<std::string> names;
  for (const io::ReconstructionView& view : reconstruction.views) names.push_back(view.name);
  bad_argument("view " + printable(name, 200) + " was not reconstructed in " + reconstruction.folder +
               " (its views: " + first_few(names) + ")");
}

// The depth map of a view at the reconstruction's size, checked against it.
DepthMap view_depth(const std::string& path, const ViewSize& size) {
  std::error_code absent;
  if (!fs::exists(path, absent)) bad_input(path + ": no depth map (a shard still running or failed?)");
  DepthMap depth = io::read_depth(path);
  if (depth.width != size.width || depth.height != size.height)
    bad_input(path + ": " + std::to_string(depth.width) + "x" + std::to_string(depth.height) +
              ", not the reconstruction's " + std::to_string(size.width) + "x" + std::to_string(size.height));
  return depth;
}

// One point: its depth from the window around it, back-projected to the world
// (X = R^T (z K^-1 p - t)), all in the scene file's units.
MeasuredPoint measure_point(const io::SceneView& view, const ViewSize& own, const ViewSize& size, const DepthMap& depth,
                            const ImagePoint& p, int index, double recorded_scale) {
  const std::string which = "point " + std::to_string(index + 1) + " " + point_text(p) + " of " + view.name;
  if (!(p.u >= -0.5 && p.v >= -0.5 && p.u < own.width - 0.5 && p.v < own.height - 0.5))
    bad_argument(which + " lies outside its " + std::to_string(own.width) + "x" + std::to_string(own.height) +
                 " image (pixel centres at integers)");
  // The depth map's pixels: the image plane scaled about its edge at -0.5 (vkdps::scale_intrinsics).
  const double x = (p.u + 0.5) * size.width / own.width - 0.5, y = (p.v + 0.5) * size.height / own.height - 0.5;
  MeasuredPoint point = window_depth(depth, x, y);
  if (point.samples == 0)
    bad_input(which + " has no valid depth within " + std::to_string(kDepthWindowRadius) +
              " pixels in its depth map; pick a point on a textured surface that the reconstruction kept");
  if (recorded_scale > 0) point.depth /= recorded_scale;  // metres back to the file's units
  const Eigen::Vector3d camera = point.depth * (intrinsics_of(size.K).inverse() * Eigen::Vector3d(x, y, 1));
  const Eigen::Vector3d world = rotation_of(view.pose).transpose() * (camera - translation_of(view.pose));
  point.world = {world.x(), world.y(), world.z()};
  return point;
}

}  // namespace

DistanceScale scale_from_distance(const std::string& out, const KnownDistance& distance) {
  if (!(std::isfinite(distance.metres) && distance.metres > 0))
    bad_argument("the known distance " + number_text(distance.metres) + " is not a positive number of metres");
  const io::Reconstruction record = io::read_reconstruction(out);
  const io::ReconstructionView& reconstructed = reconstructed_view(record, distance.view);
  const io::Scene scene = io::load_scene(record.scene);  // the file's units: S is relative to them
  if (reconstructed.index >= scene.views.size() || scene.views[reconstructed.index].name != reconstructed.name)
    bad_input(out + ": view " + printable(reconstructed.name, 200) + " is not in its scene " + record.scene);
  const io::SceneView& view = scene.views[reconstructed.index];
  const ViewSize own = view_size(view, 0, 0), size = view_size(view, record.width, record.height);
  const DepthMap depth = view_depth(reconstructed.depth, size);
  DistanceScale scale;
  scale.scene = record.scene;
  scale.recorded_scale = record.scale;
  for (int i = 0; i < 2; ++i)
    scale.points[i] = measure_point(view, own, size, depth, distance.points[i], i, record.scale);
  const auto& a = scale.points[0].world;
  const auto& b = scale.points[1].world;
  scale.model_distance = std::hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]);
  if (!(scale.model_distance > 0 && std::isfinite(scale.model_distance)))
    bad_argument("points 1 " + point_text(distance.points[0]) + " and 2 " + point_text(distance.points[1]) + " of " +
                 view.name + " are one point in the model; pick two points apart");
  scale.metres_per_unit = distance.metres / scale.model_distance;
  return scale;
}

namespace {

// Reference files list one line per image: a few MB hold a million.
constexpr TextLimits kReferenceText{size_t{1} << 16, uint64_t{256} << 20};

double parse_coordinate(const TextFile& file, std::string_view token, const char* axis) {
  double value = 0;
  if (token.size() > 1 && token[0] == '+') token.remove_prefix(1);
  const auto [end, status] = std::from_chars(token.data(), token.data() + token.size(), value);
  if (status != std::errc() || end != token.data() + token.size() || !std::isfinite(value))
    file.error("expected a finite number for " + std::string(axis) + ", found '" + printable(token, 40) + "'");
  return value;
}

}  // namespace

std::vector<ReferenceCentre> read_reference_centres(const std::string& path) {
  TextFile file(path, kReferenceText, "a reference file");
  std::vector<ReferenceCentre> centres;
  std::string line;
  while (file.next(line)) {
    const std::vector<std::string_view> fields = split_fields(line);
    if (fields.empty() || fields[0][0] == '#') continue;
    if (fields.size() != 4)
      file.error("expected IMAGE_NAME X Y Z (4 fields), found " + std::to_string(fields.size()) +
                 (fields.size() > 4 ? " (an image name with spaces is not supported)" : ""));
    ReferenceCentre centre{std::string(fields[0]), {}, file.line_number()};
    static const char* const kAxes[] = {"X", "Y", "Z"};
    for (int k = 0; k < 3; ++k) centre.centre[k] = parse_coordinate(file, fields[k + 1], kAxes[k]);
    centres.push_back(std::move(centre));
  }
  return centres;
}

namespace {

// Why the points (columns) do not fix a similarity: "" when they do. Coincident
// when their spread vanishes beside their magnitude, collinear when their
// second principal extent vanishes beside the first.
std::string degeneracy(const Eigen::Matrix3Xd& points) {
  const Eigen::Matrix3Xd centred = points.colwise() - points.rowwise().mean();
  const Eigen::Vector3d extents = Eigen::JacobiSVD<Eigen::Matrix3Xd>(centred).singularValues();
  const double magnitude = points.cwiseAbs().maxCoeff();
  if (!(extents[0] > 1e-12 * magnitude)) return "coincide";
  if (!(extents[1] > 1e-6 * extents[0])) return "lie on one line";
  return "";
}

// The model's camera centres (C = -R^T t) of the named images, in the file's order.
Eigen::Matrix3Xd model_centres(const io::Scene& scene, const std::vector<ReferenceCentre>& centres,
                               const std::string& path) {
  std::map<std::string, size_t> index_of, line_of;
  for (size_t i = 0; i < scene.views.size(); ++i) index_of.emplace(scene.views[i].name, i);
  Eigen::Matrix3Xd model(3, centres.size());
  for (size_t i = 0; i < centres.size(); ++i) {
    const std::string at = path + ":" + std::to_string(centres[i].line) + ": ";
    const auto view = index_of.find(centres[i].name);
    if (view == index_of.end())
      bad_input(at + "image " + printable(centres[i].name, 200) + " is not in the scene " + scene.root + " (" +
                std::to_string(scene.views.size()) + " images, first: " + scene.views.front().name + ")");
    if (const auto [seen, added] = line_of.emplace(centres[i].name, centres[i].line); !added)
      bad_input(at + "image " + printable(centres[i].name, 200) + " is given again (first on line " +
                std::to_string(seen->second) + ")");
    const auto& pose = scene.views[view->second].pose;
    model.col(static_cast<Eigen::Index>(i)) = -rotation_of(pose).transpose() * translation_of(pose);
  }
  return model;
}

}  // namespace

ReferenceScale scale_from_reference(const io::Scene& scene, const std::vector<ReferenceCentre>& centres,
                                    const std::string& path) {
  const Eigen::Matrix3Xd model = model_centres(scene, centres, path);
  if (centres.size() < 3)
    bad_input(path + ": " + std::to_string(centres.size()) +
              " image(s) with a centre; a scale, rotation and shift need at least 3 whose centres are not on one line");
  Eigen::Matrix3Xd reference(3, centres.size());
  for (size_t i = 0; i < centres.size(); ++i)
    reference.col(static_cast<Eigen::Index>(i)) = Eigen::Vector3d(centres[i].centre.data());
  if (const std::string why = degeneracy(reference); !why.empty())
    bad_input(path + ": the " + std::to_string(centres.size()) + " reference centres " + why +
              "; the fit needs at least 3 that are not on one line");
  if (const std::string why = degeneracy(model); !why.empty())
    bad_input(path + ": the model's centres of its " + std::to_string(centres.size()) + " images " + why +
              "; the fit needs at least 3 that are not on one line");
  const Eigen::Matrix4d fit = Eigen::umeyama(model, reference, true);
  ReferenceScale scale;
  scale.metres_per_unit = fit.topLeftCorner<3, 3>().col(0).norm();
  const Eigen::Matrix3Xd mapped = (fit.topLeftCorner<3, 3>() * model).colwise() + fit.topRightCorner<3, 1>();
  double squares = 0;
  for (Eigen::Index i = 0; i < mapped.cols(); ++i) {
    scale.residual_metres.push_back((mapped.col(i) - reference.col(i)).norm());
    squares += scale.residual_metres.back() * scale.residual_metres.back();
  }
  scale.rms_metres = std::sqrt(squares / static_cast<double>(mapped.cols()));
  return scale;
}

namespace {

std::string absolute_text(const std::string& path) { return fs::absolute(path).lexically_normal().string(); }

// Names from a scene or a file may be any bytes: JSON holds them with invalid UTF-8 replaced.
std::string json_text(const nlohmann::ordered_json& json) {
  return json.dump(2, ' ', false, nlohmann::ordered_json::error_handler_t::replace) + "\n";
}

}  // namespace

std::string distance_scale_json(const DistanceScale& scale, const KnownDistance& distance, const std::string& out) {
  nlohmann::ordered_json json{
      {"metres_per_unit", scale.metres_per_unit},
      {"computed_from", "distance"},
      {"scene", scale.scene},
      {"reconstruction", absolute_text(out)},
      {"view", distance.view},
      {"points", {{distance.points[0].u, distance.points[0].v}, {distance.points[1].u, distance.points[1].v}}},
      {"length_metres", distance.metres},
      {"model_distance", scale.model_distance}};
  return json_text(json);
}

std::string reference_scale_json(const ReferenceScale& scale, const std::vector<ReferenceCentre>& centres,
                                 const std::string& scene, const std::string& path) {
  nlohmann::ordered_json residuals = nlohmann::ordered_json::object();
  for (size_t i = 0; i < centres.size(); ++i) residuals[centres[i].name] = scale.residual_metres[i];
  nlohmann::ordered_json json{{"metres_per_unit", scale.metres_per_unit},
                              {"computed_from", "reference"},
                              {"scene", absolute_text(scene)},
                              {"reference_file", absolute_text(path)},
                              {"images", centres.size()},
                              {"rms_residual_metres", scale.rms_metres},
                              {"residual_metres", residuals}};
  return json_text(json);
}

void check_scale_file_output(const std::string& path, const std::string& scene) {
  check_output_file(path);
  const fs::path folder = fs::absolute(path).parent_path();
  check_output_apart(folder.string(), "the scale file's folder", scene, "the scene", false);
}

void write_scale_file(const std::string& path, const std::string& text, const std::string& scene) {
  check_scale_file_output(path, scene);
  write_file_atomically(path, std::vector<uint8_t>(text.begin(), text.end()));
}

namespace {

// A scale file is a few hundred bytes, a reference fit's a line per image.
constexpr uint64_t kMaxScaleFileBytes = uint64_t{64} << 20;
constexpr int kMaxScaleFileDepth = 4;

}  // namespace

double read_scale_file(const std::string& path) {
  const std::vector<uint8_t> bytes = read_file_bounded(path, kMaxScaleFileBytes, "a scale file");
  const auto bounded = [&](int depth, nlohmann::json::parse_event_t, nlohmann::json&) {
    if (depth > kMaxScaleFileDepth) bad_input(path + ": nested too deep; not a scale file written by vkdps scale");
    return true;
  };
  double value = 0;
  try {
    const nlohmann::json json = nlohmann::json::parse(bytes.begin(), bytes.end(), bounded);
    const nlohmann::json& field = json.at("metres_per_unit");
    if (!field.is_number()) bad_input(path + ": metres_per_unit is not a number");
    value = field.get<double>();
  } catch (const nlohmann::json::exception& e) {
    bad_input(path + ": not a scale file written by vkdps scale (" + e.what() + ")");
  }
  if (!(std::isfinite(value) && value > 0 && value <= kMaxScale))
    bad_input(path + ": metres_per_unit " + number_text(value) + " is not a number in (0, 1e30]");
  return value;
}

}  // namespace vkdps::recon
