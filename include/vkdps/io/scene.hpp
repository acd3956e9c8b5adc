// The io component (find_package(vkdps COMPONENTS io), target vkdps::io; libvkdps_io).
// Scene folders: a set of images with known intrinsics and world-to-camera
// poses, in either of the two layouts vkdps reads.
//
//  * DeMoN/DPSNet folder: images *.jpg / *.jpeg / *.png (any case) sorted by
//    file name, cam.txt (the 3x3 K, three lines of three numbers) and
//    poses.txt (one world-to-camera 3x4 [R|t] a line, 12 numbers row-major,
//    in image order). Blank lines and '#' comment lines are skipped, as
//    np.genfromtxt (DPSNet's own loader) skips them.
//  * COLMAP text model: sparse/cameras.txt (PINHOLE or SIMPLE_PINHOLE
//    cameras), sparse/images.txt (two lines per image, the first being
//    IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME) and the images under
//    images/. Views keep the images.txt order, so the first image listed is
//    the default reference.
//
// Pixel convention: every K in a SceneView puts the centre of pixel (0, 0) at
// (0, 0), as DeMoN, DPSNet and OpenCV do. COLMAP puts it at (0.5, 0.5)
// (the upper-left image corner is its origin), so its principal point is
// moved by -0.5 pixel on load; see kColmapPixelCentre.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace vkdps::io {

// Where COLMAP puts the centre of the upper-left pixel, in its own image
// coordinates. Subtracted from COLMAP's cx and cy.
inline constexpr double kColmapPixelCentre = 0.5;

struct SceneView {
  std::string name;             // as the scene names it: file name (DeMoN) or images.txt NAME (COLMAP)
  std::string image_path;       // the file to read
  std::array<double, 9> K;      // row-major [fx s cx; 0 fy cy; 0 0 1], pixels, native image size
  std::array<double, 12> pose;  // world-to-camera [R|t], row-major 3x4, R a rotation
  // The size the camera model is for: COLMAP's WIDTH and HEIGHT, a DeMoN image's own (its header).
  int width = 0, height = 0;
  uint64_t colmap_id = 0;  // IMAGE_ID in images.txt (COLMAP), 0 for DeMoN folders
};

struct Scene {
  std::string root;
  std::string format;  // "demon" or "colmap"
  std::vector<SceneView> views;
  // What the file's lengths (translations, sparse points) are multiplied by
  // (rescale()); a COLMAP model is in metres only once rescaled, a DeMoN
  // folder always is.
  double metres_per_unit = 1;
  bool metric() const { return format == "demon" || metres_per_unit != 1; }
};

// A scene whose file is in units of `metres_per_unit` metres, made metric: the
// translations scaled now, sparse points when they are read. Throws
// InvalidArgument unless it is finite and positive.
void rescale(Scene& scene, double metres_per_unit);

// "m" for a metric scene, "units" for a model in its own units.
inline const char* depth_unit(const Scene& scene) { return scene.metric() ? "m" : "units"; }

// Detects the layout of the folder at `path` and loads it. Throws
// vkdps::Error(InvalidInput) for a missing or unrecognised folder and for
// malformed files (messages name the file and, for text, the 1-based line).
// Every image file must exist; a DeMoN folder's are read as far as their header
// (their size), a COLMAP model's not at all.
Scene load_scene(const std::string& path);

struct ViewSelection {
  size_t reference = 0;
  std::vector<size_t> sources;  // indices into Scene::views
};

// ref_name empty: views[0]. src_names empty: every view but the reference, in
// scene order. Throws InvalidInput for a scene with a single image and
// InvalidArgument for unknown or repeated names (listing the available ones)
// or for a source that is the reference.
ViewSelection select_views(const Scene& scene, const std::string& ref_name, const std::vector<std::string>& src_names);

// Checks the decoded size of a view's image against the camera's WIDTH and
// HEIGHT (skipped when both are 0): intrinsics calibrated for another size would
// silently misplace every pixel. Throws InvalidInput naming both sizes.
void check_image_size(const SceneView& view, int width, int height);

}  // namespace vkdps::io
