#include "transfusion_pose/left_right.h"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <utility>

#include "transfusion_pose/skeleton.h"

namespace transfusion_pose {
namespace {

constexpr double kDefaultTruncation = 20.0;  // px, when max_reprojection_error is off
constexpr double kExchangeCost = 0.5;        // of the truncation, per exchanged label

struct Candidate {
  int view;
  const CameraModel* camera;
  Eigen::Vector2d pixel[2];   // distorted: [0] the left label, [1] the right label
  Eigen::Matrix4d normal[2];  // the label's two weighted DLT rows r as the sum of r^T r
  double weight;
};

// The DLT rows of one undistorted pixel (pixel units and confidence weights, as triangulateDlt
// builds them) as their 4x4 normal-equation contribution.
Eigen::Matrix4d normalRows(const Eigen::Matrix<double, 3, 4>& P, const Eigen::Vector2d& u,
                           double weight) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Zero();
  for (int k = 0; k < 2; ++k) {
    const Eigen::RowVector4d r = weight * (u(k) * P.row(2) - P.row(k));
    m += r.transpose() * r;
  }
  return m;
}

// Sum over the candidates of weight x truncated reprojection error of one side, with the labels
// of the views in `exchanged` swapped; the point from the smallest eigenvector of the summed
// normal matrix (the DLT solution, cheaper than an SVD per combination).
double sideCost(const std::vector<Candidate>& c, unsigned exchanged, int side, double truncation) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Zero();
  for (size_t i = 0; i < c.size(); ++i) m += c[i].normal[(exchanged >> i & 1u) ? 1 - side : side];
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix4d> solver(m);
  const Eigen::Vector4d h = solver.eigenvectors().col(0);
  const Eigen::Vector3d X = h.head<3>() / h(3);
  double cost = 0.0;
  for (size_t i = 0; i < c.size(); ++i) {
    const Eigen::Vector2d& seen = c[i].pixel[(exchanged >> i & 1u) ? 1 - side : side];
    const double e = X.allFinite() ? (c[i].camera->project(X) - seen).norm() : truncation;
    cost += c[i].weight * (std::isfinite(e) ? std::min(e, truncation) : truncation);
  }
  return cost;
}

}  // namespace

const std::vector<std::pair<int, int>>& leftRightPairs() {
  static const std::vector<std::pair<int, int>> pairs = [] {
    std::vector<std::pair<int, int>> p;
    for (const char* limb : {"hip", "kne", "ank", "sho", "elb", "wri"})
      p.emplace_back(jointIndex(std::string("l") + limb), jointIndex(std::string("r") + limb));
    return p;
  }();
  return pairs;
}

int assignLeftRight(std::vector<View2D>& views, const TriangulationOptions& options) {
  const double truncation =
      options.max_reprojection_error > 0 ? options.max_reprojection_error : kDefaultTruncation;
  const bool weighted = options.rule == TriangulationOptions::ViewRule::kWeighted;
  int exchanges = 0;
  std::vector<Candidate> candidates;
  for (const auto& [left, right] : leftRightPairs()) {
    candidates.clear();
    for (int v = 0; v < static_cast<int>(views.size()); ++v) {
      const View2D& view = views[v];
      if (!view.camera || static_cast<int>(view.joints.size()) != kNumJoints) continue;
      const Joint2D &l = view.joints[left], &r = view.joints[right];
      if (!jointQualifies(l, options) || !jointQualifies(r, options)) continue;
      Candidate c{v, view.camera, {}, {}, weighted ? 0.5 * (l.confidence + r.confidence) : 1.0};
      c.pixel[0] = Eigen::Vector2d(l.x, l.y);
      c.pixel[1] = Eigen::Vector2d(r.x, r.y);
      const Eigen::Matrix<double, 3, 4> P = view.camera->projectionMatrix();
      bool finite = true;
      for (int s = 0; s < 2; ++s) {
        const Eigen::Vector2d u = view.camera->undistortPixel(c.pixel[s]);
        finite = finite && u.allFinite();
        c.normal[s] = normalRows(P, u, c.weight);
      }
      if (finite) candidates.push_back(c);
    }
    const int n = static_cast<int>(candidates.size());
    if (n < 2 || n > kMaxLeftRightViews) continue;
    // Exchanging every view's labels only renames the sides: the geometry of a combination and of
    // its complement is the same, so the first view's bit is fixed and the cheaper penalty taken.
    const unsigned all = (1u << n) - 1u;
    unsigned best = 0;
    double best_cost = 0.0;
    for (unsigned mask = 0; mask < (1u << (n - 1)); ++mask) {
      const unsigned m = mask << 1;
      double penalty = 0.0, complement = 0.0;
      for (int i = 0; i < n; ++i)
        ((m >> i & 1u) ? penalty : complement) += kExchangeCost * truncation * candidates[i].weight;
      const double geometry =
          sideCost(candidates, m, 0, truncation) + sideCost(candidates, m, 1, truncation);
      const unsigned chosen = penalty <= complement ? m : (all & ~m);
      const double cost = geometry + std::min(penalty, complement);
      if (mask == 0 || cost < best_cost) {
        best = chosen;
        best_cost = cost;
      }
    }
    for (int i = 0; i < n; ++i)
      if (best >> i & 1u) {
        std::swap(views[candidates[i].view].joints[left], views[candidates[i].view].joints[right]);
        ++exchanges;
      }
  }
  return exchanges;
}

}  // namespace transfusion_pose
