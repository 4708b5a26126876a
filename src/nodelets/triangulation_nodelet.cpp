// TriangulationNodelet: gathers the Keypoints2D of every camera of the rig by stamp, triangulates
// as soon as all live cameras reported (or after ~max_wait with whatever >= ~min_views came), and
// publishes Skeleton3D (also the crop feedback of the pair nodelet), rviz markers and REP-155 TF
// frames. A dead or late camera never stalls the output; stamps going backwards (bag loop) reset
// it. With ~filter the skeleton goes through the core's JointFilter (smoothing, gap prediction).
#include <diagnostic_updater/diagnostic_updater.h>
#include <geometry_msgs/TransformStamped.h>
#include <nodelet/nodelet.h>
#include <ros/ros.h>
#include <sensor_msgs/CameraInfo.h>
#include <tf2_ros/buffer.h>
#include <tf2_ros/transform_broadcaster.h>
#include <tf2_ros/transform_listener.h>
#include <visualization_msgs/MarkerArray.h>

#include <algorithm>
#include <atomic>
#include <map>
#include <memory>
#include <mutex>
#include <pluginlib/class_list_macros.hpp>
#include <string>
#include <vector>

#include "ros_conversions.h"
#include "running_stats.h"
#include "transfusion_pose/Keypoints2D.h"
#include "transfusion_pose/Skeleton3D.h"
#include "transfusion_pose/joint_filter.h"
#include "transfusion_pose/pipeline.h"
#include "transfusion_pose/rig.h"
#include "transfusion_pose/skeleton.h"

namespace transfusion_pose {

class TriangulationNodelet : public nodelet::Nodelet {
 private:
  struct Camera {
    RigCamera rig;
    std::string keypoints_topic;
    ros::Subscriber keypoints_sub, info_sub;
    sensor_msgs::CameraInfoConstPtr info;  // latest usable one
    ros::WallTime last_heard;
    bool tf_warned = false, info_warned = false;
    uint64_t received = 0, rejected = 0, missing_tf = 0;
  };

  struct Group {
    ros::Time stamp;
    ros::WallTime first_arrival;
    std::vector<Keypoints2DConstPtr> views;  // per camera, null when absent
    int count = 0;
  };

  void onInit() override;
  bool readParameters();
  void onKeypoints(size_t camera, const Keypoints2DConstPtr& msg);
  void onCameraInfo(size_t camera, const sensor_msgs::CameraInfoConstPtr& msg);
  void onTimer();
  // Runs a callback body; an exception is counted and logged (throttled), never let out to the
  // manager, where it would abort every nodelet of the process.
  template <typename F>
  void guarded(const std::string& what, F&& body) {
    try {
      body();
    } catch (const std::exception& e) {
      ++callback_errors_;
      NODELET_ERROR_THROTTLE(5.0, "%s: %s (counted in the diagnostics)", what.c_str(), e.what());
    }
  }
  void reset(const std::string& why);
  bool complete(const Group& group, const ros::WallTime& now) const;
  // Publishes (or drops, with fewer than min_views) every group up to and including `last`.
  void flushThrough(std::map<ros::Time, Group>::iterator last);
  void publish(const Group& group);
  CameraIntrinsics intrinsicsOf(Camera& camera);
  Eigen::Isometry3d worldTcam(Camera& camera, const std::string& frame, const ros::Time& stamp);
  visualization_msgs::MarkerArray markers(const FilteredSkeleton& filtered,
                                          const std_msgs::Header& header);
  void diagnose(diagnostic_updater::DiagnosticStatusWrapper& status);

  // Parameters.
  std::string rig_path_, body_id_ = "b0001", world_frame_, intrinsics_source_ = "camera_info";
  double max_sync_diff_ = 0.005, max_wait_ = 0.15, camera_timeout_ = 1.0;
  double backwards_tolerance_ = 1.0, marker_lifetime_ = 0.25;
  bool use_tf_ = true, publish_tf_ = true;
  TriangulationOptions options_;
  JointFilterOptions filter_options_;

  Rig rig_;
  std::vector<std::unique_ptr<Camera>> cameras_;
  ros::Publisher skeleton_pub_, markers_pub_;
  std::unique_ptr<tf2_ros::Buffer> tf_buffer_;
  std::unique_ptr<tf2_ros::TransformListener> tf_listener_;
  std::unique_ptr<tf2_ros::TransformBroadcaster> tf_broadcaster_;
  std::unique_ptr<diagnostic_updater::Updater> updater_;
  ros::WallTimer timer_, diagnostics_timer_;

