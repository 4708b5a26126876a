// The ROS-free pipeline: PairFusion on a seeded random 64-px export (exported at build time through
// scripts/export_model.py into build/test_fixtures/pipeline, CMakeLists.txt), the triangulation
// step, the body frame, the crop policy and the pose file / evaluation maths.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <filesystem>
#include <limits>
#include <memory>
#include <opencv2/imgproc.hpp>
#include <stdexcept>
#include <string>
#include <vector>

#include "transfusion_pose/crop_policy.h"
#include "transfusion_pose/evaluation.h"
#include "transfusion_pose/flip_test.h"
#include "transfusion_pose/gpe.h"
#include "transfusion_pose/network.h"
#include "transfusion_pose/pipeline.h"
#include "transfusion_pose/pose_file.h"
#include "transfusion_pose/skeleton.h"

namespace fs = std::filesystem;
namespace tp = transfusion_pose;

namespace {

constexpr int kImageSize = 64;
constexpr int kWidth = 160, kHeight = 120;

// Optical frame at `eye` looking at `target` (z forward, x right, y down, world z up).
Eigen::Isometry3d lookAt(const Eigen::Vector3d& eye, const Eigen::Vector3d& target) {
  const Eigen::Vector3d z = (target - eye).normalized();
  const Eigen::Vector3d x = z.cross(Eigen::Vector3d::UnitZ()).normalized();
  const Eigen::Vector3d y = z.cross(x);
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  pose.linear().col(0) = x;
  pose.linear().col(1) = y;
  pose.linear().col(2) = z;
  pose.translation() = eye;
  return pose;
}

tp::CameraIntrinsics intrinsics() {
  tp::CameraIntrinsics in;
  in.width = kWidth;
  in.height = kHeight;
  in.K << 150, 0, 80.5, 0, 150, 60.5, 0, 0, 1;
  in.D = {-0.05, 0.01, 0.001, -0.001, 0.0};
  in.distortion_model = "plumb_bob";
  return in;
}

// Four cameras on a 4 m circle around a person at the origin; `world_T_rig` moves the whole rig.
std::vector<tp::CameraModel> rigCameras(const Eigen::Isometry3d& world_T_rig) {
  std::vector<tp::CameraModel> cameras;
  for (int i = 0; i < 4; ++i) {
    const double a = M_PI / 4 + i * M_PI / 2;
    const Eigen::Vector3d eye(4 * std::cos(a), 4 * std::sin(a), 1.5);
    cameras.emplace_back(intrinsics(), world_T_rig * lookAt(eye, Eigen::Vector3d(0, 0, 1)),
                         "cam" + std::to_string(i + 1));
  }
  return cameras;
}

// A standing H36M skeleton facing +x, root 0.95 m above the floor.
std::vector<Eigen::Vector3d> standingSkeleton() {
  std::vector<Eigen::Vector3d> p(tp::kNumJoints);
  auto set = [&](const char* name, double x, double y, double z) {
    p[tp::jointIndex(name)] = Eigen::Vector3d(x, y, z);
  };
  set("root", 0, 0, 0.95);
  set("rhip", 0, -0.13, 0.93);
  set("rkne", 0.02, -0.14, 0.5);
  set("rank", 0, -0.15, 0.08);
  set("lhip", 0, 0.13, 0.93);
  set("lkne", 0.02, 0.14, 0.5);
  set("lank", 0, 0.15, 0.08);
  set("belly", 0, 0, 1.18);
  set("neck", 0, 0, 1.45);
  set("nose", 0.1, 0, 1.58);
  set("head", 0.02, 0, 1.68);
  set("lsho", 0, 0.18, 1.42);
  set("lelb", 0, 0.2, 1.15);
  set("lwri", 0.05, 0.2, 0.9);
  set("rsho", 0, -0.18, 1.42);
  set("relb", 0, -0.2, 1.15);
  set("rwri", 0.05, -0.2, 0.9);
  return p;
}

cv::Mat syntheticImage(int seed) {
  cv::Mat image(kHeight, kWidth, CV_8UC3);
  cv::RNG rng(seed);
  rng.fill(image, cv::RNG::UNIFORM, 0, 255);
  cv::circle(image, cv::Point(80, 60), 20, cv::Scalar(255, 255, 255), -1);
  return image;
}

class PipelineNetwork : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    // --image-size 64 (kImageSize) --seed 5, world and pair GPE frames.
    dir_ = fs::path(TRANSFUSION_POSE_TEST_FIXTURES) / "pipeline";
    export_rc_ = fs::exists(dir_ / "world.pt") && fs::exists(dir_ / "pair.pt") ? 0 : 1;
    if (export_rc_ == 0) {
      tp::Network::Options options;
      options.warmup_runs = 1;
      world_net_ = std::make_shared<tp::Network>((dir_ / "world.pt").string(), options);
      pair_net_ = std::make_shared<tp::Network>((dir_ / "pair.pt").string(), options);
    }
  }
  static void TearDownTestSuite() {
    world_net_.reset();
    pair_net_.reset();
  }
  void SetUp() override {
    ASSERT_EQ(export_rc_, 0) << "no exports in " << dir_ << " (make tests writes them)";
    for (int i = 0; i < 4; ++i) images_.push_back(syntheticImage(10 + i));
  }

  std::vector<tp::ViewInput> views(const std::vector<tp::CameraModel>& cameras,
                                   const Eigen::Vector3d& root) const {
    std::vector<tp::ViewInput> out(cameras.size());
    for (size_t i = 0; i < cameras.size(); ++i) {
      out[i].image = &images_[i];
      out[i].camera = &cameras[i];
      out[i].crop = tp::Crop::fromRoot(cameras[i], root, kImageSize);
    }
    return out;
  }

  static fs::path dir_;
  static int export_rc_;
  static std::shared_ptr<tp::Network> world_net_, pair_net_;
  std::vector<cv::Mat> images_;
};

