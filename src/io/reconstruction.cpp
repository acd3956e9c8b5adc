#include "vkdps/io/reconstruction.hpp"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <nlohmann/json.hpp>

#include "util/bounded_file.hpp"
#include "vkdps/io/image.hpp"
#include "vkdps/error.hpp"

namespace vkdps::io {
namespace {

namespace fs = std::filesystem;

[[noreturn]] void bad_input(const std::string& what) { throw Error(ErrorCode::InvalidInput, what); }

// reconstruct.json lists the settings and a short record per view: the cap is
// far above any scene's.
constexpr uint64_t kMaxRecordBytes = uint64_t{64} << 20;
// It nests three deep (the record, its views, a view); the parser recurses
// once per level and costs memory per open bracket, so text nested deeper
// than this is refused by a scan before it is parsed.
constexpr size_t kMaxRecordDepth = 8;
// The most parse events (a key, a value, an array's or object's start and end)
// it may hold: about ten a view, for far more views than a scene has. Each
// parsed value costs tens of bytes, so this bounds what a file of small values
// costs once parsed, which its byte cap alone would not.
constexpr size_t kMaxRecordEvents = size_t{1} << 22;
constexpr int64_t kMaxViews = int64_t{1} << 30;  // a view's index in its scene

std::string number_text(double value) {
  char text[32];
  std::snprintf(text, sizeof text, "%g", value);
  return text;
}

// Throws InvalidInput naming `path` when `text` nests arrays or objects deeper
// than kMaxRecordDepth (brackets inside strings are skipped).
void check_json_depth(const std::string& path, const std::string& text) {
  size_t depth = 0;
  bool in_string = false;
  for (size_t i = 0; i < text.size(); ++i) {
    const char c = text[i];
    if (in_string) {
      if (c == '\\')
        ++i;
      else if (c == '"')
        in_string = false;
    } else if (c == '"') {
      in_string = true;
    } else if (c == '[' || c == '{') {
      if (++depth > kMaxRecordDepth)
        bad_input(path + ": nested deeper than " + std::to_string(kMaxRecordDepth) + " levels at byte " +
                  std::to_string(i) + "; not a reconstruct.json written by vkdps reconstruct");
    } else if ((c == ']' || c == '}') && depth > 0) {
      --depth;
    }
  }
}

// The file parsed, within its byte, depth and event bounds.
nlohmann::json parse_record(const std::string& path) {
  const std::vector<uint8_t> bytes = read_file_bounded(path, kMaxRecordBytes, "a reconstruct.json");
  const std::string text(bytes.begin(), bytes.end());
  check_json_depth(path, text);
  size_t events = 0;
  const auto count = [&](int, nlohmann::json::parse_event_t, nlohmann::json&) {
    if (++events > kMaxRecordEvents)
      bad_input(path + ": more than " + std::to_string(kMaxRecordEvents) +
                " JSON values; not a reconstruct.json written by vkdps reconstruct");
    return true;
  };
  return nlohmann::json::parse(text, count);
}

// `value`, refused naming `field` unless it is in [lowest, highest] (`range`).
double number_in(const std::string& path, const std::string& field, double value, double lowest, double highest,
                 const std::string& range) {
  if (!(value >= lowest && value <= highest))
    bad_input(path + ": " + field + " " + number_text(value) + " is not a number from " + range);
  return value;
}

// The JSON number `value` as an integer, refused naming `field` unless it is
// one in [0, highest]: read as a double first, so that no value converts out
// of range.
int64_t count_in(const std::string& path, const std::string& field, const nlohmann::json& value, int64_t highest) {
  if (!value.is_number()) bad_input(path + ": " + field + " is not a number; not a reconstruct.json written by vkdps");
  const double number = value.get<double>();
  if (!(number >= 0 && number <= static_cast<double>(highest) && number == std::floor(number)))
    bad_input(path + ": " + field + " " + number_text(number) + " is not an integer from 0 to " +
              std::to_string(highest));
  return static_cast<int64_t>(number);
}

Method method_of(const std::string& path, const std::string& name) {
  try {
    return parse_method(name);
  } catch (const Error& e) {
    bad_input(path + ": " + e.what());
  }
}

std::string output_stem(const std::string& name) { return fs::path(name).replace_extension("").string(); }

// "m" with a scale or for a DeMoN folder, "units" for a COLMAP model in its
// own units (io::depth_unit), "" when the scene folder is not there.
std::string unit_of(const std::string& scene, double scale) {
  if (scale > 0) return "m";
  std::error_code ignored;
  if (fs::is_regular_file(fs::path(scene) / "sparse" / "cameras.txt", ignored)) return "units";
  if (fs::is_regular_file(fs::path(scene) / "cam.txt", ignored)) return "m";
  return "";
}

// A view's record, and the paths of its files under `out`.
ReconstructionView read_view(const std::string& path, const nlohmann::json& view, const fs::path& out,
                             const Reconstruction& record) {
  ReconstructionView v;
  v.name = view.at("name").get<std::string>();
  v.stem = output_stem(v.name);
  if (view.contains("stem") && view.at("stem").get<std::string>() != v.stem)
    bad_input(path + ": view " + v.name + " has the stem '" + view.at("stem").get<std::string>() + "', not '" + v.stem +
              "'; not a reconstruct.json written by vkdps reconstruct");
  v.index = static_cast<size_t>(count_in(path, "the index of view " + v.name, view.at("index"), kMaxViews));
  v.min_depth = static_cast<float>(
      number_in(path, "min_depth", view.value("min_depth", double{record.min_depth}), 0, kMaxMinDepth, "0 to 1e4"));
  v.depth = (out / "depth" / (v.stem + ".npy")).string();
  v.confidence = (out / "confidence" / (v.stem + ".npy")).string();
  if (record.method == Method::PatchMatch) v.normals = (out / "normal" / (v.stem + ".npy")).string();
  v.mask = (out / "masks" / (v.stem + ".png")).string();
  std::error_code ignored;
  v.complete = fs::is_regular_file(v.depth, ignored) && fs::is_regular_file(v.confidence, ignored) &&
               (v.normals.empty() || fs::is_regular_file(v.normals, ignored));
  return v;
}

// The settings of the record (a field reconstruct always writes is required;
// one added later has its default when absent).
Reconstruction read_settings(const std::string& path, const nlohmann::json& j) {
  Reconstruction r;
  r.scene = j.at("scene").get<std::string>();
  r.width = static_cast<int>(count_in(path, "width", j.at("width"), kMaxImageSide));
  r.height = static_cast<int>(count_in(path, "height", j.at("height"), kMaxImageSide));
  r.scale = number_in(path, "scale", j.value("scale", 0.0), 0, kMaxScale, "0 to 1e30");
  r.method = method_of(path, j.value("method", std::string("dpsnet")));
  const nlohmann::json zero = 0;
  r.labels = static_cast<int>(count_in(path, "labels", j.contains("labels") ? j.at("labels") : zero, kMaxLabels));
  r.min_depth =
      static_cast<float>(number_in(path, "min_depth", j.value("min_depth", 0.0), 0, kMaxMinDepth, "0 to 1e4"));
  r.neighbours = static_cast<int>(
      count_in(path, "neighbours", j.contains("neighbours") ? j.at("neighbours") : zero, kMaxNeighbours));
  r.unit = unit_of(r.scene, r.scale);
  return r;
}

}  // namespace

Reconstruction read_reconstruction(const std::string& out) {
  const fs::path folder(out);
  const std::string path = (folder / "reconstruct.json").string();
  try {
    const nlohmann::json j = parse_record(path);
    Reconstruction r = read_settings(path, j);
    r.folder = out;
    for (const auto& view : j.at("views")) r.views.push_back(read_view(path, view, folder, r));
    r.pairs = (folder / "pairs.txt").string();
    r.fused_ply = (folder / "fused.ply").string();
    r.colmap = (folder / "colmap").string();
    return r;
  } catch (const nlohmann::json::exception& e) {
    bad_input(path + ": not a reconstruct.json written by vkdps reconstruct (" + e.what() + ")");
  }
}

}  // namespace vkdps::io
