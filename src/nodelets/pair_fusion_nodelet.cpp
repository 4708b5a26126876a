// PairFusionNodelet: for each fusion pair of the rig, synchronises image + camera_info of both
// cameras, picks the crops (external ROI / skeleton feedback / localiser / full frame) and runs
// PairFusion in one worker thread. PairScheduler decides what the worker takes: the pairs'
// newest sets, the same instant for every pair under overload (so triangulation keeps all views),
// round-robin, older sets dropped and counted. Publishes Keypoints2D per view with the input
// header, plus lazily drawn debug and heatmap images.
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
#include <message_filters/subscriber.h>
#include <message_filters/sync_policies/exact_time.h>
#include <message_filters/synchronizer.h>
#include <nodelet/nodelet.h>
#include <sensor_msgs/RegionOfInterest.h>
#include <tf2_ros/transform_listener.h>

#include <array>
#include <atomic>
#include <boost/bind/bind.hpp>
#include <memory>
#include <mutex>
#include <pluginlib/class_list_macros.hpp>
#include <string>
#include <thread>
#include <vector>

#include "camera_pose_source.h"
#include "image_input.h"
#include "log_throttle.h"
#include "pair_fusion_parameters.h"
#include "running_stats.h"
#include "start_guard.h"
#include "transfusion_pose/crop_policy.h"
#include "transfusion_pose/debug_image.h"
#include "transfusion_pose/pair_scheduler.h"
#include "transfusion_pose/person_localiser.h"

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

struct InputSet {
  ImageConstPtr image[2];
  CameraInfoConstPtr info[2];
};
}  // namespace

class PairFusionNodelet : public nodelet::Nodelet {
 public:
  ~PairFusionNodelet() override { shutdown(); }

 private:
  struct Camera {
    RigCamera rig;
    ros::Publisher keypoints_pub;
    image_transport::Publisher debug_pub, heatmap_pub;
    ros::Subscriber roi_sub;
    std::string crop_source = "none";  // guarded by stats_mutex_
  };

  struct Pair {
    int index = 0, cam[2] = {0, 0};
    std::string name;
    ImageInput image_sub[2];
    message_filters::Subscriber<CameraInfo> info_sub[2];
    std::unique_ptr<message_filters::Synchronizer<ExactPolicy>> exact_sync;
    std::unique_ptr<message_filters::Synchronizer<ApproxPolicy>> approx_sync;
    std::atomic<uint64_t> received[kInputs] = {{0}, {0}, {0}, {0}};
    std::atomic<uint64_t> synced{0}, processed{0}, failed{0};
    uint64_t window_received[kInputs] = {0, 0, 0, 0}, window_synced = 0;  // sync timer only
    bool not_synchronising = false;
    RunningStats inference_ms, total_ms, latency_ms, localiser_ms;  // guarded by stats_mutex_
    uint64_t localiser_runs = 0, localiser_locks = 0, localiser_nobody = 0;
    double localiser_time = 0;  // stamp of the last localiser run (worker thread only)
  };

  void onInit() override;
  void start();
  void shutdown();
  void setUpPair(int index, const std::string& a, const std::string& b);
  void workerLoop();
  void process(Pair& pair, const InputSet& set);
  // False (and the pair's failure counted and logged) when the view cannot be used.
  bool prepareView(Pair& pair, int v, const InputSet& set, cv_bridge::CvImageConstPtr& image,
                   CameraModel& model);
  bool localise(Pair& pair, const InputSet& set, const std::array<cv::Mat, 2>& images,
                const std::array<CameraModel, 2>& models);
  void publishNobody(Pair& pair, const InputSet& set);
  void checkSynchronisation();
  void diagnose(const Pair& pair, diagnostic_updater::DiagnosticStatusWrapper& status);