fs::path PipelineNetwork::dir_;
int PipelineNetwork::export_rc_ = -1;
std::shared_ptr<tp::Network> PipelineNetwork::world_net_, PipelineNetwork::pair_net_;

}  // namespace

TEST_F(PipelineNetwork, PairFusionDecodesInsideTheCropAndMatchesItsHeatmaps) {
  const auto cameras = rigCameras(Eigen::Isometry3d::Identity());
  const auto input = views(cameras, Eigen::Vector3d(0, 0, 0.95));
  tp::PairFusionOptions options;
  options.keep_heatmaps = true;
  tp::PairFusion fusion(world_net_, options);
  const auto out = fusion.run(input[0], input[2]);
  const int hm = fusion.metadata().heatmapSize();
  ASSERT_EQ(hm, kImageSize / 4);
  for (int v = 0; v < 2; ++v) {
    const tp::ViewInput& in = input[v == 0 ? 0 : 2];
    EXPECT_EQ(out[v].camera_name, in.camera->name());
    ASSERT_EQ(out[v].joints.size(), static_cast<size_t>(tp::kNumJoints));
    ASSERT_EQ(out[v].heatmaps.size(), static_cast<size_t>(fusion.metadata().channels * hm * hm));
    EXPECT_DOUBLE_EQ(out[v].crop.side(), in.crop.side());
    const cv::Rect2d box = in.crop.box();
    // Decoded peaks are heatmap cells 0..hm-1 mapped into the crop box.
    for (const auto& joint : out[v].joints) {
      if (!joint.valid) continue;
      EXPECT_GE(joint.x, box.x - 1e-6);
      EXPECT_LT(joint.x, box.x + box.width);
      EXPECT_GE(joint.y, box.y - 1e-6);
      EXPECT_LT(joint.y, box.y + box.height);
    }
    const auto again = tp::decodeHeatmaps(out[v].heatmaps.data(), fusion.metadata().channels, hm,
                                          hm, in.crop, fusion.metadata().union_to_h36m,
                                          options.subpixel, options.subpixel_blur);
    for (int j = 0; j < tp::kNumJoints; ++j) {
      EXPECT_DOUBLE_EQ(again[j].x, out[v].joints[j].x);
      EXPECT_DOUBLE_EQ(again[j].y, out[v].joints[j].y);
      EXPECT_FLOAT_EQ(again[j].confidence, out[v].joints[j].confidence);
    }
  }
  int valid = 0;
  for (int v = 0; v < 2; ++v)
    for (const auto& joint : out[v].joints) valid += joint.valid;
  EXPECT_GT(valid, 0) << "a seeded random model should have some positive peaks";
  EXPECT_GT(fusion.lastStageTimes().total_ms, 0.0);
  EXPECT_GE(fusion.lastStageTimes().total_ms, fusion.lastStageTimes().inference_ms);

  // Deterministic: the same inputs give bit-identical heatmaps.
  const auto second = fusion.run(input[0], input[2]);
  EXPECT_EQ(second[0].heatmaps, out[0].heatmaps);
  EXPECT_EQ(second[1].heatmaps, out[1].heatmaps);
}

