#include "transfusion_pose/crop_policy.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace transfusion_pose {

std::string toString(CropSource source) {
  switch (source) {
    case CropSource::kFullFrame:
      return "full";
    case CropSource::kFeedback:
      return "feedback";
    case CropSource::kRoi:
      return "roi";
    case CropSource::kGroundTruth:
      return "gt";
    case CropSource::kLocaliser:
      return "localiser";
  }
  return "unknown";
}

CropPolicy::CropPolicy(const CropPolicyOptions& options) { setOptions(options); }

void CropPolicy::setOptions(const CropPolicyOptions& options) {
  if (!(options.track_timeout > 0))
    throw std::invalid_argument("CropPolicy: track_timeout must be > 0");
  if (!(options.roi_timeout > 0))
    throw std::invalid_argument("CropPolicy: roi_timeout must be > 0");
  if (!(options.roi_scale > 0)) throw std::invalid_argument("CropPolicy: roi_scale must be > 0");
  if (!(options.min_side >= 0)) throw std::invalid_argument("CropPolicy: min_side must be >= 0");
  options_ = options;
}

void CropPolicy::setRoot(const Eigen::Vector3d& root_world, double time, CropSource origin) {
  if (!root_world.allFinite() || !std::isfinite(time)) return;
  root_ = root_world;
  root_time_ = time;
  root_origin_ = origin;
  has_root_ = true;
}

bool CropPolicy::tracking(double time) const {
  // abs(): a bag loop makes the image older than the track, which is just as stale.
  return has_root_ && std::abs(time - root_time_) <= options_.track_timeout;
}

void CropPolicy::setRoi(const std::string& camera_name, const cv::Rect2d& roi, double time) {
  if (!(roi.width > 0 && roi.height > 0) || !std::isfinite(time)) {
    rois_.erase(camera_name);  // an empty ROI means "no person" to most detectors
    return;
  }
  rois_[camera_name] = StampedRoi{roi, time};
}

void CropPolicy::reset() {
  has_root_ = false;
  rois_.clear();
}

void CropPolicy::clearRoot() { has_root_ = false; }

bool CropPolicy::hasRoi(const std::string& camera_name, double time) const {
  const auto roi = rois_.find(camera_name);
  return roi != rois_.end() && std::abs(time - roi->second.time) <= options_.roi_timeout;
}

bool CropPolicy::localiserDue(const std::vector<std::string>& cameras, double time, double last_run,
                              double confirm_period) const {
  bool all_rois = !cameras.empty();
  for (const std::string& name : cameras) all_rois = all_rois && hasRoi(name, time);
  if (all_rois) return false;
  if (!tracking(time)) return true;
  return confirm_period > 0 && std::abs(time - last_run) >= confirm_period;
}

bool CropPolicy::applyLocaliser(const Eigen::Vector3d* root, double time, double merge_distance) {
  if (root == nullptr) {
    clearRoot();
    return false;
  }
  if (tracking(time) && (*root - root_).norm() <= merge_distance) return false;  // confirmed
  setRoot(*root, time, CropSource::kLocaliser);
  return true;
}

bool CropPolicy::usable(const Crop& crop, int width, int height) const {
  const cv::Rect2d box = crop.box();
  if (!std::isfinite(box.x) || !std::isfinite(box.y) || !std::isfinite(box.width)) return false;
  if (box.width < options_.min_side) return false;
  return box.x < width && box.y < height && box.x + box.width > 0 && box.y + box.height > 0;
}

Crop CropPolicy::choose(const CameraModel& camera, int size, double time,
                        CropSource* source) const {
  auto report = [source](CropSource s) {
    if (source != nullptr) *source = s;
  };
  const auto roi = rois_.find(camera.name());
  if (roi != rois_.end() && std::abs(time - roi->second.time) <= options_.roi_timeout) {
    const cv::Rect2d& r = roi->second.roi;
    try {
      const Crop crop(Eigen::Vector2d(r.x + 0.5 * r.width, r.y + 0.5 * r.height),
                      options_.roi_scale * std::max(r.width, r.height), size);
      if (usable(crop, camera.width(), camera.height())) {
        report(CropSource::kRoi);
        return crop;
      }
    } catch (const std::exception&) {
      // non-finite ROI: ignore it
    }
  }
  if (tracking(time)) {
    try {
      const Crop crop = Crop::fromRoot(camera, root_, size);
      if (usable(crop, camera.width(), camera.height())) {
        report(root_origin_);
        return crop;
      }
    } catch (const std::exception&) {
      // root behind this camera: fall through to the full frame
    }
  }
  report(CropSource::kFullFrame);
  return Crop::fullFrame(camera.width(), camera.height(), size);
}

}  // namespace transfusion_pose
