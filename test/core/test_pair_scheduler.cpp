// PairScheduler: common instants under overload, round-robin turns, bounded history, stale and
// late sets, dead and unsynchronised pairs, time jumps, stop.
#include <gtest/gtest.h>

#include <thread>
#include <utility>
#include <vector>

#include "transfusion_pose/pair_scheduler.h"

using transfusion_pose::PairScheduler;
using transfusion_pose::PairSchedulerOptions;

namespace {

// The set is its own stamp (milliseconds), so a test sees what was taken.
using Scheduler = PairScheduler<int>;

std::pair<int, int> takeNow(Scheduler& s) {
  int pair = -1, set = -1;
  if (!s.tryTake(&pair, &set)) return {-1, -1};
  return {pair, set};
}

void offer(Scheduler& s, int pair, int ms) { s.offer(pair, ms * 1e-3, ms); }

void expectBalanced(const Scheduler& s, int pairs) {
  for (int p = 0; p < pairs; ++p) {
    const auto c = s.counters(p);
    EXPECT_EQ(c.offered, c.taken + c.dropped + s.queued(p)) << "pair " << p;
  }
}

}  // namespace

TEST(PairScheduler, OverloadedPairsProcessTheNewestCommonInstant) {
  Scheduler s(2);
  for (int ms : {100, 133, 166}) {
    offer(s, 0, ms);
    offer(s, 1, ms);
  }
  EXPECT_EQ(takeNow(s), std::make_pair(0, 166));
  EXPECT_EQ(takeNow(s), std::make_pair(1, 166));
  EXPECT_EQ(takeNow(s), std::make_pair(-1, -1));
  EXPECT_EQ(s.counters(0).dropped, 2u);
  EXPECT_EQ(s.counters(1).dropped, 2u);
  expectBalanced(s, 2);
}

TEST(PairScheduler, PrefersAnInstantAllPairsHoldOverANewerOneOnlyOneHolds) {
  Scheduler s(3);
  offer(s, 0, 100);
  offer(s, 0, 133);  // only pair 0 has 133 yet
  offer(s, 1, 100);
  offer(s, 2, 100);
  EXPECT_EQ(takeNow(s), std::make_pair(0, 100));
  EXPECT_EQ(takeNow(s), std::make_pair(1, 100));
  EXPECT_EQ(takeNow(s), std::make_pair(2, 100));
  EXPECT_EQ(takeNow(s), std::make_pair(0, 133));  // pair 0's next turn comes later, still served
}

TEST(PairScheduler, KeepsUpWithoutOverload) {
  // Sets arrive one by one and the worker is idle: each is served at once, in order.
  Scheduler s(2);
  for (int ms = 0; ms < 300; ms += 33) {
    offer(s, 0, ms);
    EXPECT_EQ(takeNow(s), std::make_pair(0, ms));
    offer(s, 1, ms);
    EXPECT_EQ(takeNow(s), std::make_pair(1, ms));
  }
  EXPECT_EQ(s.counters(0).dropped + s.counters(1).dropped, 0u);
}

TEST(PairScheduler, TheLaggingPairFinishesTheCurrentInstantFirst) {
  Scheduler s(2);
  offer(s, 0, 100);
  EXPECT_EQ(takeNow(s), std::make_pair(0, 100));
  offer(s, 0, 133);  // pair 0 is ahead, pair 1's 100 arrives late
  offer(s, 1, 100);
  EXPECT_EQ(takeNow(s), std::make_pair(1, 100));
  EXPECT_EQ(takeNow(s), std::make_pair(0, 133));
}

TEST(PairScheduler, UnsynchronisedPairsTakeTurns) {
  // No stamp in common (free-running cameras): round robin, each gets its newest.
  Scheduler s(2);
  std::vector<int> served(2, 0);
  for (int round = 0; round < 10; ++round) {
    offer(s, 0, 1000 + 40 * round);
    offer(s, 1, 1012 + 40 * round);
    offer(s, 0, 1020 + 40 * round);
    offer(s, 1, 1032 + 40 * round);
    const auto first = takeNow(s);
    ++served[first.first];
  }
  EXPECT_EQ(served[0], 5);
  EXPECT_EQ(served[1], 5);
  expectBalanced(s, 2);
}