TEST_F(PipelineNetwork, PairFrameModelIsInvariantToMovingTheWorldFrame) {
  // The pair-canonical GPE frame only sees the rig's relative geometry; the world-frame GPE
  // (official) sees absolute directions, so moving the world changes its output.
  Eigen::Isometry3d moved = Eigen::Isometry3d::Identity();
  moved.linear() = Eigen::AngleAxisd(1.1, Eigen::Vector3d(0.3, -0.2, 1).normalized()).matrix();
  moved.translation() = Eigen::Vector3d(3, -7, 0.5);
  const auto base = rigCameras(Eigen::Isometry3d::Identity());
  const auto shifted = rigCameras(moved);
  const Eigen::Vector3d root(0, 0, 0.95);
  const auto in_base = views(base, root);
  const auto in_shifted = views(shifted, moved * root);
  ASSERT_NEAR(in_base[1].crop.centre().x(), in_shifted[1].crop.centre().x(), 1e-6);

  tp::PairFusionOptions options;
  options.keep_heatmaps = true;
  tp::PairFusion pair_fusion(pair_net_, options), world_fusion(world_net_, options);
  const auto p0 = pair_fusion.run(in_base[1], in_base[3]);
  const auto p1 = pair_fusion.run(in_shifted[1], in_shifted[3]);
  const auto w0 = world_fusion.run(in_base[1], in_base[3]);
  const auto w1 = world_fusion.run(in_shifted[1], in_shifted[3]);
  double pair_diff = 0, world_diff = 0;
  for (int v = 0; v < 2; ++v)
    for (size_t k = 0; k < p0[v].heatmaps.size(); ++k) {
      pair_diff = std::max(pair_diff, double(std::abs(p0[v].heatmaps[k] - p1[v].heatmaps[k])));
      world_diff = std::max(world_diff, double(std::abs(w0[v].heatmaps[k] - w1[v].heatmaps[k])));
    }
  EXPECT_LT(pair_diff, 1e-4);
  EXPECT_GT(world_diff, 10 * pair_diff + 1e-5);
}

TEST_F(PipelineNetwork, FlipTestAveragesThePlainAndTheMirroredPair) {
  const auto cameras = rigCameras(Eigen::Isometry3d::Identity());
  const auto input = views(cameras, Eigen::Vector3d(0, 0, 0.95));
  tp::PairFusionOptions options;
  options.keep_heatmaps = true;
  tp::PairFusion plain(pair_net_, options);
  options.flip_test = true;
  tp::PairFusion flipped(pair_net_, options);
  const auto a = plain.run(input[0], input[1]);
  const auto b = flipped.run(input[0], input[1]);

  // By hand: the mirrored crops and rays through the network, mirrored back, averaged.
  const tp::NetworkMetadata& meta = pair_net_->metadata();
  const Eigen::Matrix3d frame = tp::pairFrame(cameras[0], cameras[1]);
  std::array<cv::Mat, 2> crops, rays;
  for (int v = 0; v < 2; ++v) {
    cv::Mat crop, ray;
    input[v].crop.warp(*input[v].image, crop);
    cv::flip(crop, crops[v], 1);
    tp::cropRays(*input[v].camera, input[v].crop, meta.token_stride, frame, ray);
    tp::mirrorTokenRays(ray, meta.tokensPerSide(), rays[v]);
  }
  std::array<std::vector<float>, 2> maps;
  pair_net_->run(crops, rays, maps);
  const std::vector<int> mirror(tp::unionMirror().begin(), tp::unionMirror().end());
  const int hm = meta.heatmapSize();
  for (int v = 0; v < 2; ++v) {
    std::vector<float> back;
    tp::unflipHeatmaps(maps[v], meta.channels, hm, meta.heatmap_stride, mirror, back);
    ASSERT_EQ(b[v].heatmaps.size(), back.size());
    float worst = 0;
    for (size_t i = 0; i < back.size(); ++i)
      worst = std::max(worst, std::abs(b[v].heatmaps[i] - 0.5f * (a[v].heatmaps[i] + back[i])));
    EXPECT_LT(worst, 1e-5f) << "view " << v;
    EXPECT_NE(a[v].heatmaps, b[v].heatmaps);
  }
  EXPECT_GT(flipped.lastStageTimes().inference_ms, 0.0);

  // A world-frame model has no mirrored rays: refused, naming the option.
  tp::PairFusion world(world_net_, options);
  try {
    world.run(input[0], input[1]);
    ADD_FAILURE() << "flip_test on a world-frame model should throw";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("flip_test"), std::string::npos) << e.what();
  }
}

