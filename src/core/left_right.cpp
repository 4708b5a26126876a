#include "transfusion_pose/left_right.h"

#include <algorithm>
#include <cmath>
#include <utility>

#include "transfusion_pose/skeleton.h"

namespace transfusion_pose {
namespace {

constexpr double kDefaultTruncation = 20.0;  // px, when max_reprojection_error is off
constexpr double kExchangeCost = 0.5;        // of the truncation, per exchanged label

bool qualifies(const Joint2D& j, const TriangulationOptions& o) {
  if (!(j.valid && std::isfinite(j.x) && std::isfinite(j.y) && std::isfinite(j.confidence)))
    return false;
  return o.rule == TriangulationOptions::ViewRule::kWeighted
             ? j.confidence >= o.min_confidence && j.confidence > 0
             : j.confidence > 0;
}

struct Candidate {
  int view;
  const CameraModel* camera;
  Eigen::Matrix<double, 3, 4> projection;
  Eigen::Vector2d pixel[2], undistorted[2];  // [0] left label, [1] right label
  double weight;
};

// Sum over the candidates of weight x truncated reprojection error of one side, with the labels
// of the views in `exchanged` swapped.
double sideCost(const std::vector<Candidate>& c, unsigned exchanged, int side, double truncation,
                std::vector<Eigen::Matrix<double, 3, 4>>& P, std::vector<Eigen::Vector2d>& px,
                std::vector<double>& w) {
  P.clear();
  px.clear();
  w.clear();
  for (size_t i = 0; i < c.size(); ++i) {
    P.push_back(c[i].projection);
    px.push_back(c[i].undistorted[(exchanged >> i & 1u) ? 1 - side : side]);
    w.push_back(c[i].weight);
  }
  const Eigen::Vector3d X = triangulateDlt(P, px, w);
  double cost = 0.0;
  for (size_t i = 0; i < c.size(); ++i) {
    const double e =
        X.allFinite()
            ? (c[i].camera->project(X) - c[i].pixel[(exchanged >> i & 1u) ? 1 - side : side]).norm()
            : truncation;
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
  std::vector<Eigen::Matrix<double, 3, 4>> P;
  std::vector<Eigen::Vector2d> px;
  std::vector<double> w;
  for (const auto& [left, right] : leftRightPairs()) {
    candidates.clear();
    for (int v = 0; v < static_cast<int>(views.size()); ++v) {
      const View2D& view = views[v];
      if (!view.camera || static_cast<int>(view.joints.size()) != kNumJoints) continue;
      const Joint2D &l = view.joints[left], &r = view.joints[right];
      if (!qualifies(l, options) || !qualifies(r, options)) continue;
      Candidate c{v, view.camera, view.camera->projectionMatrix(), {}, {}, 1.0};
      c.pixel[0] = Eigen::Vector2d(l.x, l.y);
      c.pixel[1] = Eigen::Vector2d(r.x, r.y);
      for (int s = 0; s < 2; ++s) c.undistorted[s] = view.camera->undistortPixel(c.pixel[s]);
      if (!c.undistorted[0].allFinite() || !c.undistorted[1].allFinite()) continue;
      if (weighted) c.weight = 0.5 * (l.confidence + r.confidence);
      candidates.push_back(c);
    }
    const int n = static_cast<int>(candidates.size());
    if (n < 2 || n > kMaxLeftRightViews) continue;
    unsigned best = 0;
    double best_cost = 0.0;
    for (unsigned mask = 0; mask < (1u << n); ++mask) {
      double cost = sideCost(candidates, mask, 0, truncation, P, px, w) +
                    sideCost(candidates, mask, 1, truncation, P, px, w);
      for (int i = 0; i < n; ++i)
        if (mask >> i & 1u) cost += kExchangeCost * truncation * candidates[i].weight;
      if (mask == 0 || cost < best_cost) {
        best = mask;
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