  PairFusionParameters params_;
  Rig rig_;
  std::vector<std::unique_ptr<Camera>> cameras_;
  std::vector<std::unique_ptr<Pair>> pairs_;
  std::shared_ptr<Network> network_;
  std::unique_ptr<PairFusion> fusion_;
  std::unique_ptr<PersonLocaliser> localiser_;  // none: full frame until a skeleton exists
  std::unique_ptr<image_transport::ImageTransport> it_;
  std::unique_ptr<tf2_ros::Buffer> tf_buffer_;
  std::unique_ptr<tf2_ros::TransformListener> tf_listener_;
  std::unique_ptr<CameraPoseSource> poses_;
  ros::Subscriber skeleton_sub_;
  std::unique_ptr<diagnostic_updater::Updater> updater_;
  ros::WallTimer diagnostics_timer_, sync_timer_;
  std::mutex policy_mutex_;
  std::unique_ptr<CropPolicy> policy_;
  std::unique_ptr<PairScheduler<InputSet>> scheduler_;
  std::thread worker_;
  std::mutex stats_mutex_;
  StartGuard guard_;
  LogThrottle throttle_;
};

void PairFusionNodelet::onInit() {
  guard_.run(
      getName(), getNodeHandle(), getPrivateNodeHandle(), [this] { start(); },
      [this] { shutdown(); });
}

void PairFusionNodelet::shutdown() {
  if (scheduler_) scheduler_->stop();
  if (worker_.joinable()) worker_.join();
  // Inputs go first, while what their callbacks touch still exists.
  sync_timer_.stop();
  diagnostics_timer_.stop();
  skeleton_sub_.shutdown();
  for (auto& pair : pairs_)
    for (int v = 0; v < 2; ++v) {
      pair->image_sub[v].unsubscribe();
      pair->info_sub[v].unsubscribe();
    }
  pairs_.clear();
  for (auto& camera : cameras_) camera->roi_sub.shutdown();
}