TEST_F(PipelineNetwork, PipelineRunsEveryPairAndSkipsMissingViews) {
  const auto cameras = rigCameras(Eigen::Isometry3d::Identity());
  auto input = views(cameras, Eigen::Vector3d(0, 0, 0.95));
  tp::Pipeline pipeline(world_net_, {{0, 2}, {1, 3}});
  const tp::FrameOutput full = pipeline.process(input);
  ASSERT_EQ(full.views.size(), 4u);
  for (int i = 0; i < 4; ++i) {
    EXPECT_EQ(full.views[i].camera_name, cameras[i].name());
    EXPECT_EQ(full.views[i].joints.size(), static_cast<size_t>(tp::kNumJoints));
  }
  ASSERT_EQ(full.skeleton.joints.size(), static_cast<size_t>(tp::kNumJoints));
  for (const auto& joint : full.skeleton.joints) EXPECT_LE(joint.num_views, 4);

  // The pipeline's pair step is exactly PairFusion on that pair.
  tp::PairFusion fusion(world_net_);
  const auto direct = fusion.run(input[1], input[3]);
  for (int j = 0; j < tp::kNumJoints; ++j) {
    EXPECT_DOUBLE_EQ(full.views[1].joints[j].x, direct[0].joints[j].x);
    EXPECT_DOUBLE_EQ(full.views[3].joints[j].y, direct[1].joints[j].y);
  }

  // cam4 missing: its pair (cam2, cam4) is skipped and cam1+cam3 still triangulate.
  input[3].image = nullptr;
  const tp::FrameOutput partial = pipeline.process(input);
  EXPECT_TRUE(partial.views[1].joints.empty());
  EXPECT_TRUE(partial.views[3].joints.empty());
  EXPECT_EQ(partial.views[0].joints.size(), static_cast<size_t>(tp::kNumJoints));
  for (const auto& joint : partial.skeleton.joints) EXPECT_LE(joint.num_views, 2);
}

TEST_F(PipelineNetwork, BadInputsNameTheCamera) {
  const auto cameras = rigCameras(Eigen::Isometry3d::Identity());
  auto input = views(cameras, Eigen::Vector3d(0, 0, 0.95));
  tp::PairFusion fusion(world_net_);
  cv::Mat small(50, 50, CV_8UC3, cv::Scalar(0, 0, 0));
  tp::ViewInput bad = input[0];
  bad.image = &small;
  try {
    fusion.run(bad, input[2]);
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("cam1"), std::string::npos) << e.what();
  }
  tp::ViewInput wrong_crop = input[2];
  wrong_crop.crop = tp::Crop(Eigen::Vector2d(80, 60), 100, kImageSize * 2);
  EXPECT_THROW(fusion.run(input[0], wrong_crop), std::invalid_argument);
  cv::Mat gray(kHeight, kWidth, CV_8UC1, cv::Scalar(0));
  bad.image = &gray;
  EXPECT_THROW(fusion.run(bad, input[2]), std::invalid_argument);
  EXPECT_THROW(tp::PairFusion(nullptr), std::invalid_argument);
  EXPECT_THROW(tp::Pipeline(world_net_, {{0, 0}}), std::invalid_argument);
  tp::Pipeline pipeline(world_net_, {{0, 7}});
  EXPECT_THROW(pipeline.process(input), std::invalid_argument);
}

