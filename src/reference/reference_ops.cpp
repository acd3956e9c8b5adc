#include "reference/reference_ops.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>

namespace vkdps::reference {

float activate(float v, Activation activation) {
  if (activation == Activation::ReLU) return std::max(v, 0.0f);
  if (activation == Activation::LeakyReLU) return v >= 0 ? v : 0.1f * v;
  return v;
}

std::vector<float> add_then_activate(std::vector<float> v, const float* map, size_t map_count, Activation activation) {
  for (size_t i = 0; i < v.size(); ++i) v[i] = activate(v[i] + map[i % map_count], activation);
  return v;
}

namespace {

using RowMatrix = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

void apply_epilogue(float* out, int oc, size_t plane, const Epilogue& e) {
  for (int o = 0; o < oc; ++o) {
    float* row = out + o * plane;
    for (size_t i = 0; i < plane; ++i) {
      float v = row[i];
      if (e.bias) v += e.bias[o];
      if (e.scale) v *= e.scale[o];
      if (e.shift) v += e.shift[o];
      row[i] = activate(v, e.activation);
    }
  }
}

// Bilinear source position for align_corners = false, as PyTorch computes it.
struct Tap {
  int i0, i1;
  double lambda;
};

Tap source_tap(int dst, int in_size, int out_size) {
  double scale = static_cast<double>(in_size) / out_size;
  double src = std::max((dst + 0.5) * scale - 0.5, 0.0);
  int i0 = std::min(static_cast<int>(src), in_size - 1);
  int i1 = std::min(i0 + 1, in_size - 1);
  return {i0, i1, src - i0};
}

}  // namespace

std::vector<float> conv2d(const float* input, int n, int c, int h, int w, const float* weights, int oc, int kernel,
                          int stride, int dilation, int padding, const Epilogue& epilogue) {
  const int oh = (h + 2 * padding - dilation * (kernel - 1) - 1) / stride + 1;
  const int ow = (w + 2 * padding - dilation * (kernel - 1) - 1) / stride + 1;
  const int rows = c * kernel * kernel;
  const size_t plane = static_cast<size_t>(oh) * ow;
  std::vector<float> out(static_cast<size_t>(n) * oc * plane);
  Eigen::Map<const RowMatrix> wmat(weights, oc, rows);
  RowMatrix cols(rows, plane);
  for (int b = 0; b < n; ++b) {
    const float* in = input + static_cast<size_t>(b) * c * h * w;
    for (int ic = 0; ic < c; ++ic)
      for (int ky = 0; ky < kernel; ++ky)
        for (int kx = 0; kx < kernel; ++kx) {
          float* row = cols.row((ic * kernel + ky) * kernel + kx).data();
          for (int y = 0; y < oh; ++y) {
            int iy = y * stride - padding + ky * dilation;
            for (int x = 0; x < ow; ++x) {
              int ix = x * stride - padding + kx * dilation;
              bool inside = iy >= 0 && iy < h && ix >= 0 && ix < w;
              row[y * ow + x] = inside ? in[(static_cast<size_t>(ic) * h + iy) * w + ix] : 0.0f;
            }
          }
        }
    float* o = out.data() + static_cast<size_t>(b) * oc * plane;
    Eigen::Map<RowMatrix>(o, oc, plane).noalias() = wmat * cols;
    Epilogue e = epilogue;
    if (e.residual) e.residual = nullptr;
    apply_epilogue(o, oc, plane, e);
    if (epilogue.residual) {
      const float* r = epilogue.residual + static_cast<size_t>(b) * oc * plane;
      for (size_t i = 0; i < oc * plane; ++i) o[i] += r[i];
    }
  }
  return out;
}

std::vector<float> conv3d(const float* input, int d, int c, int h, int w, const float* weights, int oc,
                          const Epilogue& epilogue) {
  const size_t plane = static_cast<size_t>(h) * w;
  const int rows = c * 27;
  std::vector<float> out(static_cast<size_t>(d) * oc * plane);
  Eigen::Map<const RowMatrix> wmat(weights, oc, rows);
  RowMatrix cols(rows, plane);
  for (int od = 0; od < d; ++od) {
    for (int ic = 0; ic < c; ++ic)
      for (int kd = 0; kd < 3; ++kd)
        for (int ky = 0; ky < 3; ++ky)
          for (int kx = 0; kx < 3; ++kx) {
            float* row = cols.row(ic * 27 + kd * 9 + ky * 3 + kx).data();
            int id = od - 1 + kd;
            for (int y = 0; y < h; ++y) {
              int iy = y - 1 + ky;
              for (int x = 0; x < w; ++x) {
                int ix = x - 1 + kx;
                bool inside = id >= 0 && id < d && iy >= 0 && iy < h && ix >= 0 && ix < w;
                row[y * w + x] = inside ? input[((static_cast<size_t>(id) * c + ic) * h + iy) * w + ix] : 0.0f;
              }
            }
          }
    float* o = out.data() + static_cast<size_t>(od) * oc * plane;
    Eigen::Map<RowMatrix>(o, oc, plane).noalias() = wmat * cols;
    Epilogue e = epilogue;
    e.residual = nullptr;
    apply_epilogue(o, oc, plane, e);
    if (epilogue.residual) {
      const float* r = epilogue.residual + static_cast<size_t>(od) * oc * plane;
      for (size_t i = 0; i < oc * plane; ++i) o[i] += r[i];
    }
  }
  return out;
}

std::vector<float> avgpool2d(const float* input, int c, int h, int w, int kernel) {
  const int oh = h / kernel, ow = w / kernel;
  std::vector<float> out(static_cast<size_t>(c) * oh * ow);
  for (int ch = 0; ch < c; ++ch)
    for (int y = 0; y < oh; ++y)
      for (int x = 0; x < ow; ++x) {
        double sum = 0;
        for (int ky = 0; ky < kernel; ++ky)
          for (int kx = 0; kx < kernel; ++kx)
            sum += input[(static_cast<size_t>(ch) * h + y * kernel + ky) * w + x * kernel + kx];
        out[(static_cast<size_t>(ch) * oh + y) * ow + x] = static_cast<float>(sum / (kernel * kernel));
      }
  return out;
}

std::vector<float> upsample_bilinear(const float* input, int c, int h, int w, int oh, int ow) {
  std::vector<float> out(static_cast<size_t>(c) * oh * ow);
  for (int y = 0; y < oh; ++y) {
    Tap ty = source_tap(y, h, oh);
    for (int x = 0; x < ow; ++x) {
      Tap tx = source_tap(x, w, ow);
      for (int ch = 0; ch < c; ++ch) {
        const float* p = input + static_cast<size_t>(ch) * h * w;
        double top = (1 - tx.lambda) * p[ty.i0 * w + tx.i0] + tx.lambda * p[ty.i0 * w + tx.i1];
        double bottom = (1 - tx.lambda) * p[ty.i1 * w + tx.i0] + tx.lambda * p[ty.i1 * w + tx.i1];
        out[(static_cast<size_t>(ch) * oh + y) * ow + x] =
            static_cast<float>((1 - ty.lambda) * top + ty.lambda * bottom);
      }
    }
  }
  return out;
}

std::vector<float> plane_sweep(const float* reference, int c_ref, const float* source, int c_src, int h, int w,
                               int labels, float min_depth, const std::array<double, 9>& K_ref,
                               const std::array<double, 9>& K_src, const std::array<double, 9>& R,
                               const std::array<double, 3>& t) {
  const size_t plane = static_cast<size_t>(h) * w;
  const int channels = c_ref + c_src;
  std::vector<float> out(static_cast<size_t>(labels) * channels * plane);
  using RowMajor3 = Eigen::Matrix<double, 3, 3, Eigen::RowMajor>;
  Eigen::Matrix3d k_src = Eigen::Map<const RowMajor3>(K_src.data());
  Eigen::Matrix3d r = Eigen::Map<const RowMajor3>(R.data());
  Eigen::Vector3d tv(t[0], t[1], t[2]);
  Eigen::Matrix3d k_inv = Eigen::Map<const RowMajor3>(K_ref.data()).inverse();
  for (int l = 0; l < labels; ++l) {
    float* label_out = out.data() + static_cast<size_t>(l) * channels * plane;
    std::copy(reference, reference + c_ref * plane, label_out);
    double depth = static_cast<double>(labels) * min_depth / (l + 1e-16);
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x) {
        Eigen::Vector3d X = depth * (k_inv * Eigen::Vector3d(x, y, 1));
        Eigen::Vector3d p = k_src * (r * X + tv);
        double z = std::max(p.z(), 1e-3);
        double u = p.x() / z, v = p.y() / z;
        bool inside = u >= 0 && u <= w - 1 && v >= 0 && v <= h - 1;
        int x0 = inside ? static_cast<int>(std::floor(u)) : 0;
        int y0 = inside ? static_cast<int>(std::floor(v)) : 0;
        double lx = u - x0, ly = v - y0;
        for (int ch = 0; ch < c_src; ++ch) {
          double s = 0;
          if (inside) {
            const float* src = source + ch * plane;
            auto tap = [&](int yy, int xx) -> double {
              return (yy < h && xx < w) ? src[static_cast<size_t>(yy) * w + xx] : 0.0;
            };
            s = (1 - lx) * (1 - ly) * tap(y0, x0) + lx * (1 - ly) * tap(y0, x0 + 1) + (1 - lx) * ly * tap(y0 + 1, x0) +
                lx * ly * tap(y0 + 1, x0 + 1);
          }
          label_out[(c_ref + ch) * plane + static_cast<size_t>(y) * w + x] = static_cast<float>(s);
        }
      }
  }
  return out;
}

