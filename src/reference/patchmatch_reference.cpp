#include "reference/patchmatch_reference.hpp"

#include <algorithm>
#include <cmath>

#include "shaders/patchmatch.hpp"

namespace vkdps::reference {
namespace {

constexpr shaders::patchmatch::Constants kShader{};
constexpr int kSide = 2 * kShader.RADIUS / kShader.STEP + 1;
constexpr int kSamples = kSide * kSide;

using Vec3 = std::array<float, 3>;
float dot(const Vec3& a, const Vec3& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

uint32_t pcg(uint32_t v) {
  const uint32_t state = v * 747796405u + 2891336453u;
  const uint32_t word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
  return (word >> 22u) ^ word;
}

struct Pass {
  const net::PatchMatchProblem& pb;
  uint32_t iteration;

  Vec3 ray_of(float x, float y) const {
    const auto& k = pb.inverse_intrinsics;
    return {k[0] * x + k[1] * y + k[2], k[4] * x + k[5] * y + k[6], 1.0f};
  }
  float random01(uint32_t pixel, uint32_t draw) const {
    return static_cast<float>(pcg(pcg(pb.seed ^ pcg(pixel)) + iteration * 16u + draw) >> 8u) * (1.0f / 16777216.0f);
  }
  static Vec3 facing(const Vec3& n, const Vec3& ray) { return dot(n, ray) > 0.0f ? Vec3{-n[0], -n[1], -n[2]} : n; }
  Vec3 random_normal(uint32_t pixel, uint32_t draw, const Vec3& ray) const {
    const float z = 2.0f * random01(pixel, draw) - 1.0f, phi = 6.28318531f * random01(pixel, draw + 1u);
    const float r = std::sqrt(std::max(0.0f, 1.0f - z * z));
    return facing({r * std::cos(phi), r * std::sin(phi), z}, ray);
  }
  float random_depth(uint32_t pixel, uint32_t draw) const {
    const float u = random01(pixel, draw);
    return 1.0f / (1.0f / pb.max_depth + u * (1.0f / pb.min_depth - 1.0f / pb.max_depth));
  }
};

struct Window {
  float value_weight[kSamples], weight[kSamples];  // w (I - centre), w
  float centre, sum_weight, mean, var;
};

Window reference_window(const net::PatchMatchProblem& pb, int x, int y) {
  Window win;
  const float centre = pb.ref_grey[y * pb.w + x];
  float sw = 0, swr = 0, swrr = 0;
  for (int i = 0; i < kSamples; ++i) {
    const int dx = -kShader.RADIUS + kShader.STEP * (i % kSide), dy = -kShader.RADIUS + kShader.STEP * (i / kSide);
    const int qx = std::clamp(x + dx, 0, pb.w - 1), qy = std::clamp(y + dy, 0, pb.h - 1);
    const float v = pb.ref_grey[qy * pb.w + qx];
    const float dc = v - centre;
    const float wt =
        std::exp(-static_cast<float>(dx * dx + dy * dy) / (2.0f * kShader.SIGMA_SPATIAL * kShader.SIGMA_SPATIAL) -
                 dc * dc / (2.0f * kShader.SIGMA_COLOR * kShader.SIGMA_COLOR));
    win.value_weight[i] = wt * dc;
    win.weight[i] = wt;
    sw += wt;
    swr += wt * dc;
    swrr += wt * dc * dc;
  }
  win.centre = centre;
  win.sum_weight = sw;
  win.mean = swr / sw;
  win.var = swrr / sw - win.mean * win.mean;
  return win;
}

using SourceCosts = std::array<float, kShader.MAX_SOURCES>;
using Homography = std::array<Vec3, 3>;

// 1 - ZNCC of the reference window against source quads `quads` under the
// homography `h`, whose centre maps to (cu, cv); kShader.MAX_COST where either
// window is flat.
float window_cost(const net::PatchMatchProblem& pb, const Window& win, const float* quads, const Homography& h,
                  float qx0, float qy0, float cu, float cv) {
  float sws = 0, swss = 0, swrs = 0;
  // The shader's incremental homography: the rows at the window's first sample, a step
  // added per sample along a row.
  const float x0 = qx0 - static_cast<float>(kShader.RADIUS), y0 = qy0 - static_cast<float>(kShader.RADIUS);
  const float step = static_cast<float>(kShader.STEP);
  const Vec3 first{h[0][0] * x0 + h[0][1] * y0 + h[0][2], h[1][0] * x0 + h[1][1] * y0 + h[1][2],
                   h[2][0] * x0 + h[2][1] * y0 + h[2][2]};
  const Vec3 step_x{step * h[0][0], step * h[1][0], step * h[2][0]};
  const Vec3 step_y{step * h[0][1], step * h[1][1], step * h[2][1]};
  for (int sy = 0; sy < kSide; ++sy) {
    Vec3 c{first[0] + static_cast<float>(sy) * step_y[0], first[1] + static_cast<float>(sy) * step_y[1],
           first[2] + static_cast<float>(sy) * step_y[2]};
    for (int sx = 0; sx < kSide; ++sx) {
      float u = cu, v = cv;
      if (c[2] > 0.0f) {
        const float rz = 1.0f / c[2];
        u = std::clamp(c[0] * rz, 0.0f, static_cast<float>(pb.w - 1));
        v = std::clamp(c[1] * rz, 0.0f, static_cast<float>(pb.h - 1));
      }
      for (int r = 0; r < 3; ++r) c[r] += step_x[r];
      const int ix = static_cast<int>(u), iy = static_cast<int>(v);
      const float fx = u - static_cast<float>(ix), fy = v - static_cast<float>(iy);
      const float* t = &quads[4 * (static_cast<size_t>(iy) * pb.w + ix)];
      const float s = t[0] + t[1] * fx + (t[2] + t[3] * fx) * fy - win.centre;
      const int i = sy * kSide + sx;
      const float ws = win.weight[i] * s;
      sws += ws;
      swss += ws * s;
      swrs += win.value_weight[i] * s;
    }
  }
  const float sw = win.sum_weight, src_mean = sws / sw, src_var = swss / sw - src_mean * src_mean;
  const float cov = swrs / sw - win.mean * src_mean;
  if (win.var > kShader.MIN_VARIANCE && src_var > kShader.MIN_VARIANCE)
    return std::clamp(1.0f - cov / std::sqrt(win.var * src_var), 0.0f, kShader.MAX_COST);
  return kShader.MAX_COST;
}

// The reprojection error, capped at kShader.GEO_LIMIT, of source j's depth at
// (cu, cv) mapped back into the reference against pixel (qx0, qy0); `g` is the
// source's geometry.
float geometric_error(const net::PatchMatchProblem& pb, const float* g, int j, float qx0, float qy0, float cu,
                      float cv) {
  const size_t plane = static_cast<size_t>(pb.h) * pb.w;
  const int px = std::clamp(static_cast<int>(cu + 0.5f), 0, pb.w - 1);
  const int py = std::clamp(static_cast<int>(cv + 0.5f), 0, pb.h - 1);
  const float d = pb.source_depth[j * plane + static_cast<size_t>(py) * pb.w + px];
  float error = kShader.GEO_LIMIT;
  if (d > 0.0f) {
    const float* b = g + 12;
    const float sx = static_cast<float>(px), sy = static_cast<float>(py);
    const float bx = d * (b[0] * sx + b[1] * sy + b[2]) + b[3];
    const float by = d * (b[4] * sx + b[5] * sy + b[6]) + b[7];
    const float bz = d * (b[8] * sx + b[9] * sy + b[10]) + b[11];
    if (bz > 0.0f) error = std::min(kShader.GEO_LIMIT, std::hypot(bx / bz - qx0, by / bz - qy0));
  }
  return error;
}

// The plane's cost against each source; returns the number of sources the pixel projects into.
int source_costs(const net::PatchMatchProblem& pb, const Window& win, int x, int y, const Vec3& n, float depth,
                 SourceCosts& costs) {
  const auto& k = pb.inverse_intrinsics;
  const float qx0 = static_cast<float>(x), qy0 = static_cast<float>(y);
  const Vec3 ray{k[0] * qx0 + k[1] * qy0 + k[2], k[4] * qx0 + k[5] * qy0 + k[6], 1.0f};
  const float offset = dot(n, {depth * ray[0], depth * ray[1], depth * ray[2]});
  const float unseen = pb.geometric ? kShader.MAX_COST + kShader.GEO_WEIGHT * kShader.GEO_LIMIT : kShader.MAX_COST;
  costs.fill(unseen);
  if (!(offset < 0.0f) || depth < pb.min_depth || depth > pb.max_depth) return 0;
  const Vec3 m{(k[0] * n[0] + k[4] * n[1]) / offset, (k[1] * n[0] + k[5] * n[1]) / offset,
               (k[2] * n[0] + k[6] * n[1] + n[2]) / offset};
  const size_t plane = static_cast<size_t>(pb.h) * pb.w;
  int seen = 0;
  for (int j = 0; j < pb.sources; ++j) {
    const float* g = &pb.geometry[24 * j];
    Homography h;
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) h[r][c] = g[4 * r + c] + g[4 * r + 3] * m[c];
    const float cx = h[0][0] * qx0 + h[0][1] * qy0 + h[0][2], cy = h[1][0] * qx0 + h[1][1] * qy0 + h[1][2],
                cz = h[2][0] * qx0 + h[2][1] * qy0 + h[2][2];
    float cost = kShader.MAX_COST;
    if (cz > 0.0f) {
      const float cu = cx / cz, cv = cy / cz;
      if (cu >= 0.0f && cu <= static_cast<float>(pb.w - 1) && cv >= 0.0f && cv <= static_cast<float>(pb.h - 1)) {
        ++seen;
        cost = window_cost(pb, win, &pb.source_quads[4 * j * plane], h, qx0, qy0, cu, cv);
        if (pb.geometric) cost += kShader.GEO_WEIGHT * geometric_error(pb, g, j, qx0, qy0, cu, cv);
      }
    }
    costs[j] = pb.geometric && cost == kShader.MAX_COST ? unseen : cost;
  }
  return seen;
}

float best_mean(const net::PatchMatchProblem& pb, SourceCosts costs, int seen) {
  for (int a = 1; a < pb.sources; ++a) {  // the shader's insertion sort
    const float v = costs[a];
    int b = a - 1;
    for (; b >= 0 && costs[b] > v; --b) costs[b + 1] = costs[b];
    costs[b + 1] = v;
  }
  const int used = std::clamp(seen, std::min(2, pb.best), pb.best);
  float total = 0;
  for (int a = 0; a < used; ++a) total += costs[a];
  return total / static_cast<float>(used);
}

float weighted_mean(const net::PatchMatchProblem& pb, const SourceCosts& costs, const SourceCosts& weight,
                    float weight_sum) {
  float total = 0;
  for (int j = 0; j < pb.sources; ++j) total += weight[j] * costs[j];
  return total / weight_sum;
}

float plane_cost(const net::PatchMatchProblem& pb, const Window& win, int x, int y, const Vec3& n, float depth) {
  SourceCosts costs;
  const int seen = source_costs(pb, win, x, y, n, depth, costs);
  return best_mean(pb, costs, seen);
}

struct Offset {
  int x, y;
};
constexpr Offset kNearUp[] = {{0, -1}, {-1, -2}, {1, -2}, {-2, -3}, {2, -3}, {-3, -4}, {3, -4}};
constexpr int kFarCount = 11;
Offset rotated(Offset o, int quarter) {
  switch (quarter) {
    case 0:
      return o;
    case 1:
      return {-o.y, o.x};
    case 2:
      return {-o.x, -o.y};
    default:
      return {o.y, -o.x};
  }
}

Vec3 normalized(const Vec3& v) {
  const float l = std::sqrt(dot(v, v));
  return {v[0] / l, v[1] / l, v[2] / l};
}

struct Candidate {
  Vec3 n;
  float depth;
  SourceCosts costs;
  int seen;
};

// The pixel's own plane `h`, then for each of the 8 regions (4 near, 4 far, in
// each direction) the plane of its cheapest neighbour there, where this
// pixel's ray meets it in front of the camera.
std::vector<Candidate> propagation_candidates(const Pass& pass, const float* hyp, const float* cost, int x, int y,
                                              const Vec3& ray) {
  const net::PatchMatchProblem& pb = pass.pb;
  const float* h = &hyp[4 * (y * pb.w + x)];
  std::vector<Candidate> candidates{{{h[0], h[1], h[2]}, h[3], {}, 0}};
  for (int region = 0; region < 8; ++region) {
    const int quarter = region & 3;
    const bool near = region < 4;
    float region_c = 1e30f;
    int found = -1;
    for (int k = 0; k < (near ? 7 : kFarCount); ++k) {
      const Offset o = rotated(near ? kNearUp[k] : Offset{0, -3 - 2 * k}, quarter);
      const int nx = x + o.x, ny = y + o.y;
      if (nx < 0 || ny < 0 || nx >= pb.w || ny >= pb.h) continue;
      const float c = cost[ny * pb.w + nx];
      if (c < region_c) region_c = c, found = ny * pb.w + nx;
    }
    if (found < 0) continue;
    const float* nb = &hyp[4 * found];
    const Vec3 nb_n{nb[0], nb[1], nb[2]};
    const Vec3 nb_ray = pass.ray_of(static_cast<float>(found % pb.w), static_cast<float>(found / pb.w));
    const Vec3 nb_point{nb[3] * nb_ray[0], nb[3] * nb_ray[1], nb[3] * nb_ray[2]};
    const float along = dot(nb_n, ray);
    if (!(along < 0.0f)) continue;
    candidates.push_back({nb_n, dot(nb_n, nb_point) / along, {}, 0});
  }
  return candidates;
}

// View selection: each source weighted by how confidently the candidates match
// in it, 0 for a source where too few match well or too many badly.
struct ViewWeights {
  SourceCosts weight{};
  float sum = 0;
  bool selected = false;  // the weights are used: view selection is on and some source has weight
};

ViewWeights view_weights(const net::PatchMatchProblem& pb, const std::vector<Candidate>& candidates) {
  ViewWeights views;
  for (int j = 0; j < pb.sources; ++j) {
    int good = 0, bad = 0;
    float confidence = 0;
    for (const Candidate& c : candidates) {
      const float v = c.costs[j];
      if (v < kShader.GOOD_COST)
        ++good, confidence += std::exp(-v * v / (2.0f * kShader.SELECT_SIGMA * kShader.SELECT_SIGMA));
      else if (v > kShader.BAD_COST)
        ++bad;
    }
    views.weight[j] = good >= kShader.SELECT_MIN_GOOD && bad < kShader.SELECT_MAX_BAD ? confidence / good : 0.0f;
    views.sum += views.weight[j];
  }
  views.selected = pb.view_selection && views.sum > 0;
  return views;
}

float combined_cost(const net::PatchMatchProblem& pb, const ViewWeights& views, const SourceCosts& costs, int seen) {
  return views.selected ? weighted_mean(pb, costs, views.weight, views.sum) : best_mean(pb, costs, seen);
}

struct ScoredPlane {
  Vec3 n;
  float depth;
  float cost;
};

ScoredPlane best_candidate(const net::PatchMatchProblem& pb, const std::vector<Candidate>& candidates,
                           const ViewWeights& views) {
  ScoredPlane best{candidates[0].n, candidates[0].depth, 1e30f};
  for (const Candidate& c : candidates) {
    const float v = combined_cost(pb, views, c.costs, c.seen);
    if (v < best.cost) best = {c.n, c.depth, v};
  }
  return best;
}

// The refinement: the best plane's normal and depth each kept, drawn at random
// or perturbed, in six combinations; returns the cheapest of them and `best`.
ScoredPlane refine(const Pass& pass, const Window& win, int x, int y, const Vec3& ray, float perturbation,
                   const ViewWeights& views, ScoredPlane best) {
  const net::PatchMatchProblem& pb = pass.pb;
  const uint32_t pixel = static_cast<uint32_t>(y * pb.w + x);
  const float d_random = pass.random_depth(pixel, 3u);
  const Vec3 n_random = pass.random_normal(pixel, 4u, ray);
  const float d_perturbed = std::clamp(best.depth * (1.0f + perturbation * (2.0f * pass.random01(pixel, 6u) - 1.0f)),
                                       pb.min_depth, pb.max_depth);
  const Vec3 jitter{pass.random01(pixel, 7u) * 2.0f - 1.0f, pass.random01(pixel, 8u) * 2.0f - 1.0f,
                    pass.random01(pixel, 9u) * 2.0f - 1.0f};
  const Vec3 n_perturbed =
      Pass::facing(normalized({best.n[0] + perturbation * jitter[0], best.n[1] + perturbation * jitter[1],
                               best.n[2] + perturbation * jitter[2]}),
                   ray);
  const Vec3 n_now = best.n;
  const float d_now = best.depth;
  const std::pair<Vec3, float> trials[6] = {{n_now, d_random},    {n_random, d_now},    {n_random, d_random},
                                            {n_now, d_perturbed}, {n_perturbed, d_now}, {n_perturbed, d_perturbed}};
  for (const auto& [n, d] : trials) {
    SourceCosts costs;
    const int seen = source_costs(pb, win, x, y, n, d, costs);
    const float c = combined_cost(pb, views, costs, seen);
    if (c < best.cost) best = {n, d, c};
  }
  return best;
}

// An update of pixel (x, y): propagation from its neighbours, then refinement.
void update_pixel(const Pass& pass, int x, int y, float perturbation, float* hyp, float* cost) {
  const net::PatchMatchProblem& pb = pass.pb;
  const uint32_t pixel = static_cast<uint32_t>(y * pb.w + x);
  const Vec3 ray = pass.ray_of(static_cast<float>(x), static_cast<float>(y));
  const Window win = reference_window(pb, x, y);
  std::vector<Candidate> candidates = propagation_candidates(pass, hyp, cost, x, y, ray);
  for (Candidate& c : candidates) c.seen = source_costs(pb, win, x, y, c.n, c.depth, c.costs);
  const ViewWeights views = view_weights(pb, candidates);
  const ScoredPlane best = refine(pass, win, x, y, ray, perturbation, views, best_candidate(pb, candidates, views));
  float* h = &hyp[4 * pixel];
  h[0] = best.n[0], h[1] = best.n[1], h[2] = best.n[2], h[3] = best.depth;
  cost[pixel] = best.cost;
}

// A random-init or scoring pass at pixel (x, y): the plane drawn at random
// (RandomInit) or kept (Score), and its cost.
void score_pixel(const Pass& pass, ops::PatchMatchMode mode, int x, int y, float* hyp, float* cost) {
  const net::PatchMatchProblem& pb = pass.pb;
  const uint32_t pixel = static_cast<uint32_t>(y * pb.w + x);
  float* h = &hyp[4 * pixel];
  if (mode == ops::PatchMatchMode::RandomInit) {
    const Vec3 ray = pass.ray_of(static_cast<float>(x), static_cast<float>(y));
    const Vec3 n = pass.random_normal(pixel, 0u, ray);
    h[0] = n[0], h[1] = n[1], h[2] = n[2], h[3] = pass.random_depth(pixel, 2u);
  }
  cost[pixel] = plane_cost(pb, reference_window(pb, x, y), x, y, {h[0], h[1], h[2]}, h[3]);
}

}  // namespace

void patchmatch_pass(const net::PatchMatchProblem& pb, ops::PatchMatchMode mode, int parity, int iteration,
                     float perturbation, PatchMatchState& state) {
  const size_t plane = static_cast<size_t>(pb.h) * pb.w;
  state.hypotheses.resize(4 * plane);
  state.costs.resize(plane);
  const Pass pass{pb, static_cast<uint32_t>(iteration)};
  float* hyp = state.hypotheses.data();
  float* cost = state.costs.data();
  for (int y = 0; y < pb.h; ++y) {
    for (int x = 0; x < pb.w; ++x) {
      if (mode != ops::PatchMatchMode::Update)
        score_pixel(pass, mode, x, y, hyp, cost);
      else if (((x + y) & 1) == parity)
        update_pixel(pass, x, y, perturbation, hyp, cost);
    }
  }
}

net::PatchMatchOutputs patchmatch_forward(const net::PatchMatchInput& input, const net::PatchMatchOptions& options) {
  const std::vector<net::PatchMatchLevel> levels = net::patchmatch_levels(input, options);
  PatchMatchState state;
  if (input.initial_depth != nullptr) state.hypotheses = net::initial_hypotheses(input);
  for (size_t l = 0; l < levels.size(); ++l) {
    if (l > 0) state.hypotheses = net::upsample_hypotheses(levels[l - 1].problem, state.hypotheses, levels[l].problem);
    for (const auto& step : levels[l].steps)
      patchmatch_pass(levels[l].problem, step.mode, step.parity, step.iteration, step.perturbation, state);
  }
  return net::patchmatch_outputs(levels.back().problem, state.hypotheses, state.costs, options);
}

}  // namespace vkdps::reference
