#include "transfusion_pose/pipeline.h"

#include <chrono>
#include <cmath>
#include <stdexcept>
#include <string>

#include "transfusion_pose/flip_test.h"
#include "transfusion_pose/gpe.h"
#include "transfusion_pose/network.h"
#include "transfusion_pose/skeleton.h"

namespace transfusion_pose {

namespace {

using Clock = std::chrono::steady_clock;

double msSince(Clock::time_point start) {
  return std::chrono::duration<double, std::milli>(Clock::now() - start).count();
}

void checkView(const ViewInput& view, int image_size, const char* which) {
  if (view.camera == nullptr)
    throw std::invalid_argument(std::string("PairFusion: view ") + which + " has no camera");
  const std::string& name = view.camera->name();
  if (view.image == nullptr || view.image->empty())
    throw std::invalid_argument("PairFusion: camera " + name + ": empty image");
  if (view.image->type() != CV_8UC3)
    throw std::invalid_argument("PairFusion: camera " + name + ": image must be BGR CV_8UC3");
  if (view.image->cols != view.camera->width() || view.image->rows != view.camera->height())
    throw std::invalid_argument(
        "PairFusion: camera " + name + ": image is " + std::to_string(view.image->cols) + "x" +
        std::to_string(view.image->rows) + " but the camera model is " +
        std::to_string(view.camera->width()) + "x" + std::to_string(view.camera->height()));
  if (view.crop.size() != image_size)
    throw std::invalid_argument("PairFusion: camera " + name + ": crop size " +
                                std::to_string(view.crop.size()) + " != network image size " +
                                std::to_string(image_size));
}

}  // namespace

PairFusion::PairFusion(std::shared_ptr<Network> network, const PairFusionOptions& options)
    : network_(std::move(network)) {
  if (!network_) throw std::invalid_argument("PairFusion: network is null");
  setOptions(options);
  // The model is fixed for this object: its GPE frame and whether it can be flip-tested are
  // known once, not parsed from the metadata on every pair.
  pair_frame_ = parseGpeFrame(network_->metadata().gpe_frame) == GpeFrame::kPair;
  flip_refusal_ = flipTestRefusal(network_->metadata());
  if (flip_refusal_.empty()) mirror_.assign(unionMirror().begin(), unionMirror().end());
}

void PairFusion::setOptions(const PairFusionOptions& options) {
  if (!(options.subpixel_blur >= 0) || !std::isfinite(options.subpixel_blur))
    throw std::invalid_argument("PairFusion: subpixel_blur must be >= 0 heatmap cells, got " +
                                std::to_string(options.subpixel_blur));
  options_ = options;
}

const NetworkMetadata& PairFusion::metadata() const { return network_->metadata(); }
int PairFusion::imageSize() const { return network_->metadata().image_size; }

std::array<ViewOutput, 2> PairFusion::run(const ViewInput& a, const ViewInput& b) {
  const NetworkMetadata& meta = network_->metadata();
  checkView(a, meta.image_size, "a");
  checkView(b, meta.image_size, "b");
  const auto start = Clock::now();
  const std::array<const ViewInput*, 2> views = {&a, &b};

  auto t = Clock::now();
  for (int v = 0; v < 2; ++v) views[v]->crop.warp(*views[v]->image, crops_[v]);
  times_.crop_ms = msSince(t);

  // Both views' rays share one frame: the world (official) or the pair's canonical frame.
  t = Clock::now();
  Eigen::Matrix3d world_to_frame = Eigen::Matrix3d::Identity();
  if (pair_frame_) world_to_frame = pairFrame(*a.camera, *b.camera);
  for (int v = 0; v < 2; ++v)
    cropRays(*views[v]->camera, views[v]->crop, meta.token_stride, world_to_frame, rays_[v]);
  times_.rays_ms = msSince(t);

  network_->run(crops_, rays_, heatmaps_);
  times_.normalise_ms = network_->lastStageTimes().normalise_ms;
  times_.inference_ms = network_->lastStageTimes().inference_ms;
  if (options_.flip_test) runMirrored();

  t = Clock::now();
  std::array<ViewOutput, 2> out;
  const int hm = meta.heatmapSize();
  for (int v = 0; v < 2; ++v) {
    out[v].camera_name = views[v]->camera->name();
    out[v].crop = views[v]->crop;
    out[v].joints = decodeHeatmaps(heatmaps_[v].data(), meta.channels, hm, hm, views[v]->crop,
                                   meta.union_to_h36m, options_.subpixel, options_.subpixel_blur);
    if (options_.keep_heatmaps) out[v].heatmaps = heatmaps_[v];
    out[v].non_finite = countNonFinite(heatmaps_[v]);
  }
  times_.decode_ms = msSince(t);
  times_.total_ms = msSince(start);
  return out;
}

void PairFusion::runMirrored() {
  if (!flip_refusal_.empty())
    throw std::invalid_argument("PairFusion: flip_test: " + flip_refusal_);
  const NetworkMetadata& meta = network_->metadata();
  for (int v = 0; v < 2; ++v) {
    cv::flip(crops_[v], flipped_crops_[v], 1);
    if (pair_frame_)
      mirrorTokenRays(rays_[v], meta.tokensPerSide(), flipped_rays_[v]);
    else
      rays_[v].copyTo(flipped_rays_[v]);  // unused by the model
  }
  network_->run(flipped_crops_, flipped_rays_, flipped_heatmaps_);
  times_.normalise_ms += network_->lastStageTimes().normalise_ms;
  times_.inference_ms += network_->lastStageTimes().inference_ms;
  const int hm = meta.heatmapSize();
  for (int v = 0; v < 2; ++v) {
    unflipHeatmaps(flipped_heatmaps_[v], meta.channels, hm, meta.heatmap_stride, mirror_,
                   unflipped_[v]);
    std::vector<float>& plain = heatmaps_[v];
    for (size_t i = 0; i < plain.size(); ++i) plain[i] = 0.5f * (plain[i] + unflipped_[v][i]);
  }
}

size_t countNonFinite(const std::vector<float>& values) {
  size_t n = 0;
  for (float v : values) n += std::isfinite(v) ? 0 : 1;
  return n;
}

std::vector<std::pair<int, int>> pairIndices(const Rig& rig) {
  std::vector<std::pair<int, int>> out;
  for (const auto& pair : rig.pairs) {
    const int a = rig.index(pair.first), b = rig.index(pair.second);
    if (a < 0 || b < 0)
      throw RigError("rig: pair [" + pair.first + ", " + pair.second + "] names an unknown camera");
    out.emplace_back(a, b);
  }
  return out;
}

Pipeline::Pipeline(std::shared_ptr<Network> network, std::vector<std::pair<int, int>> pairs,
                   const PipelineOptions& options)
    : fusion_(std::move(network), options.fusion), pairs_(std::move(pairs)), options_(options) {
  for (const auto& pair : pairs_)
    if (pair.first < 0 || pair.second < 0 || pair.first == pair.second)
      throw std::invalid_argument("Pipeline: pairs: bad pair (" + std::to_string(pair.first) +
                                  ", " + std::to_string(pair.second) + ")");
}

FrameOutput Pipeline::process(const std::vector<ViewInput>& views) {
  FrameOutput out;
  out.views.resize(views.size());
  for (size_t i = 0; i < views.size(); ++i)
    if (views[i].camera != nullptr) out.views[i].camera_name = views[i].camera->name();
  std::vector<bool> done(views.size(), false);
  auto t = Clock::now();
  for (const auto& pair : pairs_) {
    const size_t a = pair.first, b = pair.second;
    if (a >= views.size() || b >= views.size())
      throw std::invalid_argument("Pipeline: pair (" + std::to_string(a) + ", " +
                                  std::to_string(b) + ") but only " + std::to_string(views.size()) +
                                  " views");
    if (views[a].image == nullptr || views[b].image == nullptr) continue;
    if (done[a] && done[b]) continue;
    std::array<ViewOutput, 2> result = fusion_.run(views[a], views[b]);
    if (!done[a]) out.views[a] = std::move(result[0]);
    if (!done[b]) out.views[b] = std::move(result[1]);
    done[a] = done[b] = true;
  }
  out.fusion_ms = msSince(t);

  t = Clock::now();
  std::vector<View2D> observed;
  for (size_t i = 0; i < views.size(); ++i)
    if (done[i])
      observed.push_back(View2D{views[i].camera, out.views[i].joints, out.views[i].crop.side()});
  out.skeleton = triangulateViews(observed, options_.triangulation);
  out.triangulation_ms = msSince(t);
  return out;
}

}  // namespace transfusion_pose
