// InstantGrouper: complete instants at once, partial ones after the wait (which grows with the
// views' arrival spread), silent cameras not waited for, order kept, late / duplicate / backward
// stamps, too few views, a camera off clock.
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
  // Camera 2 stops; after camera_timeout the others' instants are complete without it.
  g.add(0, 11.0, 0, 0.9, &out);
  g.add(1, 11.0, 1, 0.9, &out);
  g.poll(1.2, &out);
  out.clear();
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

TEST(InstantGrouper, TheWaitGrowsWithTheArrivalSpreadUpToHalfTheCameraTimeout) {
  InstantGrouperOptions options;
  options.max_wait = 0.15;
  options.camera_timeout = 1.0;
  Grouper g(3, options);
  Instants out;
  EXPECT_DOUBLE_EQ(g.wait(), 0.15);
  // One pair worker: camera 2's views come 0.2 s after the others', every instant.
  for (int i = 0; i < 10; ++i) {
    const double t = 10.0 + i, now = 0.3 * i;
    g.add(0, t, 0, now, &out);
    g.add(1, t, 1, now, &out);
    g.add(2, t, 2, now + 0.2, &out);
  }
  EXPECT_EQ(out.size(), 10u);
  EXPECT_NEAR(g.wait(), 0.3, 1e-9);  // 1.5 x the 0.2 s spread
  // A partial instant now waits 0.3 s, not 0.15.
  g.add(0, 20.0, 0, 3.0, &out);
  g.add(1, 20.0, 1, 3.0, &out);
  g.poll(3.2, &out);
  EXPECT_EQ(out.size(), 10u);
  g.poll(3.31, &out);
  EXPECT_EQ(out.size(), 11u);
  // Views most of a second late never make it wait more than camera_timeout / 2.
  for (int i = 0; i < 40; ++i) {
    const double now = 5.0 + i;
    g.add(0, 40.0 + i, 0, now, &out);
    g.add(1, 40.0 + i, 1, now, &out);
    g.poll(now + 0.6, &out);
    EXPECT_EQ(g.add(2, 40.0 + i, 2, now + 0.9, &out), Grouper::Arrival::kLate);
  }
  EXPECT_NEAR(g.wait(), 0.5, 1e-9);
}

TEST(InstantGrouper, ACameraAheadOfEveryOtherClockIsIgnoredAndNotWaitedFor) {
  InstantGrouperOptions options;
  options.camera_timeout = 1.0;
  Grouper g(4, options);
  Instants out;
  for (int c = 0; c < 4; ++c) g.add(c, 10.0, c, 0.0, &out);
  ASSERT_EQ(out.size(), 1u);
  // Camera 3's clock is 100 s ahead: its views are ignored, the others' instants complete at once.
  for (int i = 1; i <= 5; ++i) {
    const double t = 10.0 + 0.1 * i, now = 0.1 * i;
    EXPECT_EQ(g.add(3, t + 100.0, 3, now, &out),
              i == 1 ? Grouper::Arrival::kWentOffClock : Grouper::Arrival::kOffClock);
    for (int c = 0; c < 3; ++c) EXPECT_EQ(g.add(c, t, c, now, &out), Grouper::Arrival::kGrouped);
    EXPECT_TRUE(g.offClock(3, now));
  }
  ASSERT_EQ(out.size(), 6u);
  EXPECT_EQ(out.back().count, 3);
  EXPECT_EQ(g.counters().off_clock, 5u);
  EXPECT_EQ(g.counters().restarts, 0u);
  // Its clock is set right: it is grouped again.
  EXPECT_EQ(g.add(3, 10.6, 3, 0.6, &out), Grouper::Arrival::kGrouped);
  EXPECT_FALSE(g.offClock(3, 0.6));
}

TEST(InstantGrouper, ACameraOffClockThatReportsFirstAfterAPauseIsNotWaitedForLong) {
  InstantGrouperOptions options;
  options.camera_timeout = 1.0;
  Grouper g(4, options);
  Instants out;
  for (int c = 0; c < 4; ++c) g.add(c, 10.0, c, 0.0, &out);
  out.clear();
  // After 2.5 s of silence camera 3 (100 s ahead) is first: nobody to judge it by, so it is taken.
  // From its second view on, the other three are the clock.
  for (int i = 0; i < 5; ++i) {
    const double t = 12.5 + 0.2 * i, now = 2.5 + 0.2 * i;
    g.add(3, t + 100.0, 3, now, &out);
    for (int c = 0; c < 3; ++c) g.add(c, t, c, now + 0.01, &out);
    g.poll(now + 0.19, &out);
  }
  ASSERT_GE(out.size(), 4u);
  for (const auto& instant : out) EXPECT_EQ(instant.count, 3);
  EXPECT_EQ(g.counters().off_clock, 4u);
}

