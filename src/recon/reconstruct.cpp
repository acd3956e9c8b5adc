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
#include <thread>

#include "util/atomic_file.hpp"
#include "util/bounded_file.hpp"
#include "vkdps/io/depth_io.hpp"
#include "io/png.hpp"
#include "vkdps/io/image.hpp"
#include "io/metrics.hpp"
#include "io/npy.hpp"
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
// each other, so with this many each image is decoded once (540 x 360 RGB:
// ~0.6 MB an image); the byte cap keeps memory bounded at any --size (an
// 8192 x 8192 image is 192 MiB).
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
      loaded.K = net::scale_intrinsics(v.K, static_cast<double>(width_) / loaded.image.width,
                                       static_cast<double>(height_) / loaded.image.height);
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

// A planar float32 npy of `planes` x height x width, or nothing when the file
// is missing or not that (a rerun then recomputes it).
std::optional<std::vector<float>> read_planes(const std::string& path, size_t planes, const ViewSize& size) {
  std::error_code ignored;
  if (!fs::exists(path, ignored)) return std::nullopt;
  try {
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

// `min_depth_of`: each reference's nearest-plane parameter.
template <typename MinDepthOf>
nlohmann::ordered_json manifest(const io::Scene& scene, const ReconstructOptions& o, int width, int height,
                                const std::vector<size_t>& refs, const MinDepthOf& min_depth_of) {
  nlohmann::ordered_json views = nlohmann::ordered_json::array();
  for (size_t r : refs)
    views.push_back({{"index", r},
                     {"name", scene.views[r].name},
                     {"stem", output_stem(scene.views[r].name)},
                     {"min_depth", min_depth_of(r)}});
  return {{"scene", fs::absolute(scene.root).lexically_normal().string()},
          {"method", method_name(o.method)},
          {"labels", o.labels},
          {"min_depth", o.min_depth},
          {"scale", o.scale},
          {"width", width},
          {"height", height},
          {"neighbours", o.neighbours},
          {"views", views}};
}

// reconstruct.json lists the settings and the views (~20 bytes a view).
constexpr uint64_t kMaxManifestBytes = uint64_t{64} << 20;

std::string read_text(const fs::path& path) {
  const std::vector<uint8_t> bytes = read_file_bounded(path.string(), kMaxManifestBytes, "a reconstruct.json");
  return std::string(bytes.begin(), bytes.end());
}

void write_text(const fs::path& path, const std::string& text) {
  write_file_atomically(path.string(), std::vector<uint8_t>(text.begin(), text.end()));
}

// `unit` labels the colour bar (io::write_depth_color_png).
void write_view_outputs(const fs::path& out, const std::string& stem, const DepthResult& result, float far_limit,
                        const std::string& unit) {
  DepthMap depth = result.depth;
  DepthMap confidence = result.confidence;
  DepthMap normals = result.normals;
  const bool with_normals = !normals.values.empty();
  io::mask_invalid_depth(depth, &confidence, far_limit, with_normals ? &normals : nullptr);
  const auto paths = view_outputs(out, stem, with_normals);
  if (with_normals) {
    fs::create_directories(fs::path(paths[5]).parent_path());
    write_npy_f32(paths[5], {3, static_cast<size_t>(depth.height), static_cast<size_t>(depth.width)},
                  normals.values.data());
  }
  for (const auto& p : paths) fs::create_directories(fs::path(p).parent_path());
  auto [lo, hi] = io::depth_colour_range(depth, 0.5f, 10.0f);
  io::write_depth_png_mm(paths[1], depth);
  io::write_depth_color_png(paths[2], depth, lo, hi, unit);
  io::write_depth_npy(paths[3], confidence);
  io::write_unit_png(paths[4], confidence);
  io::write_depth_npy(paths[0], depth);
}

}  // namespace

int reconstruct(const ReconstructOptions& options) {
  ReconstructOptions o = options;  // min_depth may come from the sparse points
  const auto start = std::chrono::steady_clock::now();
  auto say = [&](const std::string& line) {
    if (!o.quiet) std::fprintf(stderr, "[%7.2fs] %s\n", seconds_since(start), line.c_str());
  };
  const bool patchmatch = o.method == Method::PatchMatch;
  if (o.weights.empty() && o.method == Method::Dpsnet)
    bad_argument("give --weights FILE for DPSNet, or --method classic or patchmatch");
  if (!o.weights.empty() && o.method != Method::Dpsnet)
    bad_argument(std::string("--weights and --method ") + method_name(o.method) + " exclude each other");
  if (o.neighbours == 0) o.neighbours = default_neighbours(o.method);
  if (o.shard_count < 1 || o.shard_index < 1 || o.shard_index > o.shard_count)
    bad_argument("--shard " + std::to_string(o.shard_index) + "/" + std::to_string(o.shard_count) +
                 ": expected I/N with 1 <= I <= N");
  if (o.neighbours < 1) bad_argument("--neighbours must be at least 1");
  if (patchmatch && o.neighbours > kPatchMatchMaxSources)
    bad_argument("--neighbours " + std::to_string(o.neighbours) + ": PatchMatch takes at most " +
                 std::to_string(kPatchMatchMaxSources));
  if (!o.views.empty() && o.every > 1) bad_argument("--views and --every exclude each other");
  int width = 0, height = 0;
  if (!o.size.empty()) io::parse_size_argument(o.size, &width, &height);

  // ---- every check of the input, before the device is opened ----------------
  io::Scene scene = io::load_scene(o.scene);
  if (o.scale > 0) io::rescale(scene, o.scale);
  if (scene.views.size() < 2) bad_input("scene " + scene.root + " has fewer than two images");
  std::unique_ptr<PairList> given_pairs;
  if (!o.pairs_file.empty()) given_pairs = std::make_unique<PairList>(read_pairs(o.pairs_file, scene.views.size()));
  const std::vector<size_t> refs = choose_references(scene, o, given_pairs.get());
  if (refs.empty()) bad_argument("no view to reconstruct (--every " + std::to_string(o.every) + ")");
  std::map<std::string, size_t> stems;
  for (size_t r : refs)
    if (auto [it, fresh] = stems.try_emplace(output_stem(scene.views[r].name), r); !fresh)
      bad_input("images " + scene.views[it->second].name + " and " + scene.views[r].name +
                " would share the output name " + it->first + " (names differing only in the extension)");
  // Every image's header is read here: a missing one, one that is not a PNG
  // or JPEG, or one too large stops the run now, naming it, rather than after
  // an hour of GPU work. Pixels are decoded when a view needs them.
  const std::vector<ViewSize> sizes = view_sizes(scene, width, height);
  ImageCache images(scene, width, height);
  say("scene " + scene.root + ": " + std::to_string(scene.views.size()) + " views (" + scene.format + "), " +
      std::to_string(refs.size()) + " to reconstruct");

  // Each reference's sweep from the points it sees; a reference seeing too
  // few gets one from the points its neighbours see in its image (below),
  // else the nearest of the others'; deterministic, so every shard of a
  // reconstruction computes the same ones.
  const std::vector<SparsePoint> points = read_sparse_points(scene);
  std::map<size_t, float> view_min_depth;  // references with a sweep from their own or their neighbours' points
  if (!o.min_depth_given) {
    double nearest = INFINITY;
    for (size_t r : refs)
      if (const auto range = sparse_depth_range(scene, r, points)) {
        view_min_depth[r] = static_cast<float>(min_depth_for(*range, o.labels));
        nearest = std::min<double>(nearest, view_min_depth[r]);
      }
    if (!view_min_depth.empty()) o.min_depth = static_cast<float>(nearest);
  }
  auto min_depth_of = [&](size_t view) {
    const auto it = view_min_depth.find(view);
    return it == view_min_depth.end() ? o.min_depth : it->second;
  };

  ViewSelectionOptions selection;
  selection.min_depth = o.labels * static_cast<double>(o.min_depth) / (o.labels - 1);
  selection.max_depth = o.labels * static_cast<double>(o.min_depth);
  if (patchmatch) {
    selection.pose_angle_deg = kPatchMatchPoseAngleDeg;
    selection.points_angle_deg = kPatchMatchPointsAngleDeg;
  }
  PairList pairs;
  if (given_pairs) {
    std::map<size_t, const PairEntry*> by_ref;
    for (const auto& e : *given_pairs) by_ref[e.reference] = &e;
    for (size_t r : refs) pairs.push_back(by_ref.count(r) ? *by_ref[r] : PairEntry{r, {}});
  } else {
    say(points.empty() ? std::string("neighbours from the poses (no sparse points)")
                       : "neighbours from " + std::to_string(points.size()) + " sparse points");
    pairs = select_neighbours(scene, sizes, points, refs, selection);
  }
  if (!o.min_depth_given) {
    const size_t own = view_min_depth.size();
    for (const PairEntry& e : pairs) {
      if (view_min_depth.count(e.reference)) continue;
      std::vector<size_t> neighbours;
      for (size_t k = 0; k < std::min<size_t>(o.neighbours, e.neighbours.size()); ++k)
        neighbours.push_back(e.neighbours[k].view);
      if (const auto range = neighbour_depth_range(scene, e.reference, sizes[e.reference], neighbours, points))
        view_min_depth[e.reference] = static_cast<float>(min_depth_for(*range, o.labels));
    }
    char line[400];
    if (!view_min_depth.empty()) {
      double nearest = INFINITY, farthest = 0;
      for (const auto& [view, min_depth] : view_min_depth) {
        nearest = std::min<double>(nearest, min_depth);
        farthest = std::max<double>(farthest, min_depth);
      }
      std::string others;
      if (view_min_depth.size() > own)
        others = ", of " + std::to_string(view_min_depth.size() - own) + " from their neighbours' points in them";
      if (view_min_depth.size() < refs.size())
        others += ", of " + std::to_string(refs.size() - view_min_depth.size()) + " the nearest of those";
      std::snprintf(line, sizeof line,
                    "depth planes per view from the sparse points of %zu of %zu views%s: nearest planes %.4g to %.4g "
                    "%s (farthest finite planes %.4g to %.4g)",
                    own, refs.size(), others.c_str(), o.labels * nearest / (o.labels - 1),
                    o.labels * farthest / (o.labels - 1), scene.metric() ? "m" : "(model units)", o.labels * nearest,
                    o.labels * farthest);
      o.min_depth = static_cast<float>(nearest);
    } else {
      std::snprintf(line, sizeof line, "depth planes %.4g to %.4g plus infinity, the metric default (%s)",
                    o.labels * o.min_depth / (o.labels - 1), o.labels * o.min_depth,
                    points.empty() ? "no sparse points" : "too few sparse points in these views");
    }
    say(line);
  }

  const fs::path out(o.out);
  const std::string manifest_text = manifest(scene, o, width, height, refs, min_depth_of).dump(2) + "\n";
  const fs::path manifest_path = out / "reconstruct.json";
  if (fs::exists(manifest_path) && read_text(manifest_path) != manifest_text)
    bad_argument(o.out + " holds a reconstruction with other settings or views (" + manifest_path.string() +
                 "); use another -o folder or remove it");

  // ---- the shard's views ------------------------------------------------------
  std::vector<size_t> todo;  // indices into pairs
  std::vector<std::string> skipped;
  size_t already = 0;
  for (size_t p = 0; p < pairs.size(); ++p) {
    if (p % o.shard_count != static_cast<size_t>(o.shard_index - 1)) continue;
    const auto& name = scene.views[pairs[p].reference].name;
    const std::string stem = output_stem(name);
    if (pairs[p].neighbours.empty()) {
      skipped.push_back(name + ": no usable neighbour");
    } else if (untouched(out, stem, patchmatch)) {
      todo.push_back(p);
    } else if (const std::string damage = view_damage(out, stem, sizes[pairs[p].reference], patchmatch);
               damage.empty()) {
      ++already;
    } else {
      say("view " + name + ": " + damage + "; recomputing it");
      todo.push_back(p);
    }
  }

  // The device, and every view of the shard checked to fit it, before anything
  // is written or decoded: a --size that cannot run leaves the folder as it was.
  std::shared_ptr<Context> context;
  std::optional<DepthEstimator> estimator;
  if (!todo.empty()) {
    std::shared_ptr<const Weights> weights;
    if (o.method == Method::Dpsnet) weights = Weights::load(o.weights);
    ContextOptions context_options;
    context_options.device = o.device;
    context_options.method = o.method;
    context = std::make_shared<Context>(context_options);
    say("device " + context->device().name + " (" + context->device().driver + ")");
    estimator.emplace(weights      ? DepthEstimator(context, weights)
                      : patchmatch ? DepthEstimator::patchmatch(context)
                                   : DepthEstimator::classic(context));
    std::set<std::array<int, 3>> checked;
    for (size_t p : todo) {
      const ViewSize& size = sizes[pairs[p].reference];
      const int count = static_cast<int>(std::min<size_t>(o.neighbours, pairs[p].neighbours.size()));
      if (checked.insert({size.width, size.height, count}).second) {
        try {
          estimator->check_fits(size.width, size.height, o.labels, count);
        } catch (const Error& e) {
          if (e.code() != ErrorCode::LimitExceeded) throw;
          throw Error(ErrorCode::LimitExceeded, "view " + scene.views[pairs[p].reference].name + ": " + e.what());
        }
      }
    }
  }

  fs::create_directories(out);
  write_text(manifest_path, manifest_text);
  write_pairs((out / "pairs.txt").string(), pairs);
  if (!o.quiet) {
    std::string listing = "pairs (" + (out / "pairs.txt").string() + "):\n";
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
    std::fputs(listing.c_str(), stdout);
    std::fflush(stdout);
  }
  if (o.shard_count > 1)
    say("shard " + std::to_string(o.shard_index) + "/" + std::to_string(o.shard_count) + ": " +
        std::to_string(todo.size() + already + skipped.size()) + " of " + std::to_string(pairs.size()) + " views");
  if (already) say(std::to_string(already) + " view(s) already complete in " + o.out + ", skipped");

  size_t done = 0, features_computed = 0, features_reused = 0;
  // The request of a reference with its first `count` neighbours; `held`
  // keeps the images it points to (the cache may evict while sources are fetched).
  auto make_request = [&](const PairEntry& entry, std::vector<Loaded>& held, std::string& sources) {
    const size_t count = std::min<size_t>(o.neighbours, entry.neighbours.size());
    DepthRequest request;
    request.labels = o.labels;
    request.min_depth = min_depth_of(entry.reference);
    held.clear();
    held.push_back(images.get(entry.reference));
    for (size_t k = 0; k < count; ++k) held.push_back(images.get(entry.neighbours[k].view));
    for (size_t k = 0; k < held.size(); ++k) {
      const size_t v = k == 0 ? entry.reference : entry.neighbours[k - 1].view;
      View view{{held[k].image.width, held[k].image.height, held[k].image.rgb.data()},
                {held[k].K, scene.views[v].pose}};
      // Every image of the scene at one size: its index names its pixels.
      if (!o.no_feature_cache && o.method != Method::Classic) view.image.feature_id = v + 1;
      if (k == 0) {
        request.reference = view;
      } else {
        request.sources.push_back(view);
        sources += (k > 1 ? " " : "") + scene.views[v].name;
      }
    }
    return request;
  };
  // PatchMatch's photometric pass, for every reference of the shard and every
  // neighbour its geometric pass reads: written to patchmatch/STEM.npy (so
  // reruns and other shards reuse it) and read back when needed.
  std::map<size_t, PairEntry> photometric_pairs;
  if (estimator && patchmatch) {
    std::set<size_t> needed;
    for (size_t p : todo) {
      needed.insert(pairs[p].reference);
      for (size_t k = 0; k < std::min<size_t>(o.neighbours, pairs[p].neighbours.size()); ++k)
        needed.insert(pairs[p].neighbours[k].view);
    }
    for (size_t p = 0; p < pairs.size(); ++p) photometric_pairs[pairs[p].reference] = pairs[p];
    std::vector<size_t> others;
    for (size_t v : needed)
      if (!photometric_pairs.count(v)) others.push_back(v);
    if (!others.empty())
      for (const auto& e : select_neighbours(scene, sizes, points, others, selection))
        photometric_pairs[e.reference] = e;
    const auto loop_start = std::chrono::steady_clock::now();
    size_t computed = 0;
    for (size_t v : needed) {
      const std::string stem = output_stem(scene.views[v].name);
      const fs::path path = photometric_path(out, stem);
      if (read_planes(path.string(), 4, sizes[v]) || photometric_pairs[v].neighbours.empty()) continue;
      const auto view_start = std::chrono::steady_clock::now();
      std::vector<Loaded> held;
      std::string sources;
      const auto result = estimator->run(make_request(photometric_pairs[v], held, sources));
      features_reused += result.features_reused;
      const size_t plane = result.depth.values.size();
      std::vector<float> planes(4 * plane);
      std::copy(result.depth.values.begin(), result.depth.values.end(), planes.begin());
      std::copy(result.normals.values.begin(), result.normals.values.end(), planes.begin() + plane);
      fs::create_directories(path.parent_path());
      write_npy_f32(path.string(), {4, static_cast<size_t>(sizes[v].height), static_cast<size_t>(sizes[v].width)},
                    planes.data());
      ++computed;
      say(view_progress("photometric ", computed, needed.size(), scene.views[v].name, view_start, loop_start, sources));
    }
  }
  if (estimator) {
    const auto loop_start = std::chrono::steady_clock::now();
    for (size_t p : todo) {
      const auto view_start = std::chrono::steady_clock::now();
      const PairEntry& entry = pairs[p];
      std::vector<Loaded> held;
      std::string sources;
      DepthRequest request = make_request(entry, held, sources);
      const float far_limit = o.labels * request.min_depth;
      // PatchMatch's geometric pass: from the view's photometric planes, with its sources' depth.
      std::vector<std::vector<float>> maps;
      if (patchmatch) {
        const size_t count = request.sources.size();
        for (size_t k = 0; k <= count; ++k) {
          const size_t v = k == 0 ? entry.reference : entry.neighbours[k - 1].view;
          auto planes = read_planes(photometric_path(out, output_stem(scene.views[v].name)).string(), 4, sizes[v]);
          // A neighbour without neighbours of its own has no depth: it adds the full geometric penalty.
          maps.push_back(planes ? std::move(*planes) : std::vector<float>(4 * sizes[v].width * sizes[v].height, 0.f));
        }
        const size_t plane = maps[0].size() / 4;
        request.reference.depth = maps[0].data();
        request.reference.normals = maps[0].data() + plane;
        for (size_t k = 0; k < count; ++k) request.sources[k].depth = maps[k + 1].data();
      }
      const auto result = estimator->run(request);
      for (const std::string& warning : io::check_sweep_depth(result.depth, o.labels, request.min_depth))
        std::fprintf(stderr, "vkdps: warning: %s: %s\n", scene.views[entry.reference].name.c_str(), warning.c_str());
      features_reused += result.features_reused;
      features_computed += held.size() - result.features_reused;
      const std::string& name = scene.views[entry.reference].name;
      write_view_outputs(out, output_stem(name), result, far_limit, io::depth_unit(scene));
      ++done;
      say(view_progress("", done, todo.size(), name, view_start, loop_start, sources));
    }
    if (size_t messages = context->validation_message_count()) {
      std::fprintf(stderr, "vkdps: the Vulkan validation layer reported %zu message(s)\n", messages);
      return 1;
    }
  }

  size_t fused = 0;
  const bool fuses = o.shard_count == 1;
  if (fuses) fused = fuse_output(o.out, o.fusion, o.quiet);
  std::string summary = "vkdps reconstruct: " + std::to_string(done) + " view(s) done";
  if (already) summary += ", " + std::to_string(already) + " already complete";
  summary += ", " + std::to_string(skipped.size()) + " skipped";
  for (const auto& s : skipped) summary += "\n  skipped " + s;
  summary += fuses ? "\n  fused " + std::to_string(fused) + " points into " + (out / "fused.ply").string()
                   : "\n  shard " + std::to_string(o.shard_index) + "/" + std::to_string(o.shard_count) +
                         " done; once every shard is, run: vkdps fuse " + o.out;
  char time[160];
  std::snprintf(time, sizeof time, "\n  %.1f s (%zu image(s) decoded)", seconds_since(start), images.decoded());
  summary += time;
  if (o.method == Method::Dpsnet && done > 0) {
    std::snprintf(time, sizeof time, "\n  DPSNet features: %zu computed, %zu reused from the cache", features_computed,
                  features_reused);
    summary += time;
  }
  if (o.method == Method::PatchMatch && done > 0) {
    std::snprintf(time, sizeof time, "\n  PatchMatch source images: %zu reused from the cache (each level counted)",
                  features_reused);
    summary += time;
  }
  std::fprintf(stderr, "%s\n", summary.c_str());
  return 0;
}

size_t fuse_output(const std::string& out_dir, const FusionOptions& options, bool quiet) {
  const auto start = std::chrono::steady_clock::now();
  const fs::path out(out_dir);
  const fs::path manifest_path = out / "reconstruct.json";
  const ReconstructionRecord manifest = read_reconstruction_record(manifest_path.string());
  io::Scene scene = io::load_scene(manifest.scene);
  if (manifest.scale > 0) io::rescale(scene, manifest.scale);
  const PairList pairs = read_pairs((out / "pairs.txt").string(), scene.views.size());
  const int width = manifest.width, height = manifest.height;
  const std::vector<ViewSize> sizes = view_sizes(scene, width, height);
  ImageCache images(scene, width, height);
  const bool normals = manifest.method == Method::PatchMatch;  // its outputs include normal maps

  // Every view's geometry first (names, sizes, cameras, neighbours); the maps
  // are read when a view is fused, so memory holds a bounded number of them.
  std::vector<FusionView> geometry;
  std::vector<size_t> scene_view;  // index in geometry -> scene view
  std::map<size_t, size_t> slot;   // scene view -> index in geometry
  for (const auto& entry : pairs) {
    if (entry.neighbours.empty()) continue;
    const io::SceneView& sv = scene.views[entry.reference];
    const ViewSize& size = sizes[entry.reference];
    if (const std::string damage = view_damage(out, output_stem(sv.name), size, normals); !damage.empty())
      bad_input(out_dir + ": view " + sv.name + " has no complete depth and confidence maps (" + damage +
                "; a shard still running or failed?); run its shard again");
    FusionView v;
    v.name = sv.name;
    v.width = size.width;
    v.height = size.height;
    v.K = size.K;
    v.pose = sv.pose;
    slot[entry.reference] = geometry.size();
    scene_view.push_back(entry.reference);
    geometry.push_back(std::move(v));
  }
  for (const auto& entry : pairs) {
    auto it = slot.find(entry.reference);
    if (it == slot.end()) continue;
    for (const auto& n : entry.neighbours)
      if (auto s = slot.find(n.view); s != slot.end()) geometry[it->second].neighbours.push_back(s->second);
  }

  // The maps of a view, read on first use and kept in a least-recently-used
  // cache of kMapCacheViews (a view's maps: 2 floats + 3 bytes a pixel).
  constexpr size_t kMapCacheViews = 24;
  std::list<std::pair<size_t, std::shared_ptr<const FusionView>>> maps;
  auto view_maps = [&](size_t g) -> std::shared_ptr<const FusionView> {
    for (auto it = maps.begin(); it != maps.end(); ++it)
      if (it->first == g) {
        maps.splice(maps.begin(), maps, it);
        return it->second;
      }
    auto v = std::make_shared<FusionView>(geometry[g]);
    const std::string stem = output_stem(v->name);
    const auto paths = view_outputs(out, stem, normals);
    const auto depth = io::read_depth(paths[0]);
    const auto confidence = io::read_depth(paths[3]);
    if (depth.width != v->width || depth.height != v->height || confidence.width != depth.width ||
        confidence.height != depth.height)
      bad_input(paths[0] + ": its size does not match the image at the reconstruction's size");
    v->depth = depth.values;
    v->confidence = confidence.values;
    v->rgb = images.get(scene_view[g]).image.rgb;
    maps.emplace_front(g, std::move(v));
    if (maps.size() > kMapCacheViews) maps.pop_back();
    return maps.front().second;
  };

  // fused.ply, masks/ and colmap/ replace the previous ones as one set.
  StagedOutputs outputs(out.string());
  const fs::path staging(outputs.staging());
  fs::create_directories(staging / "masks");
  FusedPlyWriter ply((staging / "fused.ply").string());
  ColmapWorkspaceWriter colmap((staging / "colmap").string(), geometry);
  // Two views at a time, one per worker; their outputs are written in view
  // order, so the files do not depend on timing.
  constexpr size_t kWorkers = 2;
  for (size_t first = 0; first < geometry.size(); first += kWorkers) {
    const size_t count = std::min(kWorkers, geometry.size() - first);
    std::vector<std::shared_ptr<const FusionView>> held;  // alive while fused, whatever the cache evicts
    std::vector<std::pair<const FusionView*, std::vector<const FusionView*>>> work;
    for (size_t k = 0; k < count; ++k) {
      held.push_back(view_maps(first + k));
      work.push_back({held.back().get(), {}});
    }
    for (size_t k = 0; k < count; ++k)
      for (size_t n : geometry[first + k].neighbours) {
        held.push_back(view_maps(n));
        work[k].second.push_back(held.back().get());
      }
    std::vector<ViewFusion> fused(count);
    std::exception_ptr failure;
    std::vector<std::thread> threads;
    for (size_t k = 1; k < count; ++k)
      threads.emplace_back([&, k] {
        try {
          fused[k] = fuse_view(*work[k].first, work[k].second, options);
        } catch (...) {
          failure = std::current_exception();
        }
      });
    try {
      fused[0] = fuse_view(*work[0].first, work[0].second, options);
    } catch (...) {
      failure = std::current_exception();
    }
    for (auto& t : threads) t.join();
    if (failure) std::rethrow_exception(failure);
    for (size_t k = 0; k < count; ++k) {
      const FusionView& v = *work[k].first;
      cv::Mat mask(v.height, v.width, CV_8UC1);
      for (size_t p = 0; p < fused[k].kept.size(); ++p) mask.data[p] = fused[k].kept[p] ? 255 : 0;
      const fs::path path = staging / "masks" / (output_stem(v.name) + ".png");
      fs::create_directories(path.parent_path());
      io::write_png(path.string(), mask);
      ply.add(fused[k].points);
      colmap.add(first + k, v, fused[k].kept, fused[k].normals);
    }
  }
  ply.finish();
  colmap.finish();
  outputs.commit();
  if (!quiet)
    std::fprintf(stderr, "[fuse] %zu views, %zu points -> %s, masks/, colmap/ (%.1f s)\n", geometry.size(), ply.count(),
                 (out / "fused.ply").string().c_str(), seconds_since(start));
  return ply.count();
}

namespace {

Method method_of_record(const std::string& manifest_path, const std::string& name) {
  try {
    return parse_method(name);
  } catch (const Error& e) {
    bad_input(manifest_path + ": " + e.what());
  }
}

}  // namespace

ReconstructionRecord read_reconstruction_record(const std::string& manifest_path) {
  try {
    const nlohmann::json manifest = nlohmann::json::parse(read_text(manifest_path));
    ReconstructionRecord record{manifest.at("scene").get<std::string>(),
                                manifest.at("width").get<int>(),
                                manifest.at("height").get<int>(),
                                manifest.value("scale", 0.0),
                                method_of_record(manifest_path, manifest.value("method", std::string("dpsnet"))),
                                manifest.value("neighbours", 0),
                                {}};
    if (!(record.scale >= 0)) bad_input(manifest_path + ": a negative or NaN scale");
    for (const auto& view : manifest.at("views")) record.views.push_back(view.at("name").get<std::string>());
    if (record.width < 0 || record.height < 0) bad_input(manifest_path + ": negative width or height");
    return record;
  } catch (const nlohmann::json::exception& e) {
    bad_input(manifest_path + ": not a reconstruct.json written by vkdps reconstruct (" + e.what() + ")");
  }
}

}  // namespace vkdps::recon
