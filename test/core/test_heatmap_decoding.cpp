// Official heatmap decoding (official lib/core/inference.py get_max_preds / get_final_preds):
// argmax (first maximum), X = cx + (x - w/2) side/w, non-positive peaks invalid, union -> H36M
// channel map, optional sub-pixel refinement.
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <stdexcept>

#include "transfusion_pose/heatmap_decoding.h"
#include "transfusion_pose/skeleton.h"

using namespace transfusion_pose;

namespace {

constexpr int kChannels = kNumUnionJoints, kSize = 64;

struct Heatmaps {
  std::vector<float> data = std::vector<float>(static_cast<size_t>(kChannels) * kSize * kSize, 0.f);
  float* channel(int c) { return data.data() + static_cast<size_t>(c) * kSize * kSize; }
  // Gaussian of sigma 2 and peak `peak` at (x, y) heatmap pixels, as the official targets.
  void gaussian(int c, double x, double y, double peak = 1.0) {
    for (int j = 0; j < kSize; ++j)
      for (int i = 0; i < kSize; ++i)
        channel(c)[j * kSize + i] = static_cast<float>(
            peak * std::exp(-((i - x) * (i - x) + (j - y) * (j - y)) / (2.0 * 2.0 * 2.0)));
  }
};

std::vector<int> unionMap() {
  const auto& u = unionToH36m();
  return std::vector<int>(u.begin(), u.end());
}

const Crop kCrop(Eigen::Vector2d(518.02, 455.64), 443.02, 256);

}  // namespace

TEST(HeatmapDecoding, GaussiansAtKnownPixelsMapToImagePixels) {
  Heatmaps hm;
  const auto u = unionMap();
  for (int j = 0; j < kNumJoints; ++j) hm.gaussian(u[j], 5 + 3 * j, 60 - 2 * j, 0.5 + 0.02 * j);
  const auto joints = decodeHeatmaps(hm.data.data(), kChannels, kSize, kSize, kCrop, u);
  ASSERT_EQ(joints.size(), static_cast<size_t>(kNumJoints));
  const double f = 443.02 / 64.0;
  for (int j = 0; j < kNumJoints; ++j) {
    EXPECT_TRUE(joints[j].valid);
    EXPECT_NEAR(joints[j].x, 518.02 + (5 + 3 * j - 32) * f, 1e-9) << j;
    EXPECT_NEAR(joints[j].y, 455.64 + (60 - 2 * j - 32) * f, 1e-9) << j;
    EXPECT_FLOAT_EQ(joints[j].confidence, 0.5f + 0.02f * j);
  }
  // Index 32 is the crop centre; index 0 the crop's top-left corner.
  Heatmaps c;
  c.gaussian(0, 32, 32);
  c.gaussian(1, 0, 0);
  const auto centre = decodeHeatmaps(c.data.data(), kChannels, kSize, kSize, kCrop, {0, 1});
  EXPECT_NEAR(centre[0].x, 518.02, 1e-9);
  EXPECT_NEAR(centre[0].y, 455.64, 1e-9);
  EXPECT_NEAR(centre[1].x, 518.02 - 221.51, 1e-9);
  EXPECT_NEAR(centre[1].y, 455.64 - 221.51, 1e-9);
}

TEST(HeatmapDecoding, UnsupervisedChannelsAreSkipped) {
  // A strong peak on union channel 8 (thorax, never supervised) must not leak into any joint.
  Heatmaps hm;
  const auto u = unionMap();
  for (int j = 0; j < kNumJoints; ++j) hm.gaussian(u[j], 10, 10, 0.3);
  hm.gaussian(8, 50, 50, 5.0);
  for (const Joint2D& joint : decodeHeatmaps(hm.data.data(), kChannels, kSize, kSize, kCrop, u))
    EXPECT_FLOAT_EQ(joint.confidence, 0.3f);
}

TEST(HeatmapDecoding, TiesGoToTheFirstMaximum) {
  Heatmaps hm;
  hm.channel(0)[10 * kSize + 40] = 0.7f;  // (40, 10) comes first in row-major order
  hm.channel(0)[20 * kSize + 5] = 0.7f;
  hm.channel(0)[10 * kSize + 41] = 0.7f;
  const auto j = decodeHeatmaps(hm.data.data(), kChannels, kSize, kSize, kCrop, {0});
  const double f = 443.02 / 64.0;
  EXPECT_NEAR(j[0].x, 518.02 + (40 - 32) * f, 1e-9);
  EXPECT_NEAR(j[0].y, 455.64 + (10 - 32) * f, 1e-9);
}

TEST(HeatmapDecoding, NonPositivePeaksAreInvalid) {
  Heatmaps hm;
  for (float& v : hm.data) v = -0.25f;
  hm.channel(1)[3 * kSize + 7] = -0.01f;  // still negative
  // Channel 2 all zero: a zero peak is not positive either.
  for (int i = 0; i < kSize * kSize; ++i) hm.channel(2)[i] = 0.f;
  const auto j = decodeHeatmaps(hm.data.data(), kChannels, kSize, kSize, kCrop, {0, 1, 2});
  for (const Joint2D& joint : j) {
    EXPECT_FALSE(joint.valid);
    // The official masks to heatmap (0, 0) before mapping back.
    EXPECT_NEAR(joint.x, 518.02 - 221.51, 1e-9);
    EXPECT_NEAR(joint.y, 455.64 - 221.51, 1e-9);
  }
  EXPECT_FLOAT_EQ(j[0].confidence, -0.25f);
  EXPECT_FLOAT_EQ(j[1].confidence, -0.01f);
  EXPECT_FLOAT_EQ(j[2].confidence, 0.f);
}

