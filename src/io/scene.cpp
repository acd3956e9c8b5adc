#include "vkdps/io/scene.hpp"

#include <Eigen/Geometry>
#include <algorithm>
#include <cctype>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <string_view>

#include "util/text.hpp"
#include "util/text_file.hpp"
#include "vkdps/error.hpp"
#include "vkdps/io/image.hpp"

namespace vkdps::io {
namespace {

namespace fs = std::filesystem;

// No scene file has lines this long (a COLMAP POINTS2D line of 100k features
// is ~3 MB); the cap keeps a binary file without newlines from being read
// into one huge string.
constexpr size_t kMaxLineBytes = size_t{64} << 20;
// R^T R may deviate from I by this much: poses printed with 7 significant
// digits are orthonormal to ~1e-6, anything worse is not a rotation.
constexpr double kRotationTolerance = 1e-3;
// Slack for the constant entries of K (0 0 1 in the last row), which a
// matrix product may leave a rounding error away from exact.
constexpr double kIntrinsicsTolerance = 1e-9;
constexpr size_t kMaxListedNames = 20;
// How much of a token from a possibly binary file a message shows.
constexpr size_t kShownChars = 40;

[[noreturn]] void fail(const std::string& what) { throw Error(ErrorCode::InvalidInput, what); }

std::string format_number(double value) {
  char text[32];
  std::snprintf(text, sizeof text, "%.9g", value);
  return text;
}

// Scene files of any real size fit (a COLMAP images.txt of 10,000 images with
// 100k features each is ~30 GB, far beyond what a run can hold anyway).
constexpr TextLimits kSceneText{kMaxLineBytes, uint64_t{64} << 30};

TextFile open_text(const fs::path& path) { return TextFile(path.string(), kSceneText, "a scene file"); }

double parse_number(const TextFile& file, std::string_view token, const std::string& what) {
  std::string_view text = token;
  // printf-style writers may emit "+1.5", which from_chars does not accept.
  if (text.size() > 1 && text[0] == '+' && text[1] != '-' && text[1] != '+') text.remove_prefix(1);
  double value = 0;
  const auto [end, status] = std::from_chars(text.data(), text.data() + text.size(), value);
  if (status == std::errc::result_out_of_range) {
    file.error(what + " '" + printable(token, kShownChars) + "' is out of the range of a double");
  }
  if (status != std::errc() || end != text.data() + text.size()) {
    file.error("expected a number for " + what + ", found '" + printable(token, kShownChars) + "'");
  }
  if (!std::isfinite(value)) file.error(what + " is not finite ('" + printable(token, kShownChars) + "')");
  return value;
}

uint64_t parse_unsigned(const TextFile& file, std::string_view token, const std::string& what) {
  uint64_t value = 0;
  const auto [end, status] = std::from_chars(token.data(), token.data() + token.size(), value);
  if (status != std::errc() || end != token.data() + token.size()) {
    file.error("expected a non-negative integer for " + what + ", found '" + printable(token, kShownChars) + "'");
  }
  return value;
}

std::string lowercase(std::string text) {
  std::transform(text.begin(), text.end(), text.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return text;
}

bool is_file(const fs::path& path) {
  std::error_code ignored;
  return fs::is_regular_file(path, ignored);
}

// Empty when the 3x3 part of `pose` is a rotation, else what is wrong with it.
std::string rotation_problem(const std::array<double, 12>& pose) {
  Eigen::Matrix3d R;
  R << pose[0], pose[1], pose[2], pose[4], pose[5], pose[6], pose[8], pose[9], pose[10];
  const double deviation = (R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
  if (!(deviation <= kRotationTolerance)) {
    return "the 3x3 part is not a rotation (max |R^T R - I| = " + format_number(deviation) + ")";
  }
  if (R.determinant() < 0) return "the 3x3 part is a reflection, not a rotation (det R = -1)";
  return "";
}

std::string list_names(const std::vector<SceneView>& views) {
  std::string out;
  for (size_t i = 0; i < views.size() && i < kMaxListedNames; ++i) {
    out += (i ? ", " : "") + views[i].name;
  }
  if (views.size() > kMaxListedNames) {
    out += " and " + std::to_string(views.size() - kMaxListedNames) + " more";
  }
  return out;
}

// --- DeMoN / DPSNet folders --------------------------------------------------

// The numbers of a data line, or nothing for a blank or comment line; '#'
// starts a comment anywhere, as in np.genfromtxt.
std::vector<std::string_view> data_tokens(std::string_view line) {
  return split_fields(line.substr(0, line.find('#')));
}

std::array<double, 9> read_demon_intrinsics(const fs::path& path) {
  TextFile file = open_text(path);
  std::array<double, 9> K{};
  int rows = 0;
  std::string line;
  while (file.next(line)) {
    const auto tokens = data_tokens(line);
    if (tokens.empty()) continue;
    if (rows == 3) file.error("unexpected fourth row; cam.txt holds the 3x3 intrinsic matrix K");
    if (tokens.size() != 3) {
      file.error("expected 3 numbers (row " + std::to_string(rows + 1) + " of the 3x3 K), found " +
                 std::to_string(tokens.size()));
    }
    double* row = &K[3 * rows];
    for (int col = 0; col < 3; ++col) {
      row[col] = parse_number(file, tokens[col], "K(" + std::to_string(rows + 1) + "," + std::to_string(col + 1) + ")");
    }
    auto require_constant = [&](int col, double expected) {
      if (std::abs(row[col] - expected) > kIntrinsicsTolerance) {
        file.error("K must be [fx s cx; 0 fy cy; 0 0 1] but K(" + std::to_string(rows + 1) + "," +
                   std::to_string(col + 1) + ") is " + format_number(row[col]));
      }
      row[col] = expected;
    };
    if (rows == 0 && !(row[0] > 0)) file.error("fx = K(1,1) must be positive, is " + format_number(row[0]));
    if (rows == 1) {
      require_constant(0, 0);
      if (!(row[1] > 0)) file.error("fy = K(2,2) must be positive, is " + format_number(row[1]));
    }
    if (rows == 2) {
      require_constant(0, 0);
      require_constant(1, 0);
      require_constant(2, 1);
    }
    ++rows;
  }
  if (rows < 3) {
    fail(file.path() + ": expected the 3 rows of the 3x3 intrinsic matrix K, found " + std::to_string(rows));
  }
  return K;
}

std::vector<std::array<double, 12>> read_demon_poses(const fs::path& path) {
  TextFile file = open_text(path);
  std::vector<std::array<double, 12>> poses;
  std::string line;
  while (file.next(line)) {
    const auto tokens = data_tokens(line);
    if (tokens.empty()) continue;
    if (tokens.size() != 12) {
      file.error("expected 12 numbers (a world-to-camera 3x4 [R|t], row-major), found " +
                 std::to_string(tokens.size()));
    }
    std::array<double, 12> pose{};
    for (size_t i = 0; i < 12; ++i) {
      pose[i] = parse_number(file, tokens[i], "pose value " + std::to_string(i + 1));
    }
    if (const std::string problem = rotation_problem(pose); !problem.empty()) file.error(problem);
    poses.push_back(pose);
  }
  return poses;
}

// An image name the COLMAP text format can hold (vkdps writes a COLMAP
// workspace from any scene): no whitespace, no control characters; "" when
// it is fine, else why not.
std::string unsafe_name_reason(std::string_view name) {
  for (const char c : name) {
    const auto byte = static_cast<unsigned char>(c);
    if (byte < 0x20 || byte == 0x7f) return "holds a control character";
    if (std::isspace(byte)) return "holds whitespace";
  }
  return "";
}

Scene load_demon(const fs::path& root, const std::string& name) {
  std::vector<std::string> images;
  std::error_code error;
  for (fs::directory_iterator it(root, error), end; !error && it != end; it.increment(error)) {
    const std::string extension = lowercase(it->path().extension().string());
    if ((extension == ".jpg" || extension == ".jpeg" || extension == ".png") && is_file(it->path())) {
      images.push_back(it->path().filename().string());
    }
  }
  if (error) fail(name + ": cannot list the folder: " + error.message());
  if (images.empty()) fail(name + ": no images (*.jpg, *.jpeg, *.png) next to cam.txt");
  for (const std::string& image : images) {
    if (const std::string reason = unsafe_name_reason(image); !reason.empty()) {
      fail((root / printable(image, kShownChars)).string() + ": the image name " + reason +
           ", which a COLMAP model cannot hold; rename the file");
    }
  }
  std::sort(images.begin(), images.end());

  const std::array<double, 9> K = read_demon_intrinsics(root / "cam.txt");
  const auto poses = read_demon_poses(root / "poses.txt");
  if (poses.size() != images.size()) {
    fail(name + ": " + std::to_string(images.size()) + " images (*.jpg, *.jpeg, *.png) but " +
         (root / "poses.txt").string() + " has " + std::to_string(poses.size()) +
         " poses; it needs one line per image, in file name order");
  }
  // cam.txt's K is for each image as stored, so a view's size is its image's (read from the
  // header alone, checked against the bounds of io/image.hpp).
  Scene scene{name, "demon", {}};
  for (size_t i = 0; i < images.size(); ++i) {
    const std::string path = (root / images[i]).string();
    const ImageSize size = read_image_size(path);
    scene.views.push_back({images[i], path, K, poses[i], size.width, size.height});
  }
  return scene;
}

// --- COLMAP text models ------------------------------------------------------

struct ColmapCamera {
  std::array<double, 9> K;
  int width, height;
  size_t line;
};

int parse_size(const TextFile& file, std::string_view token, const char* what) {
  const uint64_t value = parse_unsigned(file, token, what);
  if (value == 0 || value > static_cast<uint64_t>(std::numeric_limits<int>::max())) {
    file.error(std::string(what) + " " + printable(token, kShownChars) + " is not a plausible image size");
  }
  return static_cast<int>(value);
}

std::map<uint64_t, ColmapCamera> read_colmap_cameras(const fs::path& path) {
  TextFile file = open_text(path);
  std::map<uint64_t, ColmapCamera> cameras;
  std::string line;
  while (file.next(line)) {
    const auto tokens = split_fields(line);
    if (tokens.empty() || tokens[0].front() == '#') continue;
    if (tokens.size() < 4) {
      file.error("expected CAMERA_ID MODEL WIDTH HEIGHT PARAMS..., found " + std::to_string(tokens.size()) + " fields");
    }
    const uint64_t id = parse_unsigned(file, tokens[0], "CAMERA_ID");
    const std::string model(tokens[1]);
    size_t param_count = 0;
    if (model == "PINHOLE") {
      param_count = 4;  // fx fy cx cy
    } else if (model == "SIMPLE_PINHOLE") {
      param_count = 3;  // f cx cy
    } else {
      file.error("camera model '" + printable(model, kShownChars) +
                 "' is not supported: vkdps needs distortion-free PINHOLE or SIMPLE_PINHOLE "
                 "cameras; undistort the images first with `colmap image_undistorter` and load "
                 "its output folder");
    }
    const int width = parse_size(file, tokens[2], "WIDTH");
    const int height = parse_size(file, tokens[3], "HEIGHT");
    if (tokens.size() != 4 + param_count) {
      file.error(model + " takes " + std::to_string(param_count) + " parameters, found " +
                 std::to_string(tokens.size() - 4));
    }
    std::vector<double> params;
    for (size_t i = 0; i < param_count; ++i) {
      params.push_back(parse_number(file, tokens[4 + i], model + " parameter " + std::to_string(i + 1)));
    }
    const double fx = params[0];
    const double fy = param_count == 4 ? params[1] : params[0];
    const double cx = params[param_count - 2] - kColmapPixelCentre;
    const double cy = params[param_count - 1] - kColmapPixelCentre;
    if (!(fx > 0) || !(fy > 0)) {
      file.error("focal lengths must be positive, found " + format_number(fx) + " and " + format_number(fy));
    }
    const auto [it, inserted] =
        cameras.try_emplace(id, ColmapCamera{{fx, 0, cx, 0, fy, cy, 0, 0, 1}, width, height, file.line_number()});
    if (!inserted) {
      file.error("CAMERA_ID " + std::to_string(id) + " defined twice (first on line " +
                 std::to_string(it->second.line) + ")");
    }
  }
  return cameras;
}

std::string list_camera_ids(const std::map<uint64_t, ColmapCamera>& cameras) {
  if (cameras.empty()) return "none";
  std::string out;
  size_t listed = 0;
  for (const auto& [id, camera] : cameras) {
    if (listed == kMaxListedNames) return out + " and " + std::to_string(cameras.size() - listed) + " more";
    out += (listed++ ? ", " : "") + std::to_string(id);
  }
  return out;
}

// The image lines read so far, by IMAGE_ID and by normalised NAME, each with
// its line number, so that a second listing names the first.
struct ColmapListed {
  std::map<uint64_t, size_t> image_ids;
  std::map<std::string, size_t> names;
};

// A quaternion that normalises to a rotation: non-zero and finite.
void check_quaternion(const TextFile& file, const double (&v)[7]) {
  const double norm = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2] + v[3] * v[3]);
  if (!(norm > 1e-6) || !std::isfinite(norm)) {
    file.error("quaternion (" + format_number(v[0]) + ", " + format_number(v[1]) + ", " + format_number(v[2]) + ", " +
               format_number(v[3]) + ") has a zero or non-finite norm and is no rotation");
  }
}

// NAME as a path inside the images folder, normalised, and listed once.
std::string colmap_image_name(const TextFile& file, const std::string& listed_name, ColmapListed& listed) {
  // NAME is relative to the images folder (COLMAP's image_path): an absolute
  // path or a ".." would let a hostile model make vkdps read any file.
  const fs::path relative_name(listed_name);
  if (relative_name.is_absolute() ||
      std::find(relative_name.begin(), relative_name.end(), fs::path("..")) != relative_name.end()) {
    file.error("image name " + printable(listed_name, kShownChars) + " is not a path inside the images folder");
  }
  if (const std::string reason = unsafe_name_reason(listed_name); !reason.empty()) {
    file.error("image name " + printable(listed_name, kShownChars) + " " + reason);
  }
  // "./a.png" and ".//a.png" are a.png: one image, one set of outputs.
  const std::string image_name = relative_name.lexically_normal().generic_string();
  if (const auto [it, inserted] = listed.names.try_emplace(image_name, file.line_number()); !inserted) {
    file.error("image " + printable(listed_name, kShownChars) + " listed twice (first on line " +
               std::to_string(it->second) + (listed_name == image_name ? "" : ", as " + image_name) + ")");
  }
  return image_name;
}

// One image line of images.txt (IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME)
// as a view.
SceneView read_colmap_image(const TextFile& file, const std::vector<std::string_view>& tokens, const fs::path& root,
                            const std::map<uint64_t, ColmapCamera>& cameras, ColmapListed& listed) {
  if (tokens.size() != 10) {
    file.error("expected IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME, found " + std::to_string(tokens.size()) +
               " fields" + (tokens.size() > 10 ? " (image names with spaces are not supported)" : ""));
  }
  const uint64_t image_id = parse_unsigned(file, tokens[0], "IMAGE_ID");
  if (const auto [it, inserted] = listed.image_ids.try_emplace(image_id, file.line_number()); !inserted) {
    file.error("IMAGE_ID " + std::to_string(image_id) + " listed twice (first on line " + std::to_string(it->second) +
               ")");
  }
  const char* const fields[] = {"QW", "QX", "QY", "QZ", "TX", "TY", "TZ"};
  double v[7];
  for (size_t i = 0; i < 7; ++i) v[i] = parse_number(file, tokens[1 + i], fields[i]);
  const uint64_t camera_id = parse_unsigned(file, tokens[8], "CAMERA_ID");
  const std::string listed_name(tokens[9]);
  check_quaternion(file, v);
  const auto camera = cameras.find(camera_id);
  if (camera == cameras.end()) {
    file.error("unknown CAMERA_ID " + std::to_string(camera_id) + " (" + (root / "sparse" / "cameras.txt").string() +
               " defines: " + list_camera_ids(cameras) + ")");
  }
  const std::string image_name = colmap_image_name(file, listed_name, listed);
  const fs::path image_path = root / "images" / image_name;
  if (!is_file(image_path)) file.error("image file " + image_path.string() + " does not exist");

  // COLMAP stores Hamilton quaternions, QW first, rotating world into camera.
  const Eigen::Matrix3d R = Eigen::Quaterniond(v[0], v[1], v[2], v[3]).normalized().toRotationMatrix();
  const ColmapCamera& intrinsics = camera->second;
  SceneView view{image_name, image_path.string(), intrinsics.K, {}, intrinsics.width, intrinsics.height, image_id};
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) view.pose[4 * r + c] = R(r, c);
    view.pose[4 * r + 3] = v[4 + r];
  }
  return view;
}

