// filter_poses: runs the temporal JointFilter (the triangulation nodelet's ~filter) over the
// skeletons of a pose file (offline_pipeline's --out or --unfiltered-out), without the network,
// so filter settings and gap benchmarks are cheap to evaluate (scripts/evaluate_joint_filter.py).
#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdlib>
#include <iostream>
#include <stdexcept>
#include <string>

#include "cli.h"
#include "transfusion_pose/joint_filter.h"
#include "transfusion_pose/pose_file.h"
#include "transfusion_pose/skeleton.h"

namespace tp = transfusion_pose;

namespace {

const char* kUsage =
    "usage: filter_poses --in POSES.json --out FILTERED.json [--rate HZ] [--no-filter]\n"
    "                    [--filter-<option> V ...]\n"
    "\n"
    "Filters the joints_3d of every frame of POSES.json in order (a null joint is missing; a\n"
    "frame whose joints are all null is a whole missing frame). Frame ids that are numbers are\n"
    "at id / HZ seconds (default 10 Hz), other ids at their position / HZ. num_views and\n"
    "reprojection_error, when present, set each joint's measurement noise. Writes the filtered\n"
    "joints with a per-joint status (0 missing, 1 measured, 2 predicted).\n"
    "  --filter-<option> V  a JointFilterOptions value (see offline_pipeline --help)\n";

const tp::Cli kCli{"filter_poses", kUsage};

bool numeric(const std::string& s) {
  return !s.empty() && std::all_of(s.begin(), s.end(), ::isdigit);
}

}  // namespace

int main(int argc, char** argv) {
  std::string in, out;
  double rate = 10.0;
  tp::JointFilterOptions options;
  for (int i = 1; i < argc; ++i) {
    const std::string flag = argv[i];
    if (flag == "-h" || flag == "--help") {
      std::cout << kUsage;
      return 0;
    }
    if (flag == "--no-filter") {
      options.enabled = false;
      continue;
    }
    if (i + 1 >= argc) kCli.usageError(flag + ": missing value");
    const std::string value = argv[++i];
    bool known = true;
    if (flag == "--in")
      in = value;
    else if (flag == "--out")
      out = value;
    else if (flag == "--rate")
      rate = kCli.parseDouble(flag, value);
    else
      known = false;
    for (const tp::JointFilterParameter& p : tp::jointFilterParameters(options)) {
      std::string name = p.name;
      std::replace(name.begin(), name.end(), '_', '-');
      if (known || flag != "--filter-" + name) continue;
      const double v = kCli.parseDouble(flag, value);
      if (p.real != nullptr) *p.real = v;
      if (p.integer != nullptr) {
        if (v != std::floor(v))
          kCli.usageError(flag + ": expected an integer, got '" + value + "'");
        *p.integer = static_cast<int>(v);
      }
      known = true;
    }
    if (!known) kCli.usageError("unknown argument '" + flag + "'");
  }
  if (in.empty() || out.empty()) kCli.usageError("--in and --out are required");
  if (!(rate > 0)) kCli.usageError("--rate: must be > 0");
  const std::string problem = tp::jointFilterOptionsProblem(options);
  if (!problem.empty()) {
    std::string name = problem.substr(0, problem.find(':'));
    std::replace(name.begin(), name.end(), '_', '-');
    kCli.usageError("--filter-" + name + problem.substr(problem.find(':')));
  }
  try {
    tp::PoseFile file = tp::readPoseFile(in);
    tp::JointFilter filter(options);
    for (size_t f = 0; f < file.frames.size(); ++f) {
      tp::FrameRecord& record = file.frames[f];
      if (!record.joints_3d.empty() && record.joints_3d.size() != size_t(tp::kNumJoints))
        throw std::runtime_error(in + ": frame " + record.id + ": expected " +
                                 std::to_string(tp::kNumJoints) + " joints");
      tp::Skeleton3DEstimate measured;
      measured.joints.assign(tp::kNumJoints, tp::TriangulatedJoint());
      for (size_t j = 0; j < record.joints_3d.size(); ++j) {
        tp::TriangulatedJoint& joint = measured.joints[j];
        joint.position = record.joints_3d[j];
        joint.valid =
            joint.position.allFinite() && (record.num_views.size() <= j || record.num_views[j] > 0);
        joint.num_views = record.num_views.size() > j ? record.num_views[j] : 2;
        if (record.confidence.size() > j) joint.confidence = record.confidence[j];
        if (record.reprojection_error.size() > j)
          joint.reprojection_error = record.reprojection_error[j];
      }
      const double t = (numeric(record.id) ? std::stod(record.id) : double(f)) / rate;
      const tp::FilteredSkeleton result = filter.update(t, measured);
      record.joints_3d.assign(tp::kNumJoints, Eigen::Vector3d::Constant(std::nan("")));
      record.num_views.assign(tp::kNumJoints, 0);
      record.confidence.assign(tp::kNumJoints, 0.f);
      record.reprojection_error.assign(tp::kNumJoints, 0.f);
      record.status.assign(tp::kNumJoints, 0);
      for (int j = 0; j < tp::kNumJoints; ++j) {
        const tp::TriangulatedJoint& joint = result.skeleton.joints[j];
        record.status[j] = static_cast<int>(result.status[j]);
        if (!joint.valid) continue;
        record.joints_3d[j] = joint.position;
        record.num_views[j] = joint.num_views;
        record.confidence[j] = joint.confidence;
        record.reprojection_error[j] = static_cast<float>(joint.reprojection_error);
      }
    }
    tp::writePoseFile(file, out);
    std::cout << "{\"frames\": " << file.frames.size()
              << ", \"rejections\": " << filter.rejections() << ", \"resets\": " << filter.resets()
              << "}" << std::endl;
  } catch (const std::exception& e) {
    std::cerr << "filter_poses: error: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
