// PairFusionNodelet: for each fusion pair of the rig (PairInput: image + camera_info of both
// cameras, synchronised), picks the crops (external ROI / skeleton feedback / localiser / full
// frame) and runs PairFusion in one worker thread. PairScheduler decides what the worker takes:
// the pairs' newest sets, the same instant for every pair under overload (so triangulation keeps
// all views), round-robin, older sets dropped and counted. When a camera goes silent, its
// partner runs with a stand-in partner (StandInPairs) so its view is not lost. Publishes
// Keypoints2D per view with the input header, an instant's together (InstantOutbox), plus lazily
// drawn debug and heatmap images. The crop rule timeouts, ROI scale, subpixel decoding and the
// flip test are tunable at run time (cfg/PairFusion.cfg).
#include <cv_bridge/cv_bridge.h>
#include <nodelet/nodelet.h>
#include <sensor_msgs/RegionOfInterest.h>

#include <array>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <pluginlib/class_list_macros.hpp>
#include <string>
#include <thread>
#include <vector>

#include "camera_pose_source.h"
#include "camera_tf_listener.h"
#include "crop_state.h"
#include "log_throttle.h"
#include "pair_input.h"
#include "reconfigure.h"
#include "start_guard.h"
#include "transfusion_pose/flip_test.h"
#include "transfusion_pose/instant_outbox.h"
#include "transfusion_pose/person_localiser.h"
#include "transfusion_pose/stand_in_pairs.h"
#include "view_publisher.h"

namespace transfusion_pose {

using sensor_msgs::Image;

class PairFusionNodelet : public nodelet::Nodelet {
 public:
  ~PairFusionNodelet() override { shutdown(); }

 private:
  struct Camera {
    RigCamera rig;
    std::unique_ptr<ViewPublisher> out;  // cameras in a pair only
    ros::Subscriber roi_sub;
  };
  struct HeldView {  // a view's keypoints waiting for the rest of its instant's turns
    ViewPublisher* out;
    PairInput* pair;
    Keypoints2D keypoints;
  };

  void onInit() override;
  void start();
  void shutdown();
  std::unique_ptr<PairInput> makePair(int slot, int a, int b, bool stand_in);
  void updateStandIns();
  void workerLoop();
  void sendHeld(double next_stamp, bool flush);
  double meanProcessingSeconds();  // of the rig pairs' sets so far
  void process(PairInput& pair, const PairSet& set);
  // False (and the pair's failure counted and logged) when the view cannot be used.
  bool prepareView(PairInput& pair, int v, const PairSet& set, cv_bridge::CvImageConstPtr& image,
                   CameraModel& model);
  bool localise(PairInput& pair, const PairSet& set, const std::array<cv::Mat, 2>& images,
                const std::array<CameraModel, 2>& models);
  void publishNobody(PairInput& pair, const PairSet& set);