Scene load_colmap(const fs::path& root, const std::string& name) {
  const fs::path images_txt = root / "sparse" / "images.txt";
  if (!is_file(images_txt)) {
    fail(images_txt.string() + ": missing; a COLMAP text model needs sparse/cameras.txt and sparse/images.txt");
  }
  const auto cameras = read_colmap_cameras(root / "sparse" / "cameras.txt");
  TextFile file = open_text(images_txt);
  Scene scene{name, "colmap", {}};
  ColmapListed listed;
  size_t points_of_line = 0;  // the image line whose POINTS2D line comes next, or 0
  std::string line;
  while (file.next(line)) {
    const auto tokens = split_fields(line);
    if (points_of_line != 0) {
      // The points are not needed, but a line that is not triples means the
      // two-lines-per-image layout is off and later images would be misread.
      if (tokens.size() % 3 != 0) {
        file.error("expected the POINTS2D line (X Y POINT3D_ID triples) of the image on line " +
                   std::to_string(points_of_line) + ", found " + std::to_string(tokens.size()) + " fields");
      }
      points_of_line = 0;
      continue;
    }
    if (tokens.empty() || tokens[0].front() == '#') continue;
    scene.views.push_back(read_colmap_image(file, tokens, root, cameras, listed));
    points_of_line = file.line_number();
  }
  if (scene.views.empty()) fail(images_txt.string() + ": lists no images");
  return scene;
}

}  // namespace