TEST(InstantGrouper, EveryClockJumpingAheadIsTheNewTimeOnceTwoCamerasReportIt) {
  InstantGrouperOptions options;
  options.camera_timeout = 1.0;
  Grouper g(3, options);
  Instants out;
  for (int c = 0; c < 3; ++c) g.add(c, 10.0, c, 0.0, &out);
  out.clear();
  // Every camera jumps 100 s ahead (a new recording): the first to report is ahead of the others,
  // the second is not ahead of the (upper) median any more.
  EXPECT_EQ(g.add(0, 110.0, 0, 0.1, &out), Grouper::Arrival::kWentOffClock);
  EXPECT_EQ(g.add(1, 110.0, 1, 0.1, &out), Grouper::Arrival::kGrouped);
  EXPECT_EQ(g.add(2, 110.0, 2, 0.1, &out), Grouper::Arrival::kGrouped);
  for (int c = 0; c < 3; ++c) EXPECT_EQ(g.add(c, 110.2, c, 0.3, &out), Grouper::Arrival::kGrouped);
  ASSERT_FALSE(out.empty());
  EXPECT_EQ(out.back().count, 3);
  EXPECT_DOUBLE_EQ(out.back().stamp, 110.2);
}

TEST(InstantGrouper, AnInstantDroppedForTooFewViewsDoesNotMakeItsLateViewsLate) {
  InstantGrouperOptions options;
  options.max_wait = 0.15;
  options.min_views = 2;
  Grouper g(3, options);
  Instants out;
  for (int c = 0; c < 3; ++c) g.add(c, 10.0, c, 0.0, &out);
  out.clear();
  g.add(0, 11.0, 0, 1.0, &out);
  g.poll(1.2, &out);  // one view: dropped
  EXPECT_TRUE(out.empty());
  EXPECT_EQ(g.counters().dropped_few_views, 1u);
  EXPECT_EQ(g.add(1, 11.0, 1, 1.25, &out), Grouper::Arrival::kGrouped);
  EXPECT_EQ(g.add(2, 11.0, 2, 1.26, &out), Grouper::Arrival::kGrouped);
  g.poll(1.5, &out);
  ASSERT_EQ(out.size(), 1u);
  EXPECT_EQ(out[0].count, 2);
}

TEST(InstantGrouper, AfterEveryCameraWasSilentTheFirstInstantWaitsForAll) {
  InstantGrouperOptions options;
  options.camera_timeout = 1.0;
  Grouper g(2, options);
  Instants out;
  g.add(0, 10.0, 0, 0.0, &out);
  g.add(1, 10.0, 1, 0.0, &out);
  out.clear();
  // A pause of 5 s (every camera silent), then camera 0 reports first: camera 1 is waited for.
  g.add(0, 15.0, 0, 5.0, &out);
  EXPECT_TRUE(out.empty());
  g.add(1, 15.0, 1, 5.05, &out);
  ASSERT_EQ(out.size(), 1u);
  EXPECT_EQ(out[0].count, 2);
}

TEST(InstantGrouper, FrozenStampsAreLateNotNewInstants) {
  // A driver whose stamp never advances: one instant, then every view is late (counted; the
  // nodelet's diagnostics turn "keypoints arrive, no skeleton" into a stalled ERROR).
  Grouper g(2, {});
  Instants out;
  for (int i = 0; i < 20; ++i) {
    const double now = 0.1 * i;
    g.add(0, 50.0, 0, now, &out);
    g.add(1, 50.0, 1, now, &out);
    g.poll(now + 0.05, &out);
  }
  EXPECT_EQ(out.size(), 1u);
  EXPECT_EQ(g.counters().late, 38u);
  EXPECT_EQ(g.counters().restarts, 0u);
}

TEST(InstantGrouper, AtAStartOnlyTheFirstInstantMissesALateView) {
  // One pair worker on a slow CPU: cameras 0 and 1 report first, camera 2 (the next pair's, or a
  // stand-in pair's one view) 0.25 s later, more than the least wait. The first instant goes out
  // without it (nothing is known yet), and that is no spread of 0 s: its late view teaches the
  // wait, so from the second instant on every instant has all three views.
  InstantGrouperOptions options;
  options.max_wait = 0.15;
  Grouper g(3, options);
  Instants out;
  for (int i = 0; i < 8; ++i) {
    const double t = 10.0 + 0.1 * i, now = 0.3 * i;
    g.add(0, t, 0, now, &out);
    g.add(1, t, 1, now, &out);
    g.poll(now + 0.16, &out);
    g.add(2, t, 2, now + 0.25, &out);
    g.poll(now + 0.29, &out);
  }
  ASSERT_EQ(out.size(), 8u);
  EXPECT_EQ(out[0].count, 2);
  for (size_t i = 1; i < out.size(); ++i) EXPECT_EQ(out[i].count, 3) << "instant " << i;
  EXPECT_EQ(g.counters().late, 1u);
  EXPECT_NEAR(g.wait(), 1.5 * 0.25, 1e-9);
}
