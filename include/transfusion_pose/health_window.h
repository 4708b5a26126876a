// HealthWindow: counter totals sampled at every diagnostics update, and how much each grew over
// the last `window` seconds, so that a status tells what happens now: cumulative counters would
// report an old failure forever, or hide a new one behind hours of successes.
#pragma once

#include <array>
#include <cstdint>
#include <deque>
#include <utility>

namespace transfusion_pose {

template <size_t N>
class HealthWindow {
 public:
  using Totals = std::array<uint64_t, N>;
  explicit HealthWindow(double window) : window_(window) {}

  // Adds the sample (now in s); returns each total's growth over the window. *full: the samples
  // span (nearly) the whole window, so "nothing happened" means something.
  Totals update(double now, const Totals& totals, bool* full = nullptr) {
    samples_.emplace_back(now, totals);
    while (samples_.size() > 2 && now - samples_[1].first >= window_) samples_.pop_front();
    const auto& [then, old] = samples_.front();
    if (full) *full = now - then >= window_ - 1.5;  // the diagnostics run every 1 s
    Totals growth{};
    for (size_t i = 0; i < N; ++i) growth[i] = totals[i] - old[i];
    return growth;
  }
  double window() const { return window_; }

 private:
  double window_;
  std::deque<std::pair<double, Totals>> samples_;
};

}  // namespace transfusion_pose
