// Cost of the left/right and bone-length checks against the triangulation they go with: one JSON
// line per rig size (the H36M S9 cameras repeated to N views, a noisy standing skeleton with
// exchanged labels in some views and wrists and ankles a metre off in others), milliseconds
// per instant for triangulateSkeleton without either check, with the left/right check, and with
// both (the defaults), and the ratios to the plain one.
#include <Eigen/Core>
#include <algorithm>
#include <chrono>
#include <iostream>
#include <random>
#include <string>
#include <vector>

#include "cli.h"
#include "transfusion_pose/left_right.h"
#include "transfusion_pose/rig.h"
#include "transfusion_pose/skeleton.h"
#include "transfusion_pose/triangulation.h"

namespace tp = transfusion_pose;

namespace {

const char* kUsage =
    "usage: benchmark_triangulation [--views N ...] [--runs R]\n"
    "\n"
    "Times triangulateSkeleton on N views (default 2 4 8; the H36M S9 rig's cameras repeated)\n"
    "without checks, with the left/right check, and with both it and the bone-length check (the\n"
    "defaults; wrists and ankles are a metre off in every third view, so it searches for them), R\n"
    "runs each (default 300), and prints one JSON line per N: ms per instant, the ratios to the\n"
    "plain triangulation, and the joints the bone check solved again or left.\n";
const tp::Cli kCli{"benchmark_triangulation", kUsage};

// A standing skeleton (metres, z up), joint order of skeleton.h.
const std::vector<Eigen::Vector3d>& standing() {
  static const std::vector<Eigen::Vector3d> X = {
      {0.10, 0.20, 0.95}, {0.00, 0.20, 0.95}, {0.00, 0.22, 0.50},  {0.00, 0.25, 0.08},
      {0.20, 0.20, 0.95}, {0.20, 0.18, 0.50}, {0.20, 0.15, 0.08},  {0.10, 0.21, 1.18},
      {0.10, 0.22, 1.45}, {0.10, 0.12, 1.55}, {0.10, 0.20, 1.68},  {0.28, 0.22, 1.42},
      {0.35, 0.15, 1.15}, {0.40, 0.05, 0.92}, {-0.08, 0.22, 1.42}, {-0.15, 0.28, 1.15},
      {-0.12, 0.05, 1.00}};
  return X;
}

// 3 px noise; every third view (from the second) has the knees' labels exchanged, and every third
// (from the third) sees the wrists and ankles a metre away with more confidence than the others,
// so that the bone-length check searches for all four: the checks' worst case.
std::vector<tp::View2D> noisyViews(const std::vector<tp::CameraModel>& cameras) {
  std::mt19937 rng(3);
  std::normal_distribution<double> noise(0.0, 3.0);
  const std::vector<int> ends = {tp::jointIndex("lwri"), tp::jointIndex("rwri"),
                                 tp::jointIndex("lank"), tp::jointIndex("rank")};
  std::vector<tp::View2D> views;
  for (size_t c = 0; c < cameras.size(); ++c) {
    tp::View2D view;
    view.camera = &cameras[c];
    for (int j = 0; j < tp::kNumJoints; ++j) {
      const bool away = c % 3 == 2 && std::find(ends.begin(), ends.end(), j) != ends.end();
      const Eigen::Vector3d X =
          standing()[j] + (away ? Eigen::Vector3d(0.0, -1.0, 0.3) : Eigen::Vector3d::Zero());
      const Eigen::Vector2d uv = cameras[c].project(X);
      tp::Joint2D joint;
      joint.x = uv.x() + noise(rng);
      joint.y = uv.y() + noise(rng);
      joint.confidence = away ? 0.95f : 0.5f + 0.03f * static_cast<float>(j % 10);
      joint.valid = true;
      view.joints.push_back(joint);
    }
    if (c % 3 == 1)
      std::swap(view.joints[tp::jointIndex("lkne")], view.joints[tp::jointIndex("rkne")]);
    views.push_back(view);
  }
  return views;
}

double msPerInstant(const std::vector<tp::View2D>& views, const tp::TriangulationOptions& options,
                    int runs) {
  int valid = 0;
  const auto start = std::chrono::steady_clock::now();
  for (int r = 0; r < runs; ++r) valid += tp::triangulateSkeleton(views, options).valid;
  const double ms =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  if (valid != runs) std::cerr << "benchmark_triangulation: some skeletons were invalid\n";
  return ms / runs;
}

}  // namespace

int main(int argc, char** argv) {
  std::vector<int> sizes;
  int runs = 300;
  for (int i = 1; i < argc; ++i) {
    const std::string flag = argv[i];
    if (flag == "-h" || flag == "--help") {
      std::cout << kUsage;
      return 0;
    }
    if (i + 1 >= argc) kCli.usageError(flag + ": missing value");
    if (flag == "--views") {
      while (i + 1 < argc && std::string(argv[i + 1]).rfind("--", 0) != 0) {
        const int n = kCli.parseInt(flag, argv[++i]);
        if (n < 2) kCli.usageError("--views: at least 2, got " + std::to_string(n));
        sizes.push_back(n);
      }
    } else if (flag == "--runs") {
      runs = kCli.parseInt(flag, argv[++i]);
      if (runs < 1) kCli.usageError("--runs: at least 1");
    } else {
      kCli.usageError("unknown flag " + flag);
    }
  }
  if (sizes.empty()) sizes = {2, 4, 8};
  const tp::Rig rig =
      tp::loadRig(std::string(TRANSFUSION_POSE_SOURCE_DIR) + "/config/rigs/h36m_s9.yaml");
  for (const int n : sizes) {
    std::vector<tp::CameraModel> cameras;
    for (int c = 0; c < n; ++c) cameras.push_back(rig.cameras[c % rig.cameras.size()].model());
    const auto views = noisyViews(cameras);
    tp::TriangulationOptions plain, checked, defaults;
    plain.left_right_check = false;
    plain.max_bone_ratio = 0;
    checked.max_bone_ratio = 0;
    msPerInstant(views, defaults, 10);  // warm-up
    const double plain_ms = msPerInstant(views, plain, runs);
    const double checked_ms = msPerInstant(views, checked, runs);
    const double defaults_ms = msPerInstant(views, defaults, runs);
    const tp::Skeleton3DEstimate estimate = tp::triangulateSkeleton(views, defaults);
    std::cout << "{\"views\": " << n << ", \"plain_ms\": " << plain_ms
              << ", \"checked_ms\": " << checked_ms << ", \"ratio\": " << checked_ms / plain_ms
              << ", \"defaults_ms\": " << defaults_ms
              << ", \"defaults_ratio\": " << defaults_ms / plain_ms
              << ", \"bone_corrections\": " << estimate.bone_corrections
              << ", \"implausible_bones\": " << estimate.implausible_bones << "}" << std::endl;
  }
  return 0;
}