  std::mutex mutex_;  // everything below
  std::map<ros::Time, Group> groups_;
  std::atomic<uint64_t> callback_errors_{0};
  ros::Time newest_seen_, last_published_, last_now_;
  bool delete_all_ = true;  // DELETEALL leads the next MarkerArray (start, reset)
  bool heard_any_ = false;
  uint64_t published_complete_ = 0, published_partial_ = 0, dropped_few_views_ = 0, late_ = 0;
  uint64_t resets_ = 0, valid_skeletons_ = 0;
  RunningStats latency_ms_, views_used_;
  std::unique_ptr<JointFilter> filter_;
  uint64_t predicted_joints_ = 0, filter_resets_ = 0;
};

bool TriangulationNodelet::readParameters() {
  ros::NodeHandle& pnh = getPrivateNodeHandle();
  if (!pnh.getParam("rig", rig_path_) || rig_path_.empty()) {
    NODELET_FATAL("~rig: required parameter (path of the rig YAML) is not set");
    return false;
  }
  pnh.param("body_id", body_id_, body_id_);
  pnh.param("max_sync_diff", max_sync_diff_, max_sync_diff_);
  pnh.param("max_wait", max_wait_, max_wait_);
  pnh.param("camera_timeout", camera_timeout_, camera_timeout_);
  pnh.param("backwards_tolerance", backwards_tolerance_, backwards_tolerance_);
  pnh.param("marker_lifetime", marker_lifetime_, marker_lifetime_);
  pnh.param("intrinsics", intrinsics_source_, intrinsics_source_);
  pnh.param("use_tf", use_tf_, use_tf_);
  pnh.param("publish_tf", publish_tf_, publish_tf_);
  pnh.param("min_views", options_.min_views, options_.min_views);
  pnh.param("min_confidence", options_.min_confidence, options_.min_confidence);
  pnh.param("max_reprojection_error", options_.max_reprojection_error,
            options_.max_reprojection_error);
  std::string rule = "weighted";
  pnh.param("view_rule", rule, rule);
  if (rule == "weighted") {
    options_.rule = TriangulationOptions::ViewRule::kWeighted;
  } else if (rule == "official") {
    options_.rule = TriangulationOptions::ViewRule::kOfficial;
  } else {
    NODELET_FATAL("~view_rule: expected 'weighted' or 'official', got '%s'", rule.c_str());
    return false;
  }
  pnh.param("filter", filter_options_.enabled, filter_options_.enabled);
  for (const JointFilterParameter& p : jointFilterParameters(filter_options_)) {
    const std::string name = std::string("filter_") + p.name;
    if (p.real != nullptr) pnh.param(name, *p.real, *p.real);
    if (p.integer != nullptr) pnh.param(name, *p.integer, *p.integer);
  }
  const std::string filter_problem = jointFilterOptionsProblem(filter_options_);
  if (!filter_problem.empty()) {
    NODELET_FATAL("~filter_%s", filter_problem.c_str());  // the problem starts with the name
    return false;
  }
  if (body_id_.size() != 5)
    NODELET_WARN("~body_id: '%s' is not 5 characters; hri_rviz assumes 5-character body ids",
                 body_id_.c_str());
  if (intrinsics_source_ != "camera_info" && intrinsics_source_ != "rig") {
    NODELET_FATAL("~intrinsics: expected 'camera_info' or 'rig', got '%s'",
                  intrinsics_source_.c_str());
    return false;
  }
  const std::vector<std::pair<const char*, double>> positive = {
      {"max_wait", max_wait_},
      {"camera_timeout", camera_timeout_},
      {"backwards_tolerance", backwards_tolerance_},
      {"marker_lifetime", marker_lifetime_}};
  for (const auto& p : positive)
    if (!(p.second > 0)) {
      NODELET_FATAL("~%s: must be > 0, got %g", p.first, p.second);
      return false;
    }
  if (max_sync_diff_ < 0) {
    NODELET_FATAL("~max_sync_diff: must be >= 0, got %g", max_sync_diff_);
    return false;
  }
  if (options_.min_views < 2) {
    NODELET_FATAL("~min_views: must be >= 2, got %d", options_.min_views);
    return false;
  }
  return true;
}

void TriangulationNodelet::onInit() {
  quietTimeJumpLoggers();
  ros::NodeHandle& nh = getNodeHandle();
  ros::NodeHandle& pnh = getPrivateNodeHandle();
  if (!readParameters()) return;
  filter_ = std::make_unique<JointFilter>(filter_options_);
  try {
    rig_ = loadRig(rig_path_);
  } catch (const std::exception& e) {
    NODELET_FATAL("~rig: %s", e.what());
    return;
  }
  pnh.param("world_frame", world_frame_, rig_.world_frame);

  // ~cameras: subset of the rig's cameras to expect (default all).
  std::vector<std::string> names;
  if (!pnh.getParam("cameras", names))
    for (const auto& c : rig_.cameras) names.push_back(c.name);
  if (names.size() < 2) {
    NODELET_FATAL("~cameras: need at least 2 cameras, got %zu", names.size());
    return;
  }
  const ros::WallTime now = ros::WallTime::now();
  for (const std::string& name : names) {
    if (rig_.index(name) < 0) {
      NODELET_FATAL("~cameras: '%s' is not a camera of %s", name.c_str(), rig_path_.c_str());
      cameras_.clear();
      return;
    }
    auto camera = std::make_unique<Camera>();
    camera->rig = rig_.camera(name);
    pnh.param(name + "/keypoints_topic", camera->keypoints_topic, name + "/keypoints");
    pnh.param(name + "/camera_info_topic", camera->rig.camera_info_topic,
              camera->rig.camera_info_topic);
    camera->last_heard = now;  // reset at the first keypoints; then silent ones are not waited for
    cameras_.push_back(std::move(camera));
  }

  tf_buffer_ = std::make_unique<tf2_ros::Buffer>();
  tf_listener_ = std::make_unique<tf2_ros::TransformListener>(*tf_buffer_, nh);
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
    if (intrinsics_source_ == "camera_info")
      camera.info_sub = nh.subscribe<sensor_msgs::CameraInfo>(
          camera.rig.camera_info_topic, 1,
          [this, c](const sensor_msgs::CameraInfoConstPtr& msg) { onCameraInfo(c, msg); });
  }
  timer_ = nh.createWallTimer(
      ros::WallDuration(std::min(0.02, max_wait_ / 2)),
      [this](const ros::WallTimerEvent&) { guarded("timer", [this] { onTimer(); }); });
  diagnostics_timer_ = nh.createWallTimer(
      ros::WallDuration(1.0), [this](const ros::WallTimerEvent&) { updater_->force_update(); });
  NODELET_INFO("triangulating %zu cameras of %s in frame %s, body id %s, temporal filter %s",
               cameras_.size(), rig_path_.c_str(), world_frame_.c_str(), body_id_.c_str(),
               filter_options_.enabled ? "on" : "off");
}

