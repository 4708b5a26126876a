// PairFusionNodelet: for each fusion pair of the rig, synchronises image + camera_info of both
// cameras, picks the crops (external ROI / skeleton feedback / full frame), and runs PairFusion in
// one worker thread that always takes the newest synchronised set of each pair (older sets are
// dropped and counted, never queued; pairs are served round-robin). Publishes Keypoints2D per view
// with the input header, plus lazily drawn debug and heatmap images.
#include <ros/console.h>
// ApproximateTime prints "Detected jump back in time. Clearing message filter queues" and
// "Messages of type N arrived out of order" on every bag loop, under the including package's
// logger. Its header goes under a logger of its own, which quietTimeJumpLoggers() lowers to ERROR:
// the nodelet's own reset line and counters report a loop once.
#pragma push_macro("ROSCONSOLE_PACKAGE_NAME")
#undef ROSCONSOLE_PACKAGE_NAME
#define ROSCONSOLE_PACKAGE_NAME "transfusion_pose_sync"
#include <message_filters/sync_policies/approximate_time.h>
#pragma pop_macro("ROSCONSOLE_PACKAGE_NAME")

#include <cv_bridge/cv_bridge.h>
#include <diagnostic_updater/diagnostic_updater.h>
#include <image_transport/image_transport.h>
#include <image_transport/subscriber_filter.h>
#include <message_filters/subscriber.h>
#include <message_filters/sync_policies/exact_time.h>
#include <message_filters/synchronizer.h>
#include <nodelet/nodelet.h>
#include <ros/ros.h>
#include <sensor_msgs/CameraInfo.h>
#include <sensor_msgs/Image.h>
#include <sensor_msgs/RegionOfInterest.h>
#include <tf2_ros/buffer.h>
#include <tf2_ros/transform_listener.h>

#include <algorithm>
#include <atomic>
#include <boost/bind/bind.hpp>
#include <condition_variable>
#include <memory>
#include <mutex>
#include <opencv2/imgproc.hpp>
#include <pluginlib/class_list_macros.hpp>
#include <string>
#include <thread>
#include <vector>

#include "ros_conversions.h"
#include "running_stats.h"
#include "transfusion_pose/Keypoints2D.h"
#include "transfusion_pose/Skeleton3D.h"
#include "transfusion_pose/crop_policy.h"
#include "transfusion_pose/network.h"
#include "transfusion_pose/person_localiser.h"
#include "transfusion_pose/pipeline.h"
#include "transfusion_pose/rig.h"
#include "transfusion_pose/skeleton.h"

namespace transfusion_pose {

namespace {

using sensor_msgs::CameraInfo;
using sensor_msgs::CameraInfoConstPtr;
using sensor_msgs::Image;
using sensor_msgs::ImageConstPtr;
using ExactPolicy = message_filters::sync_policies::ExactTime<Image, CameraInfo, Image, CameraInfo>;
using ApproxPolicy =
    message_filters::sync_policies::ApproximateTime<Image, CameraInfo, Image, CameraInfo>;

constexpr int kInputs = 4;  // image a, info a, image b, info b

}  // namespace

class PairFusionNodelet : public nodelet::Nodelet {
 public:
  ~PairFusionNodelet() override;

 private:
  struct Camera {
    RigCamera rig;
    ros::Publisher keypoints_pub;
    image_transport::Publisher debug_pub, heatmap_pub;
    ros::Subscriber roi_sub;
    bool tf_warned = false;
    std::atomic<uint64_t> missing_tf{0};
    std::string crop_source = "none";  // guarded by stats_mutex_
  };

  struct Pair {
    int cam[2] = {0, 0};
    std::string name;
    image_transport::SubscriberFilter image_sub[2];
    message_filters::Subscriber<CameraInfo> info_sub[2];
    std::unique_ptr<message_filters::Synchronizer<ExactPolicy>> exact_sync;
    std::unique_ptr<message_filters::Synchronizer<ApproxPolicy>> approx_sync;
    // Latest-only slot, guarded by slot_mutex_.
    ImageConstPtr image[2];
    CameraInfoConstPtr info[2];
    bool pending = false;
    // Counters (any thread).
    std::atomic<uint64_t> received[kInputs] = {{0}, {0}, {0}, {0}};
    std::atomic<uint64_t> synced{0}, processed{0}, dropped{0}, failed{0};
    // Sync-health window (sync timer only).
    uint64_t window_received[kInputs] = {0, 0, 0, 0};
    uint64_t window_synced = 0;
    bool not_synchronising = false;
    // Timing, guarded by stats_mutex_.
    RunningStats inference_ms, total_ms, latency_ms, localiser_ms;
    uint64_t localiser_runs = 0, localiser_locks = 0, localiser_nobody = 0;
    double localiser_time = 0;  // stamp of the last localiser run (worker thread only)
  };

