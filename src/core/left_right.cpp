#include "transfusion_pose/left_right.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <utility>

#include "transfusion_pose/skeleton.h"

namespace transfusion_pose {
namespace {

constexpr double kExchangeCost = 0.5;  // of the truncation, per exchanged label

struct Candidate {
  int view;
  const CameraModel* camera;
  Eigen::Vector2d pixel[2];  // distorted: [0] the left label, [1] the right label
  // The label's ray in the weighted midpoint's normal equations (triangulateMidpoint):
  // A = w (I - d d^T), b = A c.
  Eigen::Matrix3d A[2];
  Eigen::Vector3d b[2];
  // The labels' mean confidence, in the solve and in the cost. rayWeight() of it (the main
  // solve's weight) was measured level with it (session 38: selection split 39.04 vs 39.01 mm).
  double weight;
  double side;  // crop side (px): errors count in fractions of it
};

// Sum over the candidates of weight x truncated relative reprojection error (fractions of the
// view's crop side) of one side, with the labels of the views in `exchanged` swapped; the point is
// the weighted ray midpoint of the chosen labels (the views' normal equations summed: one 3x3
// solve per combination).
double sideCost(const std::vector<Candidate>& c, uint64_t exchanged, int side, double truncation) {
  Eigen::Matrix3d A = Eigen::Matrix3d::Zero();
  Eigen::Vector3d b = Eigen::Vector3d::Zero();
  for (size_t i = 0; i < c.size(); ++i) {
    const int label = (exchanged >> i & 1u) ? 1 - side : side;
    A += c[i].A[label];
    b += c[i].b[label];
  }
  const Eigen::Vector3d X = A.ldlt().solve(b);
  double cost = 0.0;
  for (size_t i = 0; i < c.size(); ++i) {
    const Eigen::Vector2d& seen = c[i].pixel[(exchanged >> i & 1u) ? 1 - side : side];
    const double e =
        X.allFinite() ? (c[i].camera->project(X) - seen).norm() / c[i].side : truncation;
    cost += c[i].weight * (std::isfinite(e) ? std::min(e, truncation) : truncation);
  }
  return cost;
}

// Geometry of both sides plus the exchange penalty of combination m or of its complement (the
// same geometry, the sides renamed), whichever is cheaper; *chosen gets that one.
double combinationCost(const std::vector<Candidate>& c, uint64_t m, double truncation,
                       uint64_t* chosen) {
  const int n = static_cast<int>(c.size());
  const uint64_t all = n >= 64 ? ~uint64_t{0} : (uint64_t{1} << n) - 1u;
  double penalty = 0.0, complement = 0.0;
  for (int i = 0; i < n; ++i)
    ((m >> i & 1u) ? penalty : complement) += kExchangeCost * truncation * c[i].weight;
  *chosen = penalty <= complement ? m : (all & ~m);
  return sideCost(c, m, 0, truncation) + sideCost(c, m, 1, truncation) +
         std::min(penalty, complement);
}

// Every combination with the first view's bit fixed (the complement covers the rest).
uint64_t exhaustiveBest(const std::vector<Candidate>& c, double truncation) {
  const int n = static_cast<int>(c.size());
  uint64_t best = 0;
  double best_cost = 0.0;
  for (uint64_t mask = 0; mask < (uint64_t{1} << (n - 1)); ++mask) {
    uint64_t chosen = 0;
    const double cost = combinationCost(c, mask << 1, truncation, &chosen);
    if (mask == 0 || cost < best_cost) {
      best = chosen;
      best_cost = cost;
    }
  }
  return best;
}

// Too many views for every combination: from the network's labels, the single exchange that
// lowers the cost most, while one does (a local minimum; a minority of exchanged views, the
// network's failure, is undone one view at a time).
uint64_t greedyBest(const std::vector<Candidate>& c, double truncation) {
  const int n = static_cast<int>(c.size());
  uint64_t current = 0;  // the network's labels: its own naming (no exchange, no penalty)
  double cost = combinationCost(c, current, truncation, &current);
  for (int pass = 0; pass < n; ++pass) {
    uint64_t best = current;
    double best_cost = cost;
    for (int i = 0; i < n; ++i) {
      uint64_t named = 0;
      const double trial = combinationCost(c, current ^ (uint64_t{1} << i), truncation, &named);
      if (trial < best_cost) {
        best = named;
        best_cost = trial;
      }
    }
    if (best_cost >= cost) break;
    current = best;
    cost = best_cost;
  }
  return current;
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
  const double truncation = options.max_reprojection_fraction > 0
                                ? options.max_reprojection_fraction
                                : kFallbackReprojectionFraction;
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
      Candidate c{v,
                  view.camera,
                  {},
                  {},
                  {},
                  weighted ? 0.5 * (l.confidence + r.confidence) : 1.0,
                  cropSide(view)};
      if (!(c.side > 0)) continue;  // no scale to judge its errors by
      c.pixel[0] = Eigen::Vector2d(l.x, l.y);
      c.pixel[1] = Eigen::Vector2d(r.x, r.y);
      bool finite = true;
      for (int s = 0; s < 2; ++s) {
        const Eigen::Vector3d d = view.camera->pixelToRay(c.pixel[s]);
        finite = finite && d.allFinite() && d.norm() > 0;
        c.A[s] = c.weight * (Eigen::Matrix3d::Identity() - d * d.transpose());
        c.b[s] = c.A[s] * view.camera->centre();
      }
      if (finite) candidates.push_back(c);
    }
    const int n = static_cast<int>(candidates.size());
    if (n < 2 || n > kMaxLeftRightGreedyViews) continue;
    const uint64_t best = n <= kMaxLeftRightViews ? exhaustiveBest(candidates, truncation)
                                                  : greedyBest(candidates, truncation);
    for (int i = 0; i < n; ++i)
      if (best >> i & 1u) {
        std::swap(views[candidates[i].view].joints[left], views[candidates[i].view].joints[right]);
        ++exchanges;
      }
  }
  return exchanges;
}

}  // namespace transfusion_pose
