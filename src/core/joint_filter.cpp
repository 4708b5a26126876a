#include "transfusion_pose/joint_filter.h"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "transfusion_pose/skeleton.h"

namespace transfusion_pose {

namespace {
constexpr int kRoot = 0;  // skeleton.h: the pelvis comes first
}  // namespace

std::vector<JointFilterParameter> jointFilterParameters(JointFilterOptions& o) {
  return {{"measurement_noise", &o.measurement_noise},
          {"reprojection_scale", &o.reprojection_scale},
          {"process_noise", &o.process_noise},
          {"initial_velocity", &o.initial_velocity},
          {"gate", &o.gate},
          {"max_rejections", nullptr, &o.max_rejections},
          {"max_prediction", &o.max_prediction},
          {"prediction_time_constant", &o.prediction_time_constant},
          {"max_time_jump", &o.max_time_jump},
          {"bone_stiffness", &o.bone_stiffness},
          {"bone_window", nullptr, &o.bone_window},
          {"bone_min_samples", nullptr, &o.bone_min_samples}};
}

std::string jointFilterOptionsProblem(const JointFilterOptions& o) {
  auto text = [](double v) { return std::to_string(v); };
  // !(x > 0) also catches NaN.
  const std::vector<std::pair<const char*, double>> positive = {
      {"measurement_noise", o.measurement_noise},
      {"reprojection_scale", o.reprojection_scale},
      {"process_noise", o.process_noise},
      {"initial_velocity", o.initial_velocity},
      {"gate", o.gate},
      {"max_time_jump", o.max_time_jump}};
  for (const auto& p : positive)
    if (!(p.second > 0) || !std::isfinite(p.second))
      return std::string(p.first) + ": must be a finite number > 0, got " + text(p.second);
  if (!(o.max_prediction >= 0) || !std::isfinite(o.max_prediction))
    return "max_prediction: must be >= 0, got " + text(o.max_prediction);
  if (!(o.prediction_time_constant >= 0) || !std::isfinite(o.prediction_time_constant))
    return "prediction_time_constant: must be >= 0, got " + text(o.prediction_time_constant);
  if (!(o.bone_stiffness >= 0 && o.bone_stiffness <= 1))
    return "bone_stiffness: must be in [0, 1], got " + text(o.bone_stiffness);
  if (o.max_rejections < 1)
    return "max_rejections: must be >= 1, got " + std::to_string(o.max_rejections);
  if (o.bone_window < 1) return "bone_window: must be >= 1, got " + std::to_string(o.bone_window);
  if (o.bone_min_samples < 1 || o.bone_min_samples > o.bone_window)
    return "bone_min_samples: must be in [1, bone_window], got " +
           std::to_string(o.bone_min_samples);
  return "";
}

JointFilter::JointFilter(const JointFilterOptions& options) : options_(options) {
  const std::string problem = jointFilterOptionsProblem(options_);
  if (!problem.empty()) throw std::invalid_argument("joint filter: " + problem);
  reset();
  resets_ = 0;
}

void JointFilter::reset() {
  tracks_.assign(kNumJoints, Track());
  bone_samples_.assign(limbs().size(), {});
  bone_lengths_.assign(limbs().size(), 0.0);
  has_stamp_ = false;
  ++resets_;
}

double JointFilter::boneLength(size_t limb) const {
  return limb < bone_lengths_.size() ? bone_lengths_[limb] : 0.0;
}

double JointFilter::measurementVariance(const TriangulatedJoint& joint) const {
  const double views = std::max(2, joint.num_views);
  const double sigma =
      options_.measurement_noise * std::sqrt(2.0 / views) *
      (1.0 + std::max(0.0, joint.reprojection_error) / options_.reprojection_scale);
  return sigma * sigma;
}

void JointFilter::initialise(Track& track, const Eigen::Vector3d& z, double variance,
                             double stamp) const {
  track.active = true;
  track.position = z;
  track.velocity.setZero();
  track.covariance << variance, 0, 0, options_.initial_velocity * options_.initial_velocity;
  track.last_measured = stamp;
  track.rejected_in_a_row = 0;
}

namespace {

Skeleton3DEstimate withRoot(Skeleton3DEstimate skeleton) {
  const int root = jointIndex("root"), rhip = jointIndex("rhip"), lhip = jointIndex("lhip");
  const auto& j = skeleton.joints;
  skeleton.valid = true;
  if (j[root].valid)
    skeleton.root = j[root].position;
  else if (j[rhip].valid && j[lhip].valid)
    skeleton.root = 0.5 * (j[rhip].position + j[lhip].position);
  else
    skeleton.valid = false;
  return skeleton;
}

double median(const std::deque<double>& values) {
  std::vector<double> v(values.begin(), values.end());
  const auto mid = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  return *mid;
}

}  // namespace

FilteredSkeleton unfiltered(const Skeleton3DEstimate& measured) {
  if (static_cast<int>(measured.joints.size()) != kNumJoints)
    throw std::invalid_argument("joint filter: expected " + std::to_string(kNumJoints) +
                                " joints, got " + std::to_string(measured.joints.size()));
  FilteredSkeleton out;
  out.skeleton = measured;
  out.status.assign(kNumJoints, JointStatus::kMissing);
  for (int j = 0; j < kNumJoints; ++j)
    if (measured.joints[j].valid) out.status[j] = JointStatus::kMeasured;
  return out;
}

FilteredSkeleton JointFilter::update(double stamp, const Skeleton3DEstimate& measured) {
  FilteredSkeleton out = unfiltered(measured);  // checks the joints; the loop below sets status
  if (!options_.enabled) return out;
  double dt = 0;
  if (has_stamp_) {
    dt = stamp - last_stamp_;
    // A stamp going back (bag loop) or a long jump forward: the tracks describe another time.
    if (!(dt > 0) || dt > options_.max_time_jump) {
      reset();
      out.reset = true;
      dt = 0;
    }
  }
  has_stamp_ = true;
  last_stamp_ = stamp;

  Eigen::Matrix2d F;
  F << 1, dt, 0, 1;
  Eigen::Matrix2d Q;  // white-acceleration model, per axis
  Q << dt * dt * dt / 3, dt * dt / 2, dt * dt / 2, dt;
  Q *= options_.process_noise;
  std::vector<Eigen::Vector3d> positions(kNumJoints, Eigen::Vector3d::Zero());
  for (int j = 0; j < kNumJoints; ++j) {
    Track& track = tracks_[j];
    const TriangulatedJoint& z = measured.joints[j];
    const Eigen::Vector3d previous_position = track.position, previous_velocity = track.velocity;
    if (track.active && dt > 0) {
      track.position += dt * track.velocity;
      track.covariance = F * track.covariance * F.transpose() + Q;
    }
    JointStatus status = JointStatus::kPredicted;
    if (z.valid) {
      const double r = measurementVariance(z);
      if (!track.active) {
        initialise(track, z.position, r, stamp);
        status = JointStatus::kMeasured;
      } else {
        const Eigen::Vector3d innovation = z.position - track.position;
        const double s = track.covariance(0, 0) + r;
        if (innovation.squaredNorm() / s > options_.gate) {
          ++rejections_;
          if (++track.rejected_in_a_row >= options_.max_rejections) {
            // The measurements agree with each other, not with the track: follow them.
            initialise(track, z.position, r, stamp);
            status = JointStatus::kMeasured;
          }
        } else {
          const Eigen::Vector2d gain = track.covariance.col(0) / s;
          track.position += gain(0) * innovation;
          track.velocity += gain(1) * innovation;
          track.covariance -= gain * track.covariance.row(0);
          track.last_measured = stamp;
          track.rejected_in_a_row = 0;
          status = JointStatus::kMeasured;
        }
      }
    }
    if (status == JointStatus::kPredicted &&
        (!track.active || stamp - track.last_measured > options_.max_prediction + 1e-9)) {
      track.active = false;  // a gap too long to bridge: start afresh at the next measurement
      status = JointStatus::kMissing;
      if (z.valid) {  // rejected, but nothing better is left
        initialise(track, z.position, measurementVariance(z), stamp);
        status = JointStatus::kMeasured;
      }
    }
    const Track& body = tracks_[kRoot];  // updated first (joint 0)
    if (status == JointStatus::kPredicted && j != kRoot && body.active &&
        options_.prediction_time_constant > 0 && dt > 0) {
      // Limbs swing back and forth about a body that moves steadily: unobserved, a joint's
      // velocity relative to the root decays (over prediction_time_constant) instead of
      // carrying the joint away at its last speed.
      const double tau = options_.prediction_time_constant, decay = std::exp(-dt / tau);
      const Eigen::Vector3d relative = previous_velocity - body.velocity;
      track.position = previous_position + dt * body.velocity + tau * (1 - decay) * relative;
      track.velocity = body.velocity + decay * relative;
    }
    out.status[j] = status;
    positions[j] = track.position;
  }

  // Bone lengths from the filtered positions of measured joints (less noisy than the raw
  // triangulations, whose noise biases lengths upwards); the median ignores swapped limbs.
  const auto& bones = limbs();
  for (size_t b = 0; b < bones.size(); ++b) {
    const int p = bones[b].first, c = bones[b].second;
    if (out.status[p] != JointStatus::kMeasured || out.status[c] != JointStatus::kMeasured)
      continue;
    auto& samples = bone_samples_[b];
    samples.push_back((positions[c] - positions[p]).norm());
    while (static_cast<int>(samples.size()) > options_.bone_window) samples.pop_front();
    if (static_cast<int>(samples.size()) >= options_.bone_min_samples)
      bone_lengths_[b] = median(samples);
  }
  constrainBones(positions, out.status);

  for (int j = 0; j < kNumJoints; ++j) {
    TriangulatedJoint& joint = out.skeleton.joints[j];
    if (out.status[j] == JointStatus::kMissing) {
      joint = TriangulatedJoint();
      continue;
    }
    if (out.status[j] == JointStatus::kPredicted && !joint.valid) joint = TriangulatedJoint();
    joint.position = positions[j];
    joint.valid = true;
  }
  out.skeleton = withRoot(std::move(out.skeleton));
  return out;
}

void JointFilter::constrainBones(std::vector<Eigen::Vector3d>& positions,
                                 const std::vector<JointStatus>& status) const {
  if (options_.bone_stiffness <= 0) return;
  const auto& bones = limbs();
  // One Gauss-Seidel pass down the tree (limbs() lists parents first): each bone's error is
  // shared equally by its two joints, a soft pull rather than a rigid skeleton.
  for (size_t b = 0; b < bones.size(); ++b) {
    const int p = bones[b].first, c = bones[b].second;
    if (bone_lengths_[b] <= 0 || status[p] == JointStatus::kMissing ||
        status[c] == JointStatus::kMissing)
      continue;
    const Eigen::Vector3d d = positions[c] - positions[p];
    const double length = d.norm();
    if (length < 1e-6) continue;
    const Eigen::Vector3d correction =
        (0.5 * options_.bone_stiffness * (length - bone_lengths_[b]) / length) * d;
    positions[c] -= correction;
    positions[p] += correction;
  }
}

}  // namespace transfusion_pose