void PairFusionNodelet::start() {
  keepLargeAllocationsResident();
  quietTimeJumpLoggers();
  ros::NodeHandle& nh = getNodeHandle();
  ros::NodeHandle& pnh = getPrivateNodeHandle();
  params_ = readPairFusionParameters(pnh);
  if (params_.precision == Precision::kBFloat16 && !bf16Support().native)
    NODELET_WARN("~precision: bf16 requested, but %s", bf16Support().detail.c_str());
  rig_ = loadRigParameter(params_.rig_path);
  const auto pairs = selectPairs(pnh, rig_, params_.rig_path);

  // The transport before the model: a missing plugin fails in milliseconds, not after loading.
  it_ = std::make_unique<image_transport::ImageTransport>(nh);
  try {
    params_.built_in_decoder = useBuiltInDecoder(*it_, params_.image_transport, params_.decoder);
  } catch (const std::exception& e) {
    throw StartGuard::Failure("~" + std::string(e.what()));
  }
  Network::Options network_options;
  network_options.threads = params_.threads;
  network_options.precision = params_.precision;
  try {
    network_ = std::make_shared<Network>(params_.model_path, network_options);
    fusion_ = std::make_unique<PairFusion>(network_, params_.fusion);
  } catch (const std::exception& e) {
    throw StartGuard::Failure("~model: " + std::string(e.what()));
  }
  policy_ = std::make_unique<CropPolicy>(params_.crop);
  if (!params_.localiser_path.empty()) {
    try {
      localiser_ = std::make_unique<PersonLocaliser>(params_.localiser_path);
    } catch (const std::exception& e) {
      throw StartGuard::Failure("~localiser: " + std::string(e.what()));
    }
  }
  NODELET_INFO("loaded %s (%d px, gpe frame %s, %s), %zu pair(s)", params_.model_path.c_str(),
               fusion_->imageSize(), network_->metadata().gpe_frame.c_str(),
               precisionName(params_.precision), pairs.size());

  if (params_.use_tf) {
    tf_buffer_ = std::make_unique<tf2_ros::Buffer>();
    tf_listener_ = std::make_unique<tf2_ros::TransformListener>(*tf_buffer_, nh);
  }
  poses_ = std::make_unique<CameraPoseSource>(rig_, params_.rig_path, tf_buffer_.get(),
                                              params_.tf_timeout,
                                              ROSCONSOLE_DEFAULT_NAME "." + getName());
  std::vector<bool> used(rig_.cameras.size(), false);
  for (const auto& p : pairs) used[rig_.index(p.first)] = used[rig_.index(p.second)] = true;
  for (size_t c = 0; c < rig_.cameras.size(); ++c) {
    cameras_.push_back(std::make_unique<Camera>());
    Camera& camera = *cameras_.back();
    camera.rig = rig_.cameras[c];
    const std::string& name = camera.rig.name;
    // Per-camera topic overrides: ~<camera>/image_topic, ~<camera>/camera_info_topic.
    pnh.param(name + "/image_topic", camera.rig.image_topic, camera.rig.image_topic);
    pnh.param(name + "/camera_info_topic", camera.rig.camera_info_topic,
              camera.rig.camera_info_topic);
    if (!used[c]) continue;  // publishers and ROI subscribers only for cameras in a pair
    camera.keypoints_pub = nh.advertise<Keypoints2D>(name + "/keypoints", 5);
    camera.debug_pub = it_->advertise(name + "/debug_image", 1);
    camera.heatmap_pub = it_->advertise(name + "/heatmap_image", 1);
    if (params_.use_roi)
      camera.roi_sub = nh.subscribe<sensor_msgs::RegionOfInterest>(
          name + "/roi", 1, [this, name](const sensor_msgs::RegionOfInterestConstPtr& msg) {
            // RegionOfInterest has no stamp: it is taken as current.
            std::lock_guard<std::mutex> lock(policy_mutex_);
            policy_->setRoi(name, cv::Rect2d(msg->x_offset, msg->y_offset, msg->width, msg->height),
                            ros::Time::now().toSec());
          });
  }
  skeleton_sub_ = nh.subscribe<Skeleton3D>("skeleton", 1, [this](const Skeleton3DConstPtr& msg) {
    if (!skeletonHasRoot(*msg)) return;
    std::lock_guard<std::mutex> lock(policy_mutex_);
    policy_->setRoot(Eigen::Vector3d(msg->root.x, msg->root.y, msg->root.z),
                     msg->header.stamp.toSec());
  });

  scheduler_ =
      std::make_unique<PairScheduler<InputSet>>(static_cast<int>(pairs.size()), params_.scheduler);
  updater_ = std::make_unique<diagnostic_updater::Updater>(nh, pnh, getName());
  updater_->setHardwareID("transfusion_pose");
  if (params_.built_in_decoder && params_.image_transport == "compressed" &&
      params_.decoder == CompressedDecoder::kAuto)
    NODELET_WARN(
        "image_transport 'compressed': the plugin (package %s) is not installed; "
        "decoding <image_topic>/compressed with OpenCV",
        transportPackage("compressed").c_str());
  for (size_t i = 0; i < pairs.size(); ++i)
    setUpPair(static_cast<int>(i), pairs[i].first, pairs[i].second);
  diagnostics_timer_ = nh.createWallTimer(
      ros::WallDuration(1.0), [this](const ros::WallTimerEvent&) { updater_->force_update(); });
  sync_timer_ = nh.createWallTimer(ros::WallDuration(params_.sync_check_period),
                                   [this](const ros::WallTimerEvent&) { checkSynchronisation(); });
  worker_ = std::thread(&PairFusionNodelet::workerLoop, this);
}