TEST(PairScheduler, ADeadPairDoesNotBlockTheOthers) {
  Scheduler s(2);
  for (int ms = 0; ms < 200; ms += 33) {
    offer(s, 0, ms);
    EXPECT_EQ(takeNow(s), std::make_pair(0, ms));
  }
  EXPECT_EQ(s.counters(1).offered, 0u);
}

TEST(PairScheduler, HistoryBoundsTheQueue) {
  PairSchedulerOptions options;
  options.history = 3;
  Scheduler s(1, options);
  for (int ms = 0; ms < 5; ++ms) offer(s, 0, 100 * ms);
  EXPECT_EQ(s.queued(0), 3u);
  EXPECT_EQ(s.counters(0).dropped, 2u);
  EXPECT_EQ(takeNow(s), std::make_pair(0, 400));
  expectBalanced(s, 1);
}

TEST(PairScheduler, StampsWithinTheToleranceAreOneInstant) {
  Scheduler s(2);
  s.offer(0, 1.000, 1);
  s.offer(1, 1.003, 2);  // within the default 5 ms
  s.offer(1, 1.050, 3);
  int pair = -1, set = -1;
  ASSERT_TRUE(s.tryTake(&pair, &set));
  EXPECT_EQ(set, 1);
  ASSERT_TRUE(s.tryTake(&pair, &set));
  EXPECT_EQ(set, 2);
}

TEST(PairScheduler, ALateOlderSetIsDroppedNotProcessed) {
  Scheduler s(1);
  offer(s, 0, 200);
  EXPECT_EQ(takeNow(s), std::make_pair(0, 200));
  offer(s, 0, 166);  // out of order, older than what was processed
  EXPECT_EQ(takeNow(s), std::make_pair(-1, -1));
  EXPECT_EQ(s.counters(0).dropped, 1u);
  expectBalanced(s, 1);
}

TEST(PairScheduler, AJumpBackInTimeRestarts) {
  Scheduler s(2);
  offer(s, 0, 100000);
  offer(s, 1, 100000);
  EXPECT_EQ(takeNow(s).second, 100000);
  EXPECT_EQ(takeNow(s).second, 100000);
  offer(s, 0, 1000);  // a bag loop: 99 s back
  EXPECT_EQ(s.restarts(), 1u);
  EXPECT_EQ(takeNow(s), std::make_pair(0, 1000));
  offer(s, 1, 1000);
  EXPECT_EQ(takeNow(s), std::make_pair(1, 1000));
}

TEST(PairScheduler, TakeBlocksUntilAnOfferOrStop) {
  Scheduler s(1);
  std::thread producer([&] { offer(s, 0, 5); });
  int pair = -1, set = -1;
  EXPECT_TRUE(s.take(&pair, &set));
  EXPECT_EQ(set, 5);
  producer.join();
  std::thread stopper([&] { s.stop(); });
  EXPECT_FALSE(s.take(&pair, &set));
  stopper.join();
}

TEST(PairScheduler, AwaitsAPairWhoseSetsSynchroniseLater) {
  Scheduler s(2);
  EXPECT_FALSE(s.awaited(1.0));  // no instant yet
  offer(s, 0, 100);
  offer(s, 1, 66);  // pair 1's cameras synchronise later: its newest is still before 100
  EXPECT_EQ(takeNow(s), std::make_pair(0, 100));
  EXPECT_EQ(takeNow(s), std::make_pair(-1, -1));  // its 66 is stale now
  EXPECT_TRUE(s.awaited(1.0));
  EXPECT_FALSE(s.awaited(0.0));  // not heard from within that long: dead, not awaited
  int pair = -1, set = -1;
  std::thread late([&] { offer(s, 1, 100); });
  EXPECT_TRUE(s.takeFor(5.0, &pair, &set));  // returns with the set, not at the deadline
  late.join();
  EXPECT_EQ(std::make_pair(pair, set), std::make_pair(1, 100));
  EXPECT_FALSE(s.awaited(1.0));  // both served
}