TEST(TriangulateViews, RecoversAProjectedSkeletonAndToleratesTooFewViews) {
  const auto cameras = rigCameras(Eigen::Isometry3d::Identity());
  const auto truth = standingSkeleton();
  std::vector<tp::View2D> views;
  for (const auto& camera : cameras) {
    tp::View2D view{&camera, {}};
    for (const auto& p : truth) {
      const Eigen::Vector2d uv = camera.project(p);
      tp::Joint2D joint;
      joint.x = uv.x();
      joint.y = uv.y();
      joint.confidence = 0.9f;
      joint.valid = true;
      view.joints.push_back(joint);
    }
    views.push_back(view);
  }
  tp::TriangulationOptions options;
  const tp::Skeleton3DEstimate skeleton = tp::triangulateViews(views, options);
  ASSERT_TRUE(skeleton.valid);
  for (int j = 0; j < tp::kNumJoints; ++j) {
    EXPECT_TRUE(skeleton.joints[j].valid) << j;
    EXPECT_LT((skeleton.joints[j].position - truth[j]).norm(), 1e-6) << tp::jointNames()[j];
    EXPECT_EQ(skeleton.joints[j].num_views, 4);
  }
  EXPECT_LT((skeleton.root - truth[0]).norm(), 1e-6);

  // Root not seen: the root falls back to the hip midpoint.
  auto no_root = views;
  for (auto& view : no_root) view.joints[0].valid = false, view.joints[0].confidence = 0;
  const auto fallback = tp::triangulateViews(no_root, options);
  EXPECT_TRUE(fallback.valid);
  EXPECT_FALSE(fallback.joints[0].valid);
  EXPECT_LT((fallback.root - 0.5 * (truth[1] + truth[4])).norm(), 1e-6);

  // One view (or one with a wrong joint count): an invalid skeleton, no exception.
  EXPECT_FALSE(tp::triangulateViews({views[0]}, options).valid);
  auto broken = views[1];
  broken.joints.pop_back();
  EXPECT_FALSE(tp::triangulateViews({views[0], broken}, options).valid);
  EXPECT_EQ(tp::triangulateViews({}, options).joints.size(), static_cast<size_t>(tp::kNumJoints));
}

TEST(BodyPose, Rep155AxesFromHipsAndNeck) {
  tp::Skeleton3DEstimate skeleton;
  skeleton.joints.resize(tp::kNumJoints);
  const auto truth = standingSkeleton();
  for (int j = 0; j < tp::kNumJoints; ++j) {
    skeleton.joints[j].position = truth[j];
    skeleton.joints[j].valid = true;
  }
  skeleton.root = truth[0];
  skeleton.valid = true;
  const Eigen::Isometry3d pose = tp::bodyPose(skeleton);
  EXPECT_LT((pose.translation() - Eigen::Vector3d(0, 0, 0.93)).norm(), 1e-9);  // hip midpoint
  EXPECT_LT((pose.linear().col(2) - Eigen::Vector3d::UnitZ()).norm(), 1e-9);   // up
  EXPECT_LT((pose.linear().col(1) - Eigen::Vector3d::UnitY()).norm(), 1e-9);   // body's left
  EXPECT_LT((pose.linear().col(0) - Eigen::Vector3d::UnitX()).norm(), 1e-9);   // facing +x
  EXPECT_NEAR(pose.linear().determinant(), 1.0, 1e-12);

  // Person turned by 90 degrees about z: the frame turns with it.
  const Eigen::AngleAxisd turn(M_PI / 2, Eigen::Vector3d::UnitZ());
  for (int j = 0; j < tp::kNumJoints; ++j) skeleton.joints[j].position = turn * truth[j];
  const Eigen::Isometry3d turned = tp::bodyPose(skeleton);
  EXPECT_LT((turned.linear().col(0) - Eigen::Vector3d::UnitY()).norm(), 1e-9);

  // No neck: position only, world axes.
  skeleton.joints[tp::jointIndex("neck")].valid = false;
  EXPECT_TRUE(tp::bodyPose(skeleton).linear().isIdentity(1e-12));
}

