#include "transfusion_pose/heatmap_decoding.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace transfusion_pose {
namespace {

// Vertex of the parabola through (-1, left), (0, centre), (1, right), within half a cell; zero
// when the three values do not form a proper maximum (flat or not concave).
double parabolaOffset(double left, double centre, double right) {
  const double curvature = left - 2.0 * centre + right;
  if (!(curvature < 0) || !std::isfinite(left) || !std::isfinite(right)) return 0.0;
  return std::clamp(0.5 * (left - right) / curvature, -0.5, 0.5);
}

// The same vertex through the logarithms: exact for a Gaussian peak, the shape the network is
// trained to output, where the plain parabola is biased toward the cell centre. Non-positive
// neighbours have no logarithm; the plain parabola takes over there.
double gaussianOffset(double left, double centre, double right) {
  if (!(left > 0 && right > 0)) return parabolaOffset(left, centre, right);
  return parabolaOffset(std::log(left), std::log(centre), std::log(right));
}

// Normalised Gaussian taps k[0..r], r = ceil(3 sigma); empty for sigma 0 (no smoothing).
std::vector<double> gaussianTaps(double sigma) {
  if (sigma <= 0) return {};
  const int r = static_cast<int>(std::ceil(3.0 * sigma));
  std::vector<double> k(r + 1);
  double sum = 0.0;
  for (int i = 0; i <= r; ++i) {
    k[i] = std::exp(-0.5 * i * i / (sigma * sigma));
    sum += i == 0 ? k[i] : 2.0 * k[i];
  }
  for (double& v : k) v /= sum;
  return k;
}

// The map smoothed by the separable kernel `taps`, at cell (x, y) only; zeros outside the map.
double smoothedAt(const float* map, int height, int width, int x, int y,
                  const std::vector<double>& taps) {
  if (taps.empty()) return map[static_cast<size_t>(y) * width + x];
  const int r = static_cast<int>(taps.size()) - 1;
  double total = 0.0;
  for (int dy = -r; dy <= r; ++dy) {
    const int yy = y + dy;
    if (yy < 0 || yy >= height) continue;
    double row = 0.0;
    for (int dx = -r; dx <= r; ++dx) {
      const int xx = x + dx;
      if (xx >= 0 && xx < width)
        row += taps[std::abs(dx)] * map[static_cast<size_t>(yy) * width + xx];
    }
    total += taps[std::abs(dy)] * row;
  }
  return total;
}

}  // namespace

std::vector<Joint2D> decodeHeatmaps(const float* heatmaps, int channels, int height, int width,
                                    const Crop& crop, const std::vector<int>& union_to_h36m,
                                    bool subpixel, double subpixel_blur) {
  if (!heatmaps) throw std::invalid_argument("decodeHeatmaps: heatmaps is null");
  if (!(subpixel_blur >= 0) || !std::isfinite(subpixel_blur))
    throw std::invalid_argument("decodeHeatmaps: subpixel_blur must be >= 0 heatmap cells, got " +
                                std::to_string(subpixel_blur));
  if (channels <= 0 || height <= 0 || width <= 0)
    throw std::invalid_argument(
        "decodeHeatmaps: channels, height and width must be positive, got " +
        std::to_string(channels) + " x " + std::to_string(height) + " x " + std::to_string(width));
  for (size_t j = 0; j < union_to_h36m.size(); ++j)
    if (union_to_h36m[j] < 0 || union_to_h36m[j] >= channels)
      throw std::invalid_argument("decodeHeatmaps: union_to_h36m[" + std::to_string(j) +
                                  "] = " + std::to_string(union_to_h36m[j]) +
                                  " is not a channel of " + std::to_string(channels));

  // Official transform_preds: heatmap index i sits at crop coordinate i * size / width, so
  // X = cx + (x - width/2) * side / width; y uses the same (width) factor as the official affine.
  const double pixels_per_cell = crop.side() / width;
  const size_t plane = static_cast<size_t>(height) * width;
  const std::vector<double> taps = subpixel ? gaussianTaps(subpixel_blur) : std::vector<double>();
  std::vector<Joint2D> joints(union_to_h36m.size());
  for (size_t j = 0; j < union_to_h36m.size(); ++j) {
    const float* map = heatmaps + static_cast<size_t>(union_to_h36m[j]) * plane;
    // First maximum in row-major order, as numpy's argmax; NaNs never win.
    size_t best = 0;
    float peak = -std::numeric_limits<float>::infinity();
    for (size_t i = 0; i < plane; ++i)
      if (map[i] > peak) {
        peak = map[i];
        best = i;
      }
    Joint2D& joint = joints[j];
    joint.confidence = std::isfinite(peak) ? peak : 0.f;
    joint.valid = peak > 0 && std::isfinite(peak);
    double x = 0.0, y = 0.0;  // the official masks non-positive peaks to (0, 0) before mapping
    if (joint.valid) {
      const int ix = static_cast<int>(best % width), iy = static_cast<int>(best / width);
      x = ix;
      y = iy;
      if (subpixel) {
        const auto at = [&](int cx, int cy) {
          return smoothedAt(map, height, width, cx, cy, taps);
        };
        const double centre = at(ix, iy);
        if (ix > 0 && ix < width - 1) x += gaussianOffset(at(ix - 1, iy), centre, at(ix + 1, iy));
        if (iy > 0 && iy < height - 1) y += gaussianOffset(at(ix, iy - 1), centre, at(ix, iy + 1));
      }
    }
    joint.x = crop.centre().x() + (x - 0.5 * width) * pixels_per_cell;
    joint.y = crop.centre().y() + (y - 0.5 * height) * pixels_per_cell;
  }
  return joints;
}

}  // namespace transfusion_pose
