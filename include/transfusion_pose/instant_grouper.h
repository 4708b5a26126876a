// InstantGrouper: gathers the per-camera 2D views of one instant (stamps within max_sync_diff)
// for triangulation. An instant is due as soon as every camera heard from within camera_timeout
// has reported (and at least min_views did), or after the wait for views; then it and every older
// pending instant go out, in stamp order, so the output never goes back in time. The wait is
// max_wait, grown to 1.5x the 90th percentile of recent arrival spreads (first to last view of an
// instant; one sent out without a live camera's view counts by its late view) and capped at
// camera_timeout / 2: views come from several hosts, and a pair whose set synchronised late comes
// a whole inference after the others (one nodelet sends an instant's views together,
// InstantOutbox).
// A dead or late camera never stalls the output: after camera_timeout it is not waited for; a
// view for an instant already sent out is late and counted. A camera's stamp more than
// backwards_tolerance behind its own newest one restarts (bag loop). A camera stamped more than
// camera_timeout ahead of the other live cameras' clocks (their median; two at least) is off
// clock: its views are counted and ignored, and it is not waited for. Times are seconds: stamps on
// the message clock, `now` on a monotonic wall clock. Not thread-safe; ROS-free.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <deque>
#include <map>
#include <optional>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace transfusion_pose {

struct InstantGrouperOptions {
  double max_sync_diff = 0.005;      // s: stamps this close are one instant
  double max_wait = 0.15;            // s: the least wait for views (it grows with their spread)
  double camera_timeout = 1.0;       // s: a camera silent this long is not waited for
  double backwards_tolerance = 1.0;  // s: stamps further back restart (bag loop)
  int min_views = 2;                 // fewer views: the instant is dropped (counted)
};

template <typename View>
class InstantGrouper {
 public:
  struct Instant {
    double stamp = 0, first_arrival = 0;
    double last_arrival = 0;
    int opener = -1;  // the camera whose view opened it (its stamp is `stamp`)
    std::vector<std::optional<View>> views;  // per camera
    int count = 0;
  };
  // kWentOffClock: the first view of an off-clock episode, kOffClock: the ones after it.
  enum class Arrival { kGrouped, kLate, kWentOffClock, kOffClock };
  struct Counters {
    uint64_t late = 0, restarts = 0, dropped_few_views = 0, off_clock = 0;
  };

  InstantGrouper(int cameras, InstantGrouperOptions options)
      : options_(options),
        last_heard_(static_cast<size_t>(cameras), 0.0),
        arrived_(static_cast<size_t>(cameras)),
        reported_(static_cast<size_t>(cameras)),
        off_clock_at_(static_cast<size_t>(cameras)),
        off_clock_views_(static_cast<size_t>(cameras), 0),
        newest_(static_cast<size_t>(cameras)) {
    if (cameras < 1) throw std::invalid_argument("InstantGrouper: needs a camera");
    if (!(options.max_wait > 0) || !(options.camera_timeout > 0) ||
        !(options.backwards_tolerance > 0) || !(options.max_sync_diff >= 0) ||
        options.min_views < 1)
      throw std::invalid_argument("InstantGrouper: invalid options");
  }

