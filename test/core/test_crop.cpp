// The official crop affine (joints_dataset.py get_affine_transform, numbers from running it), its
// inverse, the box rule of H36M-Toolbox generate_labels.py _infer_box and the warp.
#include <gtest/gtest.h>

#include <cmath>
#include <opencv2/imgproc.hpp>
#include <stdexcept>

#include "transfusion_pose/crop.h"
#include "transfusion_pose/rig.h"

using transfusion_pose::CameraIntrinsics;
using transfusion_pose::CameraModel;
using transfusion_pose::Crop;

namespace {

// The synthetic root used when running the official code: its crop numbers are reproduced to every
// quoted digit by the H36M S9 cam1 box rule around (-0.2, 0.3, 0.9) m (world, metres).
Crop s9RootCrop(int size) {
  const transfusion_pose::Rig rig = transfusion_pose::loadRig(
      std::string(TRANSFUSION_POSE_SOURCE_DIR) + "/config/rigs/h36m_s9.yaml");
  return Crop::fromRoot(rig.camera("cam1").model(), Eigen::Vector3d(-0.2, 0.3, 0.9), size);
}

// The centre and scale as the official code printed them (rounded).
Crop referenceCrop(int size = 256) {
  return Crop(Eigen::Vector2d(518.02, 455.64), 2.2151 * 200.0, size);
}

CameraModel testCamera() {
  CameraIntrinsics in;
  in.width = 1000;
  in.height = 1002;
  in.K << 1145.04940458804, 0, 512.541504956548, 0, 1143.78109572365, 515.4514869776, 0, 0, 1;
  in.D = {-0.2071, 0.2478, -0.0014, -0.00098, -0.0031};
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  pose.linear() = Eigen::AngleAxisd(0.3, Eigen::Vector3d(0.2, 1.0, -0.4).normalized()).matrix();
  pose.translation() = Eigen::Vector3d(0.4, -0.2, -4.5);
  return CameraModel(in, pose, "cam1");
}

}  // namespace

TEST(Crop, ReferenceAffineOfTheS9SyntheticRoot) {
  const Crop crop = s9RootCrop(256);
  EXPECT_NEAR(crop.centre().x(), 518.02, 5e-3);
  EXPECT_NEAR(crop.centre().y(), 455.64, 5e-3);
  EXPECT_NEAR(crop.scale(), 2.2151, 5e-5);
  const cv::Matx23d A = crop.affine();
  EXPECT_NEAR(A(0, 0), 0.5778568, 2e-4);
  EXPECT_NEAR(A(0, 1), 0.0, 1e-12);
  EXPECT_NEAR(A(0, 2), -171.34032, 2e-4);
  EXPECT_NEAR(A(1, 0), 0.0, 1e-12);
  EXPECT_NEAR(A(1, 1), 0.5778567, 2e-4);
  EXPECT_NEAR(A(1, 2), -135.29623, 2e-4);
  // Inverse of the 64-px (heatmap) affine: slope w/64 = 6.9221.
  const cv::Matx23d inv = s9RootCrop(64).inverseAffine();
  EXPECT_NEAR(inv(0, 0), 6.9221, 2e-4);
  EXPECT_NEAR(inv(1, 1), 6.9221, 2e-4);
  EXPECT_NEAR(inv(0, 0), crop.side() / 64.0, 1e-5);
}

