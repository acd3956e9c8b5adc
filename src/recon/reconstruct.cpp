#include "recon/reconstruct.hpp"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <list>
#include <map>
#include <optional>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <set>
#include <string_view>
#include <thread>
#include <sys/stat.h>
#include <unistd.h>

#include "util/atomic_file.hpp"
#include "util/paths.hpp"
#include "util/bounded_file.hpp"
#include "util/text.hpp"
#include "vkdps/io/depth_io.hpp"
#include "io/png.hpp"
#include "vkdps/io/image.hpp"
#include "io/metrics.hpp"
#include "io/npy.hpp"
#include "vkdps/io/reconstruction.hpp"
#include "vkdps/io/scene.hpp"
#include "net/dpsnet_input.hpp"
#include "recon/colmap_workspace.hpp"
#include "recon/pairs.hpp"
#include "recon/view_selection.hpp"
#include "vkdps/vkdps.hpp"

namespace vkdps::recon {
namespace {

namespace fs = std::filesystem;

// Decoded images kept for reuse as sources: a sequence's neighbours are near
// each other, so with this many each image is decoded once; the byte cap keeps
// memory bounded at any --size.
constexpr size_t kImageCacheViews = 64;
constexpr size_t kImageCacheBytes = size_t{1} << 30;

[[noreturn]] void bad_input(const std::string& what) { throw Error(ErrorCode::InvalidInput, what); }
[[noreturn]] void bad_argument(const std::string& what) { throw Error(ErrorCode::InvalidArgument, what); }

double seconds_since(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

std::string duration_text(double seconds) {
  char text[32];
  if (seconds < 60)
    std::snprintf(text, sizeof text, "%.1f s", seconds);
  else
    std::snprintf(text, sizeof text, "%dm%02ds", static_cast<int>(seconds) / 60, static_cast<int>(seconds) % 60);
  return text;
}

// A view loop's progress line, "[STAGE DONE/TOTAL] NAME: S s (sources ...), ETA T", the ETA
// from the loop's mean time per view so far.
std::string view_progress(const std::string& stage, size_t done, size_t total, const std::string& name,
                          std::chrono::steady_clock::time_point view_start,
                          std::chrono::steady_clock::time_point loop_start, const std::string& sources) {
  char line[256];
  std::snprintf(line, sizeof line, "[%s%zu/%zu] %s: %.2f s (sources %s), ETA %s", stage.c_str(), done, total,
                name.c_str(), seconds_since(view_start), sources.c_str(),
                duration_text(seconds_since(loop_start) / done * (total - done)).c_str());
  return line;
}

struct Loaded {
  io::RgbImage image;
  std::array<double, 9> K;
};

// An image at the depth maps' size with its intrinsics, decoded on first use
// and kept in a least-recently-used cache of kImageCacheViews and
// kImageCacheBytes (the most recent one is always kept).
class ImageCache {
 public:
  ImageCache(const io::Scene& scene, int width, int height) : scene_(scene), width_(width), height_(height) {}

  const Loaded& get(size_t view) {
    if (auto it = index_.find(view); it != index_.end()) {
      entries_.splice(entries_.begin(), entries_, it->second);
      return it->second->second;
    }
    const io::SceneView& v = scene_.views[view];
    Loaded loaded{io::read_image(v.image_path), v.K};
    io::check_image_size(v, loaded.image.width, loaded.image.height);
    if (width_ > 0 && (loaded.image.width != width_ || loaded.image.height != height_)) {
      loaded.K = resized_intrinsics(v.K, loaded.image.width, loaded.image.height, width_, height_);
      loaded.image = io::resize_image(loaded.image, width_, height_);
    }
    ++decoded_;
    bytes_ += loaded.image.rgb.size();
    entries_.emplace_front(view, std::move(loaded));
    index_[view] = entries_.begin();
    while (entries_.size() > 1 && (entries_.size() > kImageCacheViews || bytes_ > kImageCacheBytes)) {
      bytes_ -= entries_.back().second.image.rgb.size();
      index_.erase(entries_.back().first);
      entries_.pop_back();
    }
    return entries_.front().second;
  }
  size_t decoded() const { return decoded_; }

 private:
  const io::Scene& scene_;
  int width_, height_;
  std::list<std::pair<size_t, Loaded>> entries_;
  std::map<size_t, std::list<std::pair<size_t, Loaded>>::iterator> index_;
  size_t decoded_ = 0;
  size_t bytes_ = 0;
};

std::string output_stem(const std::string& name) { return fs::path(name).replace_extension("").string(); }

// Depth npy, png and colour png, confidence npy and png, and for PatchMatch the normals.
std::vector<std::string> view_outputs(const fs::path& out, const std::string& stem, bool normals) {
  std::vector<std::string> paths = {
      (out / "depth" / (stem + ".npy")).string(), (out / "depth" / (stem + ".png")).string(),
      (out / "depth" / (stem + "_color.png")).string(), (out / "confidence" / (stem + ".npy")).string(),
      (out / "confidence" / (stem + ".png")).string()};
  if (normals) paths.push_back((out / "normal" / (stem + ".npy")).string());
  return paths;
}

fs::path photometric_path(const fs::path& out, const std::string& stem) { return out / "patchmatch" / (stem + ".npy"); }

// An npy's header takes at most this many bytes (a shape of a few numbers, padded).
constexpr uint64_t kMaxNpyHeaderBytes = 64 << 10;

// Whether the file at `path` is too large to be a float32 npy of `planes` x
// height x width: checked before it is read, so a file that declares a huge
// shape (a sparse file) is damage, not an allocation of what it declares.
bool too_large_for(const std::string& path, size_t planes, const ViewSize& size) {
  const uint64_t data = uint64_t{4} * planes * static_cast<uint64_t>(size.width) * static_cast<uint64_t>(size.height);
  return regular_file_size(path) > data + kMaxNpyHeaderBytes;
}

// A planar float32 npy of `planes` x height x width, or nothing when the file
// is missing or not that (a rerun then recomputes it).
std::optional<std::vector<float>> read_planes(const std::string& path, size_t planes, const ViewSize& size) {
  std::error_code ignored;
  if (!fs::exists(path, ignored)) return std::nullopt;
  try {
    if (too_large_for(path, planes, size)) return std::nullopt;
    const NpyArray a = read_npy(path);
    const std::vector<size_t> shape = {planes, static_cast<size_t>(size.height), static_cast<size_t>(size.width)};
    if (a.dtype != "<f4" || a.shape != shape) return std::nullopt;
    return npy_as_float(a);
  } catch (const Error&) {
    return std::nullopt;
  }
}

// Whether a PNG ends with its IEND chunk, as every complete one does.
bool png_has_end(const std::string& path) {
  constexpr uint8_t kEnd[12] = {0, 0, 0, 0, 'I', 'E', 'N', 'D', 0xAE, 0x42, 0x60, 0x82};
  if (regular_file_size(path) < sizeof kEnd) return false;
  std::ifstream in(path, std::ios::binary);
  in.seekg(-static_cast<std::streamoff>(sizeof kEnd), std::ios::end);
  uint8_t tail[sizeof kEnd] = {};
  in.read(reinterpret_cast<char*>(tail), sizeof tail);
  return in && std::equal(std::begin(tail), std::end(tail), std::begin(kEnd));
}

// What is wrong with a view's five outputs, "" when they are complete: each
// present, readable, of the view's size, the PNGs not cut short. Files are
// written atomically, so only something outside vkdps (a copy cut short, a
// full disk during a copy, an editor) damages one; a rerun then recomputes it.
std::string view_damage(const fs::path& out, const std::string& stem, const ViewSize& size, bool normals) {
  const std::vector<std::string> paths = view_outputs(out, stem, normals);
  for (const std::string& path : paths) {
    std::error_code ignored;
    if (!fs::exists(fs::symlink_status(path, ignored))) return path + " is missing";
  }
  try {
    for (const size_t map : {size_t{0}, size_t{3}}) {
      if (too_large_for(paths[map], 1, size))
        return paths[map] + " is larger than a " + std::to_string(size.width) + "x" + std::to_string(size.height) +
               " float32 map";
      const DepthMap values = io::read_depth(paths[map]);
      if (values.width != size.width || values.height != size.height) {
        return paths[map] + " is " + std::to_string(values.width) + "x" + std::to_string(values.height) +
               ", the view " + std::to_string(size.width) + "x" + std::to_string(size.height);
      }
    }
    for (const size_t png : {size_t{1}, size_t{2}, size_t{4}}) {
      const io::ImageSize image = io::read_image_size(paths[png]);
      if (image.height != size.height || (png != 2 && image.width != size.width)) {
        return paths[png] + " is not of the view's size";
      }
      if (!png_has_end(paths[png])) return paths[png] + " is cut short (no IEND chunk)";
    }
    if (normals && !read_planes(paths[5], 3, size)) return paths[5] + " is not a 3 x height x width float32 array";
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

// None of the view's outputs exists (a view not started yet).
bool untouched(const fs::path& out, const std::string& stem, bool normals) {
  for (const std::string& path : view_outputs(out, stem, normals)) {
    std::error_code ignored;
    if (fs::exists(fs::symlink_status(path, ignored))) return false;
  }
  return true;
}

// The references to reconstruct, in scene order.
std::vector<size_t> choose_references(const io::Scene& scene, const ReconstructOptions& o, const PairList* pairs) {
  std::vector<size_t> refs;
  if (!o.views.empty()) {
    std::set<size_t> seen;
    for (const auto& name : o.views) {
      size_t i = 0;
      while (i < scene.views.size() && scene.views[i].name != name) ++i;
      if (i == scene.views.size()) bad_argument("--views: no image '" + name + "' in scene " + scene.root);
      if (!seen.insert(i).second) bad_argument("--views: image '" + name + "' given twice");
    }
    refs.assign(seen.begin(), seen.end());
  } else if (pairs) {
    for (const auto& e : *pairs) refs.push_back(e.reference);
    std::sort(refs.begin(), refs.end());
  } else {
    for (size_t i = 0; i < scene.views.size(); ++i) refs.push_back(i);
  }
  if (o.every > 1) {
    std::vector<size_t> kept;
    for (size_t i : refs)
      if (i % static_cast<size_t>(o.every) == 0) kept.push_back(i);
    refs = kept;
  }
  return refs;
}

// reconstruct.json lists the settings and a short record per view: the cap is
// far above any scene's.
constexpr uint64_t kMaxManifestBytes = uint64_t{64} << 20;

std::string read_text(const fs::path& path) {
  const std::vector<uint8_t> bytes = read_file_bounded(path.string(), kMaxManifestBytes, "a reconstruct.json");
  return std::string(bytes.begin(), bytes.end());
}

void write_text(const fs::path& path, const std::string& text) {
  write_file_atomically(path.string(), std::vector<uint8_t>(text.begin(), text.end()));
}

// A result's maps, masked as every DepthEstimator result is; `unit` labels the colour
// bar (io::write_depth_color_png).
void write_view_outputs(const fs::path& out, const std::string& stem, const DepthResult& result,
                        const std::string& unit) {
  const DepthMap& depth = result.depth;
  const DepthMap& confidence = result.confidence;
  const DepthMap& normals = result.normals;
  const bool with_normals = !normals.values.empty();
  const auto paths = view_outputs(out, stem, with_normals);
  if (with_normals) {
    fs::create_directories(fs::path(paths[5]).parent_path());
    write_npy_f32(paths[5], {3, static_cast<size_t>(depth.height), static_cast<size_t>(depth.width)},
                  normals.values.data());
  }
  for (const auto& p : paths) fs::create_directories(fs::path(p).parent_path());
  auto [lo, hi] = io::depth_colour_range(depth, 0.5f, 10.0f, &confidence);
  const std::string clamped = io::png_depth_limit_warning(paths[1], io::write_depth_png_mm(paths[1], depth), unit);
  if (!clamped.empty()) std::fprintf(stderr, "vkdps: warning: %s\n", clamped.c_str());
  io::write_depth_color_png(paths[2], depth, lo, hi, unit);
  io::write_depth_npy(paths[3], confidence);
  io::write_unit_png(paths[4], confidence);
  io::write_depth_npy(paths[0], depth);
}

// Progress lines on stderr, "[SECONDS] LINE" with the time since `start`; none when quiet.
struct Log {
  bool quiet;
  std::chrono::steady_clock::time_point start;
  void operator()(const std::string& line) const {
    if (!quiet) std::fprintf(stderr, "[%7.2fs] %s\n", seconds_since(start), line.c_str());
  }
};

// The sources a depth map of `entry` takes: its best `neighbours`, or all it has.
size_t source_count(const PairEntry& entry, int neighbours) {
  return std::min<size_t>(neighbours, entry.neighbours.size());
}

// Refuses, naming the option, a number of ReconstructOptions outside what the
// CLI accepts (the Python module and the API pass them unchecked): labels < 2
// give no sweep and a division by zero in the depth planes.
void check_option_ranges(const ReconstructOptions& o) {
  const auto refuse = [](const std::string& option, double value, const std::string& range) {
    char text[64];
    std::snprintf(text, sizeof text, "%g", value);
    bad_argument(option + " " + text + ": expected " + range);
  };
  if (o.labels < 2 || o.labels > kMaxLabels) refuse("labels", o.labels, "2 to " + std::to_string(kMaxLabels));
  if (o.neighbours < 0 || o.neighbours > kMaxNeighbours)
    refuse("neighbours", o.neighbours, "1 to " + std::to_string(kMaxNeighbours) + " (0 for the method's default)");
  if (o.every < 0) refuse("every", o.every, "a positive number (0 for every view)");
  if (!(o.min_depth > 0 && o.min_depth <= kMaxMinDepth))
    refuse("min_depth", o.min_depth, "a number above 0 and at most " + std::to_string(static_cast<int>(kMaxMinDepth)));
  if (!(o.scale >= 0 && o.scale <= kMaxScale)) refuse("scale", o.scale, "a positive number (0 for the model's units)");
  check_fusion_options(o.fusion);
}

// The options with the method's default neighbours, after every check of the
// arguments alone.
ReconstructOptions checked_options(const ReconstructOptions& options) {
  check_option_ranges(options);
  ReconstructOptions o = options;
  if (o.weights.empty() && o.method == Method::Dpsnet)
    bad_argument("give --weights FILE for DPSNet, or --method classic or patchmatch");
  if (!o.weights.empty() && o.method != Method::Dpsnet)
    bad_argument(std::string("--weights and --method ") + method_name(o.method) + " exclude each other");
  if (o.neighbours == 0) o.neighbours = default_neighbours(o.method);
  if (o.shard_count < 1 || o.shard_index < 1 || o.shard_index > o.shard_count)
    bad_argument("--shard " + std::to_string(o.shard_index) + "/" + std::to_string(o.shard_count) +
                 ": expected I/N with 1 <= I <= N");
  if (o.neighbours < 1) bad_argument("--neighbours must be at least 1");
  if (o.method == Method::PatchMatch && o.neighbours > kPatchMatchMaxSources)
    bad_argument("--neighbours " + std::to_string(o.neighbours) + ": PatchMatch takes at most " +
                 std::to_string(kPatchMatchMaxSources));
  if (!o.views.empty() && o.every > 1) bad_argument("--views and --every exclude each other");
  return o;
}

// Each reference's nearest-plane parameter (DepthRequest::min_depth): from the
// sparse points where they give one, else `fallback`.
struct MinDepths {
  std::map<size_t, float> from_points;
  float fallback = kDefaultMinDepth;
  float of(size_t view) const {
    const auto it = from_points.find(view);
    return it == from_points.end() ? fallback : it->second;
  }
};

// The nearest of the parameters the points give; `otherwise` when they give none.
float nearest_min_depth(const std::map<size_t, float>& from_points, float otherwise) {
  if (from_points.empty()) return otherwise;
  double nearest = INFINITY;
  for (const auto& [view, min_depth] : from_points) nearest = std::min<double>(nearest, min_depth);
  return static_cast<float>(nearest);
}

// The parameter of each reference that sees enough sparse points, from their
// depths in it. Deterministic, so every shard of a reconstruction computes the
// same ones.
std::map<size_t, float> min_depths_from_own_points(const io::Scene& scene, const std::vector<size_t>& references,
                                                   const std::vector<SparsePoint>& points, int labels) {
  std::map<size_t, float> from_points;
  for (size_t r : references)
    if (const auto range = sparse_depth_range(scene, r, points))
      from_points[r] = static_cast<float>(min_depth_for(*range, labels));
  return from_points;
}

// Adds the parameter of each reference without one from the points its first
// `neighbours` sources see, where those fall in its image.
void add_min_depths_from_neighbours(const io::Scene& scene, const std::vector<ViewSize>& sizes, const PairList& pairs,
                                    const std::vector<SparsePoint>& points, int neighbours, int labels,
                                    std::map<size_t, float>& from_points) {
  for (const PairEntry& e : pairs) {
    if (from_points.count(e.reference)) continue;
    std::vector<size_t> sources;
    for (size_t k = 0; k < source_count(e, neighbours); ++k) sources.push_back(e.neighbours[k].view);
    if (const auto range = neighbour_depth_range(scene, e.reference, sizes[e.reference], sources, points))
      from_points[e.reference] = static_cast<float>(min_depth_for(*range, labels));
  }
}

// The log line of the depth planes the references sweep; `own` of them have a
// parameter from their own points.
std::string depth_planes_line(const MinDepths& min_depths, size_t own, size_t references, int labels, bool metric,
                              bool has_points) {
  char line[400];
  const std::map<size_t, float>& from_points = min_depths.from_points;
  if (from_points.empty()) {
    std::snprintf(line, sizeof line, "depth planes %.4g to %.4g plus infinity, the metric default (%s)",
                  labels * min_depths.fallback / (labels - 1), labels * min_depths.fallback,
                  has_points ? "too few sparse points in these views" : "no sparse points");
    return line;
  }
  double nearest = INFINITY, farthest = 0;
  for (const auto& [view, min_depth] : from_points) {
    nearest = std::min<double>(nearest, min_depth);
    farthest = std::max<double>(farthest, min_depth);
  }
  std::string others;
  if (from_points.size() > own)
    others = ", of " + std::to_string(from_points.size() - own) + " from their neighbours' points in them";
  if (from_points.size() < references)
    others += ", of " + std::to_string(references - from_points.size()) + " the nearest of those";
  std::snprintf(line, sizeof line,
                "depth planes per view from the sparse points of %zu of %zu views%s: nearest planes %.4g to %.4g "
                "%s (farthest finite planes %.4g to %.4g)",
                own, references, others.c_str(), labels * nearest / (labels - 1), labels * farthest / (labels - 1),
                metric ? "m" : "(model units)", labels * nearest, labels * farthest);
  return line;
}

// The scene and what every shard of its reconstruction computes alike from it:
// the references, their sizes, neighbours and depth planes.
struct Plan {
  io::Scene scene;
  int width = 0, height = 0;  // --size; 0 for each view's own
  std::vector<size_t> references;
  std::vector<ViewSize> sizes;  // of every scene view
  std::vector<SparsePoint> points;
  ViewSelectionOptions selection;
  PairList pairs;  // an entry per reference, in reference order
  MinDepths min_depths;
};

io::Scene load_checked_scene(const std::string& folder, double scale) {
  io::Scene scene = io::load_scene(folder);
  if (scale > 0) io::rescale(scene, scale);
  if (scene.views.size() < 2) bad_input("scene " + scene.root + " has fewer than two images");
  return scene;
}

// Whether `text` is valid UTF-8 (no overlong forms, surrogates or values past
// U+10FFFF): what reconstruct.json, a JSON file, can hold.
bool valid_utf8(std::string_view text) {
  for (size_t i = 0; i < text.size();) {
    const auto byte = [&](size_t k) { return static_cast<unsigned char>(text[k]); };
    const unsigned char c = byte(i);
    const size_t length = c < 0x80 ? 1 : (c >> 5) == 0x6 ? 2 : (c >> 4) == 0xe ? 3 : (c >> 3) == 0x1e ? 4 : 0;
    if (length == 0 || i + length > text.size()) return false;
    uint32_t code = length == 1 ? c : c & (0x7f >> length);
    for (size_t k = 1; k < length; ++k) {
      if ((byte(i + k) & 0xc0) != 0x80) return false;
      code = (code << 6) | (byte(i + k) & 0x3f);
    }
    constexpr uint32_t kLeast[5] = {0, 0, 0x80, 0x800, 0x10000};
    if (code < kLeast[length] || code > 0x10ffff || (code >= 0xd800 && code <= 0xdfff)) return false;
    i += length;
  }
  return true;
}

// The longest file name the file system of `folder` (or of its nearest
// existing ancestor, when it does not exist yet) takes.
size_t name_max_of(const fs::path& folder) {
  fs::path existing = fs::absolute(folder);
  std::error_code ignored;
  while (!fs::is_directory(existing, ignored) && existing.has_relative_path()) existing = existing.parent_path();
  const long limit = ::pathconf(existing.c_str(), _PC_NAME_MAX);
  return limit > 0 ? static_cast<size_t>(limit) : 255;
}

// The files under OUT that a view's name gives: for a reference its maps, mask
// and COLMAP workspace files; for every view PatchMatch's photometric planes.
std::vector<fs::path> output_names(const std::string& name, bool reference, bool patchmatch) {
  const std::string stem = output_stem(name);
  std::vector<fs::path> names;
  if (reference) {
    for (const std::string& path : view_outputs("", stem, patchmatch)) names.push_back(path);
    names.push_back(fs::path("masks") / (stem + ".png"));
    names.push_back(fs::path("colmap") / "images" / name);
    for (const char* maps : {"depth_maps", "normal_maps"})
      names.push_back(fs::path("colmap") / "stereo" / maps / (name + ".geometric.bin"));
  }
  if (patchmatch) names.push_back(photometric_path("", stem));
  return names;
}

// A temporary file is named ".NAME.vkdps-tmp" (util/atomic_file.hpp): every
// component of an output's name needs this many bytes more.
constexpr size_t kTemporaryNameBytes = std::string_view(".").size() + std::string_view(".vkdps-tmp").size();

// Refuses, naming the image, a name that reconstruct.json cannot hold or whose
// output names the file system of OUT cannot take.
void check_name_fits(const io::Scene& scene, const io::SceneView& view, const std::vector<fs::path>& names,
                     size_t name_max) {
  if (!valid_utf8(view.name))
    bad_input(scene.root + ": the image name " + printable(view.name, 80) +
              " is not valid UTF-8, which reconstruct.json cannot hold; rename the image (and its entry in "
              "images.txt for a COLMAP model)");
  for (const fs::path& name : names)
    for (const fs::path& component : name)
      if (component.string().size() + kTemporaryNameBytes > name_max)
        bad_input(scene.root + ": the image name " + printable(view.name, 80) + " gives the output file name " +
                  printable(component.string(), 80) + " of " + std::to_string(component.string().size()) +
                  " bytes, and with the " + std::to_string(kTemporaryNameBytes) +
                  " bytes its temporary adds longer than the " + std::to_string(name_max) +
                  " bytes a file name may have in the output folder; rename the image to a shorter name");
}

// Refuses, before anything is computed, names the outputs cannot carry
// (check_name_fits) and views whose outputs would share a file, or one's file
// be the folder of another's (v.png and v_color.png: the colour preview of v
// is depth/v_color.png, the depth PNG of v_color too), naming both.
void check_output_names(const io::Scene& scene, const std::vector<size_t>& references, Method method,
                        const fs::path& out) {
  const bool patchmatch = method == Method::PatchMatch;
  const size_t name_max = name_max_of(out);
  const std::set<size_t> is_reference(references.begin(), references.end());
  std::map<fs::path, size_t> files, folders;  // output name -> the view that writes it (or a file under it)
  for (size_t v = 0; v < scene.views.size(); ++v) {
    const std::vector<fs::path> names = output_names(scene.views[v].name, is_reference.count(v) > 0, patchmatch);
    if (names.empty()) continue;
    check_name_fits(scene, scene.views[v], names, name_max);
    for (const fs::path& raw : names) {
      const fs::path name = raw.lexically_normal();
      std::optional<size_t> other;
      const auto clash = [&](const std::map<fs::path, size_t>& names, const fs::path& key) {
        if (const auto it = names.find(key); it != names.end() && it->second != v && !other) other = it->second;
      };
      clash(files, name);
      clash(folders, name);
      for (fs::path up = name.parent_path(); !up.empty(); up = up.parent_path()) clash(files, up);
      if (other)
        bad_input("images " + printable(scene.views[*other].name, 80) + " and " + printable(scene.views[v].name, 80) +
                  " of " + scene.root + " would both write " + (out / name).string() +
                  "; rename one of them, or reconstruct them into separate -o folders "
                  "with --views");
      files.try_emplace(name, v);
      for (fs::path up = name.parent_path(); !up.empty(); up = up.parent_path()) folders.try_emplace(up, v);
    }
  }
}

// The view selection's depth range is the sweep's; PatchMatch wants wider angles.
ViewSelectionOptions view_selection_options(Method method, int labels, float min_depth) {
  ViewSelectionOptions selection;
  selection.min_depth = labels * static_cast<double>(min_depth) / (labels - 1);
  selection.max_depth = labels * static_cast<double>(min_depth);
  if (method == Method::PatchMatch) {
    selection.pose_angle_deg = kPatchMatchPoseAngleDeg;
    selection.points_angle_deg = kPatchMatchPointsAngleDeg;
  }
  return selection;
}

// The --pairs entries of the references; a reference the file omits has no neighbours.
PairList pairs_of_references(const PairList& given, const std::vector<size_t>& references) {
  std::map<size_t, const PairEntry*> by_reference;
  for (const auto& e : given) by_reference[e.reference] = &e;
  PairList pairs;
  for (size_t r : references) pairs.push_back(by_reference.count(r) ? *by_reference[r] : PairEntry{r, {}});
  return pairs;
}

// The references' neighbours, from --pairs or chosen.
PairList plan_pairs(const Plan& plan, const std::optional<PairList>& given_pairs, const Log& log) {
  if (given_pairs) return pairs_of_references(*given_pairs, plan.references);
  log(plan.points.empty() ? std::string("neighbours from the poses (no sparse points)")
                          : "neighbours from " + std::to_string(plan.points.size()) + " sparse points");
  return select_neighbours(plan.scene, plan.sizes, plan.points, plan.references, plan.selection);
}

// Loads the scene and plans its views; every check of the input happens here,
// before the device is opened. Each reference sweeps from the points it sees;
// one seeing too few, from the points its neighbours see in its image; else
// from the nearest of the others'.
Plan plan_views(const ReconstructOptions& o, const Log& log) {
  Plan plan;
  if (!o.size.empty()) io::parse_size_argument(o.size, &plan.width, &plan.height);
  plan.scene = load_checked_scene(o.scene, o.scale);
  std::optional<PairList> given_pairs;
  if (!o.pairs_file.empty()) given_pairs = read_pairs(o.pairs_file, plan.scene.views.size());
  plan.references = choose_references(plan.scene, o, given_pairs ? &*given_pairs : nullptr);
  if (plan.references.empty()) bad_argument("no view to reconstruct (--every " + std::to_string(o.every) + ")");
  check_output_names(plan.scene, plan.references, o.method, o.out);
  // Every image's header is read here: a missing one, one that is not a PNG
  // or JPEG, or one too large stops the run now, naming it, rather than after
  // the GPU work. Pixels are decoded when a view needs them.
  plan.sizes = view_sizes(plan.scene, plan.width, plan.height);
  log("scene " + plan.scene.root + ": " + std::to_string(plan.scene.views.size()) + " views (" + plan.scene.format +
      "), " + std::to_string(plan.references.size()) + " to reconstruct");
  plan.points = read_sparse_points(plan.scene);
  MinDepths& min_depths = plan.min_depths;
  min_depths.fallback = o.min_depth;
  if (!o.min_depth_given) {
    min_depths.from_points = min_depths_from_own_points(plan.scene, plan.references, plan.points, o.labels);
    min_depths.fallback = nearest_min_depth(min_depths.from_points, min_depths.fallback);
  }
  plan.selection = view_selection_options(o.method, o.labels, min_depths.fallback);
  plan.pairs = plan_pairs(plan, given_pairs, log);
  if (!o.min_depth_given) {
    const size_t own = min_depths.from_points.size();
    add_min_depths_from_neighbours(plan.scene, plan.sizes, plan.pairs, plan.points, o.neighbours, o.labels,
                                   min_depths.from_points);
    log(depth_planes_line(min_depths, own, plan.references.size(), o.labels, plan.scene.metric(),
                          !plan.points.empty()));
    min_depths.fallback = nearest_min_depth(min_depths.from_points, min_depths.fallback);
  }
  return plan;
}

// reconstruct.json: the settings, and each reference's index, name, output
// stem and nearest plane; a rerun or another shard must find the same.
nlohmann::ordered_json manifest(const Plan& plan, const ReconstructOptions& o) {
  nlohmann::ordered_json views = nlohmann::ordered_json::array();
  for (size_t r : plan.references)
    views.push_back({{"index", r},
                     {"name", plan.scene.views[r].name},
                     {"stem", output_stem(plan.scene.views[r].name)},
                     {"min_depth", plan.min_depths.of(r)}});
  return {{"scene", fs::absolute(plan.scene.root).lexically_normal().string()},
          {"method", method_name(o.method)},
          {"labels", o.labels},
          {"min_depth", plan.min_depths.fallback},
          {"scale", o.scale},
          {"width", plan.width},
          {"height", plan.height},
          {"neighbours", o.neighbours},
          {"views", views}};
}

// Refuses an OUT that holds a reconstruction with other settings or views.
void check_same_reconstruction(const fs::path& manifest_path, const std::string& manifest_text,
                               const std::string& out) {
  if (fs::exists(manifest_path) && read_text(manifest_path) != manifest_text)
    bad_argument(out + " holds a reconstruction with other settings or views (" + manifest_path.string() +
                 "); use another -o folder or remove it");
}

// The shard's views (--shard), as the outputs already in OUT leave them.
struct ShardViews {
  std::vector<size_t> todo;  // to compute, as indices into Plan::pairs
  std::vector<ReconstructReport::Skipped> skipped;
  size_t already = 0;  // complete from an earlier run
};

ShardViews shard_views(const Plan& plan, const ReconstructOptions& o, const Log& log) {
  const fs::path out(o.out);
  const bool normals = o.method == Method::PatchMatch;
  ShardViews shard;
  for (size_t p = 0; p < plan.pairs.size(); ++p) {
    if (p % o.shard_count != static_cast<size_t>(o.shard_index - 1)) continue;
    const size_t reference = plan.pairs[p].reference;
    const auto& name = plan.scene.views[reference].name;
    const std::string stem = output_stem(name);
    if (plan.pairs[p].neighbours.empty()) {
      shard.skipped.push_back({name, "no usable neighbour"});
    } else if (untouched(out, stem, normals)) {
      shard.todo.push_back(p);
    } else if (const std::string damage = view_damage(out, stem, plan.sizes[reference], normals); damage.empty()) {
      ++shard.already;
    } else {
      log("view " + name + ": " + damage + "; recomputing it");
      shard.todo.push_back(p);
    }
  }
  return shard;
}

// The device the shard runs on and the method's estimator on it.
struct Estimation {
  std::shared_ptr<Context> context;
  DepthEstimator estimator;
};

// The device and the estimator of the method (DPSNet's weights loaded).
Estimation open_estimator(const ReconstructOptions& o, const Log& log) {
  std::shared_ptr<const Weights> weights;
  if (o.method == Method::Dpsnet) weights = Weights::load(o.weights);
  ContextOptions context_options;
  context_options.device = o.device;
  context_options.method = o.method;
  auto context = std::make_shared<Context>(context_options);
  log("device " + context->device().name + " (" + context->device().driver + ")");
  DepthEstimator estimator = DepthEstimator::create(context, o.method, weights);
  return {std::move(context), std::move(estimator)};
}

// Throws LimitExceeded naming the first of the views to compute that cannot
// run on the device; each size and source count is checked once.
void check_views_fit(const DepthEstimator& estimator, const Plan& plan, const std::vector<size_t>& todo,
                     const ReconstructOptions& o) {
  std::set<std::array<int, 3>> checked;
  for (size_t p : todo) {
    const ViewSize& size = plan.sizes[plan.pairs[p].reference];
    const int count = static_cast<int>(source_count(plan.pairs[p], o.neighbours));
    if (!checked.insert({size.width, size.height, count}).second) continue;
    try {
      estimator.check_fits(size.width, size.height, o.labels, count);
    } catch (const Error& e) {
      if (e.code() != ErrorCode::LimitExceeded) throw;
      throw Error(ErrorCode::LimitExceeded, "view " + plan.scene.views[plan.pairs[p].reference].name + ": " + e.what());
    }
  }
}

// "pairs (PATH):" then a line per reference: its index, name and neighbours with their scores.
std::string pairs_listing(const fs::path& pairs_path, const io::Scene& scene, const PairList& pairs) {
  std::string listing = "pairs (" + pairs_path.string() + "):\n";
  for (const auto& e : pairs) {
    listing += "  " + std::to_string(e.reference) + " " + scene.views[e.reference].name + ":";
    if (e.neighbours.empty()) listing += " none usable";
    for (const auto& n : e.neighbours) {
      char score[32];
      std::snprintf(score, sizeof score, " %.3g", n.score);
      listing += " " + scene.views[n.view].name + score;
    }
    listing += "\n";
  }
  return listing;
}

// Writes OUT/reconstruct.json and OUT/pairs.txt, and lists the pairs on stdout unless quiet.
void write_plan(const fs::path& out, const std::string& manifest_text, const Plan& plan, bool quiet) {
  fs::create_directories(out);
  write_text(out / "reconstruct.json", manifest_text);
  write_pairs((out / "pairs.txt").string(), plan.pairs);
  if (quiet) return;
  std::fputs(pairs_listing(out / "pairs.txt", plan.scene, plan.pairs).c_str(), stdout);
  std::fflush(stdout);
}

void log_shard(const ShardViews& shard, const ReconstructOptions& o, size_t views, const Log& log) {
  if (o.shard_count > 1)
    log("shard " + std::to_string(o.shard_index) + "/" + std::to_string(o.shard_count) + ": " +
        std::to_string(shard.todo.size() + shard.already + shard.skipped.size()) + " of " + std::to_string(views) +
        " views");
  if (shard.already) log(std::to_string(shard.already) + " view(s) already complete in " + o.out + ", skipped");
}

// A reference's request with its first sources. `held` keeps the images the
// request points to while the cache evicts; moving a ViewRequest keeps those
// pointers valid, as a moved vector keeps its elements.
struct ViewRequest {
  DepthRequest request;
  std::vector<Loaded> held;  // the reference's image, then its sources'
  std::string sources;       // the sources' names, for the progress line
};

ViewRequest view_request(const PairEntry& entry, const ReconstructOptions& o, const Plan& plan, ImageCache& images) {
  ViewRequest view_request;
  DepthRequest& request = view_request.request;
  std::vector<Loaded>& held = view_request.held;
  request.labels = o.labels;
  request.min_depth = plan.min_depths.of(entry.reference);
  held.push_back(images.get(entry.reference));
  for (size_t k = 0; k < source_count(entry, o.neighbours); ++k) held.push_back(images.get(entry.neighbours[k].view));
  for (size_t k = 0; k < held.size(); ++k) {
    const size_t v = k == 0 ? entry.reference : entry.neighbours[k - 1].view;
    View view{{held[k].image.width, held[k].image.height, held[k].image.rgb.data()},
              {held[k].K, plan.scene.views[v].pose}};
    // Every image of the scene at one size: its index names its pixels.
    if (!o.no_feature_cache && o.method != Method::Classic) view.image.feature_id = v + 1;
    if (k == 0) {
      request.reference = view;
    } else {
      request.sources.push_back(view);
      view_request.sources += (k > 1 ? " " : "") + plan.scene.views[v].name;
    }
  }
  return view_request;
}

// What the shard's estimation counts, for the summary.
struct EstimateCounts {
  size_t done = 0;  // views whose outputs were written
  size_t features_computed = 0, features_reused = 0;
  std::vector<ReconstructReport::ViewSeconds> view_seconds;  // of each view done
};

// The views whose photometric planes the shard's geometric passes read: each
// reference of the shard and its sources.
std::set<size_t> photometric_views(const PairList& pairs, const std::vector<size_t>& todo, int neighbours) {
  std::set<size_t> views;
  for (size_t p : todo) {
    views.insert(pairs[p].reference);
    for (size_t k = 0; k < source_count(pairs[p], neighbours); ++k) views.insert(pairs[p].neighbours[k].view);
  }
  return views;
}

// The neighbours of those views: the plan's for references, chosen alike for the others.
std::map<size_t, PairEntry> photometric_pairs(const Plan& plan, const std::set<size_t>& views) {
  std::map<size_t, PairEntry> pairs;
  for (const PairEntry& e : plan.pairs) pairs[e.reference] = e;
  std::vector<size_t> others;
  for (size_t v : views)
    if (!pairs.count(v)) others.push_back(v);
  if (!others.empty())
    for (const auto& e : select_neighbours(plan.scene, plan.sizes, plan.points, others, plan.selection))
      pairs[e.reference] = e;
  return pairs;
}

// Depth, then the normals' three planes: 4 x height x width float32.
void write_photometric_planes(const fs::path& path, const DepthResult& result, const ViewSize& size) {
  const size_t plane = result.depth.values.size();
  std::vector<float> planes(4 * plane);
  std::copy(result.depth.values.begin(), result.depth.values.end(), planes.begin());
  std::copy(result.normals.values.begin(), result.normals.values.end(), planes.begin() + plane);
  fs::create_directories(path.parent_path());
  write_npy_f32(path.string(), {4, static_cast<size_t>(size.height), static_cast<size_t>(size.width)}, planes.data());
}

// PatchMatch's photometric pass, for every view photometric_views names that
// has neighbours: written to patchmatch/STEM.npy (so reruns and other shards
// reuse it) unless a valid one is there.
void run_photometric_pass(DepthEstimator& estimator, ImageCache& images, const Plan& plan,
                          const std::vector<size_t>& todo, const ReconstructOptions& o, const Log& log,
                          EstimateCounts& counts) {
  const fs::path out(o.out);
  const std::set<size_t> views = photometric_views(plan.pairs, todo, o.neighbours);
  const std::map<size_t, PairEntry> pairs = photometric_pairs(plan, views);
  const auto loop_start = std::chrono::steady_clock::now();
  size_t computed = 0;
  for (size_t v : views) {
    const fs::path path = photometric_path(out, output_stem(plan.scene.views[v].name));
    const PairEntry& entry = pairs.at(v);
    if (read_planes(path.string(), 4, plan.sizes[v]) || entry.neighbours.empty()) continue;
    const auto view_start = std::chrono::steady_clock::now();
    const ViewRequest view = view_request(entry, o, plan, images);
    const DepthResult result = estimator.run(view.request);
    counts.features_reused += result.features_reused;
    write_photometric_planes(path, result, plan.sizes[v]);
    ++computed;
    log(view_progress("photometric ", computed, views.size(), plan.scene.views[v].name, view_start, loop_start,
                      view.sources));
  }
}

// PatchMatch's geometric pass starts from the reference's photometric planes
// and reads its sources' depth: returns the planes, which the request points into.
// A source without neighbours of its own has no depth: it adds the full
// geometric penalty.
std::vector<std::vector<float>> attach_photometric_planes(DepthRequest& request, const PairEntry& entry,
                                                          const Plan& plan, const fs::path& out) {
  std::vector<std::vector<float>> maps;
  const size_t count = request.sources.size();
  for (size_t k = 0; k <= count; ++k) {
    const size_t v = k == 0 ? entry.reference : entry.neighbours[k - 1].view;
    const ViewSize& size = plan.sizes[v];
    auto planes = read_planes(photometric_path(out, output_stem(plan.scene.views[v].name)).string(), 4, size);
    maps.push_back(planes ? std::move(*planes) : std::vector<float>(4 * size.width * size.height, 0.f));
  }
  const size_t plane = maps[0].size() / 4;
  request.reference.depth = maps[0].data();
  request.reference.normals = maps[0].data() + plane;
  for (size_t k = 0; k < count; ++k) request.sources[k].depth = maps[k + 1].data();
  return maps;
}

// Estimates the depth of each view to compute and writes its outputs, with a
// progress line each.
void estimate_views(DepthEstimator& estimator, ImageCache& images, const Plan& plan, const std::vector<size_t>& todo,
                    const ReconstructOptions& o, const Log& log, EstimateCounts& counts) {
  const fs::path out(o.out);
  const auto loop_start = std::chrono::steady_clock::now();
  for (size_t p : todo) {
    const auto view_start = std::chrono::steady_clock::now();
    const PairEntry& entry = plan.pairs[p];
    ViewRequest view = view_request(entry, o, plan, images);
    std::vector<std::vector<float>> photometric_planes;
    if (o.method == Method::PatchMatch) photometric_planes = attach_photometric_planes(view.request, entry, plan, out);
    const DepthResult result = estimator.run(view.request);
    const std::string& name = plan.scene.views[entry.reference].name;
    for (const std::string& warning : io::check_sweep_depth(result.depth, o.labels, view.request.min_depth))
      std::fprintf(stderr, "vkdps: warning: %s: %s\n", name.c_str(), warning.c_str());
    counts.features_reused += result.features_reused;
    counts.features_computed += view.held.size() - result.features_reused;
    write_view_outputs(out, output_stem(name), result, io::depth_unit(plan.scene));
    ++counts.done;
    counts.view_seconds.push_back({name, seconds_since(view_start)});
    log(view_progress("", counts.done, todo.size(), name, view_start, loop_start, view.sources));
  }
}

// The report of the shard's views and their estimation, before any fusion.
ReconstructReport views_report(const ShardViews& shard, const EstimateCounts& counts, size_t decoded) {
  ReconstructReport report;
  report.done = counts.done;
  report.already_complete = shard.already;
  report.skipped = shard.skipped;
  report.view_seconds = counts.view_seconds;
  report.images_decoded = decoded;
  return report;
}

// The closing lines on stderr: views done, already complete and skipped, the
// fusion (its points, none for a shard of several), time and cache use.
std::string summary(const ReconstructOptions& o, const ReconstructReport& report, const EstimateCounts& counts) {
  std::string summary = "vkdps reconstruct: " + std::to_string(report.done) + " view(s) done";
  if (report.already_complete) summary += ", " + std::to_string(report.already_complete) + " already complete";
  summary += ", " + std::to_string(report.skipped.size()) + " skipped";
  for (const auto& s : report.skipped) summary += "\n  skipped " + s.name + ": " + s.reason;
  summary += report.fused ? "\n  fused " + std::to_string(report.fused->points) + " points into " +
                                (fs::path(o.out) / "fused.ply").string()
                          : "\n  shard " + std::to_string(o.shard_index) + "/" + std::to_string(o.shard_count) +
                                " done; once every shard is, run: vkdps fuse " + o.out;
  char line[160];
  std::snprintf(line, sizeof line, "\n  %.1f s (%zu image(s) decoded)", report.seconds, report.images_decoded);
  summary += line;
  if (o.method == Method::Dpsnet && counts.done > 0) {
    std::snprintf(line, sizeof line, "\n  DPSNet features: %zu computed, %zu reused from the cache",
                  counts.features_computed, counts.features_reused);
    summary += line;
  }
  if (o.method == Method::PatchMatch && counts.done > 0) {
    std::snprintf(line, sizeof line, "\n  PatchMatch source images: %zu reused from the cache (each level counted)",
                  counts.features_reused);
    summary += line;
  }
  return summary;
}

// The fused views' geometry (names, sizes, cameras, neighbours as indices into
// `views`) without their maps, and the scene view of each.
struct FusionGeometry {
  std::vector<FusionView> views;
  std::vector<size_t> scene_view;
};

// Every view with neighbours in `pairs`; throws InvalidInput for one whose
// outputs are not complete.
FusionGeometry fusion_geometry(const io::Scene& scene, const PairList& pairs, const std::vector<ViewSize>& sizes,
                               const std::string& out_dir, bool normals) {
  FusionGeometry geometry;
  std::map<size_t, size_t> slot;  // scene view -> index in geometry.views
  for (const auto& entry : pairs) {
    if (entry.neighbours.empty()) continue;
    const io::SceneView& sv = scene.views[entry.reference];
    const ViewSize& size = sizes[entry.reference];
    if (const std::string damage = view_damage(out_dir, output_stem(sv.name), size, normals); !damage.empty())
      bad_input(out_dir + ": view " + sv.name + " has no complete depth and confidence maps (" + damage +
                "; a shard still running or failed?); run its shard again");
    FusionView v;
    v.name = sv.name;
    v.width = size.width;
    v.height = size.height;
    v.K = size.K;
    v.pose = sv.pose;
    slot[entry.reference] = geometry.views.size();
    geometry.scene_view.push_back(entry.reference);
    geometry.views.push_back(std::move(v));
  }
  for (const auto& entry : pairs) {
    auto it = slot.find(entry.reference);
    if (it == slot.end()) continue;
    for (const auto& n : entry.neighbours)
      if (auto s = slot.find(n.view); s != slot.end()) geometry.views[it->second].neighbours.push_back(s->second);
  }
  return geometry;
}

// The maps of a fused view (depth, confidence, colours), read on first use and
// kept in a least-recently-used cache of kViews (a view's maps: 2 floats + 3
// bytes a pixel).
class FusionMapCache {
 public:
  FusionMapCache(const FusionGeometry& geometry, ImageCache& images, fs::path out, bool normals)
      : geometry_(geometry), images_(images), out_(std::move(out)), normals_(normals) {}

  // The view at index `g` of the geometry.
  std::shared_ptr<const FusionView> get(size_t g) {
    for (auto it = maps_.begin(); it != maps_.end(); ++it)
      if (it->first == g) {
        maps_.splice(maps_.begin(), maps_, it);
        return it->second;
      }
    auto v = std::make_shared<FusionView>(geometry_.views[g]);
    const auto paths = view_outputs(out_, output_stem(v->name), normals_);
    const auto depth = io::read_depth(paths[0]);
    const auto confidence = io::read_depth(paths[3]);
    if (depth.width != v->width || depth.height != v->height || confidence.width != depth.width ||
        confidence.height != depth.height)
      bad_input(paths[0] + ": its size does not match the image at the reconstruction's size");
    v->depth = depth.values;
    v->confidence = confidence.values;
    v->rgb = images_.get(geometry_.scene_view[g]).image.rgb;
    maps_.emplace_front(g, std::move(v));
    if (maps_.size() > kViews) maps_.pop_back();
    return maps_.front().second;
  }

 private:
  static constexpr size_t kViews = 24;
  const FusionGeometry& geometry_;
  ImageCache& images_;
  fs::path out_;
  bool normals_;
  std::list<std::pair<size_t, std::shared_ptr<const FusionView>>> maps_;
};

// Views are fused a batch at a time, one per worker; their outputs are written
// in view order, so the files do not depend on timing.
constexpr size_t kFusionWorkers = 2;

// Views to fuse together, each with its neighbours; `held` keeps their maps
// alive while they are fused, whatever the cache evicts.
struct FusionBatch {
  std::vector<std::shared_ptr<const FusionView>> held;
  std::vector<std::pair<const FusionView*, std::vector<const FusionView*>>> work;
};

FusionBatch fusion_batch(FusionMapCache& maps, const std::vector<FusionView>& geometry, size_t first, size_t count) {
  FusionBatch batch;
  for (size_t k = 0; k < count; ++k) {
    batch.held.push_back(maps.get(first + k));
    batch.work.push_back({batch.held.back().get(), {}});
  }
  for (size_t k = 0; k < count; ++k)
    for (size_t n : geometry[first + k].neighbours) {
      batch.held.push_back(maps.get(n));
      batch.work[k].second.push_back(batch.held.back().get());
    }
  return batch;
}

// The batch's views fused, the first on this thread and each other on its own.
std::vector<ViewFusion> fuse_batch(const FusionBatch& batch, const FusionOptions& options) {
  const size_t count = batch.work.size();
  std::vector<ViewFusion> fused(count);
  std::exception_ptr failure;
  std::vector<std::thread> threads;
  for (size_t k = 1; k < count; ++k)
    threads.emplace_back([&, k] {
      try {
        fused[k] = fuse_view(*batch.work[k].first, batch.work[k].second, options);
      } catch (...) {
        failure = std::current_exception();
      }
    });
  try {
    fused[0] = fuse_view(*batch.work[0].first, batch.work[0].second, options);
  } catch (...) {
    failure = std::current_exception();
  }
  for (auto& t : threads) t.join();
  if (failure) std::rethrow_exception(failure);
  return fused;
}

// A fused view's mask (STAGING/masks/STEM.png, 255 = kept), points and COLMAP workspace files.
void write_fused_view(const fs::path& staging, size_t index, const FusionView& v, const ViewFusion& fused,
                      FusedPlyWriter& ply, ColmapWorkspaceWriter& colmap) {
  cv::Mat mask(v.height, v.width, CV_8UC1);
  for (size_t p = 0; p < fused.kept.size(); ++p) mask.data[p] = fused.kept[p] ? 255 : 0;
  const fs::path path = staging / "masks" / (output_stem(v.name) + ".png");
  fs::create_directories(path.parent_path());
  io::write_png(path.string(), mask);
  ply.add(fused.points);
  colmap.add(index, v, fused.kept, fused.normals);
}

// Fuses every view, writing fused.ply, masks/ and colmap/ to replace the
// previous ones in OUT as one set.
FuseReport write_fusion(const fs::path& out, const std::vector<FusionView>& geometry, FusionMapCache& maps,
                        const FusionOptions& options) {
  StagedOutputs outputs(out.string());
  const fs::path staging(outputs.staging());
  fs::create_directories(staging / "masks");
  FusedPlyWriter ply((staging / "fused.ply").string());
  ColmapWorkspaceWriter colmap((staging / "colmap").string(), geometry);
  for (size_t first = 0; first < geometry.size(); first += kFusionWorkers) {
    const FusionBatch batch = fusion_batch(maps, geometry, first, std::min(kFusionWorkers, geometry.size() - first));
    const std::vector<ViewFusion> fused = fuse_batch(batch, options);
    for (size_t k = 0; k < fused.size(); ++k)
      write_fused_view(staging, first + k, *batch.work[k].first, fused[k], ply, colmap);
  }
  ply.finish(options.outlier_neighbours, options.outlier_std_ratio);
  colmap.finish();
  outputs.commit();
  return {ply.count(), ply.removed()};
}

}  // namespace

namespace {

// OUT apart from the scene, and so is each folder of OUT that outputs go to: one
// that is a symbolic link into the scene (OUT/depth to SCENE/depth) would have
// the outputs replace the scene's files through it.
void check_out_apart(const std::string& out, const std::string& out_what, const std::string& scene,
                     const std::string& scene_what) {
  check_output_apart(out, out_what, scene, scene_what, true);
  for (const char* folder : {"depth", "confidence", "normal", "patchmatch", "masks", "colmap"})
    check_output_apart((fs::path(out) / folder).string(), "the output folder", scene, scene_what, false);
}

}  // namespace

void check_fusion_options(const FusionOptions& o) {
  const auto refuse = [](const std::string& option, double value, const std::string& range) {
    char text[64];
    std::snprintf(text, sizeof text, "%g", value);
    bad_argument(option + " " + text + ": expected " + range);
  };
  if (!(o.min_confidence >= 0 && o.min_confidence <= 1)) refuse("min_confidence", o.min_confidence, "0 to 1");
  if (o.min_consistent < 0 || o.min_consistent > kMaxNeighbours)
    refuse("min_consistent", o.min_consistent, "0 to " + std::to_string(kMaxNeighbours));
  if (!(o.max_relative_depth_error > 0 && o.max_relative_depth_error <= kMaxScale))
    refuse("max_relative_depth_error", o.max_relative_depth_error, "a positive number");
  if (!(o.max_reprojection_error > 0 && o.max_reprojection_error <= kMaxScale))
    refuse("max_reprojection_error", o.max_reprojection_error, "a positive number");
  if (o.outlier_neighbours < 0 || o.outlier_neighbours > kMaxNeighbours)
    refuse("outlier_neighbours", o.outlier_neighbours, "0 to " + std::to_string(kMaxNeighbours));
  if (!(o.outlier_std_ratio > 0 && o.outlier_std_ratio <= kMaxScale))
    refuse("outlier_std_ratio", o.outlier_std_ratio, "a positive number");
}

ReconstructReport reconstruct(const ReconstructOptions& options) {
  const Log log{options.quiet, std::chrono::steady_clock::now()};
  const ReconstructOptions o = checked_options(options);
  check_out_apart(o.out, "the output folder", o.scene, "the scene");
  const Plan plan = plan_views(o, log);
  const fs::path out(o.out);
  const std::string manifest_text = manifest(plan, o).dump(2) + "\n";
  check_same_reconstruction(out / "reconstruct.json", manifest_text, o.out);
  const ShardViews shard = shard_views(plan, o, log);
  // The device, and every view of the shard checked to fit it, before anything
  // is written or decoded: a --size that cannot run leaves the folder as it was.
  std::optional<Estimation> estimation;
  if (!shard.todo.empty()) {
    estimation.emplace(open_estimator(o, log));
    check_views_fit(estimation->estimator, plan, shard.todo, o);
  }
  write_plan(out, manifest_text, plan, o.quiet);
  log_shard(shard, o, plan.pairs.size(), log);
  ImageCache images(plan.scene, plan.width, plan.height);
  EstimateCounts counts;
  if (estimation) {
    if (o.method == Method::PatchMatch)
      run_photometric_pass(estimation->estimator, images, plan, shard.todo, o, log, counts);
    estimate_views(estimation->estimator, images, plan, shard.todo, o, log, counts);
  }
  ReconstructReport report = views_report(shard, counts, images.decoded());
  if (estimation) report.validation_messages = estimation->context->validation_message_count();
  if (report.validation_messages) {
    std::fprintf(stderr, "vkdps: the Vulkan validation layer reported %zu message(s)\n", report.validation_messages);
    report.seconds = seconds_since(log.start);
    return report;
  }
  if (o.shard_count == 1) report.fused = fuse_output(o.out, o.fusion, o.quiet);
  report.seconds = seconds_since(log.start);
  std::fprintf(stderr, "%s\n", summary(o, report, counts).c_str());
  return report;
}

FuseReport fuse_output(const std::string& out_dir, const FusionOptions& options, bool quiet) {
  const auto start = std::chrono::steady_clock::now();
  const fs::path out(out_dir);
  check_fusion_options(options);
  const ReconstructionRecord record = read_reconstruction_record((out / "reconstruct.json").string());
  check_out_apart(out_dir, "the reconstruction folder", record.scene, "its scene");
  io::Scene scene = io::load_scene(record.scene);
  if (record.scale > 0) io::rescale(scene, record.scale);
  const PairList pairs = read_pairs((out / "pairs.txt").string(), scene.views.size());
  const std::vector<ViewSize> sizes = view_sizes(scene, record.width, record.height);
  const bool normals = record.method == Method::PatchMatch;  // its outputs include normal maps
  // Every view's geometry first; the maps are read when a view is fused, so
  // memory holds a bounded number of them.
  const FusionGeometry geometry = fusion_geometry(scene, pairs, sizes, out_dir, normals);
  ImageCache images(scene, record.width, record.height);
  FusionMapCache maps(geometry, images, out, normals);
  const FuseReport fused = write_fusion(out, geometry.views, maps, options);
  if (!quiet)
    std::fprintf(stderr, "[fuse] %zu views, %zu points (%zu outliers removed) -> %s, masks/, colmap/ (%.1f s)\n",
                 geometry.views.size(), fused.points, fused.outliers_removed, (out / "fused.ply").string().c_str(),
                 seconds_since(start));
  return fused;
}

ReconstructionRecord read_reconstruction_record(const std::string& manifest_path) {
  const io::Reconstruction r = io::read_reconstruction(fs::path(manifest_path).parent_path().string());
  ReconstructionRecord record{r.scene, r.width, r.height, r.scale, r.method, r.neighbours, {}};
  for (const io::ReconstructionView& view : r.views) record.views.push_back(view.name);
  return record;
}

}  // namespace vkdps::recon
