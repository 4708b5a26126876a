// The pair nodelet's parameters: each default is written once, here or in the core option struct
// it belongs to (CropPolicyOptions, PairSchedulerOptions, PairFusionOptions, Network::Options), and
// every value is checked before anything starts. A bad value throws StartGuard::Failure naming
// the parameter.
#pragma once

#include <ros/ros.h>
#include <transfusion_pose/PairFusionConfig.h>

#include <cmath>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "image_input.h"
#include "reconfigure.h"
#include "start_guard.h"
#include "transfusion_pose/crop_policy.h"
#include "transfusion_pose/network.h"
#include "transfusion_pose/pair_scheduler.h"
#include "transfusion_pose/person_localiser.h"
#include "transfusion_pose/pipeline.h"
#include "transfusion_pose/rig.h"

namespace transfusion_pose {

struct PairFusionParameters {
  std::string rig_path, model_path, localiser_path;  // ~rig, ~model required; ~localiser optional
  int threads = Network::Options().threads;
  Precision precision = Network::Options().precision;
  bool approximate_sync = true;
  int queue_size = 5;  // message_filters queue per input
  double slop = 0.02;  // s, ApproximateTime max interval
  bool use_roi = false, use_tf = true;
  double tf_timeout = 0.05;         // s, first TF wait per camera
  double sync_check_period = 15.0;  // s
  std::string image_transport = "raw";
  CompressedDecoder decoder = CompressedDecoder::kAuto;
  bool built_in_decoder = false;  // resolved: compressed through the OpenCV decoder
  bool stand_in = true;           // a silent camera's partner runs with a stand-in partner
  double camera_timeout = 1.0;    // s of stamps: a camera this far behind the others is silent
  PairFusionOptions fusion;
  CropPolicyOptions crop;
  PairSchedulerOptions scheduler;
};

namespace parameters {

[[noreturn]] inline void fail(const std::string& message) { throw StartGuard::Failure(message); }

template <typename T>
void positive(const char* name, T value) {
  if (!(value > 0)) fail(std::string("~") + name + ": must be > 0, got " + std::to_string(value));
}

}  // namespace parameters

inline PairFusionParameters readPairFusionParameters(const ros::NodeHandle& pnh) {
  using parameters::fail;
  using parameters::positive;
  PairFusionParameters p;
  if (!pnh.getParam("rig", p.rig_path) || p.rig_path.empty())
    fail("~rig: required parameter (path of the rig YAML) is not set");
  if (!pnh.getParam("model", p.model_path) || p.model_path.empty())
    fail("~model: required parameter (path of the TorchScript export) is not set");
  pnh.param("localiser", p.localiser_path, p.localiser_path);
  pnh.param("threads", p.threads, p.threads);
  std::string precision = precisionName(p.precision);
  pnh.param("precision", precision, precision);
  try {
    p.precision = parsePrecision(precision);
  } catch (const std::exception& e) {
    fail(std::string("~") + e.what());
  }
  pnh.param("approximate_sync", p.approximate_sync, p.approximate_sync);
  pnh.param("queue_size", p.queue_size, p.queue_size);
  pnh.param("slop", p.slop, p.slop);
  pnh.param("subpixel", p.fusion.subpixel, p.fusion.subpixel);
  pnh.param("subpixel_blur", p.fusion.subpixel_blur, p.fusion.subpixel_blur);
  pnh.param("flip_test", p.fusion.flip_test, p.fusion.flip_test);
  pnh.param("use_roi", p.use_roi, p.use_roi);
  pnh.param("use_tf", p.use_tf, p.use_tf);
  pnh.param("tf_timeout", p.tf_timeout, p.tf_timeout);
  pnh.param("track_timeout", p.crop.track_timeout, p.crop.track_timeout);
  pnh.param("roi_timeout", p.crop.roi_timeout, p.crop.roi_timeout);
  pnh.param("roi_scale", p.crop.roi_scale, p.crop.roi_scale);
  pnh.param("sync_check_period", p.sync_check_period, p.sync_check_period);
  pnh.param("history", p.scheduler.history, p.scheduler.history);
  pnh.param("max_sync_diff", p.scheduler.same_instant, p.scheduler.same_instant);
  pnh.param("image_transport", p.image_transport, p.image_transport);
  pnh.param("stand_in", p.stand_in, p.stand_in);
  pnh.param("camera_timeout", p.camera_timeout, p.camera_timeout);
  std::string decoder = compressedDecoderName(p.decoder);
  pnh.param("compressed_decoder", decoder, decoder);
  try {
    p.decoder = parseCompressedDecoder(decoder);
  } catch (const std::exception& e) {
    fail(std::string("~") + e.what());
  }
  if (p.threads < 1) fail("~threads: must be >= 1, got " + std::to_string(p.threads));
  if (p.queue_size < 1) fail("~queue_size: must be >= 1, got " + std::to_string(p.queue_size));
  if (p.scheduler.history < 1)
    fail("~history: must be >= 1, got " + std::to_string(p.scheduler.history));
  if (!(p.tf_timeout >= 0)) fail("~tf_timeout: must be >= 0, got " + std::to_string(p.tf_timeout));
  if (!(p.scheduler.same_instant >= 0))
    fail("~max_sync_diff: must be >= 0, got " + std::to_string(p.scheduler.same_instant));
  if (!(p.fusion.subpixel_blur >= 0) || !std::isfinite(p.fusion.subpixel_blur))
    fail("~subpixel_blur: must be >= 0 heatmap cells, got " +
         std::to_string(p.fusion.subpixel_blur));
  positive("slop", p.slop);
  positive("track_timeout", p.crop.track_timeout);
  positive("roi_timeout", p.crop.roi_timeout);
  positive("roi_scale", p.crop.roi_scale);
  positive("sync_check_period", p.sync_check_period);
  positive("camera_timeout", p.camera_timeout);
  if (p.image_transport.empty()) fail("~image_transport: must not be empty (raw, compressed, ...)");
  return p;
}

// The run-time tunable parameters (cfg/PairFusion.cfg) as they are in force.
inline PairFusionConfig toConfig(const PairFusionParameters& p) {
  PairFusionConfig c;
  c.subpixel = p.fusion.subpixel;
  c.subpixel_blur = p.fusion.subpixel_blur;
  c.flip_test = p.fusion.flip_test;
  c.track_timeout = p.crop.track_timeout;
  c.roi_timeout = p.crop.roi_timeout;
  c.roi_scale = p.crop.roi_scale;
  return c;
}

// A dynamic_reconfigure request, under the nodelet's lock: subpixel into `fusion` (the worker
// reads it per set), the crop rule timeouts and scale into the crop policy (which refuses what it
// cannot use).
inline void applyConfig(PairFusionConfig& r, const PairFusionConfig& now, PairFusionOptions& fusion,
                        CropPolicy& policy, const std::string& flip_refusal,
                        std::vector<Refusal>* refused) {
  take("subpixel", r.subpixel, now.subpixel, refused, [&](bool v) { fusion.subpixel = v; });
  take("subpixel_blur", r.subpixel_blur, now.subpixel_blur, refused,
       [&](double v) { fusion.subpixel_blur = v; });  // the .cfg's range keeps it >= 0
  take("flip_test", r.flip_test, now.flip_test, refused, [&](bool v) {
    if (v && !flip_refusal.empty()) throw std::invalid_argument(flip_refusal);
    fusion.flip_test = v;
  });
  const auto crop = [&](double CropPolicyOptions::*field) {
    return [&policy, field](double v) {
      CropPolicyOptions o = policy.options();
      o.*field = v;
      policy.setOptions(o);
    };
  };
  take("track_timeout", r.track_timeout, now.track_timeout, refused,
       crop(&CropPolicyOptions::track_timeout));
  take("roi_timeout", r.roi_timeout, now.roi_timeout, refused,
       crop(&CropPolicyOptions::roi_timeout));
  take("roi_scale", r.roi_scale, now.roi_scale, refused, crop(&CropPolicyOptions::roi_scale));
}

inline Rig loadRigParameter(const std::string& path) {
  try {
    return loadRig(path);
  } catch (const std::exception& e) {
    parameters::fail("~rig: " + std::string(e.what()));
  }
}

// The rig's pairs, or the ~pairs subset ([[cam1, cam3], ...]), each checked against the rig; as
// rig camera indices.
inline std::vector<std::pair<int, int>> selectPairs(const ros::NodeHandle& pnh, const Rig& rig,
                                                    const std::string& rig_path) {
  std::vector<std::pair<std::string, std::string>> pairs = rig.pairs;
  XmlRpc::XmlRpcValue param;
  if (pnh.getParam("pairs", param)) {
    pairs.clear();
    bool ok = param.getType() == XmlRpc::XmlRpcValue::TypeArray;
    for (int i = 0; ok && i < param.size(); ++i) {
      XmlRpc::XmlRpcValue& p = param[i];
      ok = p.getType() == XmlRpc::XmlRpcValue::TypeArray && p.size() == 2 &&
           p[0].getType() == XmlRpc::XmlRpcValue::TypeString &&
           p[1].getType() == XmlRpc::XmlRpcValue::TypeString;
      if (ok) pairs.emplace_back(static_cast<std::string>(p[0]), static_cast<std::string>(p[1]));
    }
    if (!ok || pairs.empty())
      parameters::fail("~pairs: expected a non-empty list of [camera_a, camera_b] name pairs");
  }
  for (const auto& p : pairs)
    if (rig.index(p.first) < 0 || rig.index(p.second) < 0 || p.first == p.second)
      parameters::fail("~pairs: [" + p.first + ", " + p.second +
                       "] is not a pair of two cameras of " + rig_path);
  if (pairs.empty()) parameters::fail("~rig: " + rig_path + " defines no pairs");
  std::vector<std::pair<int, int>> indices;
  for (const auto& p : pairs) indices.emplace_back(rig.index(p.first), rig.index(p.second));
  return indices;
}

// What ~model and ~localiser name, loaded (their errors name the parameter).
struct PairFusionModels {
  std::shared_ptr<Network> network;
  std::unique_ptr<PairFusion> fusion;
  std::unique_ptr<PersonLocaliser> localiser;  // none: full frame until a skeleton exists
};

inline PairFusionModels loadPairFusionModels(const PairFusionParameters& p) {
  PairFusionModels m;
  Network::Options options;
  options.threads = p.threads;
  options.precision = p.precision;
  try {
    m.network = std::make_shared<Network>(p.model_path, options);
    m.fusion = std::make_unique<PairFusion>(m.network, p.fusion);
  } catch (const std::exception& e) {
    parameters::fail("~model: " + std::string(e.what()));
  }
  if (!p.localiser_path.empty()) {
    try {
      m.localiser = std::make_unique<PersonLocaliser>(p.localiser_path);
    } catch (const std::exception& e) {
      parameters::fail("~localiser: " + std::string(e.what()));
    }
  }
  return m;
}

}  // namespace transfusion_pose