std::vector<float> depth_regression(const float* cost, int labels, int h, int w, int oh, int ow, float min_depth,
                                    float value_scale, std::vector<float>* confidence, bool peak, float far_limit) {
  std::vector<float> up = upsample_bilinear(cost, labels, h, w, oh, ow);
  for (auto& v : up) v *= value_scale;
  const size_t plane = static_cast<size_t>(oh) * ow;
  std::vector<float> depth(plane);
  if (confidence) confidence->assign(plane, 0.0f);
  for (size_t i = 0; i < plane; ++i) {
    double best = -INFINITY;
    int best_label = 0;
    for (int l = 0; l < labels; ++l)
      if (up[l * plane + i] > best) {
        best = up[l * plane + i];
        best_label = l;
      }
    double total = 0, weighted = 0;
    for (int l = 0; l < labels; ++l) {
      double e = std::exp(up[l * plane + i] - best);
      total += e;
      weighted += l * e;
    }
    double expected = weighted / total;
    if (peak) {
      expected = best_label;
      if (best_label > 0 && best_label < labels - 1) {
        const double below = up[(best_label - 1) * plane + i], above = up[(best_label + 1) * plane + i];
        const double curvature = below - 2 * best + above;
        if (curvature < 0) expected += std::clamp(0.5 * (below - above) / curvature, -0.5, 0.5);
      }
    }
    depth[i] = static_cast<float>(labels * static_cast<double>(min_depth) / (expected + 1e-16));
    // A NaN cost makes the softmax, and so its mass, NaN (and floor(NaN) no label).
    if (confidence && !std::isfinite(expected)) {
      (*confidence)[i] = NAN;
    } else if (confidence) {
      const int centre = static_cast<int>(std::floor(expected));
      double mass = 0;
      for (int l = std::max(centre - 1, 0); l <= std::min(centre + 2, labels - 1); ++l)
        mass += std::exp(up[l * plane + i] - best);
      (*confidence)[i] = static_cast<float>(mass / total);
    }
    const float d = depth[i];
    if (far_limit > 0 && (!std::isfinite(d) || d <= 0 || d > far_limit)) {
      depth[i] = 0;
      if (confidence) (*confidence)[i] = 0;
    }
  }
  return depth;
}

