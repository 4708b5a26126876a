// The live pipeline without ROS: for one synchronised set of views, each rig pair goes through
// PairFusion (crop -> GPE rays -> cross-view network -> heatmap decoding), then all views' 2D
// joints are triangulated. The nodelets and offline_pipeline are thin adapters over these two
// steps, so the offline and the live graph run the same code.
#pragma once

#include <array>
#include <memory>
#include <opencv2/core.hpp>
#include <string>
#include <utility>
#include <vector>

#include "transfusion_pose/camera_model.h"
#include "transfusion_pose/crop.h"
#include "transfusion_pose/heatmap_decoding.h"
#include "transfusion_pose/rig.h"
#include "transfusion_pose/triangulation.h"

namespace transfusion_pose {

class Network;
struct NetworkMetadata;

// One camera of a synchronised set. The pointers must outlive the call they are passed to.
struct ViewInput {
  const cv::Mat* image = nullptr;       // BGR CV_8UC3, camera->width() x camera->height()
  const CameraModel* camera = nullptr;  // intrinsics + world_T_cam at the image stamp
  Crop crop;                            // the square the network sees (see CropPolicy)
};

struct ViewOutput {
  std::string camera_name;
  Crop crop;
  std::vector<Joint2D> joints;  // kNumJoints, original (distorted) image pixels
  std::vector<float> heatmaps;  // channels x hm x hm, only with PairFusionOptions::keep_heatmaps
  size_t non_finite = 0;        // NaN/inf heatmap values (a broken model or input): joints invalid
};

// Number of NaN/inf values (they would decode to no joint at all, silently).
size_t countNonFinite(const std::vector<float>& values);

struct PairFusionOptions {
  bool subpixel = true;  // Gaussian peak refinement (false: the official cell argmax)
  // sigma (heatmap cells) of the smoothing the refinement reads the peak through; 0: the raw map.
  // 1 was chosen on the selection split (MODEL_CARD.md, session 24): 41.8 -> 40.9 mm mean.
  double subpixel_blur = 1.0;
  bool keep_heatmaps = false;  // copy the heatmaps into ViewOutput (debug images)
  // Also run the pair mirrored and average the heatmaps (flip_test.h): lower 2D error, twice the
  // network time. Pair-frame models only (run() throws for a world-frame one).
  bool flip_test = false;
};

// One pair's step. Holds the crop, ray and heatmap buffers between calls; not thread-safe (the
// network is not either), so the pair nodelet runs it in its single worker thread.
class PairFusion {
 public:
  // Throws std::invalid_argument for a null network.
  explicit PairFusion(std::shared_ptr<Network> network, const PairFusionOptions& options = {});

  // Throws std::invalid_argument naming the camera for a null/empty/non-BGR image, an image whose
  // size differs from the camera's, or a crop whose size is not the network's image size.
  std::array<ViewOutput, 2> run(const ViewInput& a, const ViewInput& b);

  const NetworkMetadata& metadata() const;
  int imageSize() const;
  const PairFusionOptions& options() const { return options_; }
  // Throws std::invalid_argument on a negative or non-finite subpixel_blur.
  void setOptions(const PairFusionOptions& options);

  struct StageTimes {
    double crop_ms = 0, rays_ms = 0, normalise_ms = 0, inference_ms = 0, decode_ms = 0,
           total_ms = 0;
  };
  const StageTimes& lastStageTimes() const { return times_; }

 private:
  std::shared_ptr<Network> network_;
  PairFusionOptions options_;
  void runMirrored();  // the flip test's second pass, averaged into heatmaps_

  std::array<cv::Mat, 2> crops_, rays_;
  std::array<std::vector<float>, 2> heatmaps_;
  std::array<cv::Mat, 2> flipped_crops_, flipped_rays_;  // flip test buffers
  std::array<std::vector<float>, 2> flipped_heatmaps_, unflipped_;
  bool pair_frame_ = false;   // the model's GPE is in the pair frame (its metadata, read once)
  std::string flip_refusal_;  // flipTestRefusal() of the network, "" when it can be flip-tested
  std::vector<int> mirror_;   // unionMirror(), when it can
  StageTimes times_;
};

struct PipelineOptions {
  PairFusionOptions fusion;
  TriangulationOptions triangulation;
};

struct FrameOutput {
  // One entry per camera of the rig, in rig order; cameras without a result (missing input, or in
  // no pair) have empty joints.
  std::vector<ViewOutput> views;
  Skeleton3DEstimate skeleton;
  double fusion_ms = 0, triangulation_ms = 0;
};

// Index pairs of a rig's `pairs` (throws RigError for an unknown camera).
std::vector<std::pair<int, int>> pairIndices(const Rig& rig);

class Pipeline {
 public:
  // pairs: indices into the views passed to process(). A camera in several pairs keeps the output
  // of the first pair that contains it (the official model fuses each view with one partner).
  Pipeline(std::shared_ptr<Network> network, std::vector<std::pair<int, int>> pairs,
           const PipelineOptions& options = {});

  // views: one per camera (rig order). A view with a null image is missing: its pair is skipped
  // and the skeleton is triangulated from the rest. Throws std::invalid_argument on bad input.
  FrameOutput process(const std::vector<ViewInput>& views);

  PairFusion& pairFusion() { return fusion_; }
  const std::vector<std::pair<int, int>>& pairs() const { return pairs_; }

 private:
  PairFusion fusion_;
  std::vector<std::pair<int, int>> pairs_;
  PipelineOptions options_;
};

}  // namespace transfusion_pose