  // A view of `camera` at `stamp` (s, > 0) arriving at `now`. Due instants go to `out`.
  // `restarted` tells the caller that time went back (it resets what depends on the timeline).
  Arrival add(int camera, double stamp, View view, double now, std::vector<Instant>* out,
              bool* restarted = nullptr) {
    if (restarted) *restarted = false;
    const auto c = static_cast<size_t>(camera);
    // The graph starts slowly (model loading), and so it does again after every camera went
    // silent: wait for every camera from the first view on.
    if (!heard_any_ || allSilent(now)) {
      for (double& t : last_heard_) t = now;
      heard_any_ = true;
    }
    last_heard_.at(c) = now;
    const bool off_clock = aheadOfOthers(c, stamp, now);
    arrived_[c] = now;
    reported_[c] = stamp;
    if (off_clock) {
      const bool episode = offClock(camera, now);
      off_clock_at_[c] = now;
      ++counters_.off_clock;
      ++off_clock_views_[c];
      return episode ? Arrival::kOffClock : Arrival::kWentOffClock;
    }
    off_clock_at_[c].reset();
    auto& newest = newest_[c];
    // Just after a restart, views of the old timeline still in flight (other cameras, other
    // hosts) are stale: dropped, not a second restart that would throw the new views away. Stale
    // means near the old timeline's end; the new one (at any playback rate) is far below it.
    if (restarted_at_ && now - restarted_at_->second < kStaleWindow &&
        stamp > restarted_at_->first - options_.backwards_tolerance) {
      ++counters_.late;
      return Arrival::kLate;
    }
    if (newest && stamp + options_.backwards_tolerance < *newest) {
      restart(now);
      if (restarted) *restarted = true;
    }
    if (!newest || stamp > *newest) newest = stamp;
    if (has_published_ && stamp <= last_published_ + options_.max_sync_diff) {
      ++counters_.late;  // its instant already went out without it: the wait was too short?
      for (const auto& [sent, first_arrival] : sent_)
        if (std::abs(sent - stamp) <= options_.max_sync_diff) addSpread(now - first_arrival);
      return Arrival::kLate;
    }
    auto it = pending_.lower_bound(stamp - options_.max_sync_diff);
    if (it == pending_.end() || it->first > stamp + options_.max_sync_diff) {
      Instant instant;
      instant.stamp = stamp;
      instant.first_arrival = now;
      instant.opener = camera;
      instant.views.resize(last_heard_.size());
      it = pending_.emplace(stamp, std::move(instant)).first;
    }
    Instant& instant = it->second;
    auto& slot = instant.views[static_cast<size_t>(camera)];
    if (!slot) ++instant.count;
    slot = std::move(view);  // a repeat of the same camera and instant replaces the first
    instant.last_arrival = now;
    if (complete(instant, now)) flushThrough(it, now, out);
    return Arrival::kGrouped;
  }

  // The timer: instants that waited max_wait, or are complete now that a camera timed out.
  void poll(double now, std::vector<Instant>* out) {
    auto due = pending_.end();
    const double waited_enough = wait();
    for (auto it = pending_.begin(); it != pending_.end(); ++it)
      if (now - it->second.first_arrival >= waited_enough || complete(it->second, now)) due = it;
    if (due != pending_.end()) flushThrough(due, now, out);
  }

  // Time went back (a stamp here, or the caller's clock): forget the old timeline. Its views still
  // in flight in the next kStaleWindow s are dropped as late.
  void restart(double now) {
    std::optional<double> old_end;
    for (const auto& n : newest_)
      if (n && (!old_end || *n > *old_end)) old_end = n;
    if (old_end) restarted_at_ = std::make_pair(*old_end, now);
    pending_.clear();
    sent_.clear();
    for (auto& n : newest_) n.reset();
    for (auto& n : reported_) n.reset();
    has_published_ = false;
    ++counters_.restarts;
  }

  bool silent(int camera, double now) const {
    return now - last_heard_.at(static_cast<size_t>(camera)) >= options_.camera_timeout;
  }
  // Whether the camera's recent views were off clock (ignored).
  bool offClock(int camera, double now) const {
    const auto& at = off_clock_at_.at(static_cast<size_t>(camera));
    return at && now - *at < options_.camera_timeout;
  }
  uint64_t offClockViews(int camera) const {
    return off_clock_views_.at(static_cast<size_t>(camera));
  }
  // The wait for views now (s): max_wait grown to the recent arrival spreads.
  double wait() const {
    const double cap = std::max(options_.max_wait, 0.5 * options_.camera_timeout);
    if (spreads_.empty()) return options_.max_wait;
    std::vector<double> sorted = spreads_;
    // Nearest rank: of two spreads the larger, not the smaller.
    const auto rank = static_cast<std::ptrdiff_t>(std::ceil(0.9 * sorted.size())) - 1;
    const auto p90 = sorted.begin() + rank;
    std::nth_element(sorted.begin(), p90, sorted.end());
    return std::clamp(1.5 * *p90, options_.max_wait, cap);
  }
  size_t pending() const { return pending_.size(); }
  const Counters& counters() const { return counters_; }

