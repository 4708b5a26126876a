// Heatmaps -> 2D joints in original-image pixels with a confidence, as the official decoding.
#pragma once

#include <vector>

#include "transfusion_pose/crop.h"

namespace transfusion_pose {

struct Joint2D {
  double x = 0.0;  // original (distorted) image pixels
  double y = 0.0;
  float confidence = 0.f;  // raw heatmap peak
  bool valid = false;      // false when the peak is not positive
};

// heatmaps: channels x height x width, row-major. Official rule: argmax (first maximum), peak <= 0
// -> invalid at (0,0) mapped; X = cx + (x - width/2) * side/width (same for y). subpixel: refine
// the argmax between cells by a parabola through the logarithms of the peak and its neighbours,
// exact for a Gaussian peak (off in the official code). subpixel_blur > 0: the fit reads the map
// smoothed by a Gaussian of that sigma (heatmap cells) around the peak (DARK's modulation: a
// network's peak is not a clean Gaussian; the argmax and the confidence stay the raw map's).
// Returns the kNumJoints H36M joints through union_to_h36m. Throws std::invalid_argument on bad
// sizes/indices or a negative or non-finite subpixel_blur.
std::vector<Joint2D> decodeHeatmaps(const float* heatmaps, int channels, int height, int width,
                                    const Crop& crop, const std::vector<int>& union_to_h36m,
                                    bool subpixel = false, double subpixel_blur = 0.0);

}  // namespace transfusion_pose
