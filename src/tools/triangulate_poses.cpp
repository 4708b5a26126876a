// triangulate_poses: triangulates again the 2D joints of every view of a pose file
// (offline_pipeline's --out) with other triangulation options, without the network, so the
// triangulation of a rig's recording is tuned in seconds (scripts/sweep_triangulation.py).
#include <cmath>
#include <iostream>
#include <map>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <vector>

#include "cli.h"
#include "frame_record.h"
#include "transfusion_pose/evaluation.h"
#include "transfusion_pose/joint_filter.h"
#include "transfusion_pose/pose_file.h"
#include "transfusion_pose/rig.h"
#include "transfusion_pose/triangulation.h"
#include "triangulation_flags.h"

namespace tp = transfusion_pose;

namespace {

const std::string kUsage =
    std::string(
        "usage: triangulate_poses --rig RIG.yaml --in POSES.json --out OUT.json [--gt GT.json]\n"
        "                         [--[no-]left-right-check] [--view-rule weighted|official]\n"
        "                         [--max-bone-ratio R] [--max-reprojection-fraction F]\n"
        "                         [--min-confidence C]\n"
        "\n"
        "Triangulates each frame of POSES.json again from its views' 2D joints (joints_2d,\n"
        "confidence: a joint of confidence 0 is not detected) and crops (none: the full frame)\n"
        "with the cameras of RIG.yaml, and writes OUT.json with the new joints_3d and the same\n"
        "views. The options are offline_pipeline's (the triangulation nodelet's parameters, same\n"
        "defaults), so the pipeline's own file triangulated with its own options gives its own\n"
        "joints back.\n"
        "Prints one JSON line: frames, left_right_exchanges, bone_corrections,\n"
        "implausible_bones, and with --gt the 3D scores of offline_pipeline (mpjpe_mm,\n"
        "mpjpe_per_joint_mm, mpjpe_occluded_mm, occluded_frames, missing_joints).\n"
        "\n") +
    tp::kTriangulationFlagsUsage;

const tp::Cli kCli{"triangulate_poses", kUsage.c_str()};

nlohmann::json number(double v) { return std::isfinite(v) ? nlohmann::json(v) : nullptr; }

}  // namespace

int main(int argc, char** argv) {
  std::string rig_path, in, out, gt;
  tp::TriangulationOptions options;
  for (int i = 1; i < argc; ++i) {
    const std::string flag = argv[i];
    if (flag == "-h" || flag == "--help") {
      std::cout << kUsage;
      return 0;
    }
    if (tp::triangulationSwitch(flag, options)) continue;
    if (i + 1 >= argc) kCli.usageError(flag + ": missing value");
    const std::string value = argv[++i];
    if (flag == "--rig")
      rig_path = value;
    else if (flag == "--in")
      in = value;
    else if (flag == "--out")
      out = value;
    else if (flag == "--gt")
      gt = value;
    else if (!tp::triangulationFlag(kCli, flag, value, options))
      kCli.usageError("unknown argument '" + flag + "'");
  }
  if (rig_path.empty() || in.empty() || out.empty())
    kCli.usageError("--rig, --in and --out are required");
  try {
    const tp::Rig rig = tp::loadRig(rig_path);
    std::map<std::string, tp::CameraModel> cameras;
    for (const tp::RigCamera& camera : rig.cameras) cameras.emplace(camera.name, camera.model());
    tp::PoseFile file = tp::readPoseFile(in);
    long exchanges = 0, corrections = 0, implausible = 0;
    for (tp::FrameRecord& record : file.frames) {
      for (const auto& named : record.views)
        if (cameras.find(named.first) == cameras.end())
          throw std::runtime_error(in + ": frame " + record.id + ": camera '" + named.first +
                                   "' is not in " + rig_path);
      std::vector<tp::View2D> views;  // in the rig's order, as the pipeline has them
      for (const tp::RigCamera& camera : rig.cameras) {
        const auto view = record.views.find(camera.name);
        if (view == record.views.end()) continue;
        if (view->second.joints_2d.size() != size_t(tp::kNumJoints))
          throw std::runtime_error(in + ": frame " + record.id + ", camera '" + camera.name +
                                   "': expected " + std::to_string(tp::kNumJoints) +
                                   " joints_2d, got " +
                                   std::to_string(view->second.joints_2d.size()));
        views.push_back(tp::View2D{&cameras.at(camera.name), tp::viewJoints(view->second),
                                   view->second.has_crop ? view->second.crop.width : 0.0});
      }
      const tp::Skeleton3DEstimate skeleton = tp::triangulateViews(views, options);
      exchanges += skeleton.left_right_exchanges;
      corrections += skeleton.bone_corrections;
      implausible += skeleton.implausible_bones;
      tp::FrameRecord result = tp::skeletonRecord(record.id, tp::unfiltered(skeleton));
      result.views = std::move(record.views);
      record = std::move(result);
    }
    tp::writePoseFile(file, out);
    nlohmann::json line = {{"frames", file.frames.size()},
                           {"left_right_exchanges", exchanges},
                           {"bone_corrections", corrections},
                           {"implausible_bones", implausible}};
    if (!gt.empty()) {
      // The 2D joints are the input's, so only the 3D scores are this tool's.
      const tp::Evaluation e = tp::evaluate(file, tp::readPoseFile(gt), tp::kJdrRadiusPx);
      nlohmann::json per_joint;
      for (int j = 0; j < tp::kNumJoints; ++j)
        per_joint[tp::jointNames()[j]] = number(e.mpjpe_per_joint_mm[j]);
      line["mpjpe_mm"] = number(e.mpjpe_mm);
      line["mpjpe_per_joint_mm"] = per_joint;
      line["mpjpe_occluded_mm"] = number(e.mpjpe_occluded_mm);
      line["occluded_frames"] = e.occluded_frames;
      line["missing_joints"] = e.missing_joints;
      line["unmatched_frames"] = e.unmatched_frames;
    }
    std::cout << line.dump() << std::endl;
  } catch (const std::exception& e) {
    std::cerr << "triangulate_poses: error: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
