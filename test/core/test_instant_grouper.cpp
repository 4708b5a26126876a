// InstantGrouper: complete instants at once, partial ones after max_wait, silent cameras not
// waited for, order kept, late / duplicate / backward stamps, too few views.
#include <gtest/gtest.h>

#include <vector>

#include "transfusion_pose/instant_grouper.h"

using transfusion_pose::InstantGrouper;
using transfusion_pose::InstantGrouperOptions;

namespace {

using Grouper = InstantGrouper<int>;  // the view is a number the test can recognise
using Instants = std::vector<Grouper::Instant>;

}  // namespace

TEST(InstantGrouper, ACompleteInstantGoesOutAtOnce) {
  Grouper g(3, {});
  Instants out;
  g.add(0, 10.000, 1, 0.00, &out);
  g.add(1, 10.002, 2, 0.01, &out);  // within max_sync_diff: the same instant
  EXPECT_TRUE(out.empty());
  g.add(2, 10.001, 3, 0.02, &out);
  ASSERT_EQ(out.size(), 1u);
  EXPECT_EQ(out[0].count, 3);
  EXPECT_DOUBLE_EQ(out[0].stamp, 10.000);
  EXPECT_EQ(*out[0].views[2], 3);
}

TEST(InstantGrouper, APartialInstantGoesOutAfterMaxWait) {
  InstantGrouperOptions options;
  options.max_wait = 0.15;
  Grouper g(3, options);
  Instants out;
  g.add(0, 10.0, 1, 0.00, &out);
  g.add(1, 10.0, 2, 0.01, &out);
  g.poll(0.10, &out);
  EXPECT_TRUE(out.empty());
  g.poll(0.16, &out);
  ASSERT_EQ(out.size(), 1u);
  EXPECT_EQ(out[0].count, 2);
  EXPECT_FALSE(out[0].views[2].has_value());
}

TEST(InstantGrouper, ASilentCameraIsNotWaitedFor) {
  InstantGrouperOptions options;
  options.camera_timeout = 1.0;
  Grouper g(3, options);
  Instants out;
  for (int c = 0; c < 3; ++c) g.add(c, 10.0, c, 0.0, &out);
  out.clear();
  // Camera 2 stops; after camera_timeout the others' instants are complete without it.
  g.add(0, 12.0, 0, 1.5, &out);
  g.add(1, 12.0, 1, 1.5, &out);
  ASSERT_EQ(out.size(), 1u);
  EXPECT_TRUE(g.silent(2, 1.5));
}

TEST(InstantGrouper, InstantsGoOutInStampOrder) {
  Grouper g(2, {});
  Instants out;
  g.add(0, 10.0, 1, 0.0, &out);
  g.add(0, 10.1, 2, 0.0, &out);
  g.add(1, 10.1, 3, 0.01, &out);  // completes 10.1: the older 10.0 goes out first
  ASSERT_EQ(out.size(), 1u);      // 10.0 had one view: dropped (min_views 2), counted
  EXPECT_DOUBLE_EQ(out[0].stamp, 10.1);
  EXPECT_EQ(g.counters().dropped_few_views, 1u);
  EXPECT_EQ(g.pending(), 0u);
}

TEST(InstantGrouper, LateAndDuplicateViews) {
  Grouper g(2, {});
  Instants out;
  g.add(0, 10.0, 1, 0.0, &out);
  g.add(0, 10.0, 5, 0.0, &out);  // the same camera again: replaces, not a second view
  g.add(1, 10.0, 2, 0.0, &out);
  ASSERT_EQ(out.size(), 1u);
  EXPECT_EQ(out[0].count, 2);
  EXPECT_EQ(*out[0].views[0], 5);
  EXPECT_EQ(g.add(1, 10.0, 3, 0.1, &out), Grouper::Arrival::kLate);
  EXPECT_EQ(g.add(1, 9.9, 3, 0.1, &out), Grouper::Arrival::kLate);
  EXPECT_EQ(g.counters().late, 2u);
}