Scene load_scene(const std::string& path) {
  const fs::path root(path);
  std::error_code error;
  const fs::file_status status = fs::status(root, error);
  if (status.type() == fs::file_type::not_found) fail(path + ": no such scene folder");
  if (error) fail(path + ": " + error.message());
  if (!fs::is_directory(status)) fail(path + ": not a folder; a scene is a folder");

  if (is_file(root / "sparse" / "cameras.txt")) return load_colmap(root, path);
  if (is_file(root / "sparse" / "cameras.bin")) {
    const std::string convert = "colmap model_converter --input_path sparse --output_path sparse --output_type TXT";
    fail(path + ": has a binary COLMAP model; convert it to text with `" + convert + "`");
  }
  const bool has_cam = is_file(root / "cam.txt");
  const bool has_poses = is_file(root / "poses.txt");
  if (has_cam && has_poses) return load_demon(root, path);
  if (has_cam || has_poses) {
    fail(path + ": has " + (has_cam ? "cam.txt but no poses.txt" : "poses.txt but no cam.txt") +
         "; a DeMoN scene folder needs both");
  }
  fail(path + ": not a scene folder (expected cam.txt + poses.txt, or sparse/cameras.txt + sparse/images.txt)");
}

void rescale(Scene& scene, double metres_per_unit) {
  if (!(std::isfinite(metres_per_unit) && metres_per_unit > 0)) {
    throw Error(ErrorCode::InvalidArgument,
                "the scale must be a finite positive number of metres per unit, got " + format_number(metres_per_unit));
  }
  for (SceneView& view : scene.views) {
    for (const int i : {3, 7, 11}) view.pose[i] *= metres_per_unit;
  }
  scene.metres_per_unit *= metres_per_unit;
}

