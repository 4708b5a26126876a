// Cost of the left/right check against the triangulation it precedes: one JSON line per rig size
// (the H36M S9 cameras repeated to N views, a noisy skeleton with exchanged labels in some views),
// milliseconds per instant for triangulateSkeleton with and without the check, and their ratio.
#include <Eigen/Core>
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
    "with and without the left/right check, R runs each (default 300), and prints one JSON line\n"
    "per N: ms per instant, and the ratio checked / plain.\n";
const tp::Cli kCli{"benchmark_triangulation", kUsage};

std::vector<tp::View2D> noisyViews(const std::vector<tp::CameraModel>& cameras) {
  std::mt19937 rng(3);
  std::normal_distribution<double> noise(0.0, 3.0);
  std::vector<tp::View2D> views;
  for (size_t c = 0; c < cameras.size(); ++c) {
    tp::View2D view;
    view.camera = &cameras[c];
    for (int j = 0; j < tp::kNumJoints; ++j) {
      const Eigen::Vector3d X(0.1 * (j % 3) - 0.1, 0.04 * j - 0.3, 0.1 * j);
      const Eigen::Vector2d uv = cameras[c].project(X);
      tp::Joint2D joint;
      joint.x = uv.x() + noise(rng);
      joint.y = uv.y() + noise(rng);
      joint.confidence = 0.5f + 0.03f * static_cast<float>(j % 10);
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
    tp::TriangulationOptions plain, checked;
    plain.left_right_check = false;
    msPerInstant(views, checked, 10);  // warm-up
    const double plain_ms = msPerInstant(views, plain, runs);
    const double checked_ms = msPerInstant(views, checked, runs);
    std::cout << "{\"views\": " << n << ", \"plain_ms\": " << plain_ms
              << ", \"checked_ms\": " << checked_ms << ", \"ratio\": " << checked_ms / plain_ms
              << "}" << std::endl;
  }
  return 0;
}
