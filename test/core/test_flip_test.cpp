// The flip test's pieces: the union left/right mirror, the mirrored pair's rays (checked against a
// really mirrored world: mirrored cameras, mirrored crops) and the heatmaps mirrored back.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <vector>

#include "h36m_cameras.h"
#include "transfusion_pose/crop.h"
#include "transfusion_pose/flip_test.h"
#include "transfusion_pose/gpe.h"
#include "transfusion_pose/heatmap_decoding.h"
#include "transfusion_pose/left_right.h"

namespace tp = transfusion_pose;

namespace {

// Camera `c` of the world mirrored by the reflection `M` (det -1), seen in images mirrored
// left-right: pixel X -> width-1-X is the camera frame's x negated (S) with cx -> width-1-cx.
tp::CameraModel mirroredCamera(const tp::CameraModel& c, const Eigen::Matrix3d& M) {
  tp::CameraIntrinsics in = c.intrinsics();
  in.K(0, 2) = in.width - 1 - in.K(0, 2);
  const Eigen::Matrix3d S = Eigen::Vector3d(-1, 1, 1).asDiagonal();
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  pose.linear() = M * c.worldTcam().linear() * S;
  pose.translation() = M * c.centre();
  return tp::CameraModel(in, pose, c.name() + "_mirrored");
}

// The crop of the mirrored image whose pixels are the plain crop's under cv::flip: crop pixel u
// maps to centre + (u - size/2) * side/size (get_affine_transform), so the centre moves by one
// crop pixel besides the mirror.
tp::Crop mirroredCrop(const tp::Crop& crop, int width) {
  const double pixel = crop.side() / crop.size();
  return tp::Crop(Eigen::Vector2d(width - 1 - crop.centre().x() + pixel, crop.centre().y()),
                  crop.side(), crop.size());
}

}  // namespace

TEST(FlipTest, UnionMirrorExchangesLeftAndRightAndAgreesWithTheH36mPairs) {
  const auto& mirror = tp::unionMirror();
  for (int c = 0; c < tp::kNumUnionJoints; ++c) EXPECT_EQ(mirror[mirror[c]], c);
  const auto& to_h36m = tp::unionToH36m();
  int exchanged = 0;
  for (const auto& [left, right] : tp::leftRightPairs()) {
    EXPECT_EQ(mirror[to_h36m[left]], to_h36m[right]);
    ++exchanged;
  }
  EXPECT_EQ(exchanged, 6);
  for (int c = 0; c < tp::kNumUnionJoints; ++c) {
    bool paired = false;
    for (const auto& [left, right] : tp::leftRightPairs())
      paired = paired || to_h36m[left] == c || to_h36m[right] == c;
    if (!paired) {
      EXPECT_EQ(mirror[c], c) << "channel " << c;
    }
  }
}

TEST(FlipTest, MirroredRaysAreThoseOfTheMirroredWorld) {
  const auto cams = tp::h36mCameras();
  ASSERT_GE(cams.size(), 2u);
  const Eigen::Vector3d root(0.3, -0.4, 0.9);
  const int size = 128, stride = 8, n = size / stride;
  // Any reflection gives the same pair-frame rays; take two different ones.
  const Eigen::Matrix3d reflections[2] = {
      Eigen::Vector3d(-1, 1, 1).asDiagonal(),
      Eigen::Matrix3d::Identity() - 2 * Eigen::Vector3d(1, 2, -0.5).normalized() *
                                        Eigen::Vector3d(1, 2, -0.5).normalized().transpose()};
  for (const Eigen::Matrix3d& M : reflections) {
    ASSERT_NEAR(M.determinant(), -1.0, 1e-12);
    for (const auto& [a, b] : {std::pair<int, int>{0, 1}, {1, 0}, {2, 3}, {0, 3}}) {
      const tp::Crop crop_a = tp::Crop::fromRoot(cams[a], root, size);
      const tp::Crop crop_b = tp::Crop::fromRoot(cams[b], root, size);
      const Eigen::Matrix3d frame = tp::pairFrame(cams[a], cams[b]);
      const tp::CameraModel ma = mirroredCamera(cams[a], M), mb = mirroredCamera(cams[b], M);
      const Eigen::Matrix3d mframe = tp::pairFrame(ma, mb);
      const std::pair<const tp::CameraModel*, const tp::CameraModel*> views[2] = {{&cams[a], &ma},
                                                                                  {&cams[b], &mb}};
      const tp::Crop crops[2] = {crop_a, crop_b};
      for (int v = 0; v < 2; ++v) {
        cv::Mat plain, mirrored, expected;
        tp::cropRays(*views[v].first, crops[v], stride, frame, plain);
        tp::mirrorTokenRays(plain, n, mirrored);
        tp::cropRays(*views[v].second, mirroredCrop(crops[v], views[v].first->width()), stride,
                     mframe, expected);
        ASSERT_EQ(mirrored.rows, n * n);
        double worst = 0;
        for (int t = 0; t < n * n; ++t)
          for (int k = 0; k < 3; ++k)
            worst = std::max(worst,
                             std::abs(double(mirrored.at<float>(t, k)) - expected.at<float>(t, k)));
        EXPECT_LT(worst, 1e-5) << "pair (" << a << ", " << b << ") view " << v;
        // Not the identity: the mirror changes the rays.
        EXPECT_GT(cv::norm(plain, mirrored, cv::NORM_INF), 1e-2);
      }
    }
  }
}