TEST(Crop, OfficialAffineCoefficients) {
  const cv::Matx23d A = referenceCrop().affine();
  // The official get_affine_transform gave [[0.5778568, 0, -171.34032], [0, 0.5778567,
  // -135.29623]]. The slope agrees to 2e-4. Its inputs are quoted rounded (centre to 0.01 px, scale
  // to 1e-4, i.e. side to 0.01 px), which moves the translation by up to a*0.005 + cx*a*0.01/side ~
  // 1e-2, so that is the tolerance there (observed 1.4e-3 and 3.7e-3).
  EXPECT_NEAR(A(0, 0), 0.5778568, 2e-4);
  EXPECT_NEAR(A(1, 1), 0.5778567, 2e-4);
  EXPECT_NEAR(A(0, 1), 0.0, 1e-12);
  EXPECT_NEAR(A(1, 0), 0.0, 1e-12);
  EXPECT_NEAR(A(0, 2), -171.34032, 1e-2);
  EXPECT_NEAR(A(1, 2), -135.29623, 1e-2);
  // Exactly the official float32 path for these inputs (the official get_affine_transform
  // re-done in numpy + cv2.getAffineTransform).
  EXPECT_NEAR(A(0, 0), 0.5778519902348163, 1e-12);
  EXPECT_NEAR(A(1, 1), 0.5778519902348163, 1e-12);
  EXPECT_NEAR(A(0, 2), -171.33889926761123, 1e-9);
  EXPECT_NEAR(A(1, 2), -135.29248929522046, 1e-9);
  // The float32 points make it differ from the closed form by ~1e-5 px, not more.
  const double a = 256.0 / 443.02;
  EXPECT_NEAR(A(0, 0), a, 1e-6);
  EXPECT_NEAR(A(0, 2), 128.0 - 518.02 * a, 1e-4);
  EXPECT_NEAR(A(1, 2), 128.0 - 455.64 * a, 1e-4);
  EXPECT_GT(std::abs(A(0, 2) - (128.0 - 518.02 * a)), 1e-7);  // ...and it really is float32
}

TEST(Crop, InverseAffineOf64PixelMapHasSlopeSideOver64) {
  const Crop crop = referenceCrop(64);
  const cv::Matx23d inv = crop.inverseAffine();
  EXPECT_NEAR(inv(0, 0), 443.02 / 64.0, 1e-5);
  EXPECT_NEAR(inv(0, 0), 6.9221, 1e-4);
  EXPECT_NEAR(inv(0, 0), 6.922187805175781, 1e-12);  // official float32 path (numpy + cv2)
  EXPECT_NEAR(inv(0, 2), 296.510009765625, 1e-9);
  EXPECT_NEAR(inv(1, 1), 443.02 / 64.0, 1e-5);
  EXPECT_NEAR(inv(0, 2), 518.02 - 32 * 443.02 / 64.0, 1e-4);
  EXPECT_NEAR(inv(1, 2), 455.64 - 32 * 443.02 / 64.0, 1e-4);
}

TEST(Crop, RoundTripAndCornerConvention) {
  const Crop crop = referenceCrop();
  for (double x : {-50.0, 0.0, 128.0, 255.0, 400.0})
    for (double y : {-10.0, 3.5, 200.25}) {
      const Eigen::Vector2d p(x, y);
      EXPECT_LT((crop.toCrop(crop.toImage(p)) - p).norm(), 1e-9);
    }
  // Crop (0,0) is the box's top-left corner, crop (size/2, size/2) the centre.
  EXPECT_LT((crop.toImage({0, 0}) - Eigen::Vector2d(518.02 - 221.51, 455.64 - 221.51)).norm(),
            1e-3);
  EXPECT_LT((crop.toImage({128, 128}) - crop.centre()).norm(), 1e-3);
  const cv::Rect2d box = crop.box();
  EXPECT_NEAR(box.x, 518.02 - 221.51, 1e-9);
  EXPECT_NEAR(box.width, 443.02, 1e-9);
  EXPECT_NEAR(box.height, 443.02, 1e-9);
  EXPECT_NEAR(crop.scale(), 2.2151, 1e-12);
}

TEST(Crop, FromRootFollowsTheBoxRule) {
  const CameraModel cam = testCamera();
  const Eigen::Vector3d root_world(0.3, 0.1, 0.2);
  const Crop crop = Crop::fromRoot(cam, root_world, 256);
  // By hand: corners at root +(-1,-0.9) and +(1,1.1) m in camera x/y, pinhole-projected.
  const Eigen::Vector3d r = cam.toCamera(root_world);
  const double fx = 1145.04940458804, fy = 1143.78109572365;
  const double u0 = fx * (r.x() - 1.0) / r.z() + 512.541504956548;
  const double u1 = fx * (r.x() + 1.0) / r.z() + 512.541504956548;
  const double v0 = fy * (r.y() - 0.9) / r.z() + 515.4514869776;
  const double v1 = fy * (r.y() + 1.1) / r.z() + 515.4514869776;
  EXPECT_NEAR(crop.centre().x(), 0.5 * (u0 + u1), 1e-9);
  EXPECT_NEAR(crop.centre().y(), 0.5 * (v0 + v1), 1e-9);
  EXPECT_NEAR(crop.side(), u1 - u0, 1e-9);
  EXPECT_NEAR(crop.side(), 2.0 * fx / r.z(), 1e-9);
  EXPECT_EQ(crop.size(), 256);
  // The centre sits 0.1 m below the root (box is 0.9 up, 1.1 down).
  EXPECT_NEAR(crop.centre().y(), fy * (r.y() + 0.1) / r.z() + 515.4514869776, 1e-9);
}