TEST(CropPolicy, FullFrameThenFeedbackThenRoiWithTimeouts) {
  const auto cameras = rigCameras(Eigen::Isometry3d::Identity());
  tp::CropPolicyOptions options;
  options.track_timeout = 0.5;
  options.roi_timeout = 0.2;
  options.roi_scale = 1.5;
  tp::CropPolicy policy(options);
  tp::CropSource source;
  const tp::Crop first = policy.choose(cameras[0], kImageSize, 10.0, &source);
  EXPECT_EQ(source, tp::CropSource::kFullFrame);
  EXPECT_DOUBLE_EQ(first.side(), kWidth);
  EXPECT_DOUBLE_EQ(first.centre().x(), kWidth / 2.0);

  const Eigen::Vector3d root(0.1, 0.2, 0.95);
  policy.setRoot(root, 10.0);
  const tp::Crop feedback = policy.choose(cameras[0], kImageSize, 10.3, &source);
  EXPECT_EQ(source, tp::CropSource::kFeedback);
  const tp::Crop expected = tp::Crop::fromRoot(cameras[0], root, kImageSize);
  EXPECT_DOUBLE_EQ(feedback.side(), expected.side());
  EXPECT_DOUBLE_EQ(feedback.centre().y(), expected.centre().y());

  policy.choose(cameras[0], kImageSize, 10.6, &source);  // track too old
  EXPECT_EQ(source, tp::CropSource::kFullFrame);
  policy.choose(cameras[0], kImageSize, 2.0, &source);  // bag looped: far in the past
  EXPECT_EQ(source, tp::CropSource::kFullFrame);

  policy.setRoi("cam1", cv::Rect2d(40, 20, 30, 60), 10.0);
  const tp::Crop roi = policy.choose(cameras[0], kImageSize, 10.1, &source);
  EXPECT_EQ(source, tp::CropSource::kRoi);
  EXPECT_DOUBLE_EQ(roi.side(), 90.0);
  EXPECT_DOUBLE_EQ(roi.centre().x(), 55.0);
  EXPECT_DOUBLE_EQ(roi.centre().y(), 50.0);
  policy.choose(cameras[1], kImageSize, 10.1, &source);  // other camera: feedback
  EXPECT_EQ(source, tp::CropSource::kFeedback);
  policy.choose(cameras[0], kImageSize, 10.3, &source);  // ROI stale, track fresh
  EXPECT_EQ(source, tp::CropSource::kFeedback);
  policy.setRoi("cam1", cv::Rect2d(0, 0, 0, 0), 10.3);  // empty ROI clears it
  policy.choose(cameras[0], kImageSize, 10.3, &source);
  EXPECT_EQ(source, tp::CropSource::kFeedback);

  policy.setRoot(Eigen::Vector3d(30, 30, 0.95), 10.3);  // behind / outside the camera
  policy.choose(cameras[0], kImageSize, 10.3, &source);
  EXPECT_EQ(source, tp::CropSource::kFullFrame);
  policy.reset();
  EXPECT_FALSE(policy.hasRoot());

  options.track_timeout = 0;
  EXPECT_THROW(tp::CropPolicy bad(options), std::invalid_argument);
}

