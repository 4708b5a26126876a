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

}  // namespace

std::vector<Joint2D> decodeHeatmaps(const float* heatmaps, int channels, int height, int width,
                                    const Crop& crop, const std::vector<int>& union_to_h36m,
                                    bool subpixel) {
  if (!heatmaps) throw std::invalid_argument("decodeHeatmaps: heatmaps is null");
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
        if (ix > 0 && ix < width - 1) x += gaussianOffset(map[best - 1], peak, map[best + 1]);
        if (iy > 0 && iy < height - 1)
          y += gaussianOffset(map[best - width], peak, map[best + width]);
      }
    }
    joint.x = crop.centre().x() + (x - 0.5 * width) * pixels_per_cell;
    joint.y = crop.centre().y() + (y - 0.5 * height) * pixels_per_cell;
  }
  return joints;
}

}  // namespace transfusion_pose