ViewSelection select_views(const Scene& scene, const std::string& ref_name, const std::vector<std::string>& src_names) {
  if (scene.views.size() < 2) {
    fail("scene " + scene.root + " has only " + (scene.views.empty() ? "no" : "one") +
         " image; DPSNet needs at least one source view");
  }
  auto find = [&scene](const std::string& name, const char* role) {
    for (size_t i = 0; i < scene.views.size(); ++i) {
      if (scene.views[i].name == name) return i;
    }
    throw Error(ErrorCode::InvalidArgument, "no " + std::string(role) + " image '" + name + "' in scene " + scene.root +
                                                "; its images are: " + list_names(scene.views));
  };
  ViewSelection selection;
  selection.reference = ref_name.empty() ? 0 : find(ref_name, "reference");
  if (src_names.empty()) {
    for (size_t i = 0; i < scene.views.size(); ++i) {
      if (i != selection.reference) selection.sources.push_back(i);
    }
    return selection;
  }
  for (const std::string& name : src_names) {
    const size_t index = find(name, "source");
    if (index == selection.reference) {
      throw Error(ErrorCode::InvalidArgument,
                  "source image '" + name + "' is the reference image; a view cannot be its own source");
    }
    if (std::find(selection.sources.begin(), selection.sources.end(), index) != selection.sources.end()) {
      throw Error(ErrorCode::InvalidArgument, "source image '" + name + "' is given twice");
    }
    selection.sources.push_back(index);
  }
  return selection;
}

void check_image_size(const SceneView& view, int width, int height) {
  if (view.width == 0 && view.height == 0) return;
  if (width != view.width || height != view.height) {
    fail(view.image_path + ": the image is " + std::to_string(width) + "x" + std::to_string(height) +
         " but its camera was calibrated for " + std::to_string(view.width) + "x" + std::to_string(view.height) +
         "; the intrinsics would not fit it");
  }
}

}  // namespace vkdps::io
