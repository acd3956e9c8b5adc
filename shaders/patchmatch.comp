#version 450
#extension GL_EXT_control_flow_attributes : require
#extension GL_EXT_samplerless_texture_functions : require
// PatchMatch multi-view stereo (Gipuma, Galliani et al. 2015; ACMH/ACMM, Xu and Tao 2019): one
// pass over the reference's pixels. Each pixel holds a slanted-plane hypothesis (unit normal n in
// the reference camera's frame, facing the camera, and the depth z at the pixel) and its cost.
//
// The cost of a hypothesis against source j is 1 - NCC, bilaterally weighted, between the
// reference window (2R+1)^2 sampled every STEP pixels and the source image sampled through the
// plane's homography H_j = M_j + k_j m^T, with M_j = K_s R K_r^-1, k_j = K_s t and
// m = K_r^-T n / (n . X) (X the pixel's 3D point); 2 when the pixel itself projects outside the
// source or behind it, or either window is flat. With source depth maps (the geometric pass, ACMM)
// it adds GEO_WEIGHT * min(reprojection error, GEO_LIMIT): the pixel's point is projected into
// source j, that pixel's depth back-projected and projected into the reference. The multi-view
// cost is the mean of the `best` lowest source costs, so that sources which do not see the point
// (occlusion) do not count; where fewer sources than that see the pixel at all, of those (at
// least two).
//
// Modes: 0 draws a random hypothesis for every pixel and scores it; 1 scores the hypotheses as
// they are (a pass starting from given ones); 2 updates the pixels of one checkerboard colour
// (parity = (x + y) & 1): of the current hypothesis, the best of the other colour's pixels in each
// of 8 regions around it (ACMH's adaptive checkerboard sampling: 4 near V shapes, 4 far lines,
// best by their stored cost) carried as planes to this pixel, and 6 random and perturbed
// variations of the winner, the lowest cost wins. Pixels of one colour read only the other's, so
// the result does not depend on the order invocations run in. Random numbers are a hash of (seed,
// pixel, iteration, draw): the pass is deterministic.
layout(local_size_x = 8, local_size_y = 8, local_size_z = 1) in;

layout(constant_id = 0) const int MAX_SOURCES = 8;
layout(constant_id = 1) const int RADIUS = 5;             // window half-size in pixels
layout(constant_id = 2) const int STEP = 2;               // window sampling step
layout(constant_id = 3) const float SIGMA_SPATIAL = 5.0;  // bilateral weight, pixels
layout(constant_id = 4) const float SIGMA_COLOR = 0.04;   // bilateral weight, grey levels in [0, 1] (3 / 255)
layout(constant_id = 5) const float MAX_COST = 2.0;
layout(constant_id = 6) const float GEO_WEIGHT = 0.2;
layout(constant_id = 7) const float GEO_LIMIT = 3.0;      // pixels
layout(constant_id = 8) const float MIN_VARIANCE = 1e-6;  // of a window's grey levels
layout(constant_id = 9) const float GOOD_COST = 0.8;      // view selection (ACMH): a good match
layout(constant_id = 10) const float BAD_COST = 1.2;      // and a bad one
layout(constant_id = 11) const int SELECT_MIN_GOOD = 2;
layout(constant_id = 12) const int SELECT_MAX_BAD = 3;
layout(constant_id = 13) const float SELECT_SIGMA = 0.3;  // of a good match's weight exp(-c^2 / 2 sigma^2)
// The pass (ops::PatchMatchMode): a pipeline each, because lavapipe runs a scoring pass slower
// with the update's code in the shader, even unreached (bench/README.md).
layout(constant_id = 14) const int MODE = 2;
const int SIDE = 2 * RADIUS / STEP + 1;  // samples per window row (-R, -R+STEP, ..., R)
const int SAMPLES = SIDE * SIDE;

