// Debug images: the crop box, joints and limbs land at their pixels; the heatmap blend is hot
// where the peak is and cold elsewhere; missing heatmaps give no image.
#include <gtest/gtest.h>

#include <opencv2/core.hpp>

#include "transfusion_pose/debug_image.h"
#include "transfusion_pose/skeleton.h"

namespace tp = transfusion_pose;

namespace {

tp::ViewOutput testView() {
  tp::ViewOutput view;
  view.crop = tp::Crop(Eigen::Vector2d(100, 75), 100, 64);  // box x 50..150, y 25..125
  view.joints.assign(tp::kNumJoints, tp::Joint2D());
  view.joints[0].x = 90;
  view.joints[0].y = 80;
  view.joints[0].valid = true;
  view.joints[1].x = 120;  // joint 1 invalid: nothing drawn there
  view.joints[1].y = 60;
  return view;
}

}  // namespace

TEST(DebugImage, DrawsTheCropJointsAndKeepsTheInput) {
  const cv::Mat image(150, 200, CV_8UC3, cv::Scalar(40, 40, 40));
  const cv::Mat canvas = tp::drawView(image, testView(), "cam1");
  ASSERT_EQ(canvas.size(), image.size());
  EXPECT_EQ(image.at<cv::Vec3b>(80, 90), cv::Vec3b(40, 40, 40));    // input untouched
  EXPECT_EQ(canvas.at<cv::Vec3b>(80, 90), cv::Vec3b(0, 0, 255));    // joint: red
  EXPECT_EQ(canvas.at<cv::Vec3b>(75, 50), cv::Vec3b(0, 255, 0));    // left box edge: green
  EXPECT_EQ(canvas.at<cv::Vec3b>(60, 120), cv::Vec3b(40, 40, 40));  // invalid joint: not drawn
  EXPECT_EQ(canvas.at<cv::Vec3b>(140, 190), cv::Vec3b(40, 40, 40));
}

TEST(DebugImage, HeatmapBlendIsHotAtThePeak) {
  tp::NetworkMetadata meta;
  meta.image_size = 64;
  meta.heatmap_stride = 4;
  meta.channels = tp::kNumJoints;
  for (int j = 0; j < tp::kNumJoints; ++j) meta.union_to_h36m.push_back(j);
  tp::ViewOutput view = testView();
  const int hm = meta.heatmapSize();
  view.heatmaps.assign(static_cast<size_t>(meta.channels) * hm * hm, 0.0f);
  view.heatmaps[3 * hm * hm + 5 * hm + 7] = 1.0f;  // channel 3, row 5, column 7
  const cv::Mat image(150, 200, CV_8UC3, cv::Scalar(100, 100, 100));
  const cv::Mat blend = tp::drawHeatmaps(image, view, meta);
  ASSERT_EQ(blend.rows, 64);
  ASSERT_EQ(blend.cols, 64);
  // JET: 1 is dark red (0, 0, 128), 0 dark blue (128, 0, 0), each half over the grey crop.
  const cv::Vec3b hot = blend.at<cv::Vec3b>(5 * 4 + 2, 7 * 4 + 2);
  const cv::Vec3b cold = blend.at<cv::Vec3b>(40, 40);
  EXPECT_NEAR(hot[2] - hot[0], 64, 2);
  EXPECT_NEAR(cold[0] - cold[2], 64, 2);
  view.heatmaps.resize(10);
  EXPECT_TRUE(tp::drawHeatmaps(image, view, meta).empty());
}
