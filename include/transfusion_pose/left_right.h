// Left/right labels per view. The network sometimes gives a limb's left and right joints the other
// way round in one view (a person seen from behind or from the side looks almost the same
// mirrored). Triangulated as labelled, such a view pulls both joints toward the middle: the 3D
// left and right limbs collapse onto one. Across views only one labelling is geometrically
// consistent, so the labels can be checked before triangulation.
#pragma once

#include <vector>

#include "transfusion_pose/triangulation.h"

namespace transfusion_pose {

// The (left, right) joint index pairs whose labels may be exchanged in a view: hips, knees,
// ankles, shoulders, elbows, wrists.
const std::vector<std::pair<int, int>>& leftRightPairs();

// For every pair, triangulates each combination of per-view exchanges of the two labels (views
// where both joints qualify under `options`' view rule) and keeps the one with the least
// confidence-weighted reprojection error in fractions of the view's crop side, each truncated at
// max_reprojection_fraction (kFallbackReprojectionFraction when that is off) and each exchange
// charged half of it times the view's confidence, so that the network's labels stand unless more
// confident views disagree. A combination and its complement differ only by which side is called
// left: of the two, the cheaper one is taken, and on a tie the first qualifying view keeps its
// labels. Exchanges the joints in `views` in place;
// returns how many (view, pair) labels it exchanged. Pairs seen by more than kMaxLeftRightViews
// views (2^(n-1) combinations) are checked greedily instead: single exchanges from the network's
// labels while one lowers the cost; pairs seen by more than kMaxLeftRightGreedyViews are left.
constexpr int kMaxLeftRightViews = 10;
constexpr int kMaxLeftRightGreedyViews = 64;
int assignLeftRight(std::vector<View2D>& views, const TriangulationOptions& options);

}  // namespace transfusion_pose
