// Flip test: the network also sees both crops mirrored left-right and its heatmaps, mirrored back
// with left and right channels exchanged, are averaged with the plain ones (the test-time
// augmentation of SimpleBaselines / HRNet). For the fusion model the mirrored pair must be a
// geometrically real one: mirroring both images is mirroring the world, and in the pair frame
// (x along the baseline, y = z x x) that leaves x and z and negates y, with each view's token
// columns reversed. In the world frame no such fixed map exists, so only pair-frame models
// (and models without GPE) can be flip-tested. Costs a second network pass per pair.
#pragma once

#include <array>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "transfusion_pose/network.h"
#include "transfusion_pose/skeleton.h"

namespace transfusion_pose {

// Why a model cannot be flip-tested, "" when it can: a world-frame GPE, or heatmap channels other
// than the union joints (whose mirror is known).
std::string flipTestRefusal(const NetworkMetadata& meta);

// Mirror image (left <-> right) of each union heatmap channel.
const std::array<int, kNumUnionJoints>& unionMirror();

// Pair-frame token rays (tokens_per_side^2 x 3 CV_32FC1, row-major tokens) of a crop -> the rays
// of the same crop mirrored left-right (cv::flip code 1): columns reversed, y negated. Throws
// std::invalid_argument on a wrong type or size.
void mirrorTokenRays(const cv::Mat& rays, int tokens_per_side, cv::Mat& out);

// Heatmaps of a mirrored crop (channels x size x size, row-major) -> heatmaps in the plain crop's
// pixels: columns reversed, channels exchanged by `mirror`, and moved right by 1 - 1/stride cells
// (linear interpolation), since heatmap cell i sits at crop pixel stride*i while the mirror maps
// crop pixel u to size*stride - 1 - u. mirror.size() must equal channels. Throws
// std::invalid_argument on bad sizes or indices.
void unflipHeatmaps(const std::vector<float>& flipped, int channels, int size, int stride,
                    const std::vector<int>& mirror, std::vector<float>& out);

}  // namespace transfusion_pose
