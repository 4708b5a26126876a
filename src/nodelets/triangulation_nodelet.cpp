// TriangulationNodelet: gathers the Keypoints2D of every camera of the rig by stamp
// (InstantGrouper: all live cameras reported, or ~max_wait with whatever >= ~min_views came),
// checks each view's left/right labels and triangulates, runs the core's JointFilter (~filter)
// and publishes Skeleton3D (also the pair nodelet's crop feedback), rviz markers and REP-155 TF.
// A dead or late camera never stalls the output; stamps going backwards (bag loop) reset it.
// The view rule, its thresholds and the check are tunable at run time (cfg/Triangulation.cfg).
#include <diagnostic_updater/diagnostic_updater.h>
#include <nodelet/nodelet.h>
#include <sensor_msgs/CameraInfo.h>
#include <tf2_ros/transform_broadcaster.h>

#include <algorithm>
#include <memory>
#include <mutex>
#include <pluginlib/class_list_macros.hpp>
#include <string>
#include <vector>

#include "camera_pose_source.h"
#include "camera_tf_listener.h"
#include "log_throttle.h"
#include "ros_conversions.h"
#include "running_stats.h"
#include "skeleton_markers.h"
#include "start_guard.h"
#include "transfusion_pose/health_window.h"
#include "transfusion_pose/triangulation.h"
#include "triangulation_parameters.h"

namespace transfusion_pose {

class TriangulationNodelet : public nodelet::Nodelet {
 public:
  ~TriangulationNodelet() override { shutdown(); }

 private:
  struct Camera {
    RigCamera rig;
    int rig_index = 0;
    std::string keypoints_topic;
    ros::Subscriber keypoints_sub, info_sub;
    sensor_msgs::CameraInfoConstPtr info;  // latest usable one
    bool info_warned = false;
    uint64_t received = 0, rejected = 0;
  };
  using Grouper = InstantGrouper<Keypoints2DConstPtr>;

  void onInit() override {
    guard_.run(
        getName(), getNodeHandle(), getPrivateNodeHandle(), [this] { start(); },
        [this] { shutdown(); });
  }
  void start();
  void shutdown();
  void onKeypoints(size_t camera, const Keypoints2DConstPtr& msg);
  void onCameraInfo(size_t camera, const sensor_msgs::CameraInfoConstPtr& msg);
  void onTimer();
  template <typename F>
  void guarded(const std::string& what, F&& body) {
    guardedCallback(throttle_, callback_errors_, getName(), what, body);
  }
  void reset(const std::string& why);
  void publish(const Grouper::Instant& instant);
  void diagnose(diagnostic_updater::DiagnosticStatusWrapper& status);

  TriangulationParameters params_;  // .triangulation under mutex_ (dynamic_reconfigure)
  Rig rig_;
  std::vector<std::unique_ptr<Camera>> cameras_;
  ros::Publisher skeleton_pub_, markers_pub_;
  std::unique_ptr<tf2_ros::Buffer> tf_buffer_;
  std::unique_ptr<CameraTfListener> tf_listener_;
  std::unique_ptr<CameraPoseSource> poses_;
  std::unique_ptr<tf2_ros::TransformBroadcaster> tf_broadcaster_;
  std::unique_ptr<diagnostic_updater::Updater> updater_;
  ros::WallTimer timer_, diagnostics_timer_;
  std::unique_ptr<Reconfigure<TriangulationConfig>> reconfigure_;  // view rule, thresholds
  StartGuard guard_;
  LogThrottle throttle_;