void PairFusionNodelet::setUpPair(int index, const std::string& a, const std::string& b) {
  pairs_.push_back(std::make_unique<Pair>());
  Pair* p = pairs_.back().get();
  p->index = index;
  p->cam[0] = rig_.index(a);
  p->cam[1] = rig_.index(b);
  p->name = a + "-" + b;
  ros::NodeHandle& nh = getNodeHandle();
  for (int v = 0; v < 2; ++v) {
    const RigCamera& rc = cameras_[p->cam[v]]->rig;
    p->image_sub[v].subscribe(*it_, nh, rc.image_topic, params_.image_transport,
                              params_.built_in_decoder, getPrivateNodeHandle());
    p->info_sub[v].subscribe(nh, rc.camera_info_topic, 1);
    p->image_sub[v].registerCallback([p, v](const ImageConstPtr&) { ++p->received[2 * v]; });
    p->info_sub[v].registerCallback(
        [p, v](const CameraInfoConstPtr&) { ++p->received[2 * v + 1]; });
  }
  // boost::bind, not a lambda: the Synchronizer calls it with 9 arguments (unused ones NullType).
  namespace ph = boost::placeholders;
  const auto on_set = [this, p](const ImageConstPtr& ia, const CameraInfoConstPtr& ca,
                                const ImageConstPtr& ib, const CameraInfoConstPtr& cb) {
    ++p->synced;
    scheduler_->offer(p->index, ia->header.stamp.toSec(), InputSet{{ia, ib}, {ca, cb}});
  };
  const auto callback = boost::bind<void>(on_set, ph::_1, ph::_2, ph::_3, ph::_4);
  if (params_.approximate_sync) {
    ApproxPolicy policy(params_.queue_size);
    policy.setMaxIntervalDuration(ros::Duration(params_.slop));
    policy.setReset(true);  // clear the queues when (sim) time jumps back: bag loops
    p->approx_sync = std::make_unique<message_filters::Synchronizer<ApproxPolicy>>(
        static_cast<const ApproxPolicy&>(policy), p->image_sub[0], p->info_sub[0], p->image_sub[1],
        p->info_sub[1]);
    p->approx_sync->registerCallback(callback);
  } else {
    ExactPolicy policy(params_.queue_size);
    policy.setReset(true);
    p->exact_sync = std::make_unique<message_filters::Synchronizer<ExactPolicy>>(
        static_cast<const ExactPolicy&>(policy), p->image_sub[0], p->info_sub[0], p->image_sub[1],
        p->info_sub[1]);
    p->exact_sync->registerCallback(callback);
  }
  updater_->add("pair " + p->name, [this, p](diagnostic_updater::DiagnosticStatusWrapper& status) {
    diagnose(*p, status);
  });
  NODELET_INFO("pair %d %s: %s + %s (%s%s), %s sync, queue %d", index, p->name.c_str(),
               cameras_[p->cam[0]]->rig.image_topic.c_str(),
               cameras_[p->cam[1]]->rig.image_topic.c_str(), params_.image_transport.c_str(),
               params_.built_in_decoder ? ", OpenCV decoder" : "",
               params_.approximate_sync ? "approximate" : "exact", params_.queue_size);
}

void PairFusionNodelet::workerLoop() {
  int index = 0;
  InputSet set;
  while (scheduler_->take(&index, &set)) {
    Pair& pair = *pairs_[static_cast<size_t>(index)];
    try {
      process(pair, set);
    } catch (const std::exception& e) {
      ++pair.failed;
      NODELET_ERROR_THROTTLE(5.0, "pair %s: %s", pair.name.c_str(), e.what());
    }
  }
}

bool PairFusionNodelet::prepareView(Pair& pair, int v, const InputSet& set,
                                    cv_bridge::CvImageConstPtr& image, CameraModel& model) {
  const Camera& camera = *cameras_[pair.cam[v]];
  const Image& msg = *set.image[v];
  std::string problem = viewInputProblem(msg, *set.info[v], camera.rig), kind = "input";
  if (problem.empty()) {
    kind = "encoding";
    try {
      image = cv_bridge::toCvShare(set.image[v], sensor_msgs::image_encodings::BGR8);
    } catch (const std::exception& e) {
      problem = camera.rig.image_topic + ": cannot convert the image to bgr8 (" + e.what() + ")";
    }
  }
  if (problem.empty()) {
    kind = "calibration";
    const std::string& frame =
        msg.header.frame_id.empty() ? camera.rig.frame_id : msg.header.frame_id;
    try {
      model = CameraModel(toIntrinsics(*set.info[v]),
                          poses_->worldTcam(pair.cam[v], frame, msg.header.stamp), camera.rig.name);
    } catch (const std::exception& e) {
      problem = camera.rig.camera_info_topic + ": " + e.what();
    }
  }
  if (problem.empty()) return true;
  ++pair.failed;
  if (throttle_.due(kind + " " + camera.rig.name))
    NODELET_ERROR("%s; skipping pair %s", problem.c_str(), pair.name.c_str());
  return false;
}

