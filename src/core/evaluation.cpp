#include "transfusion_pose/evaluation.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <nlohmann/json.hpp>
#include <stdexcept>

namespace transfusion_pose {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// Index, in `file`'s arrays, of each H36M joint (identity when the file names no joints).
std::array<int, kNumJoints> jointColumns(const PoseFile& file, const std::string& what) {
  std::array<int, kNumJoints> columns{};
  for (int j = 0; j < kNumJoints; ++j) columns[j] = j;
  if (file.joint_names.empty()) return columns;
  for (int j = 0; j < kNumJoints; ++j) {
    columns[j] = -1;
    for (size_t k = 0; k < file.joint_names.size(); ++k)
      if (file.joint_names[k] == jointNames()[j]) columns[j] = static_cast<int>(k);
    if (columns[j] < 0)
      throw std::runtime_error(what + ": joint_names lacks H36M joint '" + jointNames()[j] + "'");
  }
  return columns;
}

double meanOrNaN(double sum, int count) { return count > 0 ? sum / count : kNaN; }

nlohmann::json numberOrNull(double v) {
  return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr);
}

}  // namespace

double jdrThreshold(int network_image_size) { return 0.5 * network_image_size / 10.0; }

Evaluation evaluate(const PoseFile& prediction, const PoseFile& ground_truth,
                    double jdr_threshold_px) {
  const auto pcol = jointColumns(prediction, "prediction");
  const auto gcol = jointColumns(ground_truth, "ground truth");
  std::map<std::string, const FrameRecord*> truth;
  for (const FrameRecord& frame : ground_truth.frames) truth[frame.id] = &frame;

  Evaluation ev;
  ev.jdr_threshold_px = jdr_threshold_px;
  double frame_sum = 0, occluded_sum = 0;
  int frames_scored = 0, occluded_scored = 0;
  std::array<double, kNumJoints> joint_sum{};
  std::array<int, kNumJoints> joint_count{}, jdr_hits{}, jdr_total{};
  int visible_hits = 0, visible_total = 0;

  for (const FrameRecord& pred : prediction.frames) {
    const auto it = truth.find(pred.id);
    if (it == truth.end()) {
      ++ev.unmatched_frames;
      continue;
    }
    const FrameRecord& gt = *it->second;
    ++ev.frames;
    bool occluded = false;
    for (const auto& view : gt.views)
      for (bool visible : view.second.visible) occluded = occluded || !visible;
    if (occluded) ++ev.occluded_frames;

    // 3D
    if (gt.joints_3d.size() <= static_cast<size_t>(*std::max_element(gcol.begin(), gcol.end())))
      throw std::runtime_error("ground truth: frame " + gt.id + ": too few joints_3d");
    double sum = 0;
    int count = 0;
    for (int j = 0; j < kNumJoints; ++j) {
      const size_t pj = pcol[j];
      const bool triangulated = pj < pred.joints_3d.size() && pred.joints_3d[pj].allFinite() &&
                                (pred.num_views.size() <= pj || pred.num_views[pj] > 0);
      if (!triangulated) {
        ++ev.missing_joints;
        continue;
      }
      const double err = 1000.0 * (pred.joints_3d[pj] - gt.joints_3d[gcol[j]]).norm();
      sum += err;
      ++count;
      joint_sum[j] += err;
      ++joint_count[j];
    }
    if (count > 0) {
      frame_sum += sum / count;
      ++frames_scored;
      if (occluded) {
        occluded_sum += sum / count;
        ++occluded_scored;
      }
    }

    // 2D
    for (const auto& item : pred.views) {
      const auto gview = gt.views.find(item.first);
      if (gview == gt.views.end() || item.second.joints_2d.empty()) continue;
      const ViewRecord& pv = item.second;
      const ViewRecord& gv = gview->second;
      ++ev.jdr_views;
      for (int j = 0; j < kNumJoints; ++j) {
        const size_t pj = pcol[j], gj = gcol[j];
        if (gj >= gv.joints_2d.size()) continue;
        const bool hit = pj < pv.joints_2d.size() && pv.joints_2d[pj].allFinite() &&
                         (pj >= pv.confidence.size() || pv.confidence[pj] > 0) &&
                         (pv.joints_2d[pj] - gv.joints_2d[gj]).norm() <= jdr_threshold_px;
        ++jdr_total[j];
        jdr_hits[j] += hit;
        if (gj >= gv.visible.size() || gv.visible[gj]) {
          ++visible_total;
          visible_hits += hit;
        }
      }
    }
  }

  ev.mpjpe_mm = meanOrNaN(frame_sum, frames_scored);
  ev.mpjpe_occluded_mm = meanOrNaN(occluded_sum, occluded_scored);
  double jdr_sum = 0;
  int jdr_joints = 0;
  for (int j = 0; j < kNumJoints; ++j) {
    ev.mpjpe_per_joint_mm[j] = meanOrNaN(joint_sum[j], joint_count[j]);
    ev.jdr_per_joint[j] = jdr_total[j] > 0 ? double(jdr_hits[j]) / jdr_total[j] : kNaN;
    if (jdr_total[j] > 0) {
      jdr_sum += ev.jdr_per_joint[j];
      ++jdr_joints;
    }
  }
  ev.jdr = meanOrNaN(jdr_sum, jdr_joints);
  ev.jdr_visible = visible_total > 0 ? double(visible_hits) / visible_total : kNaN;
  return ev;
}

std::string toJsonLine(const Evaluation& ev) {
  nlohmann::json out;
  out["frames"] = ev.frames;
  out["unmatched_frames"] = ev.unmatched_frames;
  out["missing_joints"] = ev.missing_joints;
  out["mpjpe_mm"] = numberOrNull(ev.mpjpe_mm);
  out["occluded_frames"] = ev.occluded_frames;
  out["mpjpe_occluded_mm"] = numberOrNull(ev.mpjpe_occluded_mm);
  out["jdr_threshold_px"] = ev.jdr_threshold_px;
  out["jdr_views"] = ev.jdr_views;
  out["jdr"] = numberOrNull(ev.jdr);
  out["jdr_visible"] = numberOrNull(ev.jdr_visible);
  nlohmann::json per_joint_mpjpe, per_joint_jdr;
  for (int j = 0; j < kNumJoints; ++j) {
    per_joint_mpjpe[jointNames()[j]] = numberOrNull(ev.mpjpe_per_joint_mm[j]);
    per_joint_jdr[jointNames()[j]] = numberOrNull(ev.jdr_per_joint[j]);
  }
  out["mpjpe_per_joint_mm"] = per_joint_mpjpe;
  out["jdr_per_joint"] = per_joint_jdr;
  return out.dump();
}

}  // namespace transfusion_pose
