// Person localiser (see person_localiser.h). Preprocessing and decoding follow
// transfusion_pose/localiser.py (letterbox, normalise, decode_peaks); test_localiser.py and
// test_person_localiser.cpp pin both.
#include "transfusion_pose/person_localiser.h"

#include <torch/script.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>
#include <stdexcept>

namespace transfusion_pose {

std::vector<LocaliserPeak> decodeLocaliserPeaks(const float* hm, int h, int w, int stride,
                                                double scale, double threshold, int max_peaks) {
  struct Cell {
    int x, y;
    float v;
  };
  std::vector<Cell> maxima;
  auto at = [&](int x, int y) { return hm[static_cast<size_t>(y) * w + x]; };
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      const float v = at(x, y);
      if (!(v > threshold)) continue;
      bool is_max = true;
      for (int dy = -1; dy <= 1 && is_max; ++dy)
        for (int dx = -1; dx <= 1; ++dx) {
          const int xx = x + dx, yy = y + dy;
          if ((dx || dy) && xx >= 0 && yy >= 0 && xx < w && yy < h && at(xx, yy) > v) {
            is_max = false;
            break;
          }
        }
      if (is_max) maxima.push_back({x, y, v});
    }
  }
  std::stable_sort(maxima.begin(), maxima.end(),
                   [](const Cell& a, const Cell& b) { return a.v > b.v; });
  if (static_cast<int>(maxima.size()) > max_peaks) maxima.resize(std::max(0, max_peaks));
  std::vector<LocaliserPeak> out;
  const double half = (stride - 1) / 2.0;
  for (const Cell& c : maxima) {
    // Quadratic fit through the peak and its neighbours, clamped to half a cell.
    auto offset = [](double left, double mid, double right) {
      const double den = left - 2 * mid + right;
      return den < 0 ? std::clamp(0.5 * (left - right) / den, -0.5, 0.5) : 0.0;
    };
    const double dx =
        (c.x > 0 && c.x < w - 1) ? offset(at(c.x - 1, c.y), c.v, at(c.x + 1, c.y)) : 0;
    const double dy =
        (c.y > 0 && c.y < h - 1) ? offset(at(c.x, c.y - 1), c.v, at(c.x, c.y + 1)) : 0;
    out.push_back({((c.x + dx) * stride + half) / scale, ((c.y + dy) * stride + half) / scale,
                   static_cast<double>(c.v)});
  }
  return out;
}

namespace {

// Closest points of two rays C1 + s d1, C2 + t d2 (unit d): the midpoint, the gap and s, t.
bool closestPoint(const Eigen::Vector3d& c1, const Eigen::Vector3d& d1, const Eigen::Vector3d& c2,
                  const Eigen::Vector3d& d2, Eigen::Vector3d* mid, double* gap) {
  const Eigen::Vector3d w0 = c1 - c2;
  const double b = d1.dot(d2), d = d1.dot(w0), e = d2.dot(w0);
  const double den = 1.0 - b * b;
  if (den < 1e-9) return false;  // parallel rays
  const double s = (b * e - d) / den, t = (e - b * d) / den;
  if (s < 0.1 || t < 0.1) return false;  // behind (or at) a camera
  const Eigen::Vector3d p1 = c1 + s * d1, p2 = c2 + t * d2;
  *mid = 0.5 * (p1 + p2);
  *gap = (p1 - p2).norm();
  return true;
}

// Least-squares point nearest to a set of rays.
Eigen::Vector3d nearestToRays(const std::vector<Eigen::Vector3d>& centres,
                              const std::vector<Eigen::Vector3d>& dirs) {
  Eigen::Matrix3d A = Eigen::Matrix3d::Zero();
  Eigen::Vector3d b = Eigen::Vector3d::Zero();
  for (size_t i = 0; i < centres.size(); ++i) {
    const Eigen::Matrix3d P = Eigen::Matrix3d::Identity() - dirs[i] * dirs[i].transpose();
    A += P;
    b += P * centres[i];
  }
  return A.ldlt().solve(b);
}

}  // namespace