  void onInit() override;
  bool readParameters();
  void setUpPair(int index, const std::string& a, const std::string& b);
  void onSynchronised(Pair* pair, const ImageConstPtr& image_a, const CameraInfoConstPtr& info_a,
                      const ImageConstPtr& image_b, const CameraInfoConstPtr& info_b);
  void onSkeleton(const Skeleton3DConstPtr& msg);
  void onRoi(const std::string& camera, const sensor_msgs::RegionOfInterestConstPtr& msg);
  void workerLoop();
  void process(Pair& pair, const ImageConstPtr images[2], const CameraInfoConstPtr infos[2]);
  Eigen::Isometry3d worldTcam(Camera& camera, const std::string& frame, const ros::Time& stamp);
  void publishDebug(Camera& camera, const Image& image_msg, const cv::Mat& image,
                    const ViewOutput& view);
  void publishHeatmap(Camera& camera, const Image& image_msg, const cv::Mat& image,
                      const ViewOutput& view);
  void checkSynchronisation();
  void diagnose(const Pair& pair, diagnostic_updater::DiagnosticStatusWrapper& status);

  // Parameters (read once in onInit).
  std::string rig_path_, model_path_;
  int threads_ = 2, queue_size_ = 5;
  std::string precision_name_;
  Precision precision_ = Precision::kFloat32;
  bool approximate_sync_ = true, subpixel_ = false, use_roi_ = false, use_tf_ = true;
  double slop_ = 0.02, tf_timeout_ = 0.05, sync_check_period_ = 15.0;
  CropPolicyOptions crop_options_;

  Rig rig_;
  std::vector<std::unique_ptr<Camera>> cameras_;
  std::vector<std::unique_ptr<Pair>> pairs_;
  std::shared_ptr<Network> network_;
  std::unique_ptr<PairFusion> fusion_;
  std::unique_ptr<PersonLocaliser> localiser_;  // none: full frame until a skeleton exists
  std::string localiser_path_;

  std::unique_ptr<image_transport::ImageTransport> it_;
  std::unique_ptr<tf2_ros::Buffer> tf_buffer_;
  std::unique_ptr<tf2_ros::TransformListener> tf_listener_;
  ros::Subscriber skeleton_sub_;
  std::unique_ptr<diagnostic_updater::Updater> updater_;
  ros::WallTimer diagnostics_timer_, sync_timer_;

  std::mutex policy_mutex_;
  std::unique_ptr<CropPolicy> policy_;