void TriangulationNodelet::reset(const std::string& why) {
  NODELET_WARN("%s: resetting (dropping %zu pending stamp groups)", why.c_str(), groups_.size());
  groups_.clear();
  newest_seen_ = ros::Time();
  last_published_ = ros::Time();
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
                    camera.rig.camera_info_topic.c_str(), problem.c_str(), rig_path_.c_str());
    camera.info_warned = true;
    return;
  }
  camera.info = msg;
}

void TriangulationNodelet::onKeypoints(size_t c, const Keypoints2DConstPtr& msg) {
  std::lock_guard<std::mutex> lock(mutex_);
  Camera& camera = *cameras_[c];
  ++camera.received;
  const ros::WallTime now = ros::WallTime::now();
  if (!heard_any_) {
    // The graph starts up slowly (model loading): wait for every camera from the first keypoints
    // on, not from onInit.
    for (auto& other : cameras_) other->last_heard = now;
    heard_any_ = true;
  }
  camera.last_heard = now;
  const std::string problem = keypointsProblem(*msg);
  if (!problem.empty()) {
    ++camera.rejected;
    NODELET_ERROR_THROTTLE(5.0, "%s: %s", camera.keypoints_topic.c_str(), problem.c_str());
    return;
  }
  const ros::Time stamp = msg->header.stamp;
  // Stamp arithmetic in seconds (double): ros::Time +- ros::Duration throws out of the callback
  // (and aborts the manager) for stamps near 0 or near the 32-bit end.
  const double t = stamp.toSec();
  if (stamp.isZero()) {
    ++camera.rejected;
    NODELET_ERROR_THROTTLE(5.0, "%s: header.stamp is zero (unset by the driver?); dropped",
                           camera.keypoints_topic.c_str());
    return;
  }
  if (!newest_seen_.isZero() && t + backwards_tolerance_ < newest_seen_.toSec())
    reset("stamps went back from " + std::to_string(newest_seen_.toSec()) + " to " +
          std::to_string(t) + " s on " + camera.keypoints_topic + " (bag loop?)");
  if (newest_seen_.isZero() || stamp > newest_seen_) newest_seen_ = stamp;
  if (!last_published_.isZero() && t <= last_published_.toSec() + max_sync_diff_) {
    ++late_;  // its instant was already published without it
    return;
  }
  // The group within max_sync_diff of this stamp, else a new one.
  const double lowest = t - max_sync_diff_;
  auto it = groups_.lower_bound(lowest > 0 ? ros::Time(lowest) : ros::Time(0, 1));
  if (it == groups_.end() || it->first.toSec() > t + max_sync_diff_) {
    Group group;
    group.stamp = stamp;
    group.first_arrival = now;
    group.views.resize(cameras_.size());
    it = groups_.emplace(stamp, std::move(group)).first;
  }
  Group& group = it->second;
  if (!group.views[c]) ++group.count;
  group.views[c] = msg;  // a repeat of the same camera and stamp replaces the first
  if (complete(group, now)) flushThrough(it);
}