layout(binding = 0) uniform textureBuffer ref_grey;  // [h][w] grey levels
layout(binding = 1) uniform textureBuffer source_quads;  // [source][h][w]: ops::patchmatch_quads
layout(binding = 2) uniform textureBuffer source_depth;  // [source][h][w], 0 = invalid; read when geometric != 0
layout(std430, binding = 3) readonly buffer Geometry { vec4 geo[]; };  // per source: M|k rows, then B|b rows
layout(std430, binding = 4) buffer Hypotheses { vec4 hyp[]; };         // [h][w] (nx, ny, nz, depth)
layout(std430, binding = 5) buffer Costs { float cost[]; };            // [h][w]

layout(push_constant) uniform Params {
  vec4 kinv0, kinv1;  // the first two rows of K_r^-1 (the third is 0 0 1)
  uint ref_base, quad_base, depth_base, geo_base, hyp_base, cost_base;
  int h, w, sources, best, parity, iteration, geometric, view_selection;
  uint seed;
  float min_depth, max_depth, perturbation;
}
p;

vec3 ray_of(vec2 q) { return vec3(dot(p.kinv0.xy, q) + p.kinv0.z, dot(p.kinv1.xy, q) + p.kinv1.z, 1.0); }

// PCG hash (Jarzynski and Olano 2020): the same integers on the host reference.
uint pcg(uint v) {
  uint state = v * 747796405u + 2891336453u;
  uint word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
  return (word >> 22u) ^ word;
}
float random01(uint pixel, uint draw) {
  return float(pcg(pcg(p.seed ^ pcg(pixel)) + uint(p.iteration) * 16u + draw) >> 8u) * (1.0 / 16777216.0);
}

vec3 facing(vec3 n, vec3 ray) { return dot(n, ray) > 0.0 ? -n : n; }
vec3 random_normal(uint pixel, uint draw, vec3 ray) {
  float z = 2.0 * random01(pixel, draw) - 1.0, phi = 6.28318531 * random01(pixel, draw + 1u);
  float r = sqrt(max(0.0, 1.0 - z * z));
  return facing(vec3(r * cos(phi), r * sin(phi), z), ray);
}
// Uniform in inverse depth, as the fronto-parallel sweeps' labels are.
float random_depth(uint pixel, uint draw) {
  float u = random01(pixel, draw);
  return 1.0 / (1.0 / p.max_depth + u * (1.0 / p.min_depth - 1.0 / p.max_depth));
}

float ref_value_weight[SAMPLES], ref_weight[SAMPLES];  // w (I - centre), w
float ref_centre, ref_sum_weight, ref_mean, ref_var;

void load_reference_window(int x, int y) {
  float centre = texelFetch(ref_grey, int(p.ref_base) + y * p.w + x).x;
  float sw = 0.0, swr = 0.0, swrr = 0.0;
  [[unroll]] for (int i = 0; i < SAMPLES; ++i) {
    int dx = -RADIUS + STEP * (i % SIDE), dy = -RADIUS + STEP * (i / SIDE);
    int qx = clamp(x + dx, 0, p.w - 1), qy = clamp(y + dy, 0, p.h - 1);
    float v = texelFetch(ref_grey, int(p.ref_base) + qy * p.w + qx).x;
    float dc = v - centre;
    float wt = exp(-float(dx * dx + dy * dy) / (2.0 * SIGMA_SPATIAL * SIGMA_SPATIAL) -
                   dc * dc / (2.0 * SIGMA_COLOR * SIGMA_COLOR));
    // Values about the centre's, so that the variances below do not cancel.
    ref_value_weight[i] = wt * dc;
    ref_weight[i] = wt;
    sw += wt;
    swr += wt * dc;
    swrr += wt * dc * dc;
  }
  ref_centre = centre;
  ref_sum_weight = sw;
  ref_mean = swr / sw;
  ref_var = swrr / sw - ref_mean * ref_mean;
}

