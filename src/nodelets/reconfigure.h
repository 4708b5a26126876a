// Reconfigure: a nodelet's dynamic_reconfigure server for the parameters of its cfg/*.cfg (the
// README's "run time" column). Every request goes to the nodelet's apply() under the nodelet's
// own lock, the one its callbacks and worker hold while they read those values, so a change
// never lands in the middle of a frame. apply() takes each field with take(); a value the core
// refuses is put back into the request, so the server reports the value still in force, and it
// is logged (throttled) naming the parameter, while the rest of the request is taken.
#pragma once

#include <dynamic_reconfigure/server.h>
#include <ros/ros.h>

#include <boost/thread/recursive_mutex.hpp>
#include <functional>
#include <mutex>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "log_throttle.h"

namespace transfusion_pose {

// A field the core refused: its parameter name and why.
struct Refusal {
  std::string parameter, reason;
};

// One field of a request: set(requested) applies it when it differs from the value in force; when
// set throws std::invalid_argument (the core refuses it), the value in force is put back.
template <typename T, typename Set>
void take(const char* parameter, T& requested, const T& in_force, std::vector<Refusal>* refused,
          Set&& set) {
  if (requested == in_force) return;
  try {
    set(requested);
  } catch (const std::invalid_argument& e) {
    refused->push_back({parameter, e.what()});
    requested = in_force;
  }
}

template <typename Config>
class Reconfigure {
 public:
  // apply(request, in_force, refused): called under `nodelet_mutex`. `in_force` starts as the
  // values the nodelet read at start (so the first call, made here, changes nothing). logger:
  // the nodelet's name, as NODELET_* log under it.
  using Apply = std::function<void(Config&, const Config&, std::vector<Refusal>*)>;

  Reconfigure(const ros::NodeHandle& pnh, const std::string& logger, std::mutex& nodelet_mutex,
              const Config& in_force, Apply apply)
      : server_(server_mutex_, pnh),
        logger_(logger),
        nodelet_mutex_(nodelet_mutex),
        in_force_(in_force),
        apply_(std::move(apply)) {
    // The server read ~ parameters (clamped to the .cfg ranges); what is in force is what the
    // nodelet validated at start, so that is what it reports.
    server_.updateConfig(in_force_);
    server_.setCallback([this](Config& request, uint32_t) { onRequest(request); });
  }

 private:
  void onRequest(Config& request) {
    std::vector<Refusal> refused;
    {
      std::lock_guard<std::mutex> lock(nodelet_mutex_);
      apply_(request, in_force_, &refused);
      in_force_ = request;
    }
    for (const Refusal& r : refused)
      if (throttle_.due(r.parameter))
        ROS_ERROR_NAMED(logger_,
                        "dynamic_reconfigure: ~%s refused (%s); keeping the value in force",
                        r.parameter.c_str(), r.reason.c_str());
  }

  boost::recursive_mutex server_mutex_;  // the server's own (its config and callback)
  dynamic_reconfigure::Server<Config> server_;
  std::string logger_;
  std::mutex& nodelet_mutex_;
  Config in_force_;
  Apply apply_;
  LogThrottle throttle_;
};

}  // namespace transfusion_pose
