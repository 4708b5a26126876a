// Person localiser: heatmap peak decoding (cell -> original pixel, sub-cell refinement), 3D roots
// from the peaks of the distorted H36M S9 cameras (one person, two people, a false peak, a view
// without the person), and load errors naming the file.
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <stdexcept>

#include "h36m_cameras.h"
#include "transfusion_pose/person_localiser.h"
#include "transfusion_pose/rig.h"

using namespace transfusion_pose;

namespace {

std::vector<float> gaussian(int n, double cx, double cy, double sigma) {
  std::vector<float> hm(static_cast<size_t>(n) * n);
  for (int y = 0; y < n; ++y)
    for (int x = 0; x < n; ++x)
      hm[static_cast<size_t>(y) * n + x] = static_cast<float>(
          std::exp(-((x - cx) * (x - cx) + (y - cy) * (y - cy)) / (2 * sigma * sigma)));
  return hm;
}

LocaliserPeak peakAt(const CameraModel& cam, const Eigen::Vector3d& X, double score = 0.9) {
  const Eigen::Vector2d uv = cam.project(X);
  return {uv.x(), uv.y(), score};
}

}  // namespace

TEST(DecodeLocaliserPeaks, CellCentresMapToOriginalPixels) {
  // A peak exactly on cell (7, 12) of a 40x40 map, stride 4, input = original * 0.16.
  const auto hm = gaussian(40, 7, 12, 1.0);
  const auto peaks = decodeLocaliserPeaks(hm.data(), 40, 40, 4, 0.16, 0.3, 3);
  ASSERT_EQ(peaks.size(), 1u);
  EXPECT_NEAR(peaks[0].x, (4 * 7 + 1.5) / 0.16, 1e-6);
  EXPECT_NEAR(peaks[0].y, (4 * 12 + 1.5) / 0.16, 1e-6);
  EXPECT_NEAR(peaks[0].score, 1.0, 1e-6);
}

TEST(DecodeLocaliserPeaks, SubCellRefinementAndOrdering) {
  auto hm = gaussian(40, 10.3, 20.0, 1.0);
  const auto second = gaussian(40, 30, 5, 1.0);
  for (size_t i = 0; i < hm.size(); ++i) hm[i] = std::max(hm[i], 0.6f * second[i]);
  const auto peaks = decodeLocaliserPeaks(hm.data(), 40, 40, 4, 1.0, 0.3, 3);
  ASSERT_EQ(peaks.size(), 2u);                   // best first
  EXPECT_NEAR(peaks[0].x, 4 * 10.3 + 1.5, 0.4);  // the quadratic fit recovers most of 0.3 cell
  EXPECT_NEAR(peaks[1].x, 4 * 30 + 1.5, 1e-6);
  EXPECT_LT(peaks[1].score, peaks[0].score);
  EXPECT_EQ(decodeLocaliserPeaks(hm.data(), 40, 40, 4, 1.0, 0.9, 3).size(), 1u);  // only the best
  EXPECT_EQ(decodeLocaliserPeaks(hm.data(), 40, 40, 4, 1.0, 0.3, 1).size(), 1u);
}

TEST(LocaliseRoots, OnePersonFromFourDistortedViews) {
  const auto cams = h36mCameras();
  const Eigen::Vector3d root(0.3, -0.2, 0.95);
  std::vector<const CameraModel*> ptrs;
  std::vector<std::vector<LocaliserPeak>> peaks;
  for (const auto& c : cams) {
    ptrs.push_back(&c);
    peaks.push_back({peakAt(c, root)});
  }
  const auto roots = localiseRoots(ptrs, peaks, PersonLocaliserOptions());
  ASSERT_FALSE(roots.empty());
  EXPECT_EQ(roots[0].views, 4);
  EXPECT_LT((roots[0].position - root).norm(), 1e-3);
  EXPECT_NEAR(roots[0].score, 3.6, 1e-9);
  EXPECT_EQ(roots.size(), 1u);
}

TEST(LocaliseRoots, FalsePeakAndEmptyViewDoNotMoveTheRoot) {
  const auto cams = h36mCameras();
  const Eigen::Vector3d root(-0.5, 0.4, 0.9);
  std::vector<const CameraModel*> ptrs;
  std::vector<std::vector<LocaliserPeak>> peaks;
  for (const auto& c : cams) {
    ptrs.push_back(&c);
    peaks.push_back({peakAt(c, root)});
  }
  peaks[1].push_back({20.0, 30.0, 0.95});  // a stronger false peak in a corner of cam2
  peaks[3].clear();                        // cam4 sees nobody
  const auto roots = localiseRoots(ptrs, peaks, PersonLocaliserOptions());
  ASSERT_FALSE(roots.empty());
  EXPECT_EQ(roots[0].views, 3);
  EXPECT_LT((roots[0].position - root).norm(), 1e-3);
}

