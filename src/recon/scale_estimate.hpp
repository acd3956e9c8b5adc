// `vkdps scale`: a COLMAP model's metres per unit (the S of `--scale S`,
// io::rescale) from what the user knows of the world, and the small JSON file
// that records it, which `--scale FILE` reads.
//
//  * One known distance: two pixels of one reconstructed view, each given a
//    depth from its depth map and back-projected with the view's camera; S is
//    the known length over their distance in the model.
//  * Reference camera centres (COLMAP model_aligner's ref_images_path): a
//    similarity fitted from the model's centres to the given ones; S is its
//    scale.
//
// S is always relative to the scene file's units: a reconstruction made with
// --scale R has metric depth maps, which are divided by R first.
#pragma once

#include <array>
#include <string>
#include <vector>

#include "vkdps/io/scene.hpp"

namespace vkdps::recon {

// A pixel of a view's image as the scene holds it (the photo the user looked
// at): pixel centres at integers, (0, 0) the upper-left pixel (io/image.hpp).
struct ImagePoint {
  double u = 0, v = 0;
};

struct KnownDistance {
  std::string view;  // the image name
  std::array<ImagePoint, 2> points;
  double metres = 0;
};

// A point's depth is the median of the valid depths within this many pixels
// of it in the depth map (a 5 x 5 window): a single pixel may be an outlier
// or lie on the edge of a hole.
constexpr int kDepthWindowRadius = 2;

struct MeasuredPoint {
  double depth = 0;               // in the scene file's units
  size_t samples = 0;             // valid depths the median was taken over
  std::array<double, 3> world{};  // in the scene file's units
};

struct DistanceScale {
  double metres_per_unit = 0;
  double model_distance = 0;  // in the scene file's units
  std::array<MeasuredPoint, 2> points;
  std::string scene;          // the scene folder the reconstruction was made from
  double recorded_scale = 0;  // the --scale the reconstruction was made with; 0 for none
};

// S from the depth map of `distance.view` in the reconstruction folder `out`
// (OUT/reconstruct.json, OUT/depth/STEM.npy). Throws InvalidInput or
// InvalidArgument naming the view and point when the view was not
// reconstructed, a point lies outside its image or has no valid depth near
// it, or the two points are one point in the model.
DistanceScale scale_from_distance(const std::string& out, const KnownDistance& distance);

// A line `IMAGE_NAME X Y Z` of a reference file: an image's camera centre in metres.
struct ReferenceCentre {
  std::string name;
  std::array<double, 3> centre{};
  size_t line = 0;
};

// Reads `path` (bounded; '#' comments and blank lines skipped). Throws
// InvalidInput naming the file and line for a malformed line.
std::vector<ReferenceCentre> read_reference_centres(const std::string& path);

struct ReferenceScale {
  double metres_per_unit = 0;
  std::vector<double> residual_metres;  // per centre, in the file's order
  double rms_metres = 0;
};

// The similarity (Eigen::umeyama) from the model's camera centres
// (C = -R^T t) to `centres`. Throws InvalidInput naming `path` and the line
// for a name the scene does not hold or one given twice, and naming `path`
// for fewer than 3 images or centres that coincide or lie on one line (in
// either set: the fit is then not unique).
ReferenceScale scale_from_reference(const io::Scene& scene, const std::vector<ReferenceCentre>& centres,
                                    const std::string& path);

// The scale file's text: {"metres_per_unit": S, "computed_from": ...}.
std::string distance_scale_json(const DistanceScale& scale, const KnownDistance& distance, const std::string& out);
std::string reference_scale_json(const ReferenceScale& scale, const std::vector<ReferenceCentre>& centres,
                                 const std::string& scene, const std::string& path);

// Throws InvalidArgument when `path` lies inside the scene folder `scene` or
// is not a regular file where it exists.
void check_scale_file_output(const std::string& path, const std::string& scene);
// Writes `text` to `path` atomically, after check_scale_file_output.
void write_scale_file(const std::string& path, const std::string& text, const std::string& scene);

// The metres_per_unit of a file written by write_scale_file. Throws
// InvalidInput naming the file when it is unreadable, not such a file, or its
// value is not a number in (0, kMaxScale].
double read_scale_file(const std::string& path);

}  // namespace vkdps::recon