// The cost of plane (n, depth) at pixel (x, y) against each source, in costs; returns the number
// of sources the pixel projects into.
int source_costs(int x, int y, vec3 n, float depth, out float costs[MAX_SOURCES]) {
  vec2 q0 = vec2(float(x), float(y));
  vec3 ray = ray_of(q0);
  float offset = dot(n, depth * ray);  // n . X, negative for a plane facing the camera
  float unseen = p.geometric != 0 ? MAX_COST + GEO_WEIGHT * GEO_LIMIT : MAX_COST;
  for (int j = 0; j < MAX_SOURCES; ++j) costs[j] = unseen;
  if (!(offset < 0.0) || depth < p.min_depth || depth > p.max_depth) return 0;
  vec3 m = vec3(p.kinv0.x * n.x + p.kinv1.x * n.y, p.kinv0.y * n.x + p.kinv1.y * n.y,
                p.kinv0.z * n.x + p.kinv1.z * n.y + n.z) /
           offset;
  int seen = 0;  // sources the pixel projects into
  for (int j = 0; j < p.sources; ++j) {
    uint g = p.geo_base + uint(6 * j);
    vec4 r0 = geo[g], r1 = geo[g + 1u], r2 = geo[g + 2u];
    // The rows of H = M + k m^T.
    vec3 h0 = r0.xyz + r0.w * m, h1 = r1.xyz + r1.w * m, h2 = r2.xyz + r2.w * m;
    vec3 c = vec3(dot(h0.xy, q0) + h0.z, dot(h1.xy, q0) + h1.z, dot(h2.xy, q0) + h2.z);
    float c_cost = MAX_COST;
    if (c.z > 0.0) {
      float cu = c.x / c.z, cv = c.y / c.z;
      if (cu >= 0.0 && cu <= float(p.w - 1) && cv >= 0.0 && cv <= float(p.h - 1)) {
        ++seen;
        float sws = 0.0, swss = 0.0, swrs = 0.0;
        int src_base = int(p.quad_base) + j * p.h * p.w;
        // The homography's rows at the window's first sample, and their steps along a row and
        // down a column: one add per row a sample instead of a 3 x 3 product.
        vec3 first = vec3(dot(h0.xy, q0 - float(RADIUS)) + h0.z, dot(h1.xy, q0 - float(RADIUS)) + h1.z,
                          dot(h2.xy, q0 - float(RADIUS)) + h2.z);
        vec3 step_x = float(STEP) * vec3(h0.x, h1.x, h2.x), step_y = float(STEP) * vec3(h0.y, h1.y, h2.y);
        vec2 last = vec2(float(p.w - 1), float(p.h - 1));
        [[unroll]] for (int sy = 0; sy < SIDE; ++sy) {
          // A row's fetches first, then its arithmetic: each fetch is a call that clobbers the
          // vector registers, so the sums stay out of registers across fewer of them.
          vec4 t[SIDE];
          vec2 frac[SIDE];
          vec3 c = first + float(sy) * step_y;
          [[unroll]] for (int sx = 0; sx < SIDE; ++sx) {
            // Samples are clamped to the image (its border texels repeat); one behind the camera
            // takes the centre's position.
            vec2 uv = c.z > 0.0 ? clamp(c.xy * (1.0 / c.z), vec2(0.0), last) : vec2(cu, cv);
            ivec2 iuv = ivec2(uv);
            frac[sx] = uv - vec2(iuv);
            t[sx] = texelFetch(source_quads, src_base + iuv.y * p.w + iuv.x);
            c += step_x;
          }
          [[unroll]] for (int sx = 0; sx < SIDE; ++sx) {
            vec2 f = frac[sx];
            float s = t[sx].x + t[sx].y * f.x + (t[sx].z + t[sx].w * f.x) * f.y - ref_centre;
            float ws = ref_weight[sy * SIDE + sx] * s;
            sws += ws;
            swss += ws * s;
            swrs += ref_value_weight[sy * SIDE + sx] * s;
          }
        }
        float sw = ref_sum_weight, src_mean = sws / sw, src_var = swss / sw - src_mean * src_mean;
        float cov = swrs / sw - ref_mean * src_mean;
        // A flat window (under about a quarter grey level of texture) scores the worst cost.
        if (ref_var > MIN_VARIANCE && src_var > MIN_VARIANCE)
          c_cost = clamp(1.0 - cov / sqrt(ref_var * src_var), 0.0, MAX_COST);
        if (p.geometric != 0) {
          int px = clamp(int(cu + 0.5), 0, p.w - 1), py = clamp(int(cv + 0.5), 0, p.h - 1);
          float d = texelFetch(source_depth, int(p.depth_base) + j * p.h * p.w + py * p.w + px).x;
          float error = GEO_LIMIT;
          if (d > 0.0) {
            vec4 b0 = geo[g + 3u], b1 = geo[g + 4u], b2 = geo[g + 5u];
            vec2 s = vec2(float(px), float(py));
            vec3 back =
                d * vec3(dot(b0.xy, s) + b0.z, dot(b1.xy, s) + b1.z, dot(b2.xy, s) + b2.z) + vec3(b0.w, b1.w, b2.w);
            if (back.z > 0.0) error = min(GEO_LIMIT, length(back.xy / back.z - q0));
          }
          c_cost += GEO_WEIGHT * error;
        }
      }
    }
    costs[j] = p.geometric != 0 && c_cost == MAX_COST ? unseen : c_cost;
  }
  return seen;
}