std::vector<float> unpack_rgba8(const uint32_t* pixels, size_t count) {
  std::vector<float> planes(3 * count);
  for (size_t i = 0; i < count; ++i)
    for (size_t c = 0; c < 3; ++c) {
      const float v = static_cast<float>((pixels[i] >> (8 * c)) & 0xffu);
      planes[c * count + i] = (v / 255.0f - 0.5f) / 0.5f;
    }
  return planes;
}

std::vector<float> copy_strided(const float* src, std::vector<float> dst, size_t count, size_t batches,
                                size_t src_stride, size_t dst_stride) {
  for (size_t n = 0; n < batches; ++n)
    for (size_t i = 0; i < count; ++i) dst[n * dst_stride + i] = src[n * src_stride + i];
  return dst;
}

size_t count_nonfinite(const float* x, size_t n) {
  return static_cast<size_t>(std::count_if(x, x + n, [](float v) { return !std::isfinite(v); }));
}

std::vector<float> zncc_cost(const float* reference, const float* warped, int labels, int h, int w, int radius) {
  const size_t plane = static_cast<size_t>(h) * w;
  std::vector<float> cost(labels * plane);
  for (int l = 0; l < labels; ++l)
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x) {
        double si = 0, sw = 0, sii = 0, sww = 0, siw = 0;
        int valid = 0, total = 0;
        for (int yy = std::max(0, y - radius); yy <= std::min(h - 1, y + radius); ++yy)
          for (int xx = std::max(0, x - radius); xx <= std::min(w - 1, x + radius); ++xx) {
            ++total;
            double wv = warped[l * plane + yy * w + xx];
            if (wv < 0.5) continue;
            double iv = reference[yy * w + xx] - 1.5;
            wv -= 1.5;
            si += iv, sw += wv, sii += iv * iv, sww += wv * wv, siw += iv * wv;
            ++valid;
          }
        double c = 1.0;
        if (2 * valid >= total) {
          double n = valid, floor_var = n * 1e-4;
          double var_i = std::max(sii - si * si / n, floor_var), var_w = std::max(sww - sw * sw / n, floor_var);
          c = 1.0 - (siw - si * sw / n) / std::sqrt(var_i * var_w);
        }
        cost[l * plane + y * w + x] = static_cast<float>(c);
      }
  return cost;
}

