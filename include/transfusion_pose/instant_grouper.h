// InstantGrouper: gathers the per-camera 2D views of one instant (stamps within max_sync_diff)
// for triangulation. An instant is due as soon as every camera heard from within camera_timeout
// has reported (and at least min_views did), or max_wait after its first view arrived; then it
// and every older pending instant go out, in stamp order, so the output never goes back in time.
// A dead or late camera never stalls the output: after camera_timeout it is not waited for; a
// view for an instant already sent out is late and counted. A camera's stamp more than
// backwards_tolerance behind its own newest one restarts (bag loop). Times are seconds: stamps on
// the message clock, `now` on a monotonic wall clock. Not thread-safe; ROS-free.
#pragma once

#include <algorithm>
#include <cstdint>
#include <map>
#include <optional>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace transfusion_pose {

struct InstantGrouperOptions {
  double max_sync_diff = 0.005;      // s: stamps this close are one instant
  double max_wait = 0.15;            // s: publish an instant after waiting this long for views
  double camera_timeout = 1.0;       // s: a camera silent this long is not waited for
  double backwards_tolerance = 1.0;  // s: stamps further back restart (bag loop)
  int min_views = 2;                 // fewer views: the instant is dropped (counted)
};

template <typename View>
class InstantGrouper {
 public:
  struct Instant {
    double stamp = 0, first_arrival = 0;
    int opener = -1;  // the camera whose view opened it (its stamp is `stamp`)
    std::vector<std::optional<View>> views;  // per camera
    int count = 0;
  };
  enum class Arrival { kGrouped, kLate };
  struct Counters {
    uint64_t late = 0, restarts = 0, dropped_few_views = 0;
  };

  InstantGrouper(int cameras, InstantGrouperOptions options)
      : options_(options),
        last_heard_(static_cast<size_t>(cameras), 0.0),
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
    if (!heard_any_) {
      // The graph starts slowly (model loading): wait for every camera from the first view on.
      for (double& t : last_heard_) t = now;
      heard_any_ = true;
    }
    last_heard_.at(static_cast<size_t>(camera)) = now;
    // Time went back when a camera's own stamps do: one camera (host) lagging or with a clock
    // offset behind the others only makes its views late, it never resets everyone.
    auto& newest = newest_.at(static_cast<size_t>(camera));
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
      ++counters_.late;  // its instant already went out without it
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
    if (complete(instant, now)) flushThrough(it, out);
    return Arrival::kGrouped;
  }

  // The timer: instants that waited max_wait, or are complete now that a camera timed out.
  void poll(double now, std::vector<Instant>* out) {
    auto due = pending_.end();
    for (auto it = pending_.begin(); it != pending_.end(); ++it)
      if (now - it->second.first_arrival >= options_.max_wait || complete(it->second, now))
        due = it;
    if (due != pending_.end()) flushThrough(due, out);
  }

  // Time went back (a stamp here, or the caller's clock): forget the old timeline. Its views still
  // in flight in the next kStaleWindow s are dropped as late.
  void restart(double now) {
    std::optional<double> old_end;
    for (const auto& n : newest_)
      if (n && (!old_end || *n > *old_end)) old_end = n;
    if (old_end) restarted_at_ = std::make_pair(*old_end, now);
    pending_.clear();
    for (auto& n : newest_) n.reset();
    has_published_ = false;
    ++counters_.restarts;
  }

  bool silent(int camera, double now) const {
    return now - last_heard_.at(static_cast<size_t>(camera)) >= options_.camera_timeout;
  }
  size_t pending() const { return pending_.size(); }
  const Counters& counters() const { return counters_; }

 private:
  using Iterator = typename std::map<double, Instant>::iterator;

  bool complete(const Instant& instant, double now) const {
    for (size_t c = 0; c < last_heard_.size(); ++c)
      if (!instant.views[c] && now - last_heard_[c] < options_.camera_timeout) return false;
    return instant.count >= options_.min_views;  // fewer: wait (max_wait) for more
  }

  void flushThrough(Iterator last, std::vector<Instant>* out) {
    const auto end = std::next(last);
    last_published_ = has_published_ ? std::max(last_published_, last->first) : last->first;
    has_published_ = true;
    for (auto it = pending_.begin(); it != end; ++it) {
      if (it->second.count >= options_.min_views)
        out->push_back(std::move(it->second));
      else
        ++counters_.dropped_few_views;
    }
    pending_.erase(pending_.begin(), end);
  }

  InstantGrouperOptions options_;
  std::vector<double> last_heard_;
  std::map<double, Instant> pending_;
  std::vector<std::optional<double>> newest_;              // per camera
  static constexpr double kStaleWindow = 0.5;              // s after a restart
  std::optional<std::pair<double, double>> restarted_at_;  // (old timeline's end, now)
  bool heard_any_ = false, has_published_ = false;
  double last_published_ = 0;
  Counters counters_;
};

}  // namespace transfusion_pose