TEST(PoseFile, RoundTripsAndEvaluatesMpjpeAndJdr) {
  const auto truth = standingSkeleton();
  tp::PoseFile gt, pred;
  for (const auto& name : tp::jointNames()) gt.joint_names.push_back(name);
  pred.joint_names = gt.joint_names;
  for (int f = 0; f < 2; ++f) {
    tp::FrameRecord g;
    g.id = std::to_string(f);
    g.joints_3d = truth;
    tp::ViewRecord gv;
    for (int j = 0; j < tp::kNumJoints; ++j) gv.joints_2d.emplace_back(100 + j, 50);
    gv.visible.assign(tp::kNumJoints, true);
    if (f == 1) gv.visible[5] = false;
    g.views["cam1"] = gv;
    gt.frames.push_back(g);

    tp::FrameRecord p;
    p.id = std::to_string(f);
    p.joints_3d = truth;
    p.num_views.assign(tp::kNumJoints, 2);
    p.confidence.assign(tp::kNumJoints, 0.5f);
    // Frame 0: every joint 10 mm off; frame 1: 30 mm off, and the head not triangulated.
    for (auto& x : p.joints_3d) x.z() += f == 0 ? 0.010 : 0.030;
    if (f == 1) {
      p.joints_3d[10] = Eigen::Vector3d::Constant(std::nan(""));
      p.num_views[10] = 0;
    }
    tp::ViewRecord pv = gv;
    pv.visible.clear();
    pv.confidence.assign(tp::kNumJoints, 0.7f);
    pv.joints_2d[3].x() += 20.0;  // missed in both frames
    pv.joints_2d[4].x() += 12.0;  // within 12.8 px
    pv.has_crop = true;
    pv.crop = cv::Rect2d(1, 2, 3, 3);
    p.views["cam1"] = pv;
    pred.frames.push_back(p);
  }
  tp::FrameRecord extra;
  extra.id = "99";
  pred.frames.push_back(extra);

  const tp::PoseFile reread = tp::parsePoseFile(tp::formatPoseFile(pred), "memory");
  ASSERT_EQ(reread.frames.size(), 3u);
  EXPECT_EQ(reread.frames[1].num_views[10], 0);
  EXPECT_TRUE(std::isnan(reread.frames[1].joints_3d[10].x()));
  EXPECT_DOUBLE_EQ(reread.frames[0].views.at("cam1").crop.width, 3.0);
  EXPECT_NEAR(reread.frames[0].joints_3d[2].z(), truth[2].z() + 0.01, 1e-12);

  const tp::Evaluation ev = tp::evaluate(reread, gt, tp::jdrThreshold(256));
  EXPECT_DOUBLE_EQ(tp::jdrThreshold(256), 12.8);
  EXPECT_EQ(ev.frames, 2);
  EXPECT_EQ(ev.unmatched_frames, 1);
  EXPECT_EQ(ev.missing_joints, 1);
  EXPECT_NEAR(ev.mpjpe_mm, 20.0, 1e-6);
  EXPECT_NEAR(ev.mpjpe_per_joint_mm[0], 20.0, 1e-6);
  EXPECT_NEAR(ev.mpjpe_per_joint_mm[10], 10.0, 1e-6);
  EXPECT_EQ(ev.occluded_frames, 1);
  EXPECT_NEAR(ev.mpjpe_occluded_mm, 30.0, 1e-6);
  EXPECT_EQ(ev.jdr_views, 2);
  EXPECT_DOUBLE_EQ(ev.jdr_per_joint[3], 0.0);
  EXPECT_DOUBLE_EQ(ev.jdr_per_joint[4], 1.0);
  EXPECT_NEAR(ev.jdr, 16.0 / 17.0, 1e-12);
  EXPECT_NEAR(ev.jdr_visible, 31.0 / 33.0, 1e-12);  // joint 5 of frame 1 is occluded
  const std::string line = tp::toJsonLine(ev);
  EXPECT_EQ(line.find('\n'), std::string::npos);
  EXPECT_NE(line.find("\"mpjpe_mm\":20"), std::string::npos) << line;

  EXPECT_THROW(tp::parsePoseFile("{\"frames\": 3}", "bad.json"), std::runtime_error);
  try {
    tp::parsePoseFile(R"({"frames": [{"id": 4, "joints_3d": [[1, 2]]}]})", "bad.json");
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("bad.json: frame 4"), std::string::npos) << e.what();
  }
}

TEST(CropPolicy, LocaliserRootsAreReportedAndTrackingTimesOut) {
  const auto cameras = rigCameras(Eigen::Isometry3d::Identity());
  tp::CropPolicyOptions options;
  options.track_timeout = 1.0;
  tp::CropPolicy policy(options);
  const Eigen::Vector3d root(0.1, 0.2, 0.95);
  EXPECT_FALSE(policy.tracking(0.0));
  policy.setRoot(root, 10.0, tp::CropSource::kLocaliser);
  EXPECT_TRUE(policy.tracking(10.5));
  EXPECT_FALSE(policy.tracking(11.5));
  EXPECT_FALSE(policy.tracking(8.0));  // a bag loop: older images are just as stale
  tp::CropSource source = tp::CropSource::kFullFrame;
  const tp::Crop crop = policy.choose(cameras[0], kImageSize, 10.2, &source);
  EXPECT_EQ(source, tp::CropSource::kLocaliser);
  EXPECT_EQ(tp::toString(source), "localiser");
  EXPECT_DOUBLE_EQ(crop.side(), tp::Crop::fromRoot(cameras[0], root, kImageSize).side());
  policy.setRoot(root, 10.4);  // then a triangulated root: feedback again
  policy.choose(cameras[0], kImageSize, 10.5, &source);
  EXPECT_EQ(source, tp::CropSource::kFeedback);
  EXPECT_TRUE(policy.root().isApprox(root));
}

TEST(CropPolicy, ClearRootKeepsRoisAndHasRoiFollowsTheTimeout) {
  const auto cameras = rigCameras(Eigen::Isometry3d::Identity());
  tp::CropPolicyOptions options;
  options.roi_timeout = 0.2;
  tp::CropPolicy policy(options);
  policy.setRoot(Eigen::Vector3d(0.1, 0.2, 0.95), 10.0);
  policy.setRoi("cam1", cv::Rect2d(40, 20, 30, 60), 10.0);
  EXPECT_TRUE(policy.hasRoi("cam1", 10.1));
  EXPECT_FALSE(policy.hasRoi("cam1", 10.3));
  EXPECT_FALSE(policy.hasRoi("cam2", 10.1));
  policy.clearRoot();
  EXPECT_FALSE(policy.tracking(10.0));
  EXPECT_TRUE(policy.hasRoi("cam1", 10.1));
  tp::CropSource source;
  policy.choose(cameras[1], kImageSize, 10.0, &source);
  EXPECT_EQ(source, tp::CropSource::kFullFrame);
}

