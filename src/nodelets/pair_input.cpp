#include "pair_input.h"

#include <algorithm>
#include <boost/bind/bind.hpp>
#include <cstdio>

namespace transfusion_pose {

PairInput::PairInput(int slot_, int cam_a, int cam_b, const RigCamera& a, const RigCamera& b,
                     bool stand_in_)
    : slot(slot_),
      cam{cam_a, cam_b},
      camera{a, b},
      stand_in(stand_in_),
      name(a.name + "-" + b.name + (stand_in_ ? " (stand-in)" : "")) {}

void PairInput::subscribe(image_transport::ImageTransport& it, ros::NodeHandle& nh,
                          const ros::NodeHandle& pnh, const PairFusionParameters& params,
                          SetCallback on_set, ImageCallback on_image) {
  for (int v = 0; v < 2; ++v) {
    image_sub_[v].subscribe(it, nh, camera[v].image_topic, params.image_transport,
                            params.built_in_decoder, pnh);
    info_sub_[v].subscribe(nh, camera[v].camera_info_topic, kCameraQueue);
    image_sub_[v].registerCallback([this, v, on_image](const sensor_msgs::ImageConstPtr& image) {
      ++received[2 * v];
      on_image(cam[v], *image);
    });
    info_sub_[v].registerCallback(
        [this, v](const sensor_msgs::CameraInfoConstPtr&) { ++received[2 * v + 1]; });
  }
  const auto deliver = [this, on_set](const sensor_msgs::ImageConstPtr& ia,
                                      const sensor_msgs::CameraInfoConstPtr& ca,
                                      const sensor_msgs::ImageConstPtr& ib,
                                      const sensor_msgs::CameraInfoConstPtr& cb) {
    ++synced;
    if (active) on_set(PairSet{this, {ia, ib}, {ca, cb}});
  };
  // boost::bind: the Synchronizer calls it with 9 arguments (the unused ones NullType).
  namespace ph = boost::placeholders;
  const auto callback = boost::bind<void>(deliver, ph::_1, ph::_2, ph::_3, ph::_4);
  if (params.approximate_sync) {
    ApproxPolicy policy(params.queue_size);
    policy.setMaxIntervalDuration(ros::Duration(params.slop));
    policy.setReset(true);  // clear the queues when (sim) time jumps back: bag loops
    approx_sync_ = std::make_unique<message_filters::Synchronizer<ApproxPolicy>>(
        static_cast<const ApproxPolicy&>(policy), image_sub_[0], info_sub_[0], image_sub_[1],
        info_sub_[1]);
    approx_sync_->registerCallback(callback);
  } else {
    ExactPolicy policy(params.queue_size);
    policy.setReset(true);
    exact_sync_ = std::make_unique<message_filters::Synchronizer<ExactPolicy>>(
        static_cast<const ExactPolicy&>(policy), image_sub_[0], info_sub_[0], image_sub_[1],
        info_sub_[1]);
    exact_sync_->registerCallback(callback);
  }
}

void PairInput::unsubscribe() {
  for (int v = 0; v < 2; ++v) {
    image_sub_[v].unsubscribe();
    info_sub_[v].unsubscribe();
  }
}

std::string PairInput::prepareView(const PairSet& set, int v, CameraPoseSource& poses,
                                   cv_bridge::CvImageConstPtr& image, CameraModel& model,
                                   std::string* kind) const {
  const RigCamera& rc = camera[v];
  const sensor_msgs::Image& msg = *set.image[v];
  *kind = "input";
  std::string problem = viewInputProblem(msg, *set.info[v], rc);
  if (!problem.empty()) return problem;
  *kind = "encoding";
  try {
    image = cv_bridge::toCvShare(set.image[v], sensor_msgs::image_encodings::BGR8);
  } catch (const std::exception& e) {
    return rc.image_topic + ": cannot convert the image to bgr8 (" + e.what() + ")";
  }
  *kind = "calibration";
  const std::string& frame = msg.header.frame_id.empty() ? rc.frame_id : msg.header.frame_id;
  try {
    model = CameraModel(toIntrinsics(*set.info[v]),
                        poses.worldTcam(cam[v], frame, msg.header.stamp), rc.name);
  } catch (const std::exception& e) {
    return rc.camera_info_topic + ": " + e.what();
  }
  return "";
}

std::string PairInput::checkSynchronisation(const PairFusionParameters& params) {
  // Raw receipts >> synchronised sets: the inputs do not synchronise (stamps differ, or the
  // queues are too short for the network delay).
  uint64_t delta[kInputs], max_delta = 0;
  for (int k = 0; k < kInputs; ++k) {
    const uint64_t now = received[k];
    delta[k] = now - window_received_[k];
    window_received_[k] = now;
    max_delta = std::max(max_delta, delta[k]);
  }
  const uint64_t synced_now = synced, synced_window = synced_now - window_synced_;
  window_synced_ = synced_now;
  not_synchronising_ = max_delta > 0 && max_delta >= 3 * synced_window;
  if (!not_synchronising_) return "";
  char text[2048];
  std::snprintf(
      text, sizeof(text),
      "pair %s: low number of synchronised image/camera_info sets in the last %.0f s (%lu):\n"
      "\t%s: %lu\n\t%s: %lu\n\t%s: %lu\n\t%s: %lu\n"
      "Possible issues:\n"
      "\t* the stamps of the four topics do not match: try _approximate_sync:=true (now %s) or a "
      "larger _slop (now %g s)\n"
      "\t* the images arrive in bursts or late (slow network, compressed transport): increase "
      "_queue_size (now %d)\n"
      "\t* a camera_info is not published with every image",
      name.c_str(), params.sync_check_period, static_cast<unsigned long>(synced_window),
      camera[0].image_topic.c_str(), static_cast<unsigned long>(delta[0]),
      camera[0].camera_info_topic.c_str(), static_cast<unsigned long>(delta[1]),
      camera[1].image_topic.c_str(), static_cast<unsigned long>(delta[2]),
      camera[1].camera_info_topic.c_str(), static_cast<unsigned long>(delta[3]),
      params.approximate_sync ? "true" : "false", params.slop, params.queue_size);
  return text;
}

void PairInput::diagnose(diagnostic_updater::DiagnosticStatusWrapper& status,
                         const PairScheduler<PairSet>::Counters& scheduled, uint64_t missing_tf_a,
                         uint64_t missing_tf_b, uint64_t scheduler_restarts) {
  using diagnostic_msgs::DiagnosticStatus;
  bool window_full = false;
  const auto [images, sets, done, failures, bad_values] = health_.update(
      ros::WallTime::now().toSec(),
      {received[0] + received[2], synced, processed, failed, non_finite}, &window_full);
  const std::string window = std::to_string(static_cast<int>(health_.window())) + " s";
  if (stand_in && !active)
    status.summary(DiagnosticStatus::OK, "idle (stand-in, the rig pair is whole)");
  else if (failures > 0 && done == 0)
    status.summary(DiagnosticStatus::ERROR, "every set failed in the last " + window);
  else if (window_full && sets > 0 && done + failures == 0)
    status.summary(DiagnosticStatus::ERROR,
                   "stalled: sets arrive, none processed in the last " + window);
  else if (bad_values > 0)
    status.summary(DiagnosticStatus::WARN, "the network gave NaN/inf heatmaps");
  else if (failures > 0)
    status.summary(DiagnosticStatus::WARN, std::to_string(failures) + " of " +
                                               std::to_string(failures + done) +
                                               " sets failed in the last " + window);
  else if (not_synchronising_ || (window_full && images > 0 && sets == 0))
    status.summary(DiagnosticStatus::WARN, "inputs not synchronising");
  else if (missing_tf_a + missing_tf_b > 0)
    status.summary(DiagnosticStatus::WARN, "missing TF: using rig file poses");
  else if (synced == 0)
    status.summary(DiagnosticStatus::WARN, "no synchronised input yet");
  else if (window_full && images == 0)
    status.summary(DiagnosticStatus::WARN, "no input in the last " + window);
  else if (stand_in)
    status.summary(DiagnosticStatus::WARN, "stand-in for the silent partner of " + camera[0].name);
  else
    status.summary(DiagnosticStatus::OK, "running");
  status.add("processed (last " + window + ")", done);
  status.add("failed (last " + window + ")", failures);
  for (int v = 0; v < 2; ++v) {
    status.add("images received " + camera[v].name, static_cast<uint64_t>(received[2 * v]));
    status.add("camera_info received " + camera[v].name,
               static_cast<uint64_t>(received[2 * v + 1]));
  }
  status.add("synchronised", static_cast<uint64_t>(synced));
  status.add("processed", static_cast<uint64_t>(processed));
  status.add("dropped", scheduled.dropped);
  status.add("failed", static_cast<uint64_t>(failed));
  status.add("non-finite heatmap values", static_cast<uint64_t>(non_finite));
  status.add("images not decoded", image_sub_[0].decodeFailures() + image_sub_[1].decodeFailures());
  status.add("scheduler restarts (time jumps)", scheduler_restarts);
  status.add("missing TF " + camera[0].name, missing_tf_a);
  status.add("missing TF " + camera[1].name, missing_tf_b);
  std::lock_guard<std::mutex> lock(stats_mutex);
  status.add("inference ms (mean)", inference_ms.mean());
  status.add("processing ms (mean)", total_ms.mean());
  status.add("latency ms stamp to keypoints (mean)", latency_ms.mean());
  status.add("latency ms stamp to keypoints (max)", latency_ms.max());
  status.add("localiser runs", localiser_runs);
  status.add("localiser locks", localiser_locks);  // the track (re)started from it
  status.add("localiser found nobody", localiser_nobody);
  status.add("localiser ms per view (mean)", localiser_ms.mean());
  status.add("crop source " + camera[0].name, crop_source[0]);
  status.add("crop source " + camera[1].name, crop_source[1]);
}

}  // namespace transfusion_pose