  std::mutex mutex_;  // everything below
  std::unique_ptr<Grouper> grouper_;
  std::unique_ptr<JointFilter> filter_;
  std::atomic<uint64_t> callback_errors_{0};
  ros::Time last_now_;
  bool delete_all_ = true;  // DELETEALL leads the next MarkerArray (start, reset)
  uint64_t published_complete_ = 0, published_partial_ = 0, dropped_few_views_ = 0, resets_ = 0;
  uint64_t valid_skeletons_ = 0, predicted_joints_ = 0, filter_resets_ = 0, label_exchanges_ = 0;
  uint64_t bone_corrections_ = 0, implausible_bones_ = 0;
  RunningStats latency_ms_, views_used_;
  HealthWindow<2> health_{10.0};  // keypoints received, skeletons published
};

void TriangulationNodelet::shutdown() {
  reconfigure_.reset();
  timer_.stop();
  diagnostics_timer_.stop();
  for (auto& camera : cameras_) {
    camera->keypoints_sub.shutdown();
    camera->info_sub.shutdown();
  }
}

void TriangulationNodelet::start() {
  quietTimeJumpLoggers();
  ros::NodeHandle& nh = getNodeHandle();
  ros::NodeHandle& pnh = getPrivateNodeHandle();
  params_ = readTriangulationParameters(pnh);
  try {
    rig_ = loadRig(params_.rig_path);
  } catch (const std::exception& e) {
    throw StartGuard::Failure("~rig: " + std::string(e.what()));
  }
  if (params_.world_frame.empty()) params_.world_frame = rig_.world_frame;
  rig_.world_frame = params_.world_frame;
  for (const std::string& name : selectCameras(pnh, rig_, params_.rig_path)) {
    auto camera = std::make_unique<Camera>();
    camera->rig = rig_.camera(name);
    camera->rig_index = rig_.index(name);
    pnh.param(name + "/keypoints_topic", camera->keypoints_topic, name + "/keypoints");
    pnh.param(name + "/camera_info_topic", camera->rig.camera_info_topic,
              camera->rig.camera_info_topic);
    cameras_.push_back(std::move(camera));
  }
  grouper_ = std::make_unique<Grouper>(static_cast<int>(cameras_.size()), params_.grouping);
  filter_ = std::make_unique<JointFilter>(params_.filter);
  if (params_.use_tf) {
    tf_buffer_ = std::make_unique<tf2_ros::Buffer>();
    tf_listener_ = std::make_unique<CameraTfListener>(*tf_buffer_, nh);
  }
  // No waiting in a callback: the camera poses are static TF, or the rig file's.
  poses_ = std::make_unique<CameraPoseSource>(rig_, params_.rig_path, tf_buffer_.get(), 0.0,
                                              ROSCONSOLE_DEFAULT_NAME "." + getName());
  tf_broadcaster_ = std::make_unique<tf2_ros::TransformBroadcaster>();
  skeleton_pub_ = pnh.advertise<Skeleton3D>("skeleton", 5);
  markers_pub_ = pnh.advertise<visualization_msgs::MarkerArray>("markers", 5);
  updater_ = std::make_unique<diagnostic_updater::Updater>(nh, pnh, getName());
  updater_->setHardwareID("transfusion_pose");
  updater_->add("triangulation",
                [this](diagnostic_updater::DiagnosticStatusWrapper& status) { diagnose(status); });
  for (size_t c = 0; c < cameras_.size(); ++c) {
    Camera& camera = *cameras_[c];
    camera.keypoints_sub = nh.subscribe<Keypoints2D>(
        camera.keypoints_topic, 10, [this, c](const Keypoints2DConstPtr& msg) {
          guarded("keypoints " + cameras_[c]->keypoints_topic, [&] { onKeypoints(c, msg); });
        });
    if (params_.intrinsics == "camera_info")
      camera.info_sub = nh.subscribe<sensor_msgs::CameraInfo>(
          camera.rig.camera_info_topic, 1,
          [this, c](const sensor_msgs::CameraInfoConstPtr& msg) { onCameraInfo(c, msg); });
  }
  reconfigure_ = std::make_unique<Reconfigure<TriangulationConfig>>(
      pnh, getName(), mutex_, toConfig(params_.triangulation),
      [this](TriangulationConfig& request, const TriangulationConfig& now, auto* refused) {
        applyConfig(request, now, params_.triangulation, refused);
      });
  timer_ = nh.createWallTimer(
      ros::WallDuration(std::min(0.02, params_.grouping.max_wait / 2)),
      [this](const ros::WallTimerEvent&) { guarded("timer", [this] { onTimer(); }); });
  diagnostics_timer_ = nh.createWallTimer(
      ros::WallDuration(1.0), [this](const ros::WallTimerEvent&) { updater_->force_update(); });
  NODELET_INFO("triangulating %zu cameras of %s in frame %s, body id %s, temporal filter %s",
               cameras_.size(), params_.rig_path.c_str(), params_.world_frame.c_str(),
               params_.body_id.c_str(), params_.filter.enabled ? "on" : "off");
}

void TriangulationNodelet::reset(const std::string& why) {
  NODELET_WARN("%s: resetting (dropping %zu pending stamp groups)", why.c_str(),
               grouper_->pending());
  delete_all_ = true;
  ++resets_;
  filter_->reset();
  latency_ms_.reset();  // statistics of the new timeline only (a bag loop, a clock jump)
  views_used_.reset();
}

void TriangulationNodelet::onCameraInfo(size_t c, const sensor_msgs::CameraInfoConstPtr& msg) {
  std::lock_guard<std::mutex> lock(mutex_);
  Camera& camera = *cameras_[c];
  const std::string problem = cameraInfoProblem(*msg);
  if (!problem.empty()) {
    if (!camera.info_warned)
      NODELET_ERROR("%s: unusable camera_info (%s); using the intrinsics of %s",
                    camera.rig.camera_info_topic.c_str(), problem.c_str(),
                    params_.rig_path.c_str());
    camera.info_warned = true;
    return;
  }
  camera.info = msg;
}

void TriangulationNodelet::onKeypoints(size_t c, const Keypoints2DConstPtr& msg) {
  std::lock_guard<std::mutex> lock(mutex_);
  Camera& camera = *cameras_[c];
  ++camera.received;
  const std::string problem = keypointsProblem(*msg);
  if (!problem.empty()) {
    ++camera.rejected;
    if (throttle_.due("rejected " + camera.keypoints_topic))
      NODELET_ERROR("%s: %s; dropped", camera.keypoints_topic.c_str(), problem.c_str());
    return;
  }
  // Stamps as seconds (double): ros::Time arithmetic throws near 0 and the 32-bit end.
  std::vector<Grouper::Instant> due;
  bool restarted = false;
  if (grouper_->add(static_cast<int>(c), msg->header.stamp.toSec(), msg,
                    ros::WallTime::now().toSec(), &due,
                    &restarted) == Grouper::Arrival::kWentOffClock)
    NODELET_WARN("%s: stamp %.3f s is ahead of the other cameras' clocks; ignored until it agrees",
                 camera.keypoints_topic.c_str(), msg->header.stamp.toSec());  // once an episode
  if (restarted)
    reset("stamps went back to " + std::to_string(msg->header.stamp.toSec()) + " s on " +
          camera.keypoints_topic + " (bag loop?)");
  for (const Grouper::Instant& instant : due) publish(instant);
}

void TriangulationNodelet::onTimer() {
  std::lock_guard<std::mutex> lock(mutex_);
  // Sim time jumping back (bag loop) before any keypoints of the new loop arrive.
  const ros::Time now_ros = ros::Time::now();
  if (!last_now_.isZero() &&
      now_ros.toSec() + params_.grouping.backwards_tolerance < last_now_.toSec()) {
    grouper_->restart(ros::WallTime::now().toSec());
    reset("ROS time jumped back from " + std::to_string(last_now_.toSec()) + " to " +
          std::to_string(now_ros.toSec()) + " s");
  }
  last_now_ = now_ros;
  std::vector<Grouper::Instant> due;
  grouper_->poll(ros::WallTime::now().toSec(), &due);
  for (const Grouper::Instant& instant : due) publish(instant);
}

void TriangulationNodelet::publish(const Grouper::Instant& instant) {
  std::vector<CameraModel> models;
  std::vector<View2D> views;
  models.reserve(cameras_.size());
  // The stamp of the view that opened the instant, exactly (a double loses the nanoseconds).
  const ros::Time stamp = (*instant.views[instant.opener])->header.stamp;
  for (size_t c = 0; c < cameras_.size(); ++c) {
    if (!instant.views[c]) continue;
    const Keypoints2D& msg = **instant.views[c];
    Camera& camera = *cameras_[c];
    const CameraIntrinsics intrinsics =
        camera.info ? toIntrinsics(*camera.info) : camera.rig.intrinsics;
    std::string problem = keypointsSizeProblem(msg, intrinsics);
    const std::string& frame =
        msg.header.frame_id.empty() ? camera.rig.frame_id : msg.header.frame_id;
    try {
      if (problem.empty())
        models.emplace_back(intrinsics, poses_->worldTcam(camera.rig_index, frame, stamp),
                            camera.rig.name);
    } catch (const std::invalid_argument& e) {
      problem = e.what();
    }
    if (!problem.empty()) {
      ++camera.rejected;
      if (throttle_.due("camera " + camera.rig.name))
        NODELET_ERROR("%s: %s", camera.keypoints_topic.c_str(), problem.c_str());
      continue;
    }
    // The crop's side scales the reprojection errors (0, no crop: the image width).
    views.push_back(View2D{nullptr, toJoints(msg), static_cast<double>(msg.crop.width)});
  }
  for (size_t v = 0; v < views.size(); ++v) views[v].camera = &models[v];  // models is stable now
  if (static_cast<int>(views.size()) < params_.triangulation.min_views) {
    ++dropped_few_views_;
    return;
  }
  const Skeleton3DEstimate estimate = triangulateViews(views, params_.triangulation);
  label_exchanges_ += static_cast<uint64_t>(estimate.left_right_exchanges);
  bone_corrections_ += static_cast<uint64_t>(estimate.bone_corrections);
  implausible_bones_ += static_cast<uint64_t>(estimate.implausible_bones);
  const FilteredSkeleton filtered = filter_->update(stamp.toSec(), estimate);
  if (filtered.reset) ++filter_resets_;
  std_msgs::Header header;
  header.stamp = stamp;
  header.frame_id = params_.world_frame;
  predicted_joints_ += static_cast<uint64_t>(
      std::count(filtered.status.begin(), filtered.status.end(), JointStatus::kPredicted));
  skeleton_pub_.publish(skeletonMessage(filtered, header, params_.body_id));
  ++(static_cast<size_t>(instant.count) == cameras_.size() ? published_complete_
                                                           : published_partial_);
  views_used_.add(static_cast<double>(views.size()));
  latency_ms_.add((ros::Time::now().toSec() - stamp.toSec()) * 1e3);
  markers_pub_.publish(skeletonMarkers(filtered, header, params_.marker_lifetime, delete_all_));
  delete_all_ = false;
  if (!filtered.skeleton.valid) return;
  ++valid_skeletons_;
  if (params_.publish_tf)
    tf_broadcaster_->sendTransform(bodyTransforms(filtered.skeleton, header, params_.body_id));
}

void TriangulationNodelet::diagnose(diagnostic_updater::DiagnosticStatusWrapper& status) {
  using diagnostic_msgs::DiagnosticStatus;
  std::lock_guard<std::mutex> lock(mutex_);
  const double now = ros::WallTime::now().toSec();
  std::string silent;
  uint64_t missing_tf = 0, received = 0, rejected = 0;
  for (size_t c = 0; c < cameras_.size(); ++c) {
    const Camera* camera = cameras_[c].get();
    if (grouper_->silent(static_cast<int>(c), now))
      silent += (silent.empty() ? "" : ", ") + camera->rig.name;
    missing_tf += poses_->missing(camera->rig_index);
    received += camera->received;
    rejected += camera->rejected;
  }
  // Over the last 10 s, not since start: a stall now is an ERROR even after hours of output.
  const uint64_t published = published_complete_ + published_partial_;
  bool window_full = false;
  const auto [heard, sent] = health_.update(now, {received, published}, &window_full);
  const Grouper::Counters& g = grouper_->counters();
  if (window_full && heard > 0 && sent == 0)
    status.summary(DiagnosticStatus::ERROR,
                   "stalled: keypoints arrive, no skeleton in 10 s (" +
                       std::to_string(dropped_few_views_ + g.dropped_few_views) +
                       " instants with too few views, " + std::to_string(g.late) + " late, " +
                       std::to_string(rejected) + " rejected so far)");
  else if (published == 0)
    status.summary(DiagnosticStatus::WARN, "no skeleton published yet");
  else if (!silent.empty())
    status.summary(DiagnosticStatus::WARN, "cameras silent: " + silent);
  else if (missing_tf > 0)
    status.summary(DiagnosticStatus::WARN, "missing TF: using rig file poses");
  else
    status.summary(DiagnosticStatus::OK, "running");
  for (size_t c = 0; c < cameras_.size(); ++c) {
    const Camera& camera = *cameras_[c];
    status.add("keypoints received " + camera.rig.name, camera.received);
    status.add("keypoints rejected " + camera.rig.name, camera.rejected);
    status.add("keypoints off clock " + camera.rig.name,
               grouper_->offClockViews(static_cast<int>(c)));
    status.add("missing TF " + camera.rig.name, poses_->missing(camera.rig_index));
  }
  status.add("skeletons published (all views)", published_complete_);
  status.add("skeletons published (partial)", published_partial_);
  status.add("skeletons with a root", valid_skeletons_);
  status.add("stamps dropped (too few views)", dropped_few_views_ + g.dropped_few_views);
  status.add("late keypoints", g.late);
  status.add("left/right labels exchanged", label_exchanges_);
  status.add("joints re-solved (bone too long)", bone_corrections_);
  status.add("joints left with a bone too long", implausible_bones_);
  status.add("wait for views ms", grouper_->wait() * 1e3);
  status.add("resets (time went back)", resets_);
  status.add("callback errors", callback_errors_.load());
  status.add("own TF frames ignored", tf_listener_ ? tf_listener_->ignoredOwnFrames() : 0);
  status.add("views per skeleton (mean)", views_used_.mean());
  status.add("latency ms stamp to skeleton (mean)", latency_ms_.mean());
  status.add("latency ms stamp to skeleton (max)", latency_ms_.max());
  status.add("temporal filter", params_.filter.enabled ? "on" : "off");
  status.add("filter: predicted joints", predicted_joints_);
  status.add("filter: outliers rejected", filter_->rejections());
  status.add("filter: resets (time jumps)", filter_resets_);
}

}  // namespace transfusion_pose

PLUGINLIB_EXPORT_CLASS(transfusion_pose::TriangulationNodelet, nodelet::Nodelet)
