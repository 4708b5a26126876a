// offline_pipeline: runs the live Pipeline (pair fusion + triangulation) over a folder of
// synchronised frames, writes the pose JSON, and with --gt prints MPJPE / JDR as one JSON line.
#include <dirent.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <limits>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

#include "allocator.h"
#include "cli.h"
#include "frame_record.h"
#include "transfusion_pose/crop_policy.h"
#include "transfusion_pose/evaluation.h"
#include "transfusion_pose/joint_filter.h"
#include "transfusion_pose/network.h"
#include "transfusion_pose/person_localiser.h"
#include "transfusion_pose/pipeline.h"
#include "transfusion_pose/pose_file.h"
#include "transfusion_pose/rig.h"
#include "transfusion_pose/skeleton.h"
#include "triangulation_flags.h"

namespace tp = transfusion_pose;

namespace {

const std::string kUsage =
    std::string(
        "usage: offline_pipeline --rig RIG.yaml --frames DIR --model M.pt --out OUT.json\n"
        "                        [--gt GT.json] [--jdr-radius PX] [--crop gt|feedback|full]\n"
        "                        [--threads N]\n"
        "                        [--[no-]subpixel] [--subpixel-blur S] [--[no-]flip-test]\n"
        "                        [--[no-]left-right-check]\n"
        "                        [--view-rule weighted|official] [--max-bone-ratio R]\n"
        "                        [--max-reprojection-fraction F] [--min-confidence C] [--limit N]\n"
        "                        [--precision fp32|bf16|auto] [--localiser L.pt]\n"
        "                        [--localiser-every N] [--filter | --no-filter]\n"
        "                        [--filter-<option> V ...] [--rate HZ] [--unfiltered-out "
        "RAW.json]\n"
        "\n"
        "Runs pair fusion + triangulation on DIR/<camera name>/<frame id>.{png,jpg} for every "
        "camera\n"
        "of the rig and writes OUT.json (world_frame, joint_names, frames[id, joints_3d (m),\n"
        "confidence, num_views, views{camera: joints_2d, confidence, crop [x,y,w,h]}]).\n"
        "\n"
        "  --gt GT.json   ground truth in the same layout; prints one JSON line with MPJPE (mm, "
        "world\n"
        "                 frame, no alignment: overall, per joint, on frames with occluded joints) "
        "and\n"
        "                 JDR (2D joints within --jdr-radius original pixels of the truth)\n"
        "  --jdr-radius PX  default 6.4 (kJdrRadiusPx, for every model; the official code's\n"
        "                 0.5 * input size / 10 is 12.8 for its 256-px input)\n"
        "  --crop MODE    gt: box from the ground-truth root (the paper's protocol; needs --gt; "
        "frames\n"
        "                 without ground truth are skipped, counted in frames_without_gt);\n"
        "                 feedback (default): from the previous frame's triangulated root, full "
        "frame\n"
        "                 when there is none; full: always the full-frame square\n"
        "  --localiser L  person localiser model (models/localiser.pt): with --crop feedback it\n"
        "                 finds the person when there is no track (first frame, track lost)\n"
        "  --localiser-every N  also run it every N frames to confirm the track: nobody ends it, "
        "a\n"
        "                 root elsewhere re-seeds it (default 5; 0: never; 1 for independent\n"
        "                 frames, where the person moves anywhere between frames)\n"
        "  --threads N    torch intra-op threads (default 2)\n"
        "  --precision P  network precision: fp32 (default, the exact path), bf16 "
        "(AMX/AVX512-BF16;\n"
        "                 emulated and slow elsewhere), auto (bf16 where the CPU has it)\n"
        "  --no-subpixel  the official decoding: each joint at its heatmap cell; by default\n"
        "                 (--subpixel) the peak is refined between cells (a Gaussian fit)\n"
        "  --subpixel-blur S  the fit reads the map smoothed by a Gaussian of sigma S heatmap "
        "cells\n"
        "                 around the peak (default: PairFusionOptions, as the pair fusion "
        "nodelet's\n"
        "                 ~subpixel_blur; 0: the raw map)\n"
        "  --flip-test    also run every pair mirrored left-right and average the heatmaps (twice\n"
        "                 the network time; pair-frame models only); off by default\n") +
    tp::kTriangulationFlagsUsage +
    "  --limit N      process at most N frames\n"
    "  --filter       temporal filter of the skeletons (core JointFilter, as the triangulation\n"
    "                 nodelet's ~filter): for sequences only, so off by default here (datasets\n"
    "                 of independent poses, evaluate.py); --no-filter: off\n"
    "  --filter-<option> V  a JointFilterOptions value (defaults in joint_filter.h):\n"
    "                 measurement-noise, reprojection-scale, process-noise, initial-velocity,\n"
    "                 gate, max-rejections, max-prediction, prediction-time-constant,\n"
    "                 max-time-jump, bone-stiffness, bone-window, bone-min-samples\n"
    "  --rate HZ      frame rate of the sequence for the filter's clock (default 10): frame k\n"
    "                 of the sorted ids is at k / HZ s\n"
    "  --unfiltered-out RAW.json  also write the unfiltered skeletons of the same run\n";

const tp::Cli kCli{"offline_pipeline", kUsage.c_str()};

struct Args {
  std::string rig, frames, model, out, gt, crop = "feedback";
  double jdr_radius = tp::kJdrRadiusPx;
  std::string precision = tp::precisionName(tp::Network::Options().precision);
  std::string localiser;
  int localiser_every = 5;  // frames: the nodelet's 0.5 s confirm_period at 10 Hz
  int threads = 2;
  int limit = -1;
  bool subpixel = tp::PairFusionOptions().subpixel;
  double subpixel_blur = tp::PairFusionOptions().subpixel_blur;
  bool flip_test = tp::PairFusionOptions().flip_test;
  tp::TriangulationOptions triangulation;
  tp::JointFilterOptions filter;
  double rate = 10.0;
  std::string unfiltered_out;
};

// --filter-<option with dashes> V for every numeric JointFilterOptions field.
bool parseFilterFlag(const std::string& flag, const std::string& value,
                     tp::JointFilterOptions& options) {
  for (const tp::JointFilterParameter& p : tp::jointFilterParameters(options)) {
    std::string name = p.name;
    std::replace(name.begin(), name.end(), '_', '-');
    if (flag != "--filter-" + name) continue;
    if (p.real != nullptr) *p.real = kCli.parseDouble(flag, value);
    if (p.integer != nullptr) *p.integer = kCli.parseInt(flag, value);
    return true;
  }
  return false;
}

Args parseArgs(int argc, char** argv) {
  Args args;
  args.filter.enabled = false;  // see --filter in the usage
  for (int i = 1; i < argc; ++i) {
    const std::string flag = argv[i];
    if (flag == "-h" || flag == "--help") {
      std::cout << kUsage;
      std::exit(0);
    }
    if (flag == "--subpixel" || flag == "--no-subpixel") {
      args.subpixel = flag == "--subpixel";
      continue;
    }
    if (flag == "--flip-test" || flag == "--no-flip-test") {
      args.flip_test = flag == "--flip-test";
      continue;
    }
    if (tp::triangulationSwitch(flag, args.triangulation)) continue;
    if (flag == "--filter" || flag == "--no-filter") {
      args.filter.enabled = flag == "--filter";
      continue;
    }
    if (i + 1 >= argc) kCli.usageError(flag + ": missing value");
    const std::string value = argv[++i];
    if (flag == "--rig")
      args.rig = value;
    else if (flag == "--frames")
      args.frames = value;
    else if (flag == "--model")
      args.model = value;
    else if (flag == "--out")
      args.out = value;
    else if (flag == "--gt")
      args.gt = value;
    else if (flag == "--jdr-radius")
      args.jdr_radius = kCli.parseDouble(flag, value);
    else if (flag == "--crop")
      args.crop = value;
    else if (flag == "--subpixel-blur")
      args.subpixel_blur = kCli.parseDouble(flag, value);
    else if (tp::triangulationFlag(kCli, flag, value, args.triangulation))
      continue;
    else if (flag == "--threads")
      args.threads = kCli.parseInt(flag, value);
    else if (flag == "--limit")
      args.limit = kCli.parseInt(flag, value);
    else if (flag == "--precision")
      args.precision = value;
    else if (flag == "--localiser")
      args.localiser = value;
    else if (flag == "--localiser-every")
      args.localiser_every = kCli.parseInt(flag, value);
    else if (flag == "--rate")
      args.rate = kCli.parseDouble(flag, value);
    else if (flag == "--unfiltered-out")
      args.unfiltered_out = value;
    else if (!parseFilterFlag(flag, value, args.filter))
      kCli.usageError("unknown argument '" + flag + "'");
  }
  if (args.rig.empty()) kCli.usageError("--rig is required");
  if (args.frames.empty()) kCli.usageError("--frames is required");
  if (args.model.empty()) kCli.usageError("--model is required");
  if (args.out.empty()) kCli.usageError("--out is required");
  if (args.crop != "gt" && args.crop != "feedback" && args.crop != "full")
    kCli.usageError("--crop: expected gt, feedback or full, got '" + args.crop + "'");
  if (args.crop == "gt" && args.gt.empty()) kCli.usageError("--crop gt needs --gt");
  if (!(args.jdr_radius > 0)) kCli.usageError("--jdr-radius: expected > 0 px");
  if (args.threads < 1) kCli.usageError("--threads: must be >= 1");
  if (args.localiser_every < 0) kCli.usageError("--localiser-every: must be >= 0");
  if (!args.localiser.empty() && args.crop != "feedback")
    kCli.usageError("--localiser: only with --crop feedback");
  if (!(args.rate > 0)) kCli.usageError("--rate: must be > 0");
  const std::string filter_problem = tp::jointFilterOptionsProblem(args.filter);
  if (!filter_problem.empty()) {  // "<field>: ..." -> "--filter-<field with dashes>: ..."
    const size_t colon = filter_problem.find(':');
    std::string name = filter_problem.substr(0, colon);
    std::replace(name.begin(), name.end(), '_', '-');
    kCli.usageError("--filter-" + name + filter_problem.substr(colon));
  }
  try {
    tp::parsePrecision(args.precision);
  } catch (const std::exception& e) {
    kCli.usageError(std::string("--") + e.what());
  }
  return args;
}

bool isDirectory(const std::string& path) {
  struct stat st;
  return stat(path.c_str(), &st) == 0 && S_ISDIR(st.st_mode);
}

// frame id -> image path of one camera's folder.
std::map<std::string, std::string> listFrames(const std::string& dir) {
  std::map<std::string, std::string> out;
  DIR* d = opendir(dir.c_str());
  if (d == nullptr) return out;
  while (dirent* entry = readdir(d)) {
    const std::string name = entry->d_name;
    const size_t dot = name.rfind('.');
    if (dot == std::string::npos || dot == 0) continue;
    std::string ext = name.substr(dot + 1);
    std::transform(ext.begin(), ext.end(), ext.begin(), ::tolower);
    if (ext == "png" || ext == "jpg" || ext == "jpeg") out[name.substr(0, dot)] = dir + "/" + name;
  }
  closedir(d);
  return out;
}

// Numeric ids in numeric order, others after them in text order.
bool frameIdLess(const std::string& a, const std::string& b) {
  auto numeric = [](const std::string& s) {
    return !s.empty() && std::all_of(s.begin(), s.end(), ::isdigit);
  };
  const bool na = numeric(a), nb = numeric(b);
  if (na && nb) return a.size() != b.size() ? a.size() < b.size() : a < b;
  if (na != nb) return na;
  return a < b;
}

}  // namespace

