// LogThrottle: one line per key (an event kind and its camera/topic) per period. ROS's *_THROTTLE
// macros throttle per call site, so two different problems logged from one place would hide each
// other.
#pragma once

#include <ros/console.h>
#include <ros/time.h>

#include <atomic>
#include <cstdint>
#include <exception>
#include <map>
#include <mutex>
#include <string>

namespace transfusion_pose {

class LogThrottle {
 public:
  explicit LogThrottle(double period = 5.0) : period_(period) {}
  // True when `key` was not let through in the last period (and lets it through now).
  bool due(const std::string& key) {
    std::lock_guard<std::mutex> lock(mutex_);
    const ros::WallTime now = ros::WallTime::now();
    auto it = last_.find(key);
    if (it != last_.end() && (now - it->second).toSec() < period_) return false;
    last_[key] = now;
    return true;
  }

 private:
  double period_;
  std::mutex mutex_;
  std::map<std::string, ros::WallTime> last_;
};

// Runs a callback body; an exception is counted and logged (throttled per `what`), never let out
// to the nodelet manager, where it would abort every nodelet of the process.
template <typename F>
void guardedCallback(LogThrottle& throttle, std::atomic<uint64_t>& errors,
                     const std::string& logger, const std::string& what, F&& body) {
  try {
    body();
  } catch (const std::exception& e) {
    ++errors;
    if (throttle.due("callback " + what))
      ROS_ERROR_NAMED(logger, "%s: %s (counted in the diagnostics)", what.c_str(), e.what());
  }
}

}  // namespace transfusion_pose
