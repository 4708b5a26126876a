#include "transfusion_pose/stand_in_pairs.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace transfusion_pose {

StandInPairs::StandInPairs(const Rig& rig, std::vector<std::pair<int, int>> pairs, double timeout)
    : pairs_(std::move(pairs)),
      timeout_(timeout),
      last_(rig.cameras.size(), 0.0),
      heard_(rig.cameras.size(), false) {
  if (!(timeout > 0)) throw std::invalid_argument("StandInPairs: timeout must be > 0");
  const int n = static_cast<int>(rig.cameras.size());
  for (const auto& p : pairs_)
    if (p.first < 0 || p.first >= n || p.second < 0 || p.second >= n || p.first == p.second)
      throw std::invalid_argument("StandInPairs: pair (" + std::to_string(p.first) + ", " +
                                  std::to_string(p.second) + ") is not two rig cameras");
  for (const RigCamera& c : rig.cameras) {
    // The optical axis (z of the optical frame) in world.
    axis_.push_back(c.world_T_cam.linear().col(2).normalized());
    centre_.push_back(c.world_T_cam.translation());
  }
}

void StandInPairs::heard(int camera, double stamp) {
  if (camera < 0 || static_cast<size_t>(camera) >= last_.size()) return;
  const auto now = std::chrono::steady_clock::now();
  // Just after time went back, images of the old timeline still in flight are stale: they would
  // make every camera of the new one look silent.
  if (restarted_ && now - restart_time_ < std::chrono::milliseconds(500) &&
      stamp > old_end_ - timeout_)
    return;
  if (any_ && stamp < newest_ - timeout_) {
    heard_.assign(heard_.size(), false);  // time went back: start over
    any_ = false;
    restarted_ = true;
    old_end_ = newest_;
    restart_time_ = now;
  }
  if (!any_ || stamp > newest_) newest_ = stamp;
  any_ = true;
  if (!heard_[camera] || stamp > last_[camera]) last_[camera] = stamp;
  heard_[camera] = true;
}

bool StandInPairs::alive(int camera) const {
  return camera >= 0 && static_cast<size_t>(camera) < last_.size() && heard_[camera] &&
         newest_ - last_[camera] <= timeout_;
}

double StandInPairs::cost(int orphan, int lost, int candidate) const {
  const auto angle = [this](int a, int b) {
    return std::acos(std::max(-1.0, std::min(1.0, axis_[a].dot(axis_[b]))));
  };
  const double lost_baseline = (centre_[orphan] - centre_[lost]).norm();
  const double baseline = (centre_[orphan] - centre_[candidate]).norm();
  // Radians first; the baseline (relative) breaks near-ties.
  return std::abs(angle(orphan, candidate) - angle(orphan, lost)) +
         0.1 * std::abs(baseline - lost_baseline) / std::max(lost_baseline, 1e-6);
}

std::vector<StandIn> StandInPairs::plan() const {
  std::vector<StandIn> out;
  const int n = static_cast<int>(last_.size());
  for (int c = 0; c < n; ++c) {
    if (!alive(c)) continue;
    bool in_pair = false, served = false;
    int lost = -1;
    for (const auto& p : pairs_) {
      if (p.first != c && p.second != c) continue;
      in_pair = true;
      const int other = p.first == c ? p.second : p.first;
      if (alive(other))
        served = true;
      else
        lost = other;
    }
    if (!in_pair || served) continue;
    StandIn best;
    double best_cost = std::numeric_limits<double>::infinity();
    for (int k = 0; k < n; ++k) {
      if (k == c || !alive(k)) continue;
      const double cst = cost(c, lost, k);
      if (cst < best_cost) {
        best_cost = cst;
        best = StandIn{c, k};
      }
    }
    if (best.partner >= 0) out.push_back(best);
  }
  return out;
}

}  // namespace transfusion_pose