// dynamic_reconfigure retunes a running policy: the new timeout and scale apply from the next
// choice on, the track and ROIs are kept, and a value it cannot use leaves the old options.
TEST(CropPolicy, SetOptionsRetunesAndRefusesWhatItCannotUse) {
  const auto cameras = rigCameras(Eigen::Isometry3d::Identity());
  tp::CropPolicy policy;
  policy.setRoi("cam1", cv::Rect2d(40, 20, 30, 60), 10.0);
  tp::CropSource source;
  EXPECT_DOUBLE_EQ(policy.choose(cameras[0], kImageSize, 10.1, &source).side(), 60.0);
  tp::CropPolicyOptions options = policy.options();
  options.roi_scale = 1.5;
  options.roi_timeout = 0.05;
  policy.setOptions(options);
  policy.choose(cameras[0], kImageSize, 10.1, &source);  // now older than the timeout
  EXPECT_EQ(source, tp::CropSource::kFullFrame);
  options.roi_timeout = 0.5;
  policy.setOptions(options);
  const tp::Crop roi = policy.choose(cameras[0], kImageSize, 10.1, &source);  // ROI kept
  EXPECT_EQ(source, tp::CropSource::kRoi);
  EXPECT_DOUBLE_EQ(roi.side(), 90.0);
  options.roi_scale = 0.0;
  EXPECT_THROW(policy.setOptions(options), std::invalid_argument);
  EXPECT_DOUBLE_EQ(policy.options().roi_scale, 1.5);
  EXPECT_DOUBLE_EQ(policy.choose(cameras[0], kImageSize, 10.1, &source).side(), 90.0);
}

TEST(CropPolicy, LocaliserTurnAndAnswer) {
  tp::CropPolicyOptions options;
  options.track_timeout = 1.0;
  tp::CropPolicy policy(options);
  const double never = -1e9;
  EXPECT_TRUE(policy.localiserDue({"cam1", "cam2"}, 10.0, never, 0.5));  // no track
  const Eigen::Vector3d root(0.1, 0.2, 0.95);
  EXPECT_TRUE(policy.applyLocaliser(&root, 10.0, 0.5));                  // seeds
  EXPECT_FALSE(policy.localiserDue({"cam1", "cam2"}, 10.2, 10.0, 0.5));  // tracking, not yet
  EXPECT_TRUE(policy.localiserDue({"cam1", "cam2"}, 10.6, 10.0, 0.5));   // time to confirm
  EXPECT_FALSE(policy.localiserDue({"cam1", "cam2"}, 10.6, 10.0, 0.0));  // never confirms
  const Eigen::Vector3d near = root + Eigen::Vector3d(0.2, 0, 0), far(2, 2, 0.9);
  EXPECT_FALSE(policy.applyLocaliser(&near, 10.6, 0.5));  // confirmed: the track stays
  EXPECT_TRUE(policy.root().isApprox(root));
  EXPECT_TRUE(policy.applyLocaliser(&far, 10.6, 0.5));  // elsewhere: re-seeded
  EXPECT_TRUE(policy.root().isApprox(far));
  EXPECT_FALSE(policy.applyLocaliser(nullptr, 10.7, 0.5));  // nobody: the track ends
  EXPECT_FALSE(policy.tracking(10.7));
  policy.setRoi("cam1", cv::Rect2d(40, 20, 30, 60), 10.7);
  policy.setRoi("cam2", cv::Rect2d(40, 20, 30, 60), 10.7);
  EXPECT_FALSE(policy.localiserDue({"cam1", "cam2"}, 10.8, never, 0.5));  // ROIs serve
  EXPECT_TRUE(policy.localiserDue({"cam1", "cam3"}, 10.8, never, 0.5));
}

TEST(PairFusion, CountsNonFiniteHeatmapValues) {
  const float inf = std::numeric_limits<float>::infinity();
  EXPECT_EQ(tp::countNonFinite({1.f, std::nanf(""), inf, -inf, 0.f}), 3u);
  EXPECT_EQ(tp::countNonFinite({}), 0u);
}
