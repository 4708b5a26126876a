// Person localiser: finds the person's root (pelvis centre) without a ROI or a previous skeleton.
// Per view a small network (scripts/train_localiser.py, transfusion_pose/localiser.py) gives a
// root heatmap of the full frame; its peaks are triangulated across views into 3D roots, from
// which the crop policy cuts the reference box. Several roots can come back (several people);
// today's pipeline fuses the best one.
#pragma once

#include <Eigen/Core>
#include <memory>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "transfusion_pose/camera_model.h"

namespace transfusion_pose {

// A heatmap peak in original-image pixels (distorted), score = the peak's probability.
struct LocaliserPeak {
  double x = 0, y = 0, score = 0;
};

struct LocalisedRoot {
  Eigen::Vector3d position = Eigen::Vector3d::Zero();  // world, metres
  double score = 0;                                    // sum of the supporting peaks' scores
  int views = 0;                                       // views whose peak supports it
};

// The network shares the process's torch thread pool with the pose network (Network::Options).
struct PersonLocaliserOptions {
  double peak_threshold = 0.3;    // peaks below this probability are ignored
  int max_peaks = 3;              // per view
  double max_ray_distance = 0.3;  // m: two views' rays must pass this close to make a root
  double support_radius = 0.06;   // a view supports a root whose projection lies this close to one
                                  // of its peaks, as a fraction of the frame's longer side
  double merge_distance = 0.5;    // m: roots closer than this are one person
  // s: while tracking, the localiser still runs this often, so a lost person ends the track and
  // a jump to another place re-seeds it (0.5 s measured on the walking sequence; 0: never).
  double confirm_period = 0.5;
};

// Peaks of a probability heatmap [h x w] row-major (3x3 local maxima above threshold, best
// first, quadratic sub-cell refinement), mapped to original pixels: cell (i, j) is input pixel
// (stride*j + (stride-1)/2, stride*i + (stride-1)/2), input = original * scale.
std::vector<LocaliserPeak> decodeLocaliserPeaks(const float* heatmap, int h, int w, int stride,
                                                double scale, double threshold, int max_peaks);

// 3D roots from the peaks of several views (cameras[v] <-> peaks[v]), best first: every pair of
// peaks of two views whose rays pass within max_ray_distance (in front of both cameras) is a
// candidate, scored by the views that support it; candidates within merge_distance are merged.
// With `track` (the root being followed) and no candidate, one view with a peak whose ray passes
// within merge_distance of the track confirms it (it comes back as the one root): a pair's two
// views triangulate no root far more often than both miss the person, and one such miss would
// end a live track.
std::vector<LocalisedRoot> localiseRoots(const std::vector<const CameraModel*>& cameras,
                                         const std::vector<std::vector<LocaliserPeak>>& peaks,
                                         const PersonLocaliserOptions& options,
                                         const Eigen::Vector3d* track = nullptr);

class PersonLocaliser {
 public:
  // Throws std::runtime_error naming the file: missing, not a localiser export, bad metadata.
  explicit PersonLocaliser(const std::string& model_path);
  PersonLocaliser(const std::string& model_path, const PersonLocaliserOptions& options);
  ~PersonLocaliser();
  PersonLocaliser(const PersonLocaliser&) = delete;
  PersonLocaliser& operator=(const PersonLocaliser&) = delete;

  // Peaks of one BGR CV_8UC3 full frame (throws std::invalid_argument on another type).
  std::vector<LocaliserPeak> peaks(const cv::Mat& frame);
  // Peaks of every view, then localiseRoots (with the track being confirmed, if any).
  std::vector<LocalisedRoot> locate(const std::vector<cv::Mat>& frames,
                                    const std::vector<const CameraModel*>& cameras,
                                    const Eigen::Vector3d* track = nullptr);

  const PersonLocaliserOptions& options() const;
  int inputSize() const;
  double lastMs() const;  // wall time of the last peaks() call

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace transfusion_pose