int main(int argc, char** argv) {
  tp::keepLargeAllocationsResident();
  const Args args = parseArgs(argc, argv);
  try {
    const tp::Rig rig = tp::loadRig(args.rig);
    if (!isDirectory(args.frames))
      kCli.usageError("--frames: " + args.frames + " is not a directory");

    std::vector<std::map<std::string, std::string>> images(rig.cameras.size());
    std::set<std::string> ids_set;
    for (size_t c = 0; c < rig.cameras.size(); ++c) {
      images[c] = listFrames(args.frames + "/" + rig.cameras[c].name);
      for (const auto& item : images[c]) ids_set.insert(item.first);
    }
    std::vector<std::string> ids(ids_set.begin(), ids_set.end());
    std::sort(ids.begin(), ids.end(), frameIdLess);
    if (ids.empty())
      kCli.usageError("--frames: no <camera>/<frame>.{png,jpg} images under " + args.frames);
    if (args.limit >= 0 && static_cast<int>(ids.size()) > args.limit) ids.resize(args.limit);

    tp::PoseFile gt;
    std::map<std::string, const tp::FrameRecord*> gt_frames;
    if (!args.gt.empty()) {
      gt = tp::readPoseFile(args.gt);
      for (const auto& frame : gt.frames) gt_frames[frame.id] = &frame;
    }

    tp::Network::Options net_options;
    net_options.threads = args.threads;
    net_options.precision = tp::parsePrecision(args.precision);
    if (net_options.precision == tp::Precision::kBFloat16 && !tp::bf16Support().native)
      std::cerr << "offline_pipeline: --precision bf16: " << tp::bf16Support().detail << "\n";
    auto network = std::make_shared<tp::Network>(args.model, net_options);
    const int image_size = network->metadata().image_size;

    tp::PipelineOptions options;
    options.fusion.subpixel = args.subpixel;
    options.fusion.subpixel_blur = args.subpixel_blur;
    options.fusion.flip_test = args.flip_test;
    options.triangulation = args.triangulation;
    if (rig.pairs.empty()) throw std::runtime_error(args.rig + ": the rig defines no pairs");
    {  // --out is checked before the first frame, not after the last
      const std::string dir = args.out.find('/') == std::string::npos
                                  ? std::string(".")
                                  : args.out.substr(0, args.out.find_last_of('/') + 1);
      if (isDirectory(args.out) || access(dir.c_str(), W_OK) != 0)
        throw std::runtime_error(args.out + ": --out is not a writable file path");
    }
    tp::Pipeline pipeline(network, tp::pairIndices(rig), options);

    std::vector<tp::CameraModel> cameras;
    for (const auto& camera : rig.cameras) cameras.push_back(camera.model());
    tp::CropPolicyOptions crop_options;
    crop_options.track_timeout = 1.0;  // frame-index clock: only the previous frame's root
    tp::CropPolicy policy(crop_options);
    std::unique_ptr<tp::PersonLocaliser> localiser;
    if (!args.localiser.empty()) localiser = std::make_unique<tp::PersonLocaliser>(args.localiser);
    std::vector<const tp::CameraModel*> camera_ptrs;
    for (const auto& c : cameras) camera_ptrs.push_back(&c);
    int localiser_runs = 0, localiser_locks = 0, localiser_nobody = 0, frames_without_gt = 0;
    double last_localised = -std::numeric_limits<double>::infinity();
    double localiser_ms = 0;

    tp::PoseFile out;
    out.world_frame = rig.world_frame;
    for (const auto& name : tp::jointNames()) out.joint_names.push_back(name);
    tp::PoseFile unfiltered = out;
    tp::JointFilter filter(args.filter);

    const auto start = std::chrono::steady_clock::now();
    double fusion_ms = 0, triangulation_ms = 0;
    int64_t left_right_exchanges = 0, bone_corrections = 0, implausible_bones = 0;
    int missing_images = 0, unreadable_images = 0;
    for (size_t f = 0; f < ids.size(); ++f) {
      const std::string& id = ids[f];
      std::vector<cv::Mat> frame_images(rig.cameras.size());
      std::vector<tp::ViewInput> views(rig.cameras.size());
      const tp::FrameRecord* truth = nullptr;
      if (args.crop == "gt") {
        // A frame without ground truth (nobody there, make_dataset.py --absent) has no GT box:
        // it is skipped and counted.
        const auto it = gt_frames.find(id);
        if (it == gt_frames.end() || it->second->joints_3d.empty()) {
          ++frames_without_gt;
          continue;
        }
        truth = it->second;
      }
      for (size_t c = 0; c < rig.cameras.size(); ++c) {
        views[c].camera = &cameras[c];
        const auto path = images[c].find(id);
        if (path == images[c].end()) {
          ++missing_images;
          continue;
        }
        frame_images[c] =
            cv::imread(path->second, cv::IMREAD_COLOR | cv::IMREAD_IGNORE_ORIENTATION);
        if (frame_images[c].empty()) {
          // One unreadable image is a missing view, not the end of the run.
          std::fprintf(stderr, "\noffline_pipeline: %s: cannot read image; view skipped\n",
                       path->second.c_str());
          ++unreadable_images;
          continue;
        }
        views[c].image = &frame_images[c];
      }
      const double t = static_cast<double>(f);
      bool nobody = false;
      // Frame-index clock: --localiser-every N frames is the confirm period.
      if (localiser && policy.localiserDue({}, t, last_localised, args.localiser_every)) {
        // Where is the person? Every view with an image, triangulated.
        std::vector<cv::Mat> frames;
        std::vector<const tp::CameraModel*> seen;
        for (size_t c = 0; c < rig.cameras.size(); ++c)
          if (!frame_images[c].empty()) {
            frames.push_back(frame_images[c]);
            seen.push_back(camera_ptrs[c]);
          }
        const auto t0 = std::chrono::steady_clock::now();
        const auto roots =
            localiser->locate(frames, seen, policy.tracking(t) ? &policy.root() : nullptr);
        localiser_ms +=
            std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0)
                .count();
        ++localiser_runs;
        last_localised = t;
        // Nobody in view: no crop to cut, and a full-frame guess would only feed a ghost
        // skeleton back into the crops. The frame gets no skeleton; the track, if any, ends.
        nobody = roots.empty();
        localiser_nobody += nobody ? 1 : 0;
        localiser_locks += policy.applyLocaliser(nobody ? nullptr : &roots[0].position, t,
                                                 localiser->options().merge_distance);
      }
      for (size_t c = 0; c < rig.cameras.size(); ++c) {
        if (nobody) views[c].image = nullptr;  // no view: nothing to fuse or triangulate
        if (frame_images[c].empty() || nobody) continue;
        if (args.crop == "gt")
          views[c].crop = tp::Crop::fromRoot(cameras[c], truth->joints_3d[0], image_size);
        else if (args.crop == "full")
          views[c].crop = tp::Crop::fullFrame(cameras[c].width(), cameras[c].height(), image_size);
        else
          views[c].crop = policy.choose(cameras[c], image_size, t);
      }
      const tp::FrameOutput result = pipeline.process(views);
      fusion_ms += result.fusion_ms;
      triangulation_ms += result.triangulation_ms;
      left_right_exchanges += result.skeleton.left_right_exchanges;
      bone_corrections += result.skeleton.bone_corrections;
      implausible_bones += result.skeleton.implausible_bones;
      const tp::FilteredSkeleton filtered = filter.update(t / args.rate, result.skeleton);
      // Feedback as in the live graph: the published (filtered) root, and only a triangulated
      // one (the pair nodelet ignores a root with no views).
      if (filtered.skeleton.valid && result.skeleton.valid)
        policy.setRoot(filtered.skeleton.root, static_cast<double>(f));

      tp::FrameRecord record = tp::skeletonRecord(id, filtered);
      for (size_t c = 0; c < rig.cameras.size(); ++c) {
        const tp::ViewOutput& view = result.views[c];
        if (view.joints.empty()) continue;
        record.views[rig.cameras[c].name] = tp::viewRecord(view.joints, view.crop.box());
      }
      if (!args.unfiltered_out.empty()) {
        tp::FrameRecord raw = tp::skeletonRecord(id, tp::unfiltered(result.skeleton));
        raw.views = record.views;
        unfiltered.frames.push_back(std::move(raw));
      }
      out.frames.push_back(std::move(record));

      const double elapsed =
          std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
      std::fprintf(stderr, "\roffline_pipeline: frame %zu/%zu  %.2f frames/s", f + 1, ids.size(),
                   (f + 1) / std::max(elapsed, 1e-9));
    }
    std::fprintf(stderr, "\n");
    tp::writePoseFile(out, args.out);
    if (!args.unfiltered_out.empty()) tp::writePoseFile(unfiltered, args.unfiltered_out);

    const double elapsed =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    nlohmann::json line;
    if (!args.gt.empty())
      line = nlohmann::json::parse(tp::toJsonLine(tp::evaluate(out, gt, args.jdr_radius)));
    line["processed_frames"] = ids.size();
    line["missing_images"] = missing_images;
    line["unreadable_images"] = unreadable_images;
    line["crop"] = args.crop;
    line["frames_without_gt"] = frames_without_gt;
    line["localiser_runs"] = localiser_runs;
    line["localiser_locks"] = localiser_locks;
    line["localiser_nobody"] = localiser_nobody;
    line["localiser_ms_per_view"] =
        localiser_runs > 0 ? localiser_ms / (localiser_runs * double(rig.cameras.size())) : 0.0;
    line["fusion_ms_mean"] = fusion_ms / ids.size();
    line["triangulation_ms_mean"] = triangulation_ms / ids.size();
    line["frames_per_s"] = ids.size() / std::max(elapsed, 1e-9);
    line["filter"] = args.filter.enabled;
    line["filter_rejections"] = filter.rejections();
    line["left_right_exchanges"] = left_right_exchanges;
    line["bone_corrections"] = bone_corrections;
    line["implausible_bones"] = implausible_bones;
    std::cout << line.dump() << std::endl;
  } catch (const tp::RigError& e) {
    std::cerr << "offline_pipeline: rig error: " << e.what() << "\n";
    return 1;
  } catch (const std::exception& e) {
    std::cerr << "offline_pipeline: error: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
