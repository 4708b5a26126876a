// PairScheduler: hands the synchronised sets of several fusion pairs to one worker so that, when
// inference is slower than the cameras, the pairs still process the same instants (triangulation
// then gets every view of an instant) and every pair gets its turn.
//
// Each pair keeps its newest `history` sets; nothing older is ever processed (latency stays
// bounded; the rest is dropped and counted). A new instant is taken from the next pair in
// round-robin order: of its queued stamps, the one most other pairs also hold (newest on ties).
// Then every pair holding that instant is served before the next instant starts. A pair whose
// cameras are dead or unsynchronised only loses its own turns, never blocks the others.
#pragma once

#include <algorithm>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <mutex>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace transfusion_pose {

struct PairSchedulerOptions {
  int history = 3;              // sets kept per pair while the worker is busy
  double same_instant = 0.005;  // s: stamps this close are one instant (triangulation's rule)
  double jump_back = 1.0;  // s: a pair's stamp this far behind its own newest restarts (bag loop)
};

template <typename Set>
class PairScheduler {
 public:
  struct Counters {
    uint64_t offered = 0, taken = 0, dropped = 0;
  };

  PairScheduler(int pairs, PairSchedulerOptions options = {})
      : options_(options), pairs_(static_cast<size_t>(pairs)) {
    if (pairs < 1) throw std::invalid_argument("PairScheduler: needs at least one pair");
    if (options_.history < 1) throw std::invalid_argument("PairScheduler: history must be >= 1");
    if (!(options_.same_instant >= 0) || !(options_.jump_back > 0))
      throw std::invalid_argument("PairScheduler: same_instant must be >= 0, jump_back > 0");
  }