TEST(PairScheduler, ADeadOrPassedPairIsNotAwaited) {
  Scheduler s(3);  // pair 2 never offers
  offer(s, 0, 100);
  offer(s, 1, 133);  // pair 1 is past 100 (it dropped that set): it will not bring it
  EXPECT_EQ(takeNow(s), std::make_pair(0, 100));
  EXPECT_FALSE(s.awaited(1.0));
  int pair = -1, set = -1;
  EXPECT_TRUE(s.takeFor(0.01, &pair, &set));  // the next instant, at once
  EXPECT_EQ(std::make_pair(pair, set), std::make_pair(1, 133));
  EXPECT_FALSE(s.takeFor(0.01, &pair, &set));  // nothing: false at the deadline
  s.stop();
  EXPECT_FALSE(s.takeFor(1.0, &pair, &set));
}

TEST(PairScheduler, RejectsBadOptions) {
  PairSchedulerOptions options;
  options.history = 0;
  EXPECT_THROW(Scheduler(1, options), std::invalid_argument);
  EXPECT_THROW(Scheduler(0), std::invalid_argument);
  Scheduler s(1);
  EXPECT_THROW(s.offer(3, 0.0, 1), std::out_of_range);
}

TEST(PairScheduler, KeepsTheSetThePairOwesTheCurrentInstant) {
  // Pair 0 starts instant 100; while the worker runs it, pair 1 receives more sets than its
  // history holds. Its 100 is kept, so the instant gets both pairs' views.
  PairSchedulerOptions options;
  options.history = 2;
  Scheduler s(2, options);
  offer(s, 0, 100);
  offer(s, 1, 100);
  EXPECT_EQ(takeNow(s), std::make_pair(0, 100));
  for (int ms : {133, 166, 200}) offer(s, 1, ms);
  EXPECT_EQ(s.queued(1), 2u);
  EXPECT_EQ(takeNow(s), std::make_pair(1, 100));
  expectBalanced(s, 2);
}

TEST(PairScheduler, OldSetsInFlightAfterALoopDoNotRestartAgain) {
  Scheduler s(2);
  offer(s, 0, 105800);
  offer(s, 1, 105800);
  EXPECT_EQ(takeNow(s).second, 105800);
  EXPECT_EQ(takeNow(s).second, 105800);
  offer(s, 0, 100000);  // pair 0 loops first
  offer(s, 1, 105833);  // pair 1's last old set, still in flight: dropped
  offer(s, 1, 100000);
  EXPECT_EQ(s.restarts(), 1u);
  const auto first = takeNow(s), second = takeNow(s);  // the new instant, both pairs (in turn)
  EXPECT_EQ(first.second, 100000);
  EXPECT_EQ(second.second, 100000);
  EXPECT_EQ(first.first + second.first, 1);
  expectBalanced(s, 2);
}

TEST(PairScheduler, APairWhoseClockIsAheadDoesNotRestartTheOthers) {
  // Pair 1's cameras stamp 100 s ahead (a host with a wrong clock): both keep being served.
  Scheduler s(2);
  for (int k = 0; k < 5; ++k) {
    offer(s, 0, 1000 + 100 * k);
    offer(s, 1, 101000 + 100 * k);
    EXPECT_NE(takeNow(s).first, -1);
    EXPECT_NE(takeNow(s).first, -1);
  }
  EXPECT_EQ(s.restarts(), 0u);
  EXPECT_EQ(s.counters(0).taken, 5u);
  EXPECT_EQ(s.counters(1).taken, 5u);
}