std::vector<LocalisedRoot> localiseRoots(const std::vector<const CameraModel*>& cameras,
                                         const std::vector<std::vector<LocaliserPeak>>& peaks,
                                         const PersonLocaliserOptions& options,
                                         const Eigen::Vector3d* track) {
  if (cameras.size() != peaks.size())
    throw std::invalid_argument("localiseRoots: one peak list per camera expected");
  const size_t n = cameras.size();
  std::vector<std::vector<Eigen::Vector3d>> rays(n);
  for (size_t v = 0; v < n; ++v)
    for (const LocaliserPeak& p : peaks[v])
      rays[v].push_back(cameras[v]->pixelToRay(Eigen::Vector2d(p.x, p.y)));

  std::vector<LocalisedRoot> candidates;
  for (size_t i = 0; i < n; ++i) {
    for (size_t j = i + 1; j < n; ++j) {
      for (size_t a = 0; a < rays[i].size(); ++a) {
        for (size_t b = 0; b < rays[j].size(); ++b) {
          Eigen::Vector3d X;
          double gap = 0;
          if (!closestPoint(cameras[i]->centre(), rays[i][a], cameras[j]->centre(), rays[j][b], &X,
                            &gap) ||
              gap > options.max_ray_distance)
            continue;
          // Support: the best peak of every view near the projection of X.
          std::vector<Eigen::Vector3d> centres, dirs;
          LocalisedRoot root;
          for (size_t v = 0; v < n; ++v) {
            const Eigen::Vector2d uv = cameras[v]->project(X);
            if (!uv.allFinite()) continue;
            const double radius =
                options.support_radius * std::max(cameras[v]->width(), cameras[v]->height());
            int best = v == i ? static_cast<int>(a) : v == j ? static_cast<int>(b) : -1;
            double best_d = radius;
            for (size_t k = 0; best_d > 0 && v != i && v != j && k < peaks[v].size(); ++k) {
              const double dist = std::hypot(peaks[v][k].x - uv.x(), peaks[v][k].y - uv.y());
              if (dist <= best_d) {
                best = static_cast<int>(k);
                best_d = dist;
              }
            }
            if (best < 0) continue;
            root.score += peaks[v][best].score;
            ++root.views;
            centres.push_back(cameras[v]->centre());
            dirs.push_back(rays[v][best]);
          }
          root.position = root.views > 2 ? nearestToRays(centres, dirs) : X;
          if (root.position.allFinite()) candidates.push_back(root);
        }
      }
    }
  }
  std::stable_sort(candidates.begin(), candidates.end(),
                   [](const LocalisedRoot& a, const LocalisedRoot& b) {
                     return a.views != b.views ? a.views > b.views : a.score > b.score;
                   });
  std::vector<LocalisedRoot> roots;
  for (const LocalisedRoot& c : candidates) {
    bool merged = false;
    for (const LocalisedRoot& r : roots)
      merged |= (r.position - c.position).norm() < options.merge_distance;
    if (!merged) roots.push_back(c);
  }
  if (roots.empty() && track != nullptr && track->allFinite()) {
    // The track's own rule: a peak whose ray passes within merge_distance of it is the same
    // person (the track lags a moving person, so the image-space support radius is too tight).
    LocalisedRoot confirmed;
    confirmed.position = *track;
    for (size_t v = 0; v < n; ++v) {
      const Eigen::Vector3d to_root = *track - cameras[v]->centre();
      double best = 0;
      for (size_t k = 0; k < peaks[v].size(); ++k) {
        const double along = to_root.dot(rays[v][k]);
        if (along > 0 && (to_root - along * rays[v][k]).norm() <= options.merge_distance)
          best = std::max(best, peaks[v][k].score);
      }
      if (best > 0) {
        confirmed.score += best;
        ++confirmed.views;
      }
    }
    if (confirmed.views > 0) roots.push_back(confirmed);
  }
  return roots;
}

struct PersonLocaliser::Impl {
  std::string path;
  PersonLocaliserOptions options;
  torch::jit::Module module;
  int input_size = 0, stride = 0;
  std::array<std::array<float, 256>, 3> lut{};
  at::Tensor input;
  cv::Mat canvas;
  double last_ms = 0;
};

PersonLocaliser::PersonLocaliser(const std::string& model_path)
    : PersonLocaliser(model_path, PersonLocaliserOptions()) {}