  // From any thread (the synchroniser callbacks).
  void offer(int pair, double stamp, Set set) {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      const auto now = std::chrono::steady_clock::now();
      // Just after a restart, sets of the old timeline still in flight are stale: dropped, not
      // a second restart that would throw the new timeline's sets away. Stale means near the old
      // timeline's end; the new one (at any playback rate) is far below it.
      if (restarted_ && now - restart_time_ < std::chrono::duration<double>(kStaleWindow) &&
          stamp > restart_stamp_ - options_.jump_back) {
        ++at(pair).counters.offered;
        ++at(pair).counters.dropped;
        return;
      }
      // Time went back when a pair's own stamps do: a pair whose cameras' clock is off (ahead or
      // behind the others) never restarts everyone on every set.
      PairState& own = at(pair);
      if (own.has_newest && stamp < own.newest - options_.jump_back) {
        restart_stamp_ = own.newest;
        for (const PairState& q : pairs_)  // the old timeline's end
          if (q.has_newest) restart_stamp_ = std::max(restart_stamp_, q.newest);
        restart();
        restarted_ = true;
        restart_time_ = now;
      }
      if (!own.has_newest || stamp > own.newest) own.newest = stamp;
      own.has_newest = true;
      PairState& p = own;
      p.last_offer = now;
      p.has_offered = true;
      ++p.counters.offered;
      p.queue.emplace_back(stamp, std::move(set));
      // Out-of-order offers (approximate sync across pairs) are rare: keep the queue sorted.
      for (size_t i = p.queue.size() - 1; i > 0 && p.queue[i - 1].first > p.queue[i].first; --i)
        std::swap(p.queue[i - 1], p.queue[i]);
      trim(p);
    }
    cv_.notify_one();
  }

  // Blocks until a set is due (true) or stop() was called (false).
  bool take(int* pair, Set* set, double* stamp = nullptr) {
    std::unique_lock<std::mutex> lock(mutex_);
    while (true) {
      if (stopped_) return false;
      if (pick(pair, set, stamp)) return true;
      cv_.wait(lock);
    }
  }

  // take() for at most `seconds`: false after that, or when stop() was called.
  bool takeFor(double seconds, int* pair, Set* set, double* stamp = nullptr) {
    std::unique_lock<std::mutex> lock(mutex_);
    const auto deadline = std::chrono::steady_clock::now() +
                          std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                              std::chrono::duration<double>(std::max(0.0, seconds)));
    while (true) {
      if (stopped_) return false;
      if (pick(pair, set, stamp)) return true;
      if (cv_.wait_until(lock, deadline) == std::cv_status::timeout)
        return !stopped_ && pick(pair, set, stamp);
    }
  }

  // Whether a pair that has not served the current instant may still offer a set of it: it
  // offered within the last `live` s but nothing at or after the instant yet (its sets synchronise
  // later than the others'). A pair that is dead, or already past the instant, is not awaited.
  bool awaited(double live) const {
    std::lock_guard<std::mutex> lock(mutex_);
    if (!has_instant_) return false;
    const auto now = std::chrono::steady_clock::now();
    for (const PairState& p : pairs_)
      if (!p.served && p.has_offered && p.has_newest && p.newest < instant_ &&
          !same(p.newest, instant_) && now - p.last_offer < std::chrono::duration<double>(live))
        return true;
    return false;
  }

  // Non-blocking take (tests, polling callers).
  bool tryTake(int* pair, Set* set, double* stamp = nullptr) {
    std::lock_guard<std::mutex> lock(mutex_);
    return !stopped_ && pick(pair, set, stamp);
  }

  void stop() {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      stopped_ = true;
    }
    cv_.notify_all();
  }

  Counters counters(int pair) const {
    std::lock_guard<std::mutex> lock(mutex_);
    return pairs_.at(static_cast<size_t>(pair)).counters;
  }
  size_t queued(int pair) const {
    std::lock_guard<std::mutex> lock(mutex_);
    return pairs_.at(static_cast<size_t>(pair)).queue.size();
  }
  uint64_t restarts() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return restarts_;
  }

 private:
  struct PairState {
    std::deque<std::pair<double, Set>> queue;  // ascending stamps
    bool served = false;                       // at the current instant
    bool has_last = false, has_newest = false;
    double last = 0;    // stamp last served: older sets are stale
    double newest = 0;  // newest stamp offered
    bool has_offered = false;
    std::chrono::steady_clock::time_point last_offer;  // wall time of the newest offer
    Counters counters;
  };

  PairState& at(int pair) {
    if (pair < 0 || static_cast<size_t>(pair) >= pairs_.size())
      throw std::out_of_range("PairScheduler: no pair " + std::to_string(pair));
    return pairs_[static_cast<size_t>(pair)];
  }
  bool same(double a, double b) const { return std::abs(a - b) <= options_.same_instant; }
  void dropFront(PairState& p) {
    p.queue.pop_front();
    ++p.counters.dropped;
  }
  // Back to `history` sets, oldest first, but a set of the current instant that this pair still
  // owes is kept: losing it would cost the instant this pair's views.
  void trim(PairState& p) {
    const bool owes = has_instant_ && !p.served;
    while (static_cast<int>(p.queue.size()) > options_.history) {
      auto victim = p.queue.begin();
      if (owes && same(victim->first, instant_)) ++victim;
      if (victim == p.queue.end()) break;
      p.queue.erase(victim);
      ++p.counters.dropped;
    }
  }
  void restart() {
    for (PairState& p : pairs_) {
      p.counters.dropped += p.queue.size();
      p.queue.clear();
      p.served = false;
      p.has_last = p.has_newest = false;
    }
    has_instant_ = false;
    ++restarts_;
  }
  // Index in p.queue of the set at instant t, or -1; drops what is older (never served now).
  int holdAt(PairState& p, double t) {
    while (!p.queue.empty() && p.queue.front().first < t && !same(p.queue.front().first, t))
      dropFront(p);
    return !p.queue.empty() && same(p.queue.front().first, t) ? 0 : -1;
  }
  bool serve(size_t index, Set* set, double* stamp, int* pair) {
    PairState& p = pairs_[index];
    *pair = static_cast<int>(index);
    if (stamp) *stamp = p.queue.front().first;
    p.last = p.queue.front().first;
    p.has_last = true;
    *set = std::move(p.queue.front().second);
    p.queue.pop_front();
    p.served = true;
    ++p.counters.taken;
    return true;
  }

  bool pick(int* pair, Set* set, double* stamp) {
    const size_t n = pairs_.size();
    for (PairState& p : pairs_)  // a pair never goes back in time
      while (p.has_last && !p.queue.empty() && p.queue.front().first <= p.last) dropFront(p);
    // The current instant first: the pairs that hold it and have not processed it.
    if (has_instant_)
      for (size_t k = 0; k < n; ++k) {
        const size_t i = (next_ + k) % n;
        PairState& p = pairs_[i];
        if (p.served || p.queue.empty()) continue;
        // Sets a little older than the instant are stale on the same clock; a pair whose clock
        // is off by more than jump_back keeps its queue for its own turn.
        while (!p.queue.empty() && p.queue.front().first < instant_ &&
               !same(p.queue.front().first, instant_) &&
               p.queue.front().first > instant_ - options_.jump_back)
          dropFront(p);
        if (!p.queue.empty() && same(p.queue.front().first, instant_))
          return serve(i, set, stamp, pair);
      }
    // A new instant, from the next pair in turn that has anything.
    for (size_t k = 0; k < n; ++k) {
      const size_t origin = (next_ + k) % n;
      PairState& p0 = pairs_[origin];
      if (p0.queue.empty()) continue;
      double best = p0.queue.back().first;
      int best_cover = -1;
      for (const auto& entry : p0.queue) {
        int cover = 0;
        for (const PairState& q : pairs_)
          for (const auto& other : q.queue)
            if (same(other.first, entry.first)) {
              ++cover;
              break;
            }
        if (cover >= best_cover) {  // ascending stamps: ties go to the newest
          best_cover = cover;
          best = entry.first;
        }
      }
      instant_ = best;
      has_instant_ = true;
      for (PairState& q : pairs_) q.served = false;
      next_ = (origin + 1) % n;
      holdAt(p0, instant_);
      return serve(origin, set, stamp, pair);
    }
    return false;
  }

  const PairSchedulerOptions options_;
  mutable std::mutex mutex_;
  std::condition_variable cv_;
  std::vector<PairState> pairs_;
  size_t next_ = 0;
  bool has_instant_ = false, stopped_ = false;
  double instant_ = 0;
  uint64_t restarts_ = 0;
  static constexpr double kStaleWindow = 0.5;  // s after a restart
  bool restarted_ = false;
  double restart_stamp_ = 0;
  std::chrono::steady_clock::time_point restart_time_;
};

}  // namespace transfusion_pose