TEST(FlipTest, UnflippedHeatmapPeaksWhereThePlainCropHasTheJoint) {
  // A joint at crop pixel u renders (targets.py) at heatmap cell u/stride; in the mirrored crop it
  // sits at pixel size-1-u. Mirrored back, the peak must decode at u/stride again.
  const int stride = 4, hm = 32, size = hm * stride, channels = tp::kNumUnionJoints;
  const std::vector<int> mirror(tp::unionMirror().begin(), tp::unionMirror().end());
  for (double u : {17.0, 40.3, 63.5, 101.75}) {
    const double v = 55.2;
    std::vector<float> flipped(static_cast<size_t>(channels) * hm * hm, 0.f);
    const int lsho = 14, rsho = 17;  // union channels
    const double mu_x = (size - 1 - u) / stride, mu_y = v / stride;
    for (int y = 0; y < hm; ++y)
      for (int x = 0; x < hm; ++x) {
        const float g = std::exp(-((x - mu_x) * (x - mu_x) + (y - mu_y) * (y - mu_y)) / 8.0);
        flipped[(static_cast<size_t>(rsho) * hm + y) * hm + x] = g;  // mirrored: left is right
      }
    std::vector<float> back;
    tp::unflipHeatmaps(flipped, channels, hm, stride, mirror, back);
    // Decode the lsho channel through a crop whose pixels are heatmap cells (side = hm).
    const tp::Crop cells(Eigen::Vector2d(hm / 2.0, hm / 2.0), hm, hm);
    const auto joints =
        tp::decodeHeatmaps(back.data(), channels, hm, hm, cells, std::vector<int>(17, lsho), true);
    ASSERT_TRUE(joints[0].valid);
    EXPECT_NEAR(joints[0].x, u / stride, 0.08) << "u " << u;
    EXPECT_NEAR(joints[0].y, v / stride, 0.02);
    float elsewhere = 0;
    for (size_t i = static_cast<size_t>(rsho) * hm * hm;
         i < static_cast<size_t>(rsho + 1) * hm * hm; ++i)
      elsewhere = std::max(elsewhere, back[i]);
    EXPECT_EQ(elsewhere, 0.f) << "the right shoulder channel stays empty";
  }
}

TEST(FlipTest, BadInputThrows) {
  cv::Mat rays(16 * 16, 3, CV_32FC1, cv::Scalar(0)), out;
  EXPECT_THROW(tp::mirrorTokenRays(rays, 15, out), std::invalid_argument);
  EXPECT_THROW(tp::mirrorTokenRays(cv::Mat(256, 3, CV_64FC1), 16, out), std::invalid_argument);
  EXPECT_THROW(tp::mirrorTokenRays(rays, 16, rays), std::invalid_argument);
  std::vector<float> maps(20 * 8 * 8, 0.f), back;
  const std::vector<int> mirror(tp::unionMirror().begin(), tp::unionMirror().end());
  EXPECT_THROW(tp::unflipHeatmaps(maps, 20, 7, 4, mirror, back), std::invalid_argument);
  EXPECT_THROW(tp::unflipHeatmaps(maps, 20, 8, 4, std::vector<int>(19, 0), back),
               std::invalid_argument);
  EXPECT_THROW(tp::unflipHeatmaps(maps, 20, 8, 4, std::vector<int>(20, 20), back),
               std::invalid_argument);
}
