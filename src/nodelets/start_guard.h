// StartGuard: a nodelet's onInit work runs inside run(). A failure (a parameter check, a file that
// does not load, a transport that cannot subscribe) never escapes into the nodelet manager:
//   * one FATAL line naming the reason,
//   * the nodelet's teardown of what it had created (subscribers first),
//   * an ERROR on /diagnostics ("not started: <reason>") for as long as the nodelet stays loaded,
//     so a monitor shows why nothing comes instead of a silent nodelet,
//   * with ~exit_on_failure (documented for a nodelet in a manager of its own), the process exits
//     with status 1, so roslaunch's required/respawn and scripts see the failure.
// Other nodelets of the manager keep running.
#pragma once

#include <diagnostic_updater/diagnostic_updater.h>
#include <ros/ros.h>

#include <cstdio>
#include <cstdlib>
#include <exception>
#include <memory>
#include <string>

namespace transfusion_pose {

// ~exit_on_failure, read only after a failed start (both nodelets).
struct StartGuardOptions {
  bool exit_on_failure = false;
};

class StartGuard {
 public:
  // A start failure whose message is complete (it names the parameter or file).
  struct Failure : std::runtime_error {
    using std::runtime_error::runtime_error;
  };

  template <typename Start, typename Teardown>
  bool run(const std::string& name, ros::NodeHandle& nh, ros::NodeHandle& pnh, Start&& start,
           Teardown&& teardown) {
    try {
      start();
      return true;
    } catch (const std::exception& e) {
      reason_ = e.what();
    } catch (...) {
      reason_ = "unknown exception";
    }
    ROS_FATAL_NAMED(name, "not started: %s", reason_.c_str());
    try {
      teardown();
    } catch (const std::exception& e) {
      ROS_ERROR_NAMED(name, "teardown after the failed start: %s", e.what());
    }
    StartGuardOptions options;
    pnh.param("exit_on_failure", options.exit_on_failure, options.exit_on_failure);
    if (options.exit_on_failure) {
      // Later, from a timer: the FATAL line reaches rosout first and the loader is not mid-call.
      exit_timer_ = nh.createWallTimer(
          ros::WallDuration(0.5),
          [](const ros::WallTimerEvent&) {
            std::fflush(nullptr);
            std::_Exit(EXIT_FAILURE);
          },
          true);
      return false;
    }
    updater_ = std::make_unique<diagnostic_updater::Updater>(nh, pnh, name);
    updater_->setHardwareID("transfusion_pose");
    updater_->add("start", [this](diagnostic_updater::DiagnosticStatusWrapper& status) {
      status.summary(diagnostic_msgs::DiagnosticStatus::ERROR, "not started: " + reason_);
    });
    timer_ = nh.createWallTimer(ros::WallDuration(1.0),
                                [this](const ros::WallTimerEvent&) { updater_->force_update(); });
    return false;
  }

 private:
  std::string reason_;
  std::unique_ptr<diagnostic_updater::Updater> updater_;
  ros::WallTimer timer_, exit_timer_;
};

}  // namespace transfusion_pose