TEST(InstantGrouper, AStampFarBackRestarts) {
  Grouper g(2, {});
  Instants out;
  g.add(0, 100.0, 1, 0.0, &out);
  g.add(1, 100.0, 2, 0.0, &out);
  bool restarted = false;
  EXPECT_EQ(g.add(0, 10.0, 3, 0.1, &out, &restarted), Grouper::Arrival::kGrouped);  // bag loop
  EXPECT_TRUE(restarted);
  g.add(1, 10.0, 4, 0.1, &out);
  ASSERT_EQ(out.size(), 2u);
  EXPECT_DOUBLE_EQ(out[1].stamp, 10.0);
  EXPECT_EQ(g.counters().restarts, 1u);
}

TEST(InstantGrouper, RejectsBadOptions) {
  InstantGrouperOptions options;
  options.max_wait = 0;
  EXPECT_THROW(Grouper(2, options), std::invalid_argument);
  EXPECT_THROW(Grouper(0, {}), std::invalid_argument);
}

TEST(InstantGrouper, ACameraLaggingBehindTheOthersIsLateNotAReset) {
  // Camera 2's host runs 1.8 s behind (or its clock is off): its views are late, nothing restarts.
  Grouper g(3, {});
  Instants out;
  for (int k = 0; k < 5; ++k) {
    g.add(0, 100.0 + k, 1, k, &out);
    g.add(1, 100.0 + k, 2, k, &out);
    g.poll(k + 0.2, &out);  // max_wait: out with cameras 0 and 1
    bool restarted = true;
    EXPECT_EQ(g.add(2, 98.2 + k, 3, k + 0.3, &out, &restarted), Grouper::Arrival::kLate);
    EXPECT_FALSE(restarted);
  }
  EXPECT_EQ(out.size(), 5u);
  EXPECT_EQ(g.counters().restarts, 0u);
  EXPECT_EQ(g.counters().late, 5u);
}

TEST(InstantGrouper, OldViewsInFlightAfterALoopDoNotRestartAgain) {
  Grouper g(2, {});
  Instants out;
  g.add(0, 105.8, 1, 0.0, &out);
  g.add(1, 105.8, 2, 0.0, &out);
  g.add(0, 100.0, 3, 0.05, &out);  // camera 0 loops first
  // Camera 1's last old view arrives, then its new ones: one restart, the new instant complete.
  EXPECT_EQ(g.add(1, 106.0, 4, 0.06, &out), Grouper::Arrival::kLate);
  g.add(1, 100.0, 5, 0.07, &out);
  EXPECT_EQ(g.counters().restarts, 1u);
  ASSERT_EQ(out.size(), 2u);
  EXPECT_DOUBLE_EQ(out[1].stamp, 100.0);
  EXPECT_EQ(out[1].count, 2);
}

TEST(InstantGrouper, AFastReplaysNewTimelineIsNotMistakenForStaleViews) {
  // A bag looped at 3x: 0.15 s after the loop the new stamps are already 0.45 s on.
  Grouper g(2, {});
  Instants out;
  g.add(0, 105.8, 1, 0.0, &out);
  g.add(1, 105.8, 2, 0.0, &out);
  g.add(0, 100.0, 3, 0.05, &out);
  g.add(1, 100.0, 4, 0.06, &out);
  g.add(0, 102.0, 5, 0.2, &out);
  g.add(1, 102.0, 6, 0.21, &out);
  EXPECT_EQ(g.counters().late, 0u);
  ASSERT_EQ(out.size(), 3u);
  EXPECT_DOUBLE_EQ(out[2].stamp, 102.0);
}

TEST(InstantGrouper, ARestartByTheCallersClockAlsoDropsTheOldTimelinesViews) {
  // The triangulation nodelet restarts when ROS time jumps back, before any new view: old views
  // still in flight must not come out after that as skeletons of the old timeline.
  Grouper g(2, {});
  Instants out;
  g.add(0, 105.6, 1, 0.0, &out);
  g.add(1, 105.6, 2, 0.0, &out);
  g.restart(0.10);
  EXPECT_EQ(g.add(0, 105.8, 3, 0.12, &out), Grouper::Arrival::kLate);
  g.add(0, 100.0, 4, 0.2, &out);
  g.add(1, 100.0, 5, 0.2, &out);
  ASSERT_EQ(out.size(), 2u);
  EXPECT_DOUBLE_EQ(out[1].stamp, 100.0);
}