std::vector<float> box_filter(const float* input, int planes, int h, int w, int radius) {
  const size_t plane = static_cast<size_t>(h) * w;
  std::vector<float> out(planes * plane);
  for (int k = 0; k < planes; ++k)
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x) {
        double sum = 0;
        int count = 0;
        for (int yy = std::max(0, y - radius); yy <= std::min(h - 1, y + radius); ++yy)
          for (int xx = std::max(0, x - radius); xx <= std::min(w - 1, x + radius); ++xx) {
            sum += input[k * plane + yy * w + xx];
            ++count;
          }
        out[k * plane + y * w + x] = static_cast<float>(sum / count);
      }
  return out;
}

std::vector<float> guided_filter(const float* p, int planes, const float* guide, int h, int w, int radius, float eps) {
  const size_t plane = static_cast<size_t>(h) * w;
  std::vector<float> ii(plane);
  for (size_t i = 0; i < plane; ++i) ii[i] = guide[i] * guide[i];
  auto mean_i = box_filter(guide, 1, h, w, radius), mean_ii = box_filter(ii.data(), 1, h, w, radius);
  std::vector<float> ip(planes * plane);
  for (int k = 0; k < planes; ++k)
    for (size_t i = 0; i < plane; ++i) ip[k * plane + i] = guide[i] * p[k * plane + i];
  auto mean_p = box_filter(p, planes, h, w, radius), mean_ip = box_filter(ip.data(), planes, h, w, radius);
  std::vector<float> a(planes * plane), b(planes * plane);
  for (int k = 0; k < planes; ++k)
    for (size_t i = 0; i < plane; ++i) {
      double var = mean_ii[i] - static_cast<double>(mean_i[i]) * mean_i[i];
      double cov = mean_ip[k * plane + i] - static_cast<double>(mean_i[i]) * mean_p[k * plane + i];
      a[k * plane + i] = static_cast<float>(cov / (var + eps));
      b[k * plane + i] = static_cast<float>(mean_p[k * plane + i] - a[k * plane + i] * mean_i[i]);
    }
  auto mean_a = box_filter(a.data(), planes, h, w, radius), mean_b = box_filter(b.data(), planes, h, w, radius);
  std::vector<float> q(planes * plane);
  for (int k = 0; k < planes; ++k)
    for (size_t i = 0; i < plane; ++i) q[k * plane + i] = mean_a[k * plane + i] * guide[i] + mean_b[k * plane + i];
  return q;
}

}  // namespace vkdps::reference