  PairFusionParameters params_;
  Rig rig_;
  std::vector<std::unique_ptr<Camera>> cameras_;
  std::vector<std::unique_ptr<PairInput>> pairs_;  // the rig pairs (fixed after start)
  std::mutex stand_in_mutex_;
  // Created when first needed, then only switched on and off (callbacks may hold them).
  std::map<std::pair<int, int>, std::unique_ptr<PairInput>> stand_ins_;  // (orphan, partner)
  std::unique_ptr<StandInPairs> stand_in_plan_;
  PairFusionModels models_;
  std::unique_ptr<image_transport::ImageTransport> it_;
  std::unique_ptr<tf2_ros::Buffer> tf_buffer_;
  std::unique_ptr<CameraTfListener> tf_listener_;
  std::unique_ptr<CameraPoseSource> poses_;
  ros::Subscriber skeleton_sub_;
  std::unique_ptr<diagnostic_updater::Updater> updater_;
  ros::WallTimer diagnostics_timer_, sync_timer_, stand_in_timer_;
  std::unique_ptr<CropState> crops_;  // crop policy + fusion options, one lock
  std::unique_ptr<Reconfigure<PairFusionConfig>> reconfigure_;
  std::unique_ptr<PairScheduler<PairSet>> scheduler_;
  std::unique_ptr<InstantOutbox<HeldView>> outbox_;  // the worker's only
  std::thread worker_;
  StartGuard guard_;
  LogThrottle throttle_;
};

void PairFusionNodelet::onInit() {
  guard_.run(
      getName(), getNodeHandle(), getPrivateNodeHandle(), [this] { start(); },
      [this] { shutdown(); });
}

void PairFusionNodelet::shutdown() {
  reconfigure_.reset();
  if (scheduler_) scheduler_->stop();
  if (worker_.joinable()) worker_.join();
  // Inputs go first, while what their callbacks touch still exists.
  for (ros::WallTimer* timer : {&sync_timer_, &diagnostics_timer_, &stand_in_timer_}) timer->stop();
  skeleton_sub_.shutdown();
  for (auto& pair : pairs_) pair->unsubscribe();
  {
    std::lock_guard<std::mutex> lock(stand_in_mutex_);
    for (auto& entry : stand_ins_) entry.second->unsubscribe();
  }
  for (auto& camera : cameras_) camera->roi_sub.shutdown();
}

void PairFusionNodelet::start() {
  quietTimeJumpLoggers();
  ros::NodeHandle& nh = getNodeHandle();
  ros::NodeHandle& pnh = getPrivateNodeHandle();
  params_ = readPairFusionParameters(pnh);
  if (params_.precision == Precision::kBFloat16 && !bf16Support().native)
    NODELET_WARN("~precision: bf16 requested, but %s", bf16Support().detail.c_str());
  rig_ = loadRigParameter(params_.rig_path);
  const auto indices = selectPairs(pnh, rig_, params_.rig_path);
  // The transport before the model: a missing plugin fails in milliseconds, not after loading.
  it_ = std::make_unique<image_transport::ImageTransport>(nh);
  try {
    params_.built_in_decoder = useBuiltInDecoder(*it_, params_.image_transport, params_.decoder);
  } catch (const std::exception& e) {
    throw StartGuard::Failure("~" + std::string(e.what()));
  }
  models_ = loadPairFusionModels(params_);
  const std::string flip_refusal = flipTestRefusal(models_.network->metadata());
  if (params_.fusion.flip_test && !flip_refusal.empty())
    throw StartGuard::Failure("~flip_test: " + flip_refusal);
  crops_ = std::make_unique<CropState>(params_.crop, params_.fusion, flip_refusal);
  NODELET_INFO("loaded %s (%d px, gpe frame %s, %s), %zu pair(s)", params_.model_path.c_str(),
               models_.fusion->imageSize(), models_.network->metadata().gpe_frame.c_str(),
               precisionName(params_.precision), indices.size());
  if (params_.use_tf) {
    tf_buffer_ = std::make_unique<tf2_ros::Buffer>();
    tf_listener_ = std::make_unique<CameraTfListener>(*tf_buffer_, nh);
  }
  poses_ = std::make_unique<CameraPoseSource>(rig_, params_.rig_path, tf_buffer_.get(),
                                              params_.tf_timeout,
                                              ROSCONSOLE_DEFAULT_NAME "." + getName());
  for (size_t c = 0; c < rig_.cameras.size(); ++c) {
    cameras_.push_back(std::make_unique<Camera>());
    Camera& camera = *cameras_.back();
    camera.rig = rig_.cameras[c];
    const std::string& name = camera.rig.name;
    // Per-camera topic overrides: ~<camera>/image_topic, ~<camera>/camera_info_topic.
    pnh.param(name + "/image_topic", camera.rig.image_topic, camera.rig.image_topic);
    pnh.param(name + "/camera_info_topic", camera.rig.camera_info_topic,
              camera.rig.camera_info_topic);
    bool used = false;  // publishers and ROI subscribers only for cameras in a pair
    for (const auto& p : indices) used = used || p.first == int(c) || p.second == int(c);
    if (!used) continue;
    camera.out = std::make_unique<ViewPublisher>(nh, *it_, name);
    if (params_.use_roi)
      camera.roi_sub = nh.subscribe<sensor_msgs::RegionOfInterest>(
          name + "/roi", 1, [this, name](const sensor_msgs::RegionOfInterestConstPtr& msg) {
            // RegionOfInterest has no stamp: it is taken as current.
            crops_->setRoi(name, cv::Rect2d(msg->x_offset, msg->y_offset, msg->width, msg->height),
                           ros::Time::now().toSec());
          });
  }
  skeleton_sub_ = nh.subscribe<Skeleton3D>("skeleton", 1, [this](const Skeleton3DConstPtr& msg) {
    if (!skeletonHasRoot(*msg)) return;
    crops_->setRoot(Eigen::Vector3d(msg->root.x, msg->root.y, msg->root.z),
                    msg->header.stamp.toSec());
  });
  // Scheduler slots: the rig pairs, then one per camera for its stand-in pairs.
  scheduler_ = std::make_unique<PairScheduler<PairSet>>(
      static_cast<int>(indices.size() + rig_.cameras.size()), params_.scheduler);
  if (params_.stand_in)
    stand_in_plan_ = std::make_unique<StandInPairs>(rig_, indices, params_.camera_timeout);
  updater_ = std::make_unique<diagnostic_updater::Updater>(nh, pnh, getName());
  updater_->setHardwareID("transfusion_pose");
  if (params_.built_in_decoder && params_.decoder == CompressedDecoder::kAuto)
    NODELET_WARN(
        "image_transport 'compressed': the plugin (package %s) is not installed; "
        "decoding <image_topic>/compressed with OpenCV",
        transportPackage("compressed").c_str());
  for (size_t i = 0; i < indices.size(); ++i)
    pairs_.push_back(makePair(static_cast<int>(i), indices[i].first, indices[i].second, false));
  diagnostics_timer_ = nh.createWallTimer(
      ros::WallDuration(1.0), [this](const ros::WallTimerEvent&) { updater_->force_update(); });
  sync_timer_ = nh.createWallTimer(  // (stand-ins are checked by the plan, not by the counts)
      ros::WallDuration(params_.sync_check_period), [this](const ros::WallTimerEvent&) {
        for (auto& pair : pairs_)
          if (const std::string w = pair->checkSynchronisation(params_); !w.empty())
            NODELET_WARN("%s", w.c_str());
      });
  if (stand_in_plan_)
    stand_in_timer_ = nh.createWallTimer(ros::WallDuration(0.25),
                                         [this](const ros::WallTimerEvent&) { updateStandIns(); });
  reconfigure_ = std::make_unique<Reconfigure<PairFusionConfig>>(
      pnh, getName(), crops_->mutex(), toConfig(params_),
      [this](PairFusionConfig& request, const PairFusionConfig& now, auto* refused) {
        crops_->applyLocked(request, now, refused);
      });
  outbox_ =
      std::make_unique<InstantOutbox<HeldView>>(params_.scheduler.same_instant, [](HeldView& held) {
        held.out->send(held.keypoints);
        held.pair->recordLatency((ros::Time::now().toSec() - held.keypoints.header.stamp.toSec()) *
                                 1e3);  // in seconds: a bogus stamp's difference would throw
      });
  worker_ = std::thread(&PairFusionNodelet::workerLoop, this);
}

std::unique_ptr<PairInput> PairFusionNodelet::makePair(int slot, int a, int b, bool stand_in) {
  auto pair = std::make_unique<PairInput>(slot, a, b, cameras_[a]->rig, cameras_[b]->rig, stand_in);
  PairInput* p = pair.get();
  p->subscribe(
      *it_, getNodeHandle(), getPrivateNodeHandle(), params_,
      [this](PairSet&& set) {
        const double stamp = set.image[0]->header.stamp.toSec();  // before the set is moved
        scheduler_->offer(set.pair->slot, stamp, std::move(set));
      },
      [this](int camera, const Image& image) {
        if (!stand_in_plan_) return;
        std::lock_guard<std::mutex> lock(stand_in_mutex_);
        stand_in_plan_->heard(camera, image.header.stamp.toSec());
      });
  updater_->add("pair " + p->name, [this, p](diagnostic_updater::DiagnosticStatusWrapper& s) {
    p->diagnose(s, scheduler_->counters(p->slot), poses_->missing(p->cam[0]),
                poses_->missing(p->cam[1]), scheduler_->restarts());
  });
  NODELET_INFO("pair %d %s: %s + %s (%s%s), %s sync, queue %d", slot, p->name.c_str(),
               p->camera[0].image_topic.c_str(), p->camera[1].image_topic.c_str(),
               params_.image_transport.c_str(), params_.built_in_decoder ? ", OpenCV decoder" : "",
               params_.approximate_sync ? "approximate" : "exact", params_.queue_size);
  return pair;
}

void PairFusionNodelet::updateStandIns() {
  std::lock_guard<std::mutex> lock(stand_in_mutex_);
  const std::vector<StandIn> plan = stand_in_plan_->plan();
  for (auto& entry : stand_ins_) {
    const StandIn key{entry.first.first, entry.first.second};
    const bool wanted = std::find(plan.begin(), plan.end(), key) != plan.end();
    if (entry.second->active.exchange(wanted) != wanted)
      NODELET_WARN("%s %s", wanted ? "a camera is silent again: running" : "stopping",
                   entry.second->name.c_str());
  }
  for (const StandIn& s : plan) {
    auto& slot = stand_ins_[{s.orphan, s.partner}];
    if (slot) continue;
    // Scheduler slot: after the rig pairs, one per orphan camera.
    slot = makePair(static_cast<int>(pairs_.size()) + s.orphan, s.orphan, s.partner, true);
    NODELET_WARN("camera silent: running %s so that %s keeps its view", slot->name.c_str(),
                 slot->camera[0].name.c_str());
  }
}

void PairFusionNodelet::workerLoop() {
  int slot = 0;
  PairSet set;
  double stamp = 0;
  while (true) {
    // Nothing to take now. A pair whose sets synchronise later than the others' (starved
    // callbacks at a high input rate) may still bring this instant: the worker is idle anyway, so
    // the held views wait for it up to one mean processing. Then the instant's turns are over and
    // its views go out together.
    if (!scheduler_->tryTake(&slot, &set, &stamp) &&
        !(outbox_->held() > 0 && scheduler_->awaited(params_.camera_timeout) &&
          scheduler_->takeFor(meanProcessingSeconds(), &slot, &set, &stamp))) {
      sendHeld(0, true);
      if (!scheduler_->take(&slot, &set, &stamp)) break;
    }
    sendHeld(stamp, false);  // another instant: the last one's views go out first
    PairInput& pair = *set.pair;
    try {
      process(pair, set);
    } catch (const std::exception& e) {
      ++pair.failed;
      if (throttle_.due("exception " + pair.name))
        NODELET_ERROR("pair %s: %s", pair.name.c_str(), e.what());
    }
  }
  sendHeld(0, true);
}

double PairFusionNodelet::meanProcessingSeconds() {
  double sum = 0;
  int n = 0;
  for (auto& pair : pairs_) {
    std::lock_guard<std::mutex> lock(pair->stats_mutex);
    if (pair->total_ms.count() == 0) continue;
    sum += pair->total_ms.mean();
    ++n;
  }
  return n > 0 ? sum / n * 1e-3 : 0.0;  // nothing processed yet: no wait
}

void PairFusionNodelet::sendHeld(double next_stamp, bool flush) {
  try {
    if (flush)
      outbox_->flush();
    else
      outbox_->begin(next_stamp);
  } catch (const std::exception& e) {  // a publisher that throws loses its own view only
    if (throttle_.due("send keypoints")) NODELET_ERROR("sending keypoints: %s", e.what());
  }
}

bool PairFusionNodelet::prepareView(PairInput& pair, int v, const PairSet& set,
                                    cv_bridge::CvImageConstPtr& image, CameraModel& model) {
  std::string kind;
  const std::string problem = pair.prepareView(set, v, *poses_, image, model, &kind);
  if (problem.empty()) return true;
  ++pair.failed;
  if (throttle_.due(kind + " " + pair.camera[v].name))
    NODELET_ERROR("%s; skipping pair %s", problem.c_str(), pair.name.c_str());
  return false;
}

void PairFusionNodelet::process(PairInput& pair, const PairSet& set) {
  const ros::WallTime start = ros::WallTime::now();
  std::array<cv_bridge::CvImageConstPtr, 2> cv_images;
  std::array<CameraModel, 2> models;
  for (int v = 0; v < 2; ++v)
    if (!prepareView(pair, v, set, cv_images[v], models[v])) return;
  const std::array<cv::Mat, 2> images = {cv_images[0]->image, cv_images[1]->image};
  if (models_.localiser && !localise(pair, set, images, models)) {
    publishNobody(pair, set);
    return;
  }
  std::array<ViewInput, 2> inputs;
  std::array<std::string, 2> source;
  for (int v = 0; v < 2; ++v) {
    CropSource rule;
    inputs[v].image = &images[v];
    inputs[v].camera = &models[v];
    inputs[v].crop = crops_->choose(models[v], models_.fusion->imageSize(),
                                    set.image[v]->header.stamp.toSec(), &rule);
    source[v] = toString(rule);
    std::lock_guard<std::mutex> lock(pair.stats_mutex);
    pair.crop_source[v] = source[v];
  }
  const int views = pair.stand_in ? 1 : 2;       // a stand-in publishes its orphan's view only
  PairFusionOptions options = crops_->fusion();  // subpixel, flip_test may change at run time
  options.keep_heatmaps = false;                 // lazy: copy heatmaps only when someone looks
  for (int v = 0; v < views; ++v)
    options.keep_heatmaps = options.keep_heatmaps || cameras_[pair.cam[v]]->out->wantsHeatmaps();
  models_.fusion->setOptions(options);
  const std::array<ViewOutput, 2> out = models_.fusion->run(inputs[0], inputs[1]);
  const size_t non_finite = out[0].non_finite + out[1].non_finite;
  if (non_finite > 0) {
    pair.non_finite += non_finite;
    if (throttle_.due("non-finite " + pair.name))
      NODELET_WARN("pair %s: %zu NaN/inf heatmap values from %s (joints there are invalid)",
                   pair.name.c_str(), non_finite, params_.model_path.c_str());
  }
  for (int v = 0; v < views; ++v) {
    ViewPublisher* view = cameras_[pair.cam[v]]->out.get();
    outbox_->hold({view, &pair, view->keypoints(*set.image[v], out[v])});
  }
  ++pair.processed;
  pair.recordTimes(models_.fusion->lastStageTimes().inference_ms,
                   (ros::WallTime::now() - start).toSec() * 1e3);
  for (int v = 0; v < views; ++v)
    cameras_[pair.cam[v]]->out->publishImages(set.image[v]->header, images[v], out[v],
                                              pair.camera[v].name + " crop: " + source[v],
                                              models_.network->metadata());
}

bool PairFusionNodelet::localise(PairInput& pair, const PairSet& set,
                                 const std::array<cv::Mat, 2>& images,
                                 const std::array<CameraModel, 2>& models) {
  const double stamp = set.image[0]->header.stamp.toSec();
  if (!crops_->localiserDue({models[0].name(), models[1].name()}, stamp, pair.localiser_time,
                            models_.localiser->options().confirm_period))
    return true;
  // No fresh ROIs or skeleton (or time to confirm the skeleton): find the person in the pair's
  // full frames.
  // A fresh track is confirmed by one view's peak: the pair's two views often triangulate no
  // root while the person is there (the card's recall per view: 86.5 %); a miss costs the pair's
  // views.
  const std::optional<Eigen::Vector3d> track = crops_->trackedRoot(stamp);
  const auto roots = models_.localiser->locate({images[0], images[1]}, {&models[0], &models[1]},
                                               track ? &*track : nullptr);
  pair.localiser_time = stamp;
  const bool seed = crops_->applyLocaliser(roots.empty() ? nullptr : &roots[0].position, stamp,
                                           models_.localiser->options().merge_distance);
  pair.recordLocaliser(seed, roots.empty(), models_.localiser->lastMs());
  return !roots.empty();
}

void PairFusionNodelet::publishNobody(PairInput& pair, const PairSet& set) {
  // Nobody in view: no inference (a full-frame guess would feed a ghost skeleton back into the
  // crops). The keypoints go out all invalid, so triangulation hears the cameras at this stamp
  // and publishes an instant without joints.
  for (int v = 0; v < (pair.stand_in ? 1 : 2); ++v) {
    ViewPublisher* view = cameras_[pair.cam[v]]->out.get();
    outbox_->hold({view, &pair, view->nobody(*set.image[v])});
    std::lock_guard<std::mutex> stats(pair.stats_mutex);
    pair.crop_source[v] = "nobody (localiser)";
  }
  ++pair.processed;
}

}  // namespace transfusion_pose

PLUGINLIB_EXPORT_CLASS(transfusion_pose::PairFusionNodelet, nodelet::Nodelet)
