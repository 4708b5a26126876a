// InstantOutbox: holds a pair worker's outputs of one instant until the worker is done with that
// instant (it takes a set of another instant, or has nothing to take and no pair is awaited,
// PairScheduler::awaited), then sends them together.
// PairScheduler serves every pair that holds an instant before the next one starts, so the
// triangulation gets all of one nodelet's views of an instant at once: its wait for views then
// covers other hosts and dead pairs, not the uneven inference times of the pairs in turn (at a
// high input rate those outgrew the learnt wait and cost skeletons a pair's views). Each output
// is delayed by at most the rest of its instant's turns. Not thread-safe (one worker); ROS-free.
#pragma once

#include <cmath>
#include <exception>
#include <functional>
#include <stdexcept>
#include <utility>
#include <vector>

namespace transfusion_pose {

template <typename Output>
class InstantOutbox {
 public:
  using Send = std::function<void(Output&)>;

  // same_instant: s, stamps this close are one instant (PairScheduler's rule).
  InstantOutbox(double same_instant, Send send)
      : same_instant_(same_instant), send_(std::move(send)) {
    if (!(same_instant >= 0)) throw std::invalid_argument("InstantOutbox: same_instant < 0");
    if (!send_) throw std::invalid_argument("InstantOutbox: no send function");
  }

  // Before the worker processes a set at `stamp`: what is held for another instant goes out.
  void begin(double stamp) {
    if (!held_.empty() && std::abs(stamp - stamp_) > same_instant_) flush();
    stamp_ = stamp;
  }
  // An output of the instant begun last.
  void hold(Output output) { held_.push_back(std::move(output)); }
  // The worker has nothing to take (or stops): everything held goes out, in the order held.
  void flush() {
    // A send that throws loses only its own output: the others still go out, then the first
    // error is rethrown (the caller counts it); nothing is held to be sent twice.
    std::vector<Output> out;
    out.swap(held_);
    std::exception_ptr error;
    for (Output& o : out) {
      try {
        send_(o);
      } catch (...) {
        if (!error) error = std::current_exception();
      }
    }
    if (error) std::rethrow_exception(error);
  }
  size_t held() const { return held_.size(); }

 private:
  double same_instant_;
  Send send_;
  double stamp_ = 0;
  std::vector<Output> held_;
};

}  // namespace transfusion_pose
