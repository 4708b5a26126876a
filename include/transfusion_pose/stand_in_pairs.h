// StandInPairs: a fusion pair needs both images, so when one camera of a pair goes silent its
// partner's views would be lost too. This tracks when each camera was last heard (by image stamp,
// so it works the same live and for bags at any rate) and, for a live camera whose every rig
// partner is silent, names a stand-in partner among the live cameras: the one whose geometry with
// it is closest to the lost pair's (angle between the optical axes, then baseline), so the
// network sees a pair like those it was trained on. A stand-in pair publishes only the orphan's
// view (the partner's comes from its own pair). Not thread-safe.
#pragma once

#include <chrono>
#include <utility>
#include <vector>

#include "transfusion_pose/rig.h"

namespace transfusion_pose {

struct StandIn {
  int orphan = -1, partner = -1;  // rig camera indices
  bool operator==(const StandIn& o) const { return orphan == o.orphan && partner == o.partner; }
};

class StandInPairs {
 public:
  // pairs: rig camera indices of the pairs this nodelet runs. timeout (s): a camera whose newest
  // stamp is this far behind the newest stamp of any camera is silent. Throws
  // std::invalid_argument for a bad index or timeout.
  StandInPairs(const Rig& rig, std::vector<std::pair<int, int>> pairs, double timeout);

  // A stamp far behind the newest (bag loop, time jump) restarts the bookkeeping.
  void heard(int camera, double stamp);
  bool alive(int camera) const;
  // One stand-in per orphan, in camera order; empty when every pair has both cameras.
  std::vector<StandIn> plan() const;

 private:
  double cost(int orphan, int lost, int candidate) const;

  std::vector<std::pair<int, int>> pairs_;
  std::vector<Eigen::Vector3d> axis_, centre_;
  double timeout_;
  std::vector<double> last_;
  std::vector<bool> heard_;
  bool any_ = false, restarted_ = false;
  double newest_ = 0, old_end_ = 0;
  std::chrono::steady_clock::time_point restart_time_;
};

}  // namespace transfusion_pose