bool TriangulationNodelet::complete(const Group& group, const ros::WallTime& now) const {
  // Complete when every camera heard from within camera_timeout has reported.
  for (size_t c = 0; c < cameras_.size(); ++c)
    if (!group.views[c] && (now - cameras_[c]->last_heard).toSec() < camera_timeout_) return false;
  return group.count >= options_.min_views;  // fewer: wait (max_wait) for more to come
}

void TriangulationNodelet::onTimer() {
  std::lock_guard<std::mutex> lock(mutex_);
  // Sim time jumping back (bag loop) before any keypoints of the new loop arrive.
  const ros::Time now_ros = ros::Time::now();
  if (!last_now_.isZero() && now_ros.toSec() + backwards_tolerance_ < last_now_.toSec())
    reset("ROS time jumped back from " + std::to_string(last_now_.toSec()) + " to " +
          std::to_string(now_ros.toSec()) + " s");
  last_now_ = now_ros;
  const ros::WallTime now = ros::WallTime::now();
  // The newest group that is due (waited max_wait, or complete now that a camera timed out);
  // flushing it flushes every older one too, so stamps go out in order.
  auto due = groups_.end();
  for (auto it = groups_.begin(); it != groups_.end(); ++it)
    if ((now - it->second.first_arrival).toSec() >= max_wait_ || complete(it->second, now))
      due = it;
  if (due != groups_.end()) flushThrough(due);
}

void TriangulationNodelet::flushThrough(std::map<ros::Time, Group>::iterator last) {
  const auto end = std::next(last);
  for (auto it = groups_.begin(); it != end; ++it) {
    if (it->second.count >= options_.min_views)
      publish(it->second);
    else
      ++dropped_few_views_;
  }
  last_published_ = std::max(last_published_, last->first);
  groups_.erase(groups_.begin(), end);
}

CameraIntrinsics TriangulationNodelet::intrinsicsOf(Camera& camera) {
  if (camera.info) return toIntrinsics(*camera.info);
  return camera.rig.intrinsics;
}

Eigen::Isometry3d TriangulationNodelet::worldTcam(Camera& camera, const std::string& frame,
                                                  const ros::Time& stamp) {
  if (use_tf_) {
    try {
      // No waiting in a callback: the camera poses are static TF, or the rig file's.
      return toIsometry(tf_buffer_->lookupTransform(world_frame_, frame, stamp));
    } catch (const tf2::TransformException& e) {
      ++camera.missing_tf;
      if (!camera.tf_warned)
        NODELET_WARN("no TF %s <- %s (%s); using the pose of %s for camera %s",
                     world_frame_.c_str(), frame.c_str(), e.what(), rig_path_.c_str(),
                     camera.rig.name.c_str());
      camera.tf_warned = true;
    }
  }
  return camera.rig.world_T_cam;
}