void PairFusionNodelet::process(Pair& pair, const InputSet& set) {
  const ros::WallTime start = ros::WallTime::now();
  std::array<cv_bridge::CvImageConstPtr, 2> cv_images;
  std::array<CameraModel, 2> models;
  for (int v = 0; v < 2; ++v)
    if (!prepareView(pair, v, set, cv_images[v], models[v])) return;
  const std::array<cv::Mat, 2> images = {cv_images[0]->image, cv_images[1]->image};
  if (localiser_ && !localise(pair, set, images, models)) {
    publishNobody(pair, set);
    return;
  }
  std::array<ViewInput, 2> inputs;
  for (int v = 0; v < 2; ++v) {
    CropSource source;
    inputs[v].image = &images[v];
    inputs[v].camera = &models[v];
    {
      std::lock_guard<std::mutex> lock(policy_mutex_);
      inputs[v].crop = policy_->choose(models[v], fusion_->imageSize(),
                                       set.image[v]->header.stamp.toSec(), &source);
    }
    std::lock_guard<std::mutex> lock(stats_mutex_);
    cameras_[pair.cam[v]]->crop_source = toString(source);
  }
  Camera* cams[2] = {cameras_[pair.cam[0]].get(), cameras_[pair.cam[1]].get()};
  const bool want_heatmaps =
      cams[0]->heatmap_pub.getNumSubscribers() > 0 || cams[1]->heatmap_pub.getNumSubscribers() > 0;
  PairFusionOptions options = fusion_->options();
  options.keep_heatmaps = want_heatmaps;  // lazy: copy heatmaps only when someone looks
  fusion_->setOptions(options);
  const std::array<ViewOutput, 2> out = fusion_->run(inputs[0], inputs[1]);
  for (int v = 0; v < 2; ++v) {
    const Image& msg = *set.image[v];
    Keypoints2D keypoints = toKeypoints(out[v].joints, out[v].crop, cams[v]->rig.name,
                                        static_cast<int>(msg.width), static_cast<int>(msg.height));
    keypoints.header = msg.header;
    cams[v]->keypoints_pub.publish(keypoints);
  }
  ++pair.processed;
  {
    std::lock_guard<std::mutex> lock(stats_mutex_);
    pair.inference_ms.add(fusion_->lastStageTimes().inference_ms);
    pair.total_ms.add((ros::WallTime::now() - start).toSec() * 1e3);
    // In seconds: a Time difference beyond 2^31 s (a bogus stamp) would throw.
    pair.latency_ms.add((ros::Time::now().toSec() - set.image[0]->header.stamp.toSec()) * 1e3);
  }
  for (int v = 0; v < 2; ++v) {
    const std_msgs::Header& header = set.image[v]->header;
    if (cams[v]->debug_pub.getNumSubscribers() > 0) {
      std::string label;
      {
        std::lock_guard<std::mutex> lock(stats_mutex_);
        label = cams[v]->rig.name + " crop: " + cams[v]->crop_source;
      }
      cams[v]->debug_pub.publish(
          cv_bridge::CvImage(header, "bgr8", drawView(images[v], out[v], label)).toImageMsg());
    }
    if (want_heatmaps && cams[v]->heatmap_pub.getNumSubscribers() > 0) {
      const cv::Mat blend = drawHeatmaps(images[v], out[v], network_->metadata());
      if (!blend.empty())
        cams[v]->heatmap_pub.publish(cv_bridge::CvImage(header, "bgr8", blend).toImageMsg());
    }
  }
}