PersonLocaliser::PersonLocaliser(const std::string& model_path,
                                 const PersonLocaliserOptions& options)
    : impl_(std::make_unique<Impl>()) {
  Impl& d = *impl_;
  d.path = model_path;
  d.options = options;
  if (!(options.peak_threshold > 0 && options.peak_threshold < 1))
    throw std::runtime_error(model_path + ": localiser peak_threshold must lie in (0, 1)");
  if (!std::ifstream(model_path, std::ios::binary).good())
    throw std::runtime_error(model_path + ": localiser model does not exist or is not readable");
  torch::jit::ExtraFilesMap extra{{"metadata.json", ""}};
  try {
    d.module = torch::jit::load(model_path, torch::kCPU, extra);
  } catch (const std::exception& e) {
    throw std::runtime_error(model_path + ": not a loadable TorchScript archive");
  }
  nlohmann::json meta;
  try {
    meta = nlohmann::json::parse(extra["metadata.json"]);
  } catch (const std::exception&) {
    throw std::runtime_error(model_path + ": localiser archive has no valid metadata.json");
  }
  if (meta.value("kind", std::string()) != "person_localiser" ||
      meta.value("format_version", 0) != 1)
    throw std::runtime_error(model_path + ": not a person localiser export (metadata kind/format)");
  d.input_size = meta.value("input_size", 0);
  d.stride = meta.value("stride", 0);
  if (d.input_size < 16 || d.input_size > 2048 || d.stride < 1 || d.input_size % d.stride)
    throw std::runtime_error(model_path + ": localiser metadata input_size/stride out of range");
  const auto mean = meta.value("mean", std::vector<float>{});
  const auto stdev = meta.value("std", std::vector<float>{});
  if (mean.size() != 3 || stdev.size() != 3)
    throw std::runtime_error(model_path + ": localiser metadata mean/std must have 3 values");
  for (int c = 0; c < 3; ++c)
    for (int p = 0; p < 256; ++p)
      d.lut[c][p] = (static_cast<float>(p) / 255.0f - mean[c]) / stdev[c];
  d.module.eval();
  d.module = torch::jit::optimize_for_inference(d.module);
  d.input = torch::zeros({1, 3, d.input_size, d.input_size}, torch::kFloat32);
  d.canvas = cv::Mat::zeros(d.input_size, d.input_size, CV_8UC3);
  c10::InferenceMode guard;
  // Three runs: TorchScript's profiling executor optimises the graph after its first runs, which
  // are several times slower; in the live graph they would drop the first frames.
  at::Tensor out;
  for (int i = 0; i < 3; ++i) out = d.module.forward({d.input}).toTensor();
  const int hm = d.input_size / d.stride;
  if (out.dim() != 4 || out.size(0) != 1 || out.size(1) != 1 || out.size(2) != hm ||
      out.size(3) != hm)
    throw std::runtime_error(model_path + ": localiser output shape does not match its metadata");
}

PersonLocaliser::~PersonLocaliser() = default;

const PersonLocaliserOptions& PersonLocaliser::options() const { return impl_->options; }
int PersonLocaliser::inputSize() const { return impl_->input_size; }
double PersonLocaliser::lastMs() const { return impl_->last_ms; }

std::vector<LocaliserPeak> PersonLocaliser::peaks(const cv::Mat& frame) {
  Impl& d = *impl_;
  if (frame.type() != CV_8UC3 || frame.empty())
    throw std::invalid_argument("PersonLocaliser::peaks: expected a non-empty BGR CV_8UC3 frame");
  const auto t0 = std::chrono::steady_clock::now();
  const int s = d.input_size;
  const double scale = static_cast<double>(s) / std::max(frame.cols, frame.rows);
  // std::nearbyint rounds half to even, as Python's round() in localiser.letterbox.
  const int nw = std::max(1, static_cast<int>(std::nearbyint(frame.cols * scale)));
  const int nh = std::max(1, static_cast<int>(std::nearbyint(frame.rows * scale)));
  d.canvas.setTo(cv::Scalar::all(0));
  cv::Mat roi = d.canvas(cv::Rect(0, 0, std::min(nw, s), std::min(nh, s)));
  cv::resize(frame, roi, roi.size(), 0, 0, cv::INTER_AREA);
  float* dst = d.input.data_ptr<float>();
  const size_t plane = static_cast<size_t>(s) * s;
  for (int y = 0; y < s; ++y) {
    const uint8_t* px = d.canvas.ptr<uint8_t>(y);
    for (int x = 0; x < s; ++x, px += 3)
      for (int c = 0; c < 3; ++c) dst[c * plane + static_cast<size_t>(y) * s + x] = d.lut[c][px[c]];
  }
  at::Tensor out;
  {
    c10::InferenceMode guard;
    out = d.module.forward({d.input}).toTensor().contiguous();
  }
  const int hm = s / d.stride;
  auto result = decodeLocaliserPeaks(out.data_ptr<float>(), hm, hm, d.stride, scale,
                                     d.options.peak_threshold, d.options.max_peaks);
  d.last_ms =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  return result;
}

std::vector<LocalisedRoot> PersonLocaliser::locate(const std::vector<cv::Mat>& frames,
                                                   const std::vector<const CameraModel*>& cameras,
                                                   const Eigen::Vector3d* track) {
  if (frames.size() != cameras.size())
    throw std::invalid_argument("PersonLocaliser::locate: one frame per camera expected");
  std::vector<std::vector<LocaliserPeak>> all;
  all.reserve(frames.size());
  for (const cv::Mat& f : frames) all.push_back(peaks(f));
  return localiseRoots(cameras, all, impl_->options, track);
}

}  // namespace transfusion_pose