// The multi-view cost without a view selection: the mean of the `best` lowest source costs.
float best_mean(float costs[MAX_SOURCES], int seen) {
  // Insertion sort of at most MAX_SOURCES values.
  for (int a = 1; a < p.sources; ++a) {
    float v = costs[a];
    int b = a - 1;
    while (b >= 0 && costs[b] > v) {
      costs[b + 1] = costs[b];
      --b;
    }
    costs[b + 1] = v;
  }
  // Where fewer than `best` sources see the pixel (near the image border), the ones that do,
  // but at least two: a single source would match anything somewhere.
  int used = clamp(seen, min(2, p.best), p.best);
  float total = 0.0;
  for (int a = 0; a < used; ++a) total += costs[a];
  return total / float(used);
}

// The multi-view cost with a view selection (weights, zero for views not selected).
float weighted_mean(float costs[MAX_SOURCES], float weight[MAX_SOURCES], float weight_sum) {
  float total = 0.0;
  for (int j = 0; j < p.sources; ++j) total += weight[j] * costs[j];
  return total / weight_sum;
}

float plane_cost(int x, int y, vec3 n, float depth) {
  float costs[MAX_SOURCES];
  int seen = source_costs(x, y, n, depth, costs);
  return best_mean(costs, seen);
}

// Offsets of ACMH's 8 sampling regions for the pixel's colour: all of the other colour.
const int NEAR_COUNT = 7, FAR_COUNT = 11;
const ivec2 NEAR_UP[NEAR_COUNT] =
    ivec2[](ivec2(0, -1), ivec2(-1, -2), ivec2(1, -2), ivec2(-2, -3), ivec2(2, -3), ivec2(-3, -4), ivec2(3, -4));
ivec2 rotated(ivec2 o, int quarter) {  // the up region turned by quarter * 90 degrees
  return quarter == 0 ? o : quarter == 1 ? ivec2(-o.y, o.x) : quarter == 2 ? -o : ivec2(o.y, -o.x);
}

