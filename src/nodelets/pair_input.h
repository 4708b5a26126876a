// PairInput: the ROS side of one fusion pair: image + camera_info of both cameras (ImageInput and
// message_filters' ApproximateTime / ExactTime), receipt counters, the synchronisation health
// check, the pair's statistics and its diagnostics. Each synchronised set goes to a callback.
// A stand-in pair (see StandInPairs) publishes only its first camera's view.
#pragma once

// ApproximateTime prints "Detected jump back in time. Clearing message filter queues" and
// "Messages of type N arrived out of order" on every bag loop, under the including package's
// logger. Its header goes under a logger of its own, which quietTimeJumpLoggers() lowers to ERROR:
// the nodelet's own reset line and counters report a loop once.
#include <ros/console.h>
#pragma push_macro("ROSCONSOLE_PACKAGE_NAME")
#undef ROSCONSOLE_PACKAGE_NAME
#define ROSCONSOLE_PACKAGE_NAME "transfusion_pose_sync"
#include <message_filters/sync_policies/approximate_time.h>
#pragma pop_macro("ROSCONSOLE_PACKAGE_NAME")

#include <cv_bridge/cv_bridge.h>
#include <diagnostic_updater/diagnostic_updater.h>
#include <message_filters/subscriber.h>
#include <message_filters/sync_policies/exact_time.h>
#include <message_filters/synchronizer.h>
#include <sensor_msgs/CameraInfo.h>
#include <sensor_msgs/Image.h>

#include <atomic>
#include <functional>
#include <memory>
#include <mutex>
#include <string>

#include "camera_pose_source.h"
#include "image_input.h"
#include "pair_fusion_parameters.h"
#include "running_stats.h"
#include "transfusion_pose/health_window.h"
#include "transfusion_pose/pair_scheduler.h"

namespace transfusion_pose {

class PairInput;

// One synchronised set of a pair, as the scheduler queues it.
struct PairSet {
  PairInput* pair = nullptr;
  sensor_msgs::ImageConstPtr image[2];
  sensor_msgs::CameraInfoConstPtr info[2];
};

class PairInput {
 public:
  static constexpr int kInputs = 4;  // image a, info a, image b, info b

  // slot: the pair's index in the scheduler. cam: rig camera indices.
  PairInput(int slot, int cam_a, int cam_b, const RigCamera& a, const RigCamera& b, bool stand_in);
  ~PairInput() { unsubscribe(); }

  using SetCallback = std::function<void(PairSet&&)>;
  using ImageCallback = std::function<void(int camera, const sensor_msgs::Image&)>;
  void subscribe(image_transport::ImageTransport& it, ros::NodeHandle& nh,
                 const ros::NodeHandle& pnh, const PairFusionParameters& params, SetCallback on_set,
                 ImageCallback on_image);
  void unsubscribe();

  // View v of a set as the network needs it: the bgr8 image and the camera model (intrinsics
  // from camera_info, pose from `poses`). "" or the problem, naming the topic; *kind classes it
  // (input, encoding, calibration) for throttling.
  std::string prepareView(const PairSet& set, int v, CameraPoseSource& poses,
                          cv_bridge::CvImageConstPtr& image, CameraModel& model,
                          std::string* kind) const;

  // Every sync_check_period: "" or the warning (image_pipeline's stereo_view check).
  std::string checkSynchronisation(const PairFusionParameters& params);
  void diagnose(diagnostic_updater::DiagnosticStatusWrapper& status,
                const PairScheduler<PairSet>::Counters& scheduled, uint64_t missing_tf_a,
                uint64_t missing_tf_b, uint64_t scheduler_restarts);

  const int slot;
  const int cam[2];
  const RigCamera camera[2];
  const bool stand_in;
  const std::string name;
  std::atomic<bool> active{true};  // stand-ins: only while their orphan needs them

  // Counters (any thread).
  std::atomic<uint64_t> received[kInputs] = {{0}, {0}, {0}, {0}};
  std::atomic<uint64_t> synced{0}, processed{0}, failed{0}, non_finite{0};

  // Statistics (the worker writes, diagnostics read), guarded by stats_mutex.
  std::mutex stats_mutex;
  RunningStats inference_ms, total_ms, latency_ms, localiser_ms;
  uint64_t localiser_runs = 0, localiser_locks = 0, localiser_nobody = 0;
  std::string crop_source[2] = {"none", "none"};
  double localiser_time = 0;  // stamp of the last localiser run (worker thread only)
  void recordLocaliser(bool seed, bool nobody, double ms) {
    std::lock_guard<std::mutex> lock(stats_mutex);
    ++localiser_runs;
    localiser_locks += seed ? 1 : 0;
    localiser_nobody += nobody ? 1 : 0;
    localiser_ms.add(ms);
  }
  void recordTimes(double inference, double total) {
    std::lock_guard<std::mutex> lock(stats_mutex);
    inference_ms.add(inference);
    total_ms.add(total);
  }
  void recordLatency(double latency) {  // a view's keypoints sent
    std::lock_guard<std::mutex> lock(stats_mutex);
    latency_ms.add(latency);
  }

 private:
  using Image = sensor_msgs::Image;
  using CameraInfo = sensor_msgs::CameraInfo;
  using ExactPolicy =
      message_filters::sync_policies::ExactTime<Image, CameraInfo, Image, CameraInfo>;
  using ApproxPolicy =
      message_filters::sync_policies::ApproximateTime<Image, CameraInfo, Image, CameraInfo>;

  ImageInput image_sub_[2];
  message_filters::Subscriber<CameraInfo> info_sub_[2];
  std::unique_ptr<message_filters::Synchronizer<ExactPolicy>> exact_sync_;
  std::unique_ptr<message_filters::Synchronizer<ApproxPolicy>> approx_sync_;
  uint64_t window_received_[kInputs] = {0, 0, 0, 0}, window_synced_ = 0;  // sync check only
  bool not_synchronising_ = false;
  // images, synced, processed, failed, non-finite values over the last 10 s (diagnose() only)
  HealthWindow<5> health_{10.0};
};

}  // namespace transfusion_pose
