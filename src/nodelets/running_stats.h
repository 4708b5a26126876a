// Count, mean, max and last value of a stream of timings (diagnostics).
#pragma once

#include <algorithm>
#include <cstdint>

namespace transfusion_pose {

class RunningStats {
 public:
  void add(double value) {
    ++count_;
    sum_ += value;
    max_ = count_ == 1 ? value : std::max(max_, value);
    last_ = value;
  }
  void reset() { *this = RunningStats(); }
  uint64_t count() const { return count_; }
  double mean() const { return count_ > 0 ? sum_ / count_ : 0.0; }
  double max() const { return max_; }
  double last() const { return last_; }

 private:
  uint64_t count_ = 0;
  double sum_ = 0, max_ = 0, last_ = 0;
};

}  // namespace transfusion_pose
