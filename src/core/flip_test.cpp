#include "transfusion_pose/flip_test.h"

#include <stdexcept>
#include <string>

namespace transfusion_pose {

std::string flipTestRefusal(const NetworkMetadata& meta) {
  if (meta.gpe_frame == "world")
    return "the model's GPE is in the world frame, where a mirrored pair has no fixed rays; only "
           "pair-frame models can be flip-tested";
  if (meta.channels != kNumUnionJoints)
    return "the model has " + std::to_string(meta.channels) + " heatmap channels; the left/right " +
           "mirror is known for the " + std::to_string(kNumUnionJoints) + " union joints";
  return "";
}

const std::array<int, kNumUnionJoints>& unionMirror() {
  // Union order: root rhip rkne rank lhip lkne lank belly thorax neck upper_neck nose head
  // head_top lsho lelb lwri rsho relb rwri.
  static const std::array<int, kNumUnionJoints> map = {0,  4,  5,  6,  1,  2,  3,  7,  8,  9,
                                                       10, 11, 12, 13, 17, 18, 19, 14, 15, 16};
  return map;
}

void mirrorTokenRays(const cv::Mat& rays, int tokens_per_side, cv::Mat& out) {
  const int n = tokens_per_side;
  if (n <= 0 || rays.type() != CV_32FC1 || rays.rows != n * n || rays.cols != 3)
    throw std::invalid_argument("mirrorTokenRays: expected " + std::to_string(n * n) +
                                " x 3 CV_32FC1 rays, got " + std::to_string(rays.rows) + " x " +
                                std::to_string(rays.cols));
  if (out.data == rays.data) throw std::invalid_argument("mirrorTokenRays: out aliases rays");
  out.create(n * n, 3, CV_32FC1);
  for (int r = 0; r < n; ++r)
    for (int c = 0; c < n; ++c) {
      const float* src = rays.ptr<float>(r * n + (n - 1 - c));
      float* dst = out.ptr<float>(r * n + c);
      dst[0] = src[0];
      dst[1] = -src[1];
      dst[2] = src[2];
    }
}

void unflipHeatmaps(const std::vector<float>& flipped, int channels, int size, int stride,
                    const std::vector<int>& mirror, std::vector<float>& out) {
  if (channels <= 0 || size <= 1 || stride <= 0)
    throw std::invalid_argument("unflipHeatmaps: bad channels/size/stride");
  const size_t plane = static_cast<size_t>(size) * size;
  if (flipped.size() != plane * channels)
    throw std::invalid_argument("unflipHeatmaps: expected " + std::to_string(plane * channels) +
                                " values, got " + std::to_string(flipped.size()));
  if (static_cast<int>(mirror.size()) != channels)
    throw std::invalid_argument("unflipHeatmaps: mirror has " + std::to_string(mirror.size()) +
                                " entries for " + std::to_string(channels) + " channels");
  for (int m : mirror)
    if (m < 0 || m >= channels)
      throw std::invalid_argument("unflipHeatmaps: mirror index " + std::to_string(m) +
                                  " outside [0, " + std::to_string(channels) + ")");
  if (&out == &flipped) throw std::invalid_argument("unflipHeatmaps: out aliases flipped");
  out.resize(flipped.size());
  const float shift = 1.f - 1.f / static_cast<float>(stride);
  for (int c = 0; c < channels; ++c) {
    const float* src = flipped.data() + plane * mirror[c];
    float* dst = out.data() + plane * c;
    for (int y = 0; y < size; ++y) {
      const float* row = src + static_cast<size_t>(y) * size;
      float* o = dst + static_cast<size_t>(y) * size;
      // Mirrored column of x is size-1-x; the value at x - shift blends it with its right
      // neighbour in the mirrored map (x-1 here). The first column has no left neighbour.
      o[0] = row[size - 1];
      for (int x = 1; x < size; ++x)
        o[x] = (1.f - shift) * row[size - 1 - x] + shift * row[size - x];
    }
  }
}

}  // namespace transfusion_pose
