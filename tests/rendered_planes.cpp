#include "rendered_planes.hpp"

#include <Eigen/Dense>
#include <cmath>
#include <limits>

namespace vkdps::testing {
namespace {

using Vec3 = Eigen::Vector3d;
Vec3 vec(const std::array<double, 3>& a) { return {a[0], a[1], a[2]}; }

uint32_t hash(uint32_t x, uint32_t y, uint32_t seed) {
  uint32_t h = x * 374761393u + y * 668265263u + seed * 2246822519u;
  h = (h ^ (h >> 13)) * 1274126177u;
  return h ^ (h >> 16);
}

// Smooth value noise in [0, 1]: random values on an integer lattice, smoothstep-interpolated.
double value_noise(double x, double y, uint32_t seed) {
  const double fx = std::floor(x), fy = std::floor(y);
  const auto ix = static_cast<uint32_t>(static_cast<int64_t>(fx)), iy = static_cast<uint32_t>(static_cast<int64_t>(fy));
  auto at = [&](uint32_t dx, uint32_t dy) { return (hash(ix + dx, iy + dy, seed) & 0xffff) / 65535.0; };
  auto smooth = [](double t) { return t * t * (3 - 2 * t); };
  const double tx = smooth(x - fx), ty = smooth(y - fy);
  const double top = at(0, 0) + (at(1, 0) - at(0, 0)) * tx, bottom = at(0, 1) + (at(1, 1) - at(0, 1)) * tx;
  return top + (bottom - top) * ty;
}

std::array<double, 3> texture(double a, double b, uint32_t seed) {
  std::array<double, 3> rgb{};
  for (int c = 0; c < 3; ++c) {
    const double v = 0.5 * value_noise(a * 5, b * 5, seed * 7 + c) + 0.3 * value_noise(a * 12, b * 12, seed * 11 + c) +
                     0.2 * value_noise(a * 24, b * 24, seed * 13 + c);
    rgb[c] = 255.0 * v;
  }
  return rgb;
}

struct Hit {
  double t = std::numeric_limits<double>::infinity();
  const PlanarPatch* patch = nullptr;
  double a = 0, b = 0;
};

Hit cast(const std::vector<PlanarPatch>& patches, const Vec3& origin, const Vec3& dir) {
  Hit best;
  for (const auto& p : patches) {
    const Vec3 u = vec(p.u_axis), v = vec(p.v_axis), n = u.cross(v);
    const double denom = n.dot(dir);
    if (std::abs(denom) < 1e-12) continue;
    const double t = n.dot(vec(p.origin) - origin) / denom;
    if (t <= 0 || t >= best.t) continue;
    const Vec3 rel = origin + t * dir - vec(p.origin);
    const double a = rel.dot(u) / u.squaredNorm(), b = rel.dot(v) / v.squaredNorm();
    if (std::abs(a) > p.u_extent || std::abs(b) > p.v_extent) continue;
    best = {t, &p, a, b};
  }
  return best;
}

}  // namespace

net::ViewInput RenderedView::input() const {
  net::ViewInput v;
  v.width = width;
  v.height = height;
  v.rgb = rgb.data();
  v.K = K;
  v.pose = pose;
  return v;
}

RenderedView render_view(const std::vector<PlanarPatch>& patches, int width, int height, double f,
                         const std::array<double, 3>& centre, const std::array<double, 3>& target) {
  RenderedView view;
  view.width = width;
  view.height = height;
  const double cx = (width - 1) / 2.0, cy = (height - 1) / 2.0;
  view.K = {f, 0, cx, 0, f, cy, 0, 0, 1};
  const Vec3 c = vec(centre), z = (vec(target) - c).normalized();
  const Vec3 x = Vec3(0, 1, 0).cross(z).normalized();  // world y points down in the image
  const Vec3 y = z.cross(x);
  Eigen::Matrix3d R;  // rows: the camera axes in world coordinates
  R.row(0) = x;
  R.row(1) = y;
  R.row(2) = z;
  const Vec3 t = -R * c;
  for (int r = 0; r < 3; ++r) {
    for (int k = 0; k < 3; ++k) view.pose[4 * r + k] = R(r, k);
    view.pose[4 * r + 3] = t[r];
  }
  const size_t plane = static_cast<size_t>(width) * height;
  view.rgb.resize(3 * plane);
  view.depth.assign(plane, 0.0f);
  view.normals.assign(3 * plane, 0.0f);
  for (int py = 0; py < height; ++py)
    for (int px = 0; px < width; ++px) {
      const size_t i = static_cast<size_t>(py) * width + px;
      std::array<double, 3> sum{};
      for (int s = 0; s < 9; ++s) {
        const double sx = px + (s % 3 - 1) / 3.0, sy = py + (s / 3 - 1) / 3.0;
        const Vec3 dir = R.transpose() * Vec3((sx - cx) / f, (sy - cy) / f, 1.0);
        const Hit hit = cast(patches, c, dir);
        if (!hit.patch) continue;
        const auto rgb = texture(hit.a, hit.b, hit.patch->texture_seed);
        for (int k = 0; k < 3; ++k) sum[k] += rgb[k] / 9;
      }
      for (int k = 0; k < 3; ++k) view.rgb[3 * i + k] = static_cast<uint8_t>(std::lround(std::min(255.0, sum[k])));
      const Vec3 dir = R.transpose() * Vec3((px - cx) / f, (py - cy) / f, 1.0);
      const Hit hit = cast(patches, c, dir);
      if (!hit.patch) continue;
      view.depth[i] = static_cast<float>(hit.t);  // dir has camera z = 1: t is the depth
      Vec3 n = R * vec(hit.patch->u_axis).cross(vec(hit.patch->v_axis)).normalized();
      if (n.dot(Vec3((px - cx) / f, (py - cy) / f, 1.0)) > 0) n = -n;
      for (int k = 0; k < 3; ++k) view.normals[k * plane + i] = static_cast<float>(n[k]);
    }
  return view;
}

}  // namespace vkdps::testing