void main() {
  int y = int(gl_GlobalInvocationID.y);
  int x = MODE == 2 ? 2 * int(gl_GlobalInvocationID.x) + ((y + p.parity) & 1) : int(gl_GlobalInvocationID.x);
  if (x >= p.w || y >= p.h) return;
  uint pixel = uint(y * p.w + x);
  vec3 ray = ray_of(vec2(float(x), float(y)));
  load_reference_window(x, y);

  if (MODE != 2) {
    vec4 h = MODE == 0 ? vec4(random_normal(pixel, 0u, ray), random_depth(pixel, 2u)) : hyp[p.hyp_base + pixel];
    if (MODE == 0) hyp[p.hyp_base + pixel] = h;
    cost[p.cost_base + pixel] = plane_cost(x, y, h.xyz, h.w);
    return;
  }

  // The current plane and the 8 regions' best carried to this pixel, each scored per source.
  const int CANDIDATES = 9;
  vec4 candidate[CANDIDATES];
  float matrix[CANDIDATES][MAX_SOURCES];
  int seen_of[CANDIDATES];
  candidate[0] = hyp[p.hyp_base + pixel];
  int count = 1;
  for (int region = 0; region < 8; ++region) {
    int quarter = region & 3;
    bool near = region < 4;
    float region_c = 1e30;
    int found = -1;
    for (int k = 0; k < (near ? NEAR_COUNT : FAR_COUNT); ++k) {
      ivec2 o = rotated(near ? NEAR_UP[k] : ivec2(0, -3 - 2 * k), quarter);
      int nx = x + o.x, ny = y + o.y;
      if (nx < 0 || ny < 0 || nx >= p.w || ny >= p.h) continue;
      float c = cost[p.cost_base + uint(ny * p.w + nx)];
      if (c < region_c) region_c = c, found = ny * p.w + nx;
    }
    if (found < 0) continue;
    // The neighbour's plane, carried to this pixel's ray.
    vec4 nb = hyp[p.hyp_base + uint(found)];
    vec3 nb_point = nb.w * ray_of(vec2(float(found % p.w), float(found / p.w)));
    float along = dot(nb.xyz, ray);
    if (!(along < 0.0)) continue;
    candidate[count++] = vec4(nb.xyz, dot(nb.xyz, nb_point) / along);
  }
  for (int i = 0; i < count; ++i)
    seen_of[i] = source_costs(x, y, candidate[i].xyz, candidate[i].w, matrix[i]);
  // ACMH's view selection: a source counts, weighted by how well it matches, where at least
  // SELECT_MIN_GOOD candidates match it well and fewer than SELECT_MAX_BAD badly; those are
  // the sources that see the pixel, whichever plane is right.
  float weight[MAX_SOURCES];
  float weight_sum = 0.0;
  for (int j = 0; j < MAX_SOURCES; ++j) {
    int good = 0, bad = 0;
    float confidence = 0.0;
    for (int i = 0; i < count; ++i) {
      float c = matrix[i][j];
      if (c < GOOD_COST)
        ++good, confidence += exp(-c * c / (2.0 * SELECT_SIGMA * SELECT_SIGMA));
      else if (c > BAD_COST)
        ++bad;
    }
    weight[j] = j < p.sources && good >= SELECT_MIN_GOOD && bad < SELECT_MAX_BAD ? confidence / float(good) : 0.0;
    weight_sum += weight[j];
  }
  bool selected = p.view_selection != 0 && weight_sum > 0.0;
  vec4 best_h = candidate[0];
  float best_c = 1e30;
  for (int i = 0; i < count; ++i) {
    float total = selected ? weighted_mean(matrix[i], weight, weight_sum) : best_mean(matrix[i], seen_of[i]);
    if (total < best_c) best_c = total, best_h = candidate[i];
  }

  // Refinement: random and perturbed depth and normal, alone and together.
  float d_random = random_depth(pixel, 3u);
  vec3 n_random = random_normal(pixel, 4u, ray);
  float d_perturbed =
      clamp(best_h.w * (1.0 + p.perturbation * (2.0 * random01(pixel, 6u) - 1.0)), p.min_depth, p.max_depth);
  vec3 jitter = vec3(random01(pixel, 7u), random01(pixel, 8u), random01(pixel, 9u)) * 2.0 - 1.0;
  vec3 n_perturbed = facing(normalize(best_h.xyz + p.perturbation * jitter), ray);
  vec3 n_now = best_h.xyz;
  float d_now = best_h.w;
  vec4 trials[6] = vec4[](vec4(n_now, d_random), vec4(n_random, d_now), vec4(n_random, d_random),
                          vec4(n_now, d_perturbed), vec4(n_perturbed, d_now), vec4(n_perturbed, d_perturbed));
  for (int k = 0; k < 6; ++k) {
    float c[MAX_SOURCES];
    int seen = source_costs(x, y, trials[k].xyz, trials[k].w, c);
    float total = selected ? weighted_mean(c, weight, weight_sum) : best_mean(c, seen);
    if (total < best_c) best_c = total, best_h = trials[k];
  }
  hyp[p.hyp_base + pixel] = best_h;
  cost[p.cost_base + pixel] = best_c;
}