TEST(Crop, FromRootRejectsRootBehindCamera) {
  const CameraModel cam = testCamera();
  const Eigen::Vector3d behind = cam.centre() - cam.R().row(2).transpose();
  try {
    Crop::fromRoot(cam, behind, 256);
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("cam1"), std::string::npos) << e.what();
  }
  EXPECT_THROW(Crop::fromRoot(cam, Eigen::Vector3d(NAN, 0, 0), 256), std::invalid_argument);
}

TEST(Crop, FullFrame) {
  const Crop crop = Crop::fullFrame(1000, 1002, 256);
  EXPECT_NEAR(crop.centre().x(), 500.0, 1e-12);
  EXPECT_NEAR(crop.centre().y(), 501.0, 1e-12);
  EXPECT_NEAR(crop.side(), 1002.0, 1e-12);
  EXPECT_LT((crop.toImage({128, 128}) - Eigen::Vector2d(500, 501)).norm(), 1e-3);
  EXPECT_THROW(Crop::fullFrame(0, 10, 256), std::invalid_argument);
}

TEST(Crop, RejectsBadParameters) {
  EXPECT_THROW(Crop(Eigen::Vector2d(NAN, 1), 100, 256), std::invalid_argument);
  EXPECT_THROW(Crop(Eigen::Vector2d(1, 1), 0, 256), std::invalid_argument);
  EXPECT_THROW(Crop(Eigen::Vector2d(1, 1), -5, 256), std::invalid_argument);
  EXPECT_THROW(Crop(Eigen::Vector2d(1, 1), INFINITY, 256), std::invalid_argument);
  EXPECT_THROW(Crop(Eigen::Vector2d(1, 1), 100, 0), std::invalid_argument);
}

TEST(Crop, WarpSamplesTheImageThroughTheInverseAffine) {
  // Image value = 0.25 * x + 0.5 * y + 10: bilinear sampling reproduces a plane exactly up to
  // OpenCV's 1/32-pixel interpolation grid.
  cv::Mat image(400, 600, CV_32FC1);
  for (int y = 0; y < image.rows; ++y)
    for (int x = 0; x < image.cols; ++x) image.at<float>(y, x) = 0.25f * x + 0.5f * y + 10.f;
  const Crop crop(Eigen::Vector2d(300.3, 100.7), 300.0, 128);
  cv::Mat out;
  crop.warp(image, out);
  ASSERT_EQ(out.rows, 128);
  ASSERT_EQ(out.cols, 128);
  ASSERT_EQ(out.type(), CV_32FC1);
  int inside = 0, outside = 0;
  for (int j = 0; j < 128; ++j)
    for (int i = 0; i < 128; ++i) {
      const Eigen::Vector2d p = crop.toImage({i, j});
      const float value = out.at<float>(j, i);
      if (p.x() >= 1 && p.y() >= 1 && p.x() <= image.cols - 2 && p.y() <= image.rows - 2) {
        EXPECT_NEAR(value, 0.25 * p.x() + 0.5 * p.y() + 10.0, 0.75 / 32 + 1e-3);
        ++inside;
      } else if (p.y() < -1.0) {
        EXPECT_EQ(value, 0.f);  // border constant 0 above the image
        ++outside;
      }
    }
  EXPECT_GT(inside, 10000);
  EXPECT_GT(outside, 100);
  // The output buffer is reused for the same size.
  const uchar* data = out.data;
  crop.warp(image, out);
  EXPECT_EQ(out.data, data);
  EXPECT_THROW(crop.warp(cv::Mat(), out), std::invalid_argument);
}