  std::mutex slot_mutex_;
  std::condition_variable slot_cv_;
  size_t next_pair_ = 0;
  bool stop_ = false;
  std::thread worker_;
  std::mutex stats_mutex_;
};

PairFusionNodelet::~PairFusionNodelet() {
  {
    std::lock_guard<std::mutex> lock(slot_mutex_);
    stop_ = true;
  }
  slot_cv_.notify_all();
  if (worker_.joinable()) worker_.join();
  // Inputs go first, while the slot mutex their callbacks lock still exists.
  sync_timer_.stop();
  diagnostics_timer_.stop();
  skeleton_sub_.shutdown();
  pairs_.clear();
}

bool PairFusionNodelet::readParameters() {
  ros::NodeHandle& pnh = getPrivateNodeHandle();
  if (!pnh.getParam("rig", rig_path_) || rig_path_.empty()) {
    NODELET_FATAL("~rig: required parameter (path of the rig YAML) is not set");
    return false;
  }
  if (!pnh.getParam("model", model_path_) || model_path_.empty()) {
    NODELET_FATAL("~model: required parameter (path of the TorchScript export) is not set");
    return false;
  }
  pnh.param("threads", threads_, 2);
  pnh.param("precision", precision_name_, std::string(precisionName(Network::Options().precision)));
  try {
    precision_ = parsePrecision(precision_name_);
  } catch (const std::exception& e) {
    NODELET_FATAL("~%s", e.what());
    return false;
  }
  if (precision_ == Precision::kBFloat16 && !bf16Support().native) {
    NODELET_WARN("~precision: bf16 requested, but %s", bf16Support().detail.c_str());
  }
  pnh.param("localiser", localiser_path_, std::string());
  pnh.param("approximate_sync", approximate_sync_, true);
  pnh.param("queue_size", queue_size_, 5);
  pnh.param("slop", slop_, 0.02);
  pnh.param("subpixel", subpixel_, false);
  pnh.param("use_roi", use_roi_, false);
  pnh.param("use_tf", use_tf_, true);
  pnh.param("tf_timeout", tf_timeout_, 0.05);
  pnh.param("track_timeout", crop_options_.track_timeout, 1.0);
  pnh.param("roi_timeout", crop_options_.roi_timeout, 0.5);
  pnh.param("roi_scale", crop_options_.roi_scale, 1.0);
  pnh.param("sync_check_period", sync_check_period_, 15.0);
  const auto positive = [this](const char* name, double value) {
    if (value > 0) return true;
    NODELET_FATAL("~%s: must be > 0, got %g", name, value);
    return false;
  };
  if (threads_ < 1) {
    NODELET_FATAL("~threads: must be >= 1, got %d", threads_);
    return false;
  }
  if (queue_size_ < 1) {
    NODELET_FATAL("~queue_size: must be >= 1, got %d", queue_size_);
    return false;
  }
  if (!(tf_timeout_ >= 0)) {
    NODELET_FATAL("~tf_timeout: must be >= 0, got %g", tf_timeout_);
    return false;
  }
  return positive("slop", slop_) && positive("track_timeout", crop_options_.track_timeout) &&
         positive("roi_timeout", crop_options_.roi_timeout) &&
         positive("roi_scale", crop_options_.roi_scale) &&
         positive("sync_check_period", sync_check_period_);
}

void PairFusionNodelet::onInit() {
  keepLargeAllocationsResident();
  quietTimeJumpLoggers();
  ros::NodeHandle& nh = getNodeHandle();
  ros::NodeHandle& pnh = getPrivateNodeHandle();
  if (!readParameters()) return;
  try {
    rig_ = loadRig(rig_path_);
  } catch (const std::exception& e) {
    NODELET_FATAL("~rig: %s", e.what());
    return;
  }
  // Which pairs: all of the rig's, or the ~pairs subset ([[cam1, cam3], ...]).
  std::vector<std::pair<std::string, std::string>> pairs = rig_.pairs;
  XmlRpc::XmlRpcValue pairs_param;
  if (pnh.getParam("pairs", pairs_param)) {
    pairs.clear();
    bool ok = pairs_param.getType() == XmlRpc::XmlRpcValue::TypeArray;
    for (int i = 0; ok && i < pairs_param.size(); ++i) {
      XmlRpc::XmlRpcValue& p = pairs_param[i];
      ok = p.getType() == XmlRpc::XmlRpcValue::TypeArray && p.size() == 2 &&
           p[0].getType() == XmlRpc::XmlRpcValue::TypeString &&
           p[1].getType() == XmlRpc::XmlRpcValue::TypeString;
      if (ok) pairs.emplace_back(static_cast<std::string>(p[0]), static_cast<std::string>(p[1]));
    }
    if (!ok || pairs.empty()) {
      NODELET_FATAL("~pairs: expected a non-empty list of [camera_a, camera_b] name pairs");
      return;
    }
  }
  for (const auto& p : pairs)
    if (rig_.index(p.first) < 0 || rig_.index(p.second) < 0 || p.first == p.second) {
      NODELET_FATAL("~pairs: [%s, %s] is not a pair of two cameras of %s", p.first.c_str(),
                    p.second.c_str(), rig_path_.c_str());
      return;
    }
  if (pairs.empty()) {
    NODELET_FATAL("~rig: %s defines no pairs", rig_path_.c_str());
    return;
  }

  try {
    Network::Options options;
    options.threads = threads_;
    options.precision = precision_;
    network_ = std::make_shared<Network>(model_path_, options);
    PairFusionOptions fusion_options;
    fusion_options.subpixel = subpixel_;
    fusion_ = std::make_unique<PairFusion>(network_, fusion_options);
    policy_ = std::make_unique<CropPolicy>(crop_options_);
  } catch (const std::exception& e) {
    NODELET_FATAL("~model: %s", e.what());
    return;
  }
  if (!localiser_path_.empty()) {
    try {
      localiser_ = std::make_unique<PersonLocaliser>(localiser_path_);
    } catch (const std::exception& e) {
      NODELET_FATAL("~localiser: %s", e.what());
      return;
    }
  }
  NODELET_INFO("loaded %s (%d px, gpe frame %s, %s), %zu pair(s)", model_path_.c_str(),
               fusion_->imageSize(), network_->metadata().gpe_frame.c_str(),
               precisionName(precision_), pairs.size());

  it_ = std::make_unique<image_transport::ImageTransport>(nh);
  tf_buffer_ = std::make_unique<tf2_ros::Buffer>();
  tf_listener_ = std::make_unique<tf2_ros::TransformListener>(*tf_buffer_, nh);

  for (const RigCamera& rig_camera : rig_.cameras) {
    auto camera = std::make_unique<Camera>();
    camera->rig = rig_camera;
    // Per-camera topic overrides: ~<camera>/image_topic, ~<camera>/camera_info_topic.
    pnh.param(rig_camera.name + "/image_topic", camera->rig.image_topic, rig_camera.image_topic);
    pnh.param(rig_camera.name + "/camera_info_topic", camera->rig.camera_info_topic,
              rig_camera.camera_info_topic);
    cameras_.push_back(std::move(camera));
  }
  // Publishers and ROI subscribers only for cameras in a pair.
  std::vector<bool> used(cameras_.size(), false);
  for (const auto& p : pairs) used[rig_.index(p.first)] = used[rig_.index(p.second)] = true;
  for (size_t c = 0; c < cameras_.size(); ++c) {
    if (!used[c]) continue;
    Camera& camera = *cameras_[c];
    const std::string& name = camera.rig.name;
    camera.keypoints_pub = nh.advertise<Keypoints2D>(name + "/keypoints", 5);
    camera.debug_pub = it_->advertise(name + "/debug_image", 1);
    camera.heatmap_pub = it_->advertise(name + "/heatmap_image", 1);
    if (use_roi_)
      camera.roi_sub = nh.subscribe<sensor_msgs::RegionOfInterest>(
          name + "/roi", 1,
          [this, name](const sensor_msgs::RegionOfInterestConstPtr& msg) { onRoi(name, msg); });
  }
  skeleton_sub_ = nh.subscribe("skeleton", 1, &PairFusionNodelet::onSkeleton, this);

  updater_ = std::make_unique<diagnostic_updater::Updater>(nh, pnh, getName());
  updater_->setHardwareID("transfusion_pose");
  for (size_t i = 0; i < pairs.size(); ++i)
    setUpPair(static_cast<int>(i), pairs[i].first, pairs[i].second);
  diagnostics_timer_ = nh.createWallTimer(
      ros::WallDuration(1.0), [this](const ros::WallTimerEvent&) { updater_->force_update(); });
  sync_timer_ = nh.createWallTimer(ros::WallDuration(sync_check_period_),
                                   [this](const ros::WallTimerEvent&) { checkSynchronisation(); });
  worker_ = std::thread(&PairFusionNodelet::workerLoop, this);
}

void PairFusionNodelet::setUpPair(int index, const std::string& a, const std::string& b) {
  auto pair = std::make_unique<Pair>();
  Pair* p = pair.get();
  p->cam[0] = rig_.index(a);
  p->cam[1] = rig_.index(b);
  p->name = a + "-" + b;
  ros::NodeHandle& nh = getNodeHandle();
  // ~image_transport (e.g. compressed) is read by the hints from the private namespace.
  const image_transport::TransportHints hints("raw", ros::TransportHints(), getPrivateNodeHandle());
  for (int v = 0; v < 2; ++v) {
    const RigCamera& rc = cameras_[p->cam[v]]->rig;
    p->image_sub[v].subscribe(*it_, rc.image_topic, 1, hints);
    p->info_sub[v].subscribe(nh, rc.camera_info_topic, 1);
    p->image_sub[v].registerCallback([p, v](const ImageConstPtr&) { ++p->received[2 * v]; });
    p->info_sub[v].registerCallback(
        [p, v](const CameraInfoConstPtr&) { ++p->received[2 * v + 1]; });
  }
  // boost::bind, not a lambda: the Synchronizer calls it with 9 arguments (unused ones NullType).
  namespace ph = boost::placeholders;
  const auto callback =
      boost::bind(&PairFusionNodelet::onSynchronised, this, p, ph::_1, ph::_2, ph::_3, ph::_4);
  if (approximate_sync_) {
    ApproxPolicy policy(queue_size_);
    policy.setMaxIntervalDuration(ros::Duration(slop_));
    policy.setReset(true);  // clear the queues when (sim) time jumps back: bag loops
    p->approx_sync = std::make_unique<message_filters::Synchronizer<ApproxPolicy>>(
        static_cast<const ApproxPolicy&>(policy), p->image_sub[0], p->info_sub[0], p->image_sub[1],
        p->info_sub[1]);
    p->approx_sync->registerCallback(callback);
  } else {
    ExactPolicy policy(queue_size_);
    policy.setReset(true);
    p->exact_sync = std::make_unique<message_filters::Synchronizer<ExactPolicy>>(
        static_cast<const ExactPolicy&>(policy), p->image_sub[0], p->info_sub[0], p->image_sub[1],
        p->info_sub[1]);
    p->exact_sync->registerCallback(callback);
  }
  updater_->add("pair " + p->name, [this, p](diagnostic_updater::DiagnosticStatusWrapper& status) {
    diagnose(*p, status);
  });
  NODELET_INFO("pair %d %s: %s + %s, %s sync, queue %d", index, p->name.c_str(),
               cameras_[p->cam[0]]->rig.image_topic.c_str(),
               cameras_[p->cam[1]]->rig.image_topic.c_str(),
               approximate_sync_ ? "approximate" : "exact", queue_size_);
  pairs_.push_back(std::move(pair));
}

void PairFusionNodelet::onSynchronised(Pair* pair, const ImageConstPtr& image_a,
                                       const CameraInfoConstPtr& info_a,
                                       const ImageConstPtr& image_b,
                                       const CameraInfoConstPtr& info_b) {
  ++pair->synced;
  {
    std::lock_guard<std::mutex> lock(slot_mutex_);
    if (pair->pending) ++pair->dropped;  // the worker never got to the previous set: replace it
    pair->image[0] = image_a;
    pair->info[0] = info_a;
    pair->image[1] = image_b;
    pair->info[1] = info_b;
    pair->pending = true;
  }
  slot_cv_.notify_one();
}

void PairFusionNodelet::onSkeleton(const Skeleton3DConstPtr& msg) {
  const int rhip = jointIndex("rhip"), lhip = jointIndex("lhip");
  const bool has_root =
      msg->num_views.size() == static_cast<size_t>(kNumJoints) &&
      (msg->num_views[0] > 0 || (msg->num_views[rhip] > 0 && msg->num_views[lhip] > 0));
  if (!has_root) return;
  std::lock_guard<std::mutex> lock(policy_mutex_);
  policy_->setRoot(Eigen::Vector3d(msg->root.x, msg->root.y, msg->root.z),
                   msg->header.stamp.toSec());
}

void PairFusionNodelet::onRoi(const std::string& camera,
                              const sensor_msgs::RegionOfInterestConstPtr& msg) {
  // RegionOfInterest has no stamp: it is taken as current.
  std::lock_guard<std::mutex> lock(policy_mutex_);
  policy_->setRoi(camera, cv::Rect2d(msg->x_offset, msg->y_offset, msg->width, msg->height),
                  ros::Time::now().toSec());
}

void PairFusionNodelet::workerLoop() {
  while (true) {
    Pair* pair = nullptr;
    ImageConstPtr images[2];
    CameraInfoConstPtr infos[2];
    {
      std::unique_lock<std::mutex> lock(slot_mutex_);
      slot_cv_.wait(lock, [this] {
        if (stop_) return true;
        for (const auto& p : pairs_)
          if (p->pending) return true;
        return false;
      });
      if (stop_) return;
      // Round-robin: the first pending pair after the one served last.
      for (size_t k = 0; k < pairs_.size(); ++k) {
        Pair* candidate = pairs_[(next_pair_ + k) % pairs_.size()].get();
        if (!candidate->pending) continue;
        pair = candidate;
        next_pair_ = (next_pair_ + k + 1) % pairs_.size();
        break;
      }
      for (int v = 0; v < 2; ++v) {
        images[v] = std::move(pair->image[v]);
        infos[v] = std::move(pair->info[v]);
      }
      pair->pending = false;
    }
    try {
      process(*pair, images, infos);
    } catch (const std::exception& e) {
      ++pair->failed;
      NODELET_ERROR_THROTTLE(5.0, "pair %s: %s", pair->name.c_str(), e.what());
    }
  }
}

Eigen::Isometry3d PairFusionNodelet::worldTcam(Camera& camera, const std::string& frame,
                                               const ros::Time& stamp) {
  if (use_tf_) {
    try {
      // After a first miss, do not wait again on every frame.
      const ros::Duration timeout(camera.missing_tf > 0 ? 0.0 : tf_timeout_);
      return toIsometry(tf_buffer_->lookupTransform(rig_.world_frame, frame, stamp, timeout));
    } catch (const tf2::TransformException& e) {
      ++camera.missing_tf;
      if (!camera.tf_warned) {
        NODELET_WARN("no TF %s <- %s at the image stamp (%s); using the pose of %s for camera %s",
                     rig_.world_frame.c_str(), frame.c_str(), e.what(), rig_path_.c_str(),
                     camera.rig.name.c_str());
        camera.tf_warned = true;
      }
    }
  }
  return camera.rig.world_T_cam;
}

void PairFusionNodelet::process(Pair& pair, const ImageConstPtr images[2],
                                const CameraInfoConstPtr infos[2]) {
  const ros::WallTime start = ros::WallTime::now();
  std::array<cv_bridge::CvImageConstPtr, 2> cv_images;
  std::array<CameraModel, 2> models;
  std::array<ViewInput, 2> inputs;
  const int size = fusion_->imageSize();
  for (int v = 0; v < 2; ++v) {
    Camera& camera = *cameras_[pair.cam[v]];
    const std::string problem = cameraInfoProblem(*infos[v]);
    if (!problem.empty()) {
      ++pair.failed;
      NODELET_ERROR_THROTTLE(5.0, "%s: unusable camera_info (%s); skipping pair %s",
                             camera.rig.camera_info_topic.c_str(), problem.c_str(),
                             pair.name.c_str());
      return;
    }
    if (images[v]->width != infos[v]->width || images[v]->height != infos[v]->height) {
      ++pair.failed;
      NODELET_ERROR_THROTTLE(5.0, "%s: image is %ux%u but %s says %ux%u; skipping pair %s",
                             camera.rig.image_topic.c_str(), images[v]->width, images[v]->height,
                             camera.rig.camera_info_topic.c_str(), infos[v]->width,
                             infos[v]->height, pair.name.c_str());
      return;
    }
    try {
      cv_images[v] = cv_bridge::toCvShare(images[v], sensor_msgs::image_encodings::BGR8);
    } catch (const std::exception& e) {
      ++pair.failed;
      NODELET_ERROR_THROTTLE(5.0, "%s: cannot convert the image to bgr8 (%s); skipping pair %s",
                             camera.rig.image_topic.c_str(), e.what(), pair.name.c_str());
      return;
    }
    const std::string& frame =
        images[v]->header.frame_id.empty() ? camera.rig.frame_id : images[v]->header.frame_id;
    try {
      models[v] = CameraModel(toIntrinsics(*infos[v]),
                              worldTcam(camera, frame, images[v]->header.stamp), camera.rig.name);
    } catch (const std::invalid_argument& e) {
      ++pair.failed;
      NODELET_ERROR_THROTTLE(5.0, "%s: %s; skipping pair %s", camera.rig.camera_info_topic.c_str(),
                             e.what(), pair.name.c_str());
      return;
    }
    inputs[v].image = &cv_images[v]->image;
    inputs[v].camera = &models[v];
  }
  const double stamp = images[0]->header.stamp.toSec();
  bool due = false;
  if (localiser_) {
    std::lock_guard<std::mutex> lock(policy_mutex_);
    due = policy_->localiserDue({models[0].name(), models[1].name()}, stamp, pair.localiser_time,
                                localiser_->options().confirm_period);
  }
  if (due) {
    // No fresh ROIs or skeleton (or time to confirm the skeleton): find the person in the pair's
    // full frames.
    const auto roots =
        localiser_->locate({cv_images[0]->image, cv_images[1]->image}, {&models[0], &models[1]});
    pair.localiser_time = stamp;
    {
      std::lock_guard<std::mutex> lock(policy_mutex_);
      const bool seed = policy_->applyLocaliser(roots.empty() ? nullptr : &roots[0].position, stamp,
                                                localiser_->options().merge_distance);
      std::lock_guard<std::mutex> stats(stats_mutex_);
      ++pair.localiser_runs;
      pair.localiser_locks += seed ? 1 : 0;
      pair.localiser_nobody += roots.empty() ? 1 : 0;
      pair.localiser_ms.add(localiser_->lastMs());
    }
    if (roots.empty()) {
      // Nobody in view: no inference (a full-frame guess would feed a ghost skeleton back
      // into the crops). The keypoints go out all invalid, so triangulation hears both
      // cameras at this stamp and publishes an instant without joints.
      for (int v = 0; v < 2; ++v) {
        Camera& camera = *cameras_[pair.cam[v]];
        Keypoints2D msg = toKeypoints(std::vector<Joint2D>(kNumJoints), Crop::fullFrame(1, 1, size),
                                      camera.rig.name, static_cast<int>(images[v]->width),
                                      static_cast<int>(images[v]->height));
        msg.crop = sensor_msgs::RegionOfInterest();
        msg.header = images[v]->header;
        camera.keypoints_pub.publish(msg);
        std::lock_guard<std::mutex> stats(stats_mutex_);
        camera.crop_source = "nobody (localiser)";
      }
      ++pair.processed;
      return;
    }
  }
  for (int v = 0; v < 2; ++v) {
    CropSource source;
    {
      std::lock_guard<std::mutex> lock(policy_mutex_);
      inputs[v].crop = policy_->choose(models[v], size, images[v]->header.stamp.toSec(), &source);
    }
    std::lock_guard<std::mutex> lock(stats_mutex_);
    cameras_[pair.cam[v]]->crop_source = toString(source);
  }

  const bool want_heatmaps = cameras_[pair.cam[0]]->heatmap_pub.getNumSubscribers() > 0 ||
                             cameras_[pair.cam[1]]->heatmap_pub.getNumSubscribers() > 0;
  PairFusionOptions options = fusion_->options();
  options.keep_heatmaps = want_heatmaps;  // lazy: copy heatmaps only when someone looks
  fusion_->setOptions(options);
  const std::array<ViewOutput, 2> out = fusion_->run(inputs[0], inputs[1]);

  for (int v = 0; v < 2; ++v) {
    Camera& camera = *cameras_[pair.cam[v]];
    Keypoints2D msg =
        toKeypoints(out[v].joints, out[v].crop, camera.rig.name, static_cast<int>(images[v]->width),
                    static_cast<int>(images[v]->height));
    msg.header = images[v]->header;
    camera.keypoints_pub.publish(msg);
  }
  ++pair.processed;
  {
    std::lock_guard<std::mutex> lock(stats_mutex_);
    pair.inference_ms.add(fusion_->lastStageTimes().inference_ms);
    pair.total_ms.add((ros::WallTime::now() - start).toSec() * 1e3);
    // In seconds: a Time difference beyond 2^31 s (a bogus stamp) would throw.
    pair.latency_ms.add((ros::Time::now().toSec() - images[0]->header.stamp.toSec()) * 1e3);
  }
  for (int v = 0; v < 2; ++v) {
    Camera& camera = *cameras_[pair.cam[v]];
    if (camera.debug_pub.getNumSubscribers() > 0)
      publishDebug(camera, *images[v], cv_images[v]->image, out[v]);
    if (want_heatmaps && camera.heatmap_pub.getNumSubscribers() > 0)
      publishHeatmap(camera, *images[v], cv_images[v]->image, out[v]);
  }
}

void PairFusionNodelet::publishDebug(Camera& camera, const Image& image_msg, const cv::Mat& image,
                                     const ViewOutput& view) {
  cv::Mat canvas = image.clone();
  const double scale = std::max(1.0, std::max(image.cols, image.rows) / 640.0);
  const int thick = static_cast<int>(std::lround(2 * scale));
  const cv::Rect2d box = view.crop.box();
  cv::rectangle(canvas, cv::Point2d(box.x, box.y),
                cv::Point2d(box.x + box.width, box.y + box.height), cv::Scalar(0, 255, 0), thick);
  auto point = [&](int j) { return cv::Point2d(view.joints[j].x, view.joints[j].y); };
  for (const auto& limb : limbs()) {
    if (!view.joints[limb.first].valid || !view.joints[limb.second].valid) continue;
    cv::line(canvas, point(limb.first), point(limb.second), cv::Scalar(255, 128, 0), thick,
             cv::LINE_AA);
  }
  for (int j = 0; j < kNumJoints; ++j)
    if (view.joints[j].valid)
      cv::circle(canvas, point(j), 2 * thick, cv::Scalar(0, 0, 255), -1, cv::LINE_AA);
  std::string source;
  {
    std::lock_guard<std::mutex> lock(stats_mutex_);
    source = camera.crop_source;
  }
  cv::putText(canvas, camera.rig.name + " crop: " + source, cv::Point(8, 20 * scale),
              cv::FONT_HERSHEY_SIMPLEX, 0.6 * scale, cv::Scalar(0, 255, 0), thick);
  camera.debug_pub.publish(cv_bridge::CvImage(image_msg.header, "bgr8", canvas).toImageMsg());
}

void PairFusionNodelet::publishHeatmap(Camera& camera, const Image& image_msg, const cv::Mat& image,
                                       const ViewOutput& view) {
  const NetworkMetadata& meta = network_->metadata();
  const int hm = meta.heatmapSize();
  if (view.heatmaps.size() != static_cast<size_t>(meta.channels * hm * hm)) return;
  // Max over the H36M joints' channels, 0..1 (the training targets' peak is 1).
  cv::Mat peak(hm, hm, CV_32F, cv::Scalar(0));
  for (int channel : meta.union_to_h36m) {
    const cv::Mat map(hm, hm, CV_32F, const_cast<float*>(view.heatmaps.data()) + channel * hm * hm);
    cv::max(peak, map, peak);
  }
  cv::Mat peak8, colour, resized, crop;
  peak.convertTo(peak8, CV_8U, 255.0);  // saturates outside 0..1
  cv::applyColorMap(peak8, colour, cv::COLORMAP_JET);
  cv::resize(colour, resized, cv::Size(meta.image_size, meta.image_size), 0, 0, cv::INTER_NEAREST);
  view.crop.warp(image, crop);
  cv::Mat blend;
  cv::addWeighted(crop, 0.5, resized, 0.5, 0.0, blend);
  camera.heatmap_pub.publish(cv_bridge::CvImage(image_msg.header, "bgr8", blend).toImageMsg());
}

void PairFusionNodelet::checkSynchronisation() {
  // image_pipeline's stereo_view pattern: raw receipts >> synchronised sets means the inputs do not
  // synchronise (stamps differ, or the queues are too short for the network delay).
  for (auto& pair_ptr : pairs_) {
    Pair& pair = *pair_ptr;
    uint64_t delta[kInputs];
    uint64_t max_delta = 0;
    for (int k = 0; k < kInputs; ++k) {
      const uint64_t now = pair.received[k];
      delta[k] = now - pair.window_received[k];
      pair.window_received[k] = now;
      max_delta = std::max(max_delta, delta[k]);
    }
    const uint64_t synced_now = pair.synced;
    const uint64_t synced = synced_now - pair.window_synced;
    pair.window_synced = synced_now;
    pair.not_synchronising = max_delta > 0 && max_delta >= 3 * synced;
    if (!pair.not_synchronising) continue;
    const RigCamera& a = cameras_[pair.cam[0]]->rig;
    const RigCamera& b = cameras_[pair.cam[1]]->rig;
    NODELET_WARN(
        "pair %s: low number of synchronised image/camera_info sets in the last %.0f s (%lu):\n"
        "\t%s: %lu\n\t%s: %lu\n\t%s: %lu\n\t%s: %lu\n"
        "Possible issues:\n"
        "\t* the stamps of the four topics do not match: try _approximate_sync:=true (now %s) or "
        "a larger _slop (now %g s)\n"
        "\t* the images arrive in bursts or late (slow network, compressed transport): increase "
        "_queue_size (now %d)\n"
        "\t* a camera_info is not published with every image",
        pair.name.c_str(), sync_check_period_, static_cast<unsigned long>(synced),
        a.image_topic.c_str(), static_cast<unsigned long>(delta[0]), a.camera_info_topic.c_str(),
        static_cast<unsigned long>(delta[1]), b.image_topic.c_str(),
        static_cast<unsigned long>(delta[2]), b.camera_info_topic.c_str(),
        static_cast<unsigned long>(delta[3]), approximate_sync_ ? "true" : "false", slop_,
        queue_size_);
  }
}

void PairFusionNodelet::diagnose(const Pair& pair,
                                 diagnostic_updater::DiagnosticStatusWrapper& status) {
  const Camera& a = *cameras_[pair.cam[0]];
  const Camera& b = *cameras_[pair.cam[1]];
  const uint64_t missing_tf = a.missing_tf + b.missing_tf;
  if (pair.failed > 0 && pair.processed == 0)
    status.summary(diagnostic_msgs::DiagnosticStatus::ERROR, "every synchronised set failed");
  else if (pair.not_synchronising)
    status.summary(diagnostic_msgs::DiagnosticStatus::WARN, "inputs not synchronising");
  else if (missing_tf > 0)
    status.summary(diagnostic_msgs::DiagnosticStatus::WARN, "missing TF: using rig file poses");
  else if (pair.synced == 0)
    status.summary(diagnostic_msgs::DiagnosticStatus::WARN, "no synchronised input yet");
  else
    status.summary(diagnostic_msgs::DiagnosticStatus::OK, "running");
  status.add("images received " + a.rig.name, static_cast<uint64_t>(pair.received[0]));
  status.add("camera_info received " + a.rig.name, static_cast<uint64_t>(pair.received[1]));
  status.add("images received " + b.rig.name, static_cast<uint64_t>(pair.received[2]));
  status.add("camera_info received " + b.rig.name, static_cast<uint64_t>(pair.received[3]));
  status.add("synchronised", static_cast<uint64_t>(pair.synced));
  status.add("processed", static_cast<uint64_t>(pair.processed));
  status.add("dropped", static_cast<uint64_t>(pair.dropped));
  status.add("failed", static_cast<uint64_t>(pair.failed));
  status.add("missing TF " + a.rig.name, static_cast<uint64_t>(a.missing_tf));
  status.add("missing TF " + b.rig.name, static_cast<uint64_t>(b.missing_tf));
  std::lock_guard<std::mutex> lock(stats_mutex_);
  status.add("inference ms (mean)", pair.inference_ms.mean());
  status.add("processing ms (mean)", pair.total_ms.mean());
  status.add("latency ms stamp to keypoints (mean)", pair.latency_ms.mean());
  status.add("latency ms stamp to keypoints (max)", pair.latency_ms.max());
  status.add("localiser runs", pair.localiser_runs);
  status.add("localiser locks", pair.localiser_locks);  // the track (re)started from it
  status.add("localiser found nobody", pair.localiser_nobody);
  status.add("localiser ms per view (mean)", pair.localiser_ms.mean());
  status.add("crop source " + a.rig.name, a.crop_source);
  status.add("crop source " + b.rig.name, b.crop_source);
}

}  // namespace transfusion_pose

PLUGINLIB_EXPORT_CLASS(transfusion_pose::PairFusionNodelet, nodelet::Nodelet)