void TriangulationNodelet::publish(const Group& group) {
  std::vector<CameraModel> models;
  models.reserve(cameras_.size());
  std::vector<View2D> views;
  views.reserve(cameras_.size());
  for (size_t c = 0; c < cameras_.size(); ++c) {
    const Keypoints2DConstPtr& msg = group.views[c];
    if (!msg) continue;
    Camera& camera = *cameras_[c];
    const CameraIntrinsics intrinsics = intrinsicsOf(camera);
    if (static_cast<int>(msg->image_width) != intrinsics.width ||
        static_cast<int>(msg->image_height) != intrinsics.height) {
      ++camera.rejected;
      NODELET_ERROR_THROTTLE(5.0, "%s: keypoints of a %ux%u image but the camera is %dx%d",
                             camera.keypoints_topic.c_str(), msg->image_width, msg->image_height,
                             intrinsics.width, intrinsics.height);
      continue;
    }
    const std::string& frame =
        msg->header.frame_id.empty() ? camera.rig.frame_id : msg->header.frame_id;
    try {
      models.emplace_back(intrinsics, worldTcam(camera, frame, group.stamp), camera.rig.name);
    } catch (const std::invalid_argument& e) {
      ++camera.rejected;
      NODELET_ERROR_THROTTLE(5.0, "camera %s: %s", camera.rig.name.c_str(), e.what());
      continue;
    }
    views.push_back(View2D{nullptr, toJoints(*msg)});
  }
  for (size_t v = 0; v < views.size(); ++v) views[v].camera = &models[v];  // models is stable now
  if (static_cast<int>(views.size()) < options_.min_views) {
    ++dropped_few_views_;
    return;
  }
  const FilteredSkeleton filtered =
      filter_->update(group.stamp.toSec(), triangulateViews(views, options_));
  const Skeleton3DEstimate& skeleton = filtered.skeleton;
  if (filtered.reset) ++filter_resets_;

  std_msgs::Header header;
  header.stamp = group.stamp;
  header.frame_id = world_frame_;
  Skeleton3D msg = toSkeletonMsg(skeleton, body_id_);
  msg.header = header;
  for (const JointStatus status : filtered.status) {
    msg.status.push_back(static_cast<uint8_t>(status));
    if (status == JointStatus::kPredicted) ++predicted_joints_;
  }
  skeleton_pub_.publish(msg);
  if (static_cast<size_t>(group.count) == cameras_.size())
    ++published_complete_;
  else
    ++published_partial_;
  views_used_.add(static_cast<double>(views.size()));
  latency_ms_.add((ros::Time::now().toSec() - group.stamp.toSec()) * 1e3);
  markers_pub_.publish(markers(filtered, header));
  if (!skeleton.valid) return;
  ++valid_skeletons_;
  if (!publish_tf_) return;

  const Eigen::Isometry3d world_T_body = bodyPose(skeleton);
  std::vector<geometry_msgs::TransformStamped> transforms;
  geometry_msgs::TransformStamped body = tf2::eigenToTransform(world_T_body);
  body.header = header;
  body.child_frame_id = bodyFrameName(body_id_);
  transforms.push_back(body);
  const Eigen::Isometry3d body_T_world = world_T_body.inverse();
  for (int j = 0; j < kNumJoints; ++j) {
    if (j == jointIndex("root") || !skeleton.joints[j].valid) continue;
    Eigen::Isometry3d body_T_joint = Eigen::Isometry3d::Identity();
    body_T_joint.translation() = body_T_world * skeleton.joints[j].position;
    geometry_msgs::TransformStamped joint = tf2::eigenToTransform(body_T_joint);
    joint.header.stamp = group.stamp;
    joint.header.frame_id = body.child_frame_id;
    joint.child_frame_id = jointFrameName(j, body_id_);
    transforms.push_back(joint);
  }
  tf_broadcaster_->sendTransform(transforms);
}