TEST(HeatmapDecoding, NanMapsDoNotCrash) {
  Heatmaps hm;
  for (int i = 0; i < kSize * kSize; ++i) hm.channel(0)[i] = NAN;
  hm.gaussian(1, 12, 30);
  hm.channel(1)[0] = NAN;
  const auto j = decodeHeatmaps(hm.data.data(), kChannels, kSize, kSize, kCrop, {0, 1}, true);
  EXPECT_FALSE(j[0].valid);
  EXPECT_TRUE(j[1].valid);
  EXPECT_NEAR(j[1].x, 518.02 + (12 - 32) * 443.02 / 64.0, 1e-6);
}

TEST(HeatmapDecoding, SubpixelRefinementRecoversFractionalPeaks) {
  Heatmaps hm;
  const double tx = 20.3, ty = 41.8;
  hm.gaussian(0, tx, ty);
  hm.gaussian(1, 0.2, 63.0);  // on the border: no neighbours on one side, stays integer
  const double f = 443.02 / 64.0;
  const auto plain = decodeHeatmaps(hm.data.data(), kChannels, kSize, kSize, kCrop, {0, 1});
  const auto fine = decodeHeatmaps(hm.data.data(), kChannels, kSize, kSize, kCrop, {0, 1}, true);
  const double x = (fine[0].x - 518.02) / f + 32, y = (fine[0].y - 455.64) / f + 32;
  EXPECT_NEAR(x, tx, 1e-4);  // the log-parabola is exact for a Gaussian, up to float32
  EXPECT_NEAR(y, ty, 1e-4);
  EXPECT_NEAR((plain[0].x - 518.02) / f + 32, 20.0, 1e-9);
  EXPECT_NEAR((plain[0].y - 455.64) / f + 32, 42.0, 1e-9);
  EXPECT_EQ(fine[0].confidence, plain[0].confidence);
  EXPECT_NEAR(fine[1].y, plain[1].y, 1e-9);  // row 63 has no lower neighbour
}

TEST(HeatmapDecoding, SmoothedFitIsExactOnGaussiansAndSteadierOnNoise) {
  // A Gaussian smoothed by a Gaussian is a Gaussian at the same place: the fit stays exact up to
  // sampling. On noisy maps (a network's are ragged) the smoothed fit is closer on average.
  const double f = 443.02 / 64.0;
  const auto cellX = [&](const Joint2D& j) { return (j.x - 518.02) / f + 32; };
  const auto cellY = [&](const Joint2D& j) { return (j.y - 455.64) / f + 32; };
  Heatmaps clean;
  clean.gaussian(0, 20.3, 41.8);
  const auto exact =
      decodeHeatmaps(clean.data.data(), kChannels, kSize, kSize, kCrop, {0}, true, 1.0);
  EXPECT_NEAR(cellX(exact[0]), 20.3, 1e-3);
  EXPECT_NEAR(cellY(exact[0]), 41.8, 1e-3);
  std::mt19937 rng(7);  // uniform noise from the engine's raw output: the same on every platform
  const auto uniform = [&](double lo, double hi) {
    return lo + (hi - lo) * (static_cast<double>(rng()) / 4294967296.0);
  };
  double raw_error = 0.0, smooth_error = 0.0;
  for (int trial = 0; trial < 100; ++trial) {
    Heatmaps hm;
    const double tx = uniform(20, 40), ty = uniform(20, 40);
    hm.gaussian(0, tx, ty);
    for (int i = 0; i < kSize * kSize; ++i)
      hm.channel(0)[i] += static_cast<float>(uniform(-0.05, 0.05));
    const auto raw = decodeHeatmaps(hm.data.data(), kChannels, kSize, kSize, kCrop, {0}, true);
    const auto smooth =
        decodeHeatmaps(hm.data.data(), kChannels, kSize, kSize, kCrop, {0}, true, 1.0);
    raw_error += std::hypot(cellX(raw[0]) - tx, cellY(raw[0]) - ty) / 100;
    smooth_error += std::hypot(cellX(smooth[0]) - tx, cellY(smooth[0]) - ty) / 100;
    EXPECT_EQ(smooth[0].confidence, raw[0].confidence);  // the raw peak, as without smoothing
  }
  EXPECT_GT(raw_error, 0.1);  // cells
  EXPECT_LT(smooth_error, 0.6 * raw_error);
  // Without subpixel the smoothing has nothing to do.
  const auto plain =
      decodeHeatmaps(clean.data.data(), kChannels, kSize, kSize, kCrop, {0}, false, 1.0);
  EXPECT_NEAR(cellX(plain[0]), 20.0, 1e-9);
}

TEST(HeatmapDecoding, RejectsBadArguments) {
  Heatmaps hm;
  const auto u = unionMap();
  EXPECT_THROW(decodeHeatmaps(nullptr, kChannels, kSize, kSize, kCrop, u), std::invalid_argument);
  EXPECT_THROW(decodeHeatmaps(hm.data.data(), kChannels, kSize, kSize, kCrop, u, true, -1.0),
               std::invalid_argument);
  EXPECT_THROW(decodeHeatmaps(hm.data.data(), kChannels, kSize, kSize, kCrop, u, true, NAN),
               std::invalid_argument);
  EXPECT_THROW(decodeHeatmaps(hm.data.data(), 0, kSize, kSize, kCrop, u), std::invalid_argument);
  EXPECT_THROW(decodeHeatmaps(hm.data.data(), kChannels, 0, kSize, kCrop, u),
               std::invalid_argument);
  EXPECT_THROW(decodeHeatmaps(hm.data.data(), 17, kSize, kSize, kCrop, u), std::invalid_argument);
  EXPECT_THROW(decodeHeatmaps(hm.data.data(), kChannels, kSize, kSize, kCrop, {0, -1}),
               std::invalid_argument);
}