 private:
  using Iterator = typename std::map<double, Instant>::iterator;

  bool complete(const Instant& instant, double now) const {
    for (size_t c = 0; c < last_heard_.size(); ++c)
      if (!instant.views[c] && now - last_heard_[c] < options_.camera_timeout &&
          !offClock(static_cast<int>(c), now))
        return false;
    return instant.count >= options_.min_views;  // fewer: wait (max_wait) for more
  }

  bool allSilent(double now) const {
    for (size_t c = 0; c < last_heard_.size(); ++c)
      if (!silent(static_cast<int>(c), now)) return false;
    return true;
  }

  // Ahead of where the other cameras' clocks are (the median of their latest stamps, off clock or
  // not, among those heard within camera_timeout; two at least) by more than camera_timeout. When
  // every clock jumps ahead (a new recording), the new time wins once a second camera reports it.
  bool aheadOfOthers(size_t camera, double stamp, double now) const {
    std::vector<double> others;
    for (size_t c = 0; c < reported_.size(); ++c)
      if (c != camera && reported_[c] && arrived_[c] &&
          now - *arrived_[c] < options_.camera_timeout)
        others.push_back(*reported_[c]);
    if (others.size() < 2) return false;  // with one other camera, who is to say which is off
    // The upper median: with two others, ahead of both; one lagging camera is no clock to judge by.
    const auto median = others.begin() + static_cast<std::ptrdiff_t>(others.size() / 2);
    std::nth_element(others.begin(), median, others.end());
    return stamp > *median + options_.camera_timeout;
  }

  void addSpread(double spread) {
    if (spreads_.size() < kSpreads)
      spreads_.push_back(spread);
    else
      spreads_[next_spread_] = spread;
    next_spread_ = (next_spread_ + 1) % kSpreads;
  }

  void flushThrough(Iterator last, double now, std::vector<Instant>* out) {
    const auto end = std::next(last);
    for (auto it = pending_.begin(); it != end; ++it) {
      Instant& instant = it->second;
      if (instant.count < options_.min_views) {
        ++counters_.dropped_few_views;  // it does not move the output on: its views may come
        continue;
      }
      last_published_ = has_published_ ? std::max(last_published_, it->first) : it->first;
      has_published_ = true;
      // Without a live camera's view the spread is not known yet: its late view records it (a
      // spread of what came would pull the wait down just when it is too short).
      if (complete(instant, now)) addSpread(instant.last_arrival - instant.first_arrival);
      sent_.emplace_back(it->first, instant.first_arrival);
      if (sent_.size() > kSent) sent_.pop_front();
      out->push_back(std::move(instant));
    }
    pending_.erase(pending_.begin(), end);
  }

  InstantGrouperOptions options_;
  std::vector<double> last_heard_;                   // for the wait (set for all at a start)
  std::vector<std::optional<double>> arrived_;       // wall time of each camera's last view
  std::vector<std::optional<double>> reported_;      // newest stamp each camera sent, off clock too
  std::vector<std::optional<double>> off_clock_at_;  // per camera: when it was last off clock
  std::vector<uint64_t> off_clock_views_;            // per camera
  std::map<double, Instant> pending_;
  static constexpr size_t kSpreads = 32;
  std::vector<double> spreads_;  // recent arrival spreads (s), a ring of kSpreads
  size_t next_spread_ = 0;
  static constexpr size_t kSent = 8;
  std::deque<std::pair<double, double>> sent_;             // recent (stamp, first arrival) sent out
  std::vector<std::optional<double>> newest_;              // per camera
  static constexpr double kStaleWindow = 0.5;              // s after a restart
  std::optional<std::pair<double, double>> restarted_at_;  // (old timeline's end, now)
  bool heard_any_ = false, has_published_ = false;
  double last_published_ = 0;
  Counters counters_;
};

}  // namespace transfusion_pose