bool PairFusionNodelet::localise(Pair& pair, const InputSet& set,
                                 const std::array<cv::Mat, 2>& images,
                                 const std::array<CameraModel, 2>& models) {
  const double stamp = set.image[0]->header.stamp.toSec();
  {
    std::lock_guard<std::mutex> lock(policy_mutex_);
    if (!policy_->localiserDue({models[0].name(), models[1].name()}, stamp, pair.localiser_time,
                               localiser_->options().confirm_period))
      return true;
  }
  // No fresh ROIs or skeleton (or time to confirm the skeleton): find the person in the pair's
  // full frames.
  const auto roots = localiser_->locate({images[0], images[1]}, {&models[0], &models[1]});
  pair.localiser_time = stamp;
  std::lock_guard<std::mutex> lock(policy_mutex_);
  const bool seed = policy_->applyLocaliser(roots.empty() ? nullptr : &roots[0].position, stamp,
                                            localiser_->options().merge_distance);
  std::lock_guard<std::mutex> stats(stats_mutex_);
  ++pair.localiser_runs;
  pair.localiser_locks += seed ? 1 : 0;
  pair.localiser_nobody += roots.empty() ? 1 : 0;
  pair.localiser_ms.add(localiser_->lastMs());
  return !roots.empty();
}

void PairFusionNodelet::publishNobody(Pair& pair, const InputSet& set) {
  // Nobody in view: no inference (a full-frame guess would feed a ghost skeleton back into the
  // crops). The keypoints go out all invalid, so triangulation hears both cameras at this stamp
  // and publishes an instant without joints.
  for (int v = 0; v < 2; ++v) {
    Camera& camera = *cameras_[pair.cam[v]];
    Keypoints2D msg =
        toKeypoints(std::vector<Joint2D>(kNumJoints), Crop(), camera.rig.name,
                    static_cast<int>(set.image[v]->width), static_cast<int>(set.image[v]->height));
    msg.crop = sensor_msgs::RegionOfInterest();
    msg.header = set.image[v]->header;
    camera.keypoints_pub.publish(msg);
    std::lock_guard<std::mutex> stats(stats_mutex_);
    camera.crop_source = "nobody (localiser)";
  }
  ++pair.processed;
}

void PairFusionNodelet::checkSynchronisation() {
  // image_pipeline's stereo_view pattern: raw receipts >> synchronised sets means the inputs do not
  // synchronise (stamps differ, or the queues are too short for the network delay).
  for (auto& pair_ptr : pairs_) {
    Pair& pair = *pair_ptr;
    uint64_t delta[kInputs], max_delta = 0;
    for (int k = 0; k < kInputs; ++k) {
      const uint64_t now = pair.received[k];
      delta[k] = now - pair.window_received[k];
      pair.window_received[k] = now;
      max_delta = std::max(max_delta, delta[k]);
    }
    const uint64_t synced_now = pair.synced, synced = synced_now - pair.window_synced;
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
        pair.name.c_str(), params_.sync_check_period, static_cast<unsigned long>(synced),
        a.image_topic.c_str(), static_cast<unsigned long>(delta[0]), a.camera_info_topic.c_str(),
        static_cast<unsigned long>(delta[1]), b.image_topic.c_str(),
        static_cast<unsigned long>(delta[2]), b.camera_info_topic.c_str(),
        static_cast<unsigned long>(delta[3]), params_.approximate_sync ? "true" : "false",
        params_.slop, params_.queue_size);
  }
}

void PairFusionNodelet::diagnose(const Pair& pair,
                                 diagnostic_updater::DiagnosticStatusWrapper& status) {
  const Camera& a = *cameras_[pair.cam[0]];
  const Camera& b = *cameras_[pair.cam[1]];
  const uint64_t missing_tf = poses_->missing(pair.cam[0]) + poses_->missing(pair.cam[1]);
  const auto counters = scheduler_->counters(pair.index);
  const uint64_t decode_failures =
      pair.image_sub[0].decodeFailures() + pair.image_sub[1].decodeFailures();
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
  status.add("dropped", counters.dropped);
  status.add("failed", static_cast<uint64_t>(pair.failed));
  status.add("images not decoded", decode_failures);
  status.add("scheduler restarts (time jumps)", scheduler_->restarts());
  status.add("missing TF " + a.rig.name, poses_->missing(pair.cam[0]));
  status.add("missing TF " + b.rig.name, poses_->missing(pair.cam[1]));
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