visualization_msgs::MarkerArray TriangulationNodelet::markers(const FilteredSkeleton& filtered,
                                                              const std_msgs::Header& header) {
  const Skeleton3DEstimate& skeleton = filtered.skeleton;
  // Predicted joints (a gap bridged by the filter) are drawn faint, and so are their limbs.
  auto alpha = [&filtered](int joint) {
    return filtered.status[joint] == JointStatus::kPredicted ? 0.3f : 1.0f;
  };
  visualization_msgs::MarkerArray array;
  if (delete_all_) {
    visualization_msgs::Marker clear;
    clear.header = header;
    clear.action = visualization_msgs::Marker::DELETEALL;
    array.markers.push_back(clear);
    delete_all_ = false;
  }
  auto colour = [](int joint) {
    std_msgs::ColorRGBA c;
    const std::string& name = jointNames()[joint];
    c.r = name[0] == 'r' && name != "root" ? 1.0f : 0.2f;  // right red, left blue, centre green
    c.g = name[0] != 'r' && name[0] != 'l' ? 1.0f : 0.2f;
    c.b = name[0] == 'l' ? 1.0f : 0.2f;
    if (name == "root") c.g = 1.0f, c.r = 0.2f;
    c.a = 1.0f;
    return c;
  };
  for (int j = 0; j < kNumJoints; ++j) {
    if (!skeleton.joints[j].valid) continue;
    visualization_msgs::Marker sphere;
    sphere.header = header;
    sphere.ns = "joints";
    sphere.id = j;
    sphere.type = visualization_msgs::Marker::SPHERE;
    sphere.action = visualization_msgs::Marker::ADD;
    sphere.pose.position = toPoint(skeleton.joints[j].position);
    sphere.pose.orientation.w = 1.0;
    sphere.scale.x = sphere.scale.y = sphere.scale.z = 0.06;
    sphere.color = colour(j);
    sphere.color.a = alpha(j);
    sphere.lifetime = ros::Duration(marker_lifetime_);
    array.markers.push_back(sphere);
  }
  visualization_msgs::Marker lines;
  lines.header = header;
  lines.ns = "limbs";
  lines.id = 0;
  lines.type = visualization_msgs::Marker::LINE_LIST;
  lines.action = visualization_msgs::Marker::ADD;
  lines.pose.orientation.w = 1.0;
  lines.scale.x = 0.025;
  lines.color.r = lines.color.g = lines.color.b = 0.9f;
  lines.color.a = 1.0f;
  lines.lifetime = ros::Duration(marker_lifetime_);
  for (const auto& limb : limbs()) {
    if (!skeleton.joints[limb.first].valid || !skeleton.joints[limb.second].valid) continue;
    lines.points.push_back(toPoint(skeleton.joints[limb.first].position));
    lines.points.push_back(toPoint(skeleton.joints[limb.second].position));
    std_msgs::ColorRGBA c = lines.color;
    c.a = std::min(alpha(limb.first), alpha(limb.second));
    lines.colors.push_back(c);  // per vertex: both ends of the limb alike
    lines.colors.push_back(c);
  }
  if (!lines.points.empty()) array.markers.push_back(lines);
  return array;
}

void TriangulationNodelet::diagnose(diagnostic_updater::DiagnosticStatusWrapper& status) {
  std::lock_guard<std::mutex> lock(mutex_);
  const ros::WallTime now = ros::WallTime::now();
  std::string silent;
  uint64_t missing_tf = 0;
  for (const auto& camera : cameras_) {
    if ((now - camera->last_heard).toSec() >= camera_timeout_)
      silent += (silent.empty() ? "" : ", ") + camera->rig.name;
    missing_tf += camera->missing_tf;
  }
  if (published_complete_ + published_partial_ == 0)
    status.summary(diagnostic_msgs::DiagnosticStatus::WARN, "no skeleton published yet");
  else if (!silent.empty())
    status.summary(diagnostic_msgs::DiagnosticStatus::WARN, "cameras silent: " + silent);
  else if (missing_tf > 0)
    status.summary(diagnostic_msgs::DiagnosticStatus::WARN, "missing TF: using rig file poses");
  else
    status.summary(diagnostic_msgs::DiagnosticStatus::OK, "running");
  for (const auto& camera : cameras_) {
    status.add("keypoints received " + camera->rig.name, camera->received);
    status.add("keypoints rejected " + camera->rig.name, camera->rejected);
    status.add("missing TF " + camera->rig.name, camera->missing_tf);
  }
  status.add("skeletons published (all views)", published_complete_);
  status.add("skeletons published (partial)", published_partial_);
  status.add("skeletons with a root", valid_skeletons_);
  status.add("stamps dropped (too few views)", dropped_few_views_);
  status.add("late keypoints", late_);
  status.add("resets (time went back)", resets_);
  status.add("callback errors", callback_errors_.load());
  status.add("views per skeleton (mean)", views_used_.mean());
  status.add("latency ms stamp to skeleton (mean)", latency_ms_.mean());
  status.add("latency ms stamp to skeleton (max)", latency_ms_.max());
  status.add("temporal filter", filter_options_.enabled ? "on" : "off");
  status.add("filter: predicted joints", predicted_joints_);
  status.add("filter: outliers rejected", filter_->rejections());
  status.add("filter: resets (time jumps)", filter_resets_);
}

}  // namespace transfusion_pose

PLUGINLIB_EXPORT_CLASS(transfusion_pose::TriangulationNodelet, nodelet::Nodelet)