TEST(LocaliseRoots, TwoPeopleGiveTwoRoots) {
  const auto cams = h36mCameras();
  const Eigen::Vector3d a(0.8, 0.6, 0.95), b(-0.9, -0.7, 0.9);
  std::vector<const CameraModel*> ptrs;
  std::vector<std::vector<LocaliserPeak>> peaks;
  for (const auto& c : cams) {
    ptrs.push_back(&c);
    peaks.push_back({peakAt(c, a, 0.9), peakAt(c, b, 0.7)});
  }
  const auto roots = localiseRoots(ptrs, peaks, PersonLocaliserOptions());
  ASSERT_GE(roots.size(), 2u);
  EXPECT_LT((roots[0].position - a).norm(), 1e-3);  // the stronger one first
  EXPECT_LT((roots[1].position - b).norm(), 1e-3);
  EXPECT_EQ(roots[1].views, 4);
}

TEST(LocaliseRoots, NeedsTwoViewsAndOneListPerCamera) {
  const auto cams = h36mCameras();
  std::vector<const CameraModel*> ptrs{&cams[0], &cams[1]};
  std::vector<std::vector<LocaliserPeak>> peaks{{peakAt(cams[0], {0, 0, 1})}, {}};
  EXPECT_TRUE(localiseRoots(ptrs, peaks, PersonLocaliserOptions()).empty());
  peaks.pop_back();
  EXPECT_THROW(localiseRoots(ptrs, peaks, PersonLocaliserOptions()), std::invalid_argument);
}

TEST(LocaliseRoots, OneViewsPeakConfirmsTheTrackNotAnotherPlace) {
  const auto cams = h36mCameras();
  const Eigen::Vector3d track(0.2, 0.1, 0.95);
  std::vector<const CameraModel*> ptrs{&cams[0], &cams[1]};  // one pair's views
  // The second view misses the person: no two views triangulate.
  std::vector<std::vector<LocaliserPeak>> peaks{
      {peakAt(cams[0], track + Eigen::Vector3d(0.03, 0, 0))}, {}};
  const PersonLocaliserOptions options;
  EXPECT_TRUE(localiseRoots(ptrs, peaks, options).empty());  // no track: nobody
  const auto confirmed = localiseRoots(ptrs, peaks, options, &track);
  ASSERT_EQ(confirmed.size(), 1u);
  EXPECT_EQ(confirmed[0].views, 1);
  EXPECT_NEAR(confirmed[0].score, 0.9, 1e-9);
  EXPECT_TRUE(confirmed[0].position.isApprox(track));
  // A peak far from the track's projection is no support: the track ends.
  const Eigen::Vector3d elsewhere = track + Eigen::Vector3d(1.5, 1.0, 0);
  EXPECT_TRUE(localiseRoots(ptrs, peaks, options, &elsewhere).empty());
  // Two views that triangulate a root answer with it, track or not.
  peaks[1] = {peakAt(cams[1], track + Eigen::Vector3d(0.03, 0, 0))};
  const auto found = localiseRoots(ptrs, peaks, options, &elsewhere);
  ASSERT_EQ(found.size(), 1u);
  EXPECT_EQ(found[0].views, 2);
  EXPECT_LT((found[0].position - track).norm(), 0.05);
}

TEST(PersonLocaliser, LoadErrorsNameTheFile) {
  const std::string missing = "/nonexistent/localiser.pt";
  try {
    PersonLocaliser loc(missing);
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find(missing), std::string::npos) << e.what();
  }
  const std::string garbage = ::testing::TempDir() + "/garbage_localiser.pt";
  std::ofstream(garbage) << "not a model";
  EXPECT_THROW(PersonLocaliser loc(garbage), std::runtime_error);
}

TEST(PersonLocaliser, ShippedModelRunsOnAFrame) {
  const std::string model = std::string(TRANSFUSION_POSE_SOURCE_DIR) + "/models/localiser.pt";
  if (!std::ifstream(model).good()) GTEST_SKIP() << "no " << model;
  PersonLocaliser loc(model);
  EXPECT_GE(loc.inputSize(), 16);
  const cv::Mat frame(1002, 1000, CV_8UC3, cv::Scalar(90, 110, 130));
  const auto peaks = loc.peaks(frame);  // a flat frame: nobody (or at most a weak peak)
  for (const auto& p : peaks) {
    EXPECT_TRUE(std::isfinite(p.x) && std::isfinite(p.y));
    EXPECT_GE(p.score, loc.options().peak_threshold);
  }
  EXPECT_GT(loc.lastMs(), 0.0);
  EXPECT_THROW(loc.peaks(cv::Mat(10, 10, CV_8UC1)), std::invalid_argument);
}
