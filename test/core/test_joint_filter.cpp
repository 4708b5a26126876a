// JointFilter: a ramp is followed without lag, noise is reduced, a step is followed (small) or
// re-initialised after max_rejections (large), a one-frame outlier is gated out, gaps are
// predicted up to max_prediction, time jumps reset, bone lengths are pulled to their median, bad
// options are rejected by name.
#include <gtest/gtest.h>

#include <random>
#include <stdexcept>

#include "transfusion_pose/joint_filter.h"
#include "transfusion_pose/skeleton.h"

using namespace transfusion_pose;

namespace {

constexpr double kDt = 0.1;  // 10 Hz

// A standing H36M-like skeleton (metres, z up), joint order of skeleton.h.
std::vector<Eigen::Vector3d> body() {
  return {{0.10, 0.20, 0.95}, {0.00, 0.20, 0.95}, {0.00, 0.22, 0.50},  {0.00, 0.25, 0.08},
          {0.20, 0.20, 0.95}, {0.20, 0.18, 0.50}, {0.20, 0.15, 0.08},  {0.10, 0.21, 1.18},
          {0.10, 0.22, 1.45}, {0.10, 0.12, 1.55}, {0.10, 0.20, 1.68},  {0.28, 0.22, 1.42},
          {0.35, 0.15, 1.15}, {0.40, 0.05, 0.92}, {-0.08, 0.22, 1.42}, {-0.15, 0.28, 1.15},
          {-0.12, 0.05, 1.00}};
}

// The body translated by `offset`, every joint triangulated from 4 views with 2 px error.
Skeleton3DEstimate measurement(const Eigen::Vector3d& offset) {
  Skeleton3DEstimate s;
  for (const auto& p : body()) {
    TriangulatedJoint j;
    j.position = p + offset;
    j.valid = true;
    j.num_views = 4;
    j.confidence = 0.9f;
    j.reprojection_error = 2.0;
    s.joints.push_back(j);
  }
  s.root = s.joints[0].position;
  s.valid = true;
  return s;
}

Eigen::Vector3d walk(int frame) { return Eigen::Vector3d(1.2 * kDt * frame, 0, 0); }  // 1.2 m/s

double error(const FilteredSkeleton& out, int joint, const Eigen::Vector3d& offset) {
  return (out.skeleton.joints[joint].position - (body()[joint] + offset)).norm();
}

}  // namespace

TEST(JointFilter, RampIsFollowedWithoutLag) {
  JointFilter filter;
  FilteredSkeleton out;
  for (int f = 0; f < 30; ++f) out = filter.update(f * kDt, measurement(walk(f)));
  for (int j = 0; j < kNumJoints; ++j) {
    EXPECT_EQ(out.status[j], JointStatus::kMeasured);
    EXPECT_LT(error(out, j, walk(29)), 0.005) << jointNames()[j];  // constant velocity: no lag
  }
  EXPECT_TRUE(out.skeleton.valid);
  EXPECT_LT((out.skeleton.root - out.skeleton.joints[0].position).norm(), 1e-12);
}

TEST(JointFilter, NoiseIsReducedOnARamp) {
  // A filter told of noise (0.15 m for 2 views) above the walk's 0.04 m smooths it strongly.
  JointFilterOptions o;
  o.measurement_noise = 0.15;
  JointFilter filter(o);
  std::mt19937 rng(3);
  std::normal_distribution<double> noise(0.0, 0.04);
  double raw = 0, filtered = 0, raw_accel = 0, filtered_accel = 0;
  int n = 0;
  std::vector<Eigen::Vector3d> raw_track, filtered_track;
  for (int f = 0; f < 200; ++f) {
    Skeleton3DEstimate m = measurement(walk(f));
    for (auto& j : m.joints) j.position += Eigen::Vector3d(noise(rng), noise(rng), noise(rng));
    const FilteredSkeleton out = filter.update(f * kDt, m);
    raw_track.push_back(m.joints[13].position);
    filtered_track.push_back(out.skeleton.joints[13].position);
    if (f < 20) continue;  // converged
    raw += (m.joints[13].position - (body()[13] + walk(f))).norm();
    filtered += error(out, 13, walk(f));
    ++n;
  }
  for (size_t f = 21; f + 1 < raw_track.size(); ++f) {
    // The truth has no acceleration: any second difference is jitter.
    raw_accel += (raw_track[f + 1] - 2 * raw_track[f] + raw_track[f - 1]).norm();
    filtered_accel +=
        (filtered_track[f + 1] - 2 * filtered_track[f] + filtered_track[f - 1]).norm();
  }
  EXPECT_LT(filtered / n, 0.8 * raw / n);
  EXPECT_LT(filtered_accel, 0.5 * raw_accel);
}

TEST(JointFilter, SmallStepIsFollowed) {
  JointFilter filter;
  for (int f = 0; f < 20; ++f) filter.update(f * kDt, measurement(Eigen::Vector3d::Zero()));
  const Eigen::Vector3d step(0.15, 0, 0);
  FilteredSkeleton out;
  for (int f = 20; f < 40; ++f) {
    out = filter.update(f * kDt, measurement(step));
    EXPECT_EQ(out.status[9], JointStatus::kMeasured);  // within the gate
  }
  EXPECT_LT(error(out, 9, step), 0.01);
}

TEST(JointFilter, LargeStepReinitialisesAfterMaxRejections) {
  JointFilter filter;
  const int n = filter.options().max_rejections;
  for (int f = 0; f < 20; ++f) filter.update(f * kDt, measurement(Eigen::Vector3d::Zero()));
  const Eigen::Vector3d step(3.0, 0, 0);  // far outside the gate
  for (int k = 0; k < n; ++k) {
    const FilteredSkeleton out = filter.update((20 + k) * kDt, measurement(step));
    if (k + 1 < n) {
      EXPECT_EQ(out.status[9], JointStatus::kPredicted) << k;  // gated out: stays put
      EXPECT_LT(error(out, 9, Eigen::Vector3d::Zero()), 0.02) << k;
    } else {
      EXPECT_EQ(out.status[9], JointStatus::kMeasured);  // no wrong track forever
      EXPECT_LT(error(out, 9, step), 0.05);
    }
  }
  EXPECT_EQ(filter.rejections(), static_cast<uint64_t>(kNumJoints * n));
}

TEST(JointFilter, OneFrameOutlierIsGatedOut) {
  JointFilter filter;
  for (int f = 0; f < 20; ++f) filter.update(f * kDt, measurement(walk(f)));
  Skeleton3DEstimate m = measurement(walk(20));
  m.joints[13].position += Eigen::Vector3d(0, 2.0, 0);  // a wild triangulation, one frame
  FilteredSkeleton out = filter.update(20 * kDt, m);
  EXPECT_EQ(out.status[13], JointStatus::kPredicted);
  EXPECT_LT(error(out, 13, walk(20)), 0.02);
  EXPECT_EQ(out.skeleton.joints[13].num_views, 4);  // this instant's triangulation
  out = filter.update(21 * kDt, measurement(walk(21)));
  EXPECT_EQ(out.status[13], JointStatus::kMeasured);
  EXPECT_LT(error(out, 13, walk(21)), 0.02);
}

TEST(JointFilter, GapsArePredictedUpToMaxPrediction) {
  JointFilter filter;  // max_prediction 0.35 s: 3 frames at 10 Hz
  for (int f = 0; f < 20; ++f) filter.update(f * kDt, measurement(walk(f)));
  for (int f = 20; f < 25; ++f) {
    Skeleton3DEstimate m = measurement(walk(f));
    m.joints[13].valid = false;  // the wrist is lost
    m.joints[13].num_views = 0;
    const FilteredSkeleton out = filter.update(f * kDt, m);
    if (f < 23) {
      EXPECT_EQ(out.status[13], JointStatus::kPredicted) << f;
      EXPECT_TRUE(out.skeleton.joints[13].valid);
      EXPECT_EQ(out.skeleton.joints[13].num_views, 0);
      EXPECT_LT(error(out, 13, walk(f)), 0.01) << f;  // constant velocity extrapolated
    } else {
      EXPECT_EQ(out.status[13], JointStatus::kMissing) << f;
      EXPECT_FALSE(out.skeleton.joints[13].valid);
    }
    EXPECT_EQ(out.status[12], JointStatus::kMeasured);
  }
  // Back: a fresh track at the measurement.
  const FilteredSkeleton out = filter.update(25 * kDt, measurement(walk(25)));
  EXPECT_EQ(out.status[13], JointStatus::kMeasured);
  EXPECT_LT(error(out, 13, walk(25)), 0.05);
}

TEST(JointFilter, WholeMissingFrameIsPredicted) {
  JointFilter filter;
  for (int f = 0; f < 20; ++f) filter.update(f * kDt, measurement(walk(f)));
  Skeleton3DEstimate nothing;
  nothing.joints.assign(kNumJoints, TriangulatedJoint());
  const FilteredSkeleton out = filter.update(20 * kDt, nothing);
  for (int j = 0; j < kNumJoints; ++j) {
    EXPECT_EQ(out.status[j], JointStatus::kPredicted);
    EXPECT_LT(error(out, j, walk(20)), 0.01);
  }
  EXPECT_TRUE(out.skeleton.valid);
  EXPECT_LT((out.skeleton.root - (body()[0] + walk(20))).norm(), 0.01);
}

TEST(JointFilter, TimeJumpsReset) {
  JointFilter filter;
  for (int f = 0; f < 10; ++f) EXPECT_FALSE(filter.update(f * kDt, measurement(walk(f))).reset);
  const uint64_t resets = filter.resets();
  const Eigen::Vector3d elsewhere(3, 1, 0);
  // Backwards (bag loop): the first measurement of the new timeline is taken as it is.
  FilteredSkeleton out = filter.update(0.0, measurement(elsewhere));
  EXPECT_TRUE(out.reset);
  EXPECT_LT(error(out, 9, elsewhere), 1e-9);
  // A forward jump beyond max_time_jump.
  out = filter.update(0.1 + 2 * filter.options().max_time_jump, measurement(walk(0)));
  EXPECT_TRUE(out.reset);
  EXPECT_LT(error(out, 9, walk(0)), 1e-9);
  EXPECT_EQ(filter.resets(), resets + 2);
  EXPECT_EQ(out.status[9], JointStatus::kMeasured);
}

TEST(JointFilter, BoneLengthsArePulledToTheirMedian) {
  JointFilterOptions options;
  options.bone_stiffness = 1.0;
  JointFilter filter(options);
  JointFilter unconstrained([] {
    JointFilterOptions o;
    o.bone_stiffness = 0;
    return o;
  }());
  std::mt19937 rng(5);
  std::normal_distribution<double> noise(0.0, 0.03);
  const auto& bones = limbs();
  size_t forearm = 0;  // lelb -> lwri
  while (bones[forearm] != std::make_pair(12, 13)) ++forearm;
  const double truth = (body()[13] - body()[12]).norm();
  std::vector<double> with, without;
  for (int f = 0; f < 150; ++f) {
    Skeleton3DEstimate m = measurement(walk(f));
    for (auto& j : m.joints) j.position += Eigen::Vector3d(noise(rng), noise(rng), noise(rng));
    const FilteredSkeleton a = filter.update(f * kDt, m), b = unconstrained.update(f * kDt, m);
    if (f < 30) continue;
    with.push_back((a.skeleton.joints[13].position - a.skeleton.joints[12].position).norm());
    without.push_back((b.skeleton.joints[13].position - b.skeleton.joints[12].position).norm());
  }
  auto stddev = [](const std::vector<double>& v) {
    double mean = 0, sq = 0;
    for (double x : v) mean += x / v.size();
    for (double x : v) sq += (x - mean) * (x - mean) / v.size();
    return std::sqrt(sq);
  };
  EXPECT_LT(stddev(with), 0.5 * stddev(without));
  EXPECT_NEAR(filter.boneLength(forearm), truth, 0.03);
}

TEST(JointFilter, DisabledPassesThrough) {
  JointFilterOptions options;
  options.enabled = false;
  JointFilter filter(options);
  Skeleton3DEstimate m = measurement(walk(3));
  m.joints[5].valid = false;
  // The disabled filter and unfiltered() (the tools' raw records) are one pass-through.
  for (const FilteredSkeleton& out : {filter.update(0.3, m), unfiltered(m)}) {
    EXPECT_FALSE(out.reset);
    for (int j = 0; j < kNumJoints; ++j) {
      EXPECT_EQ(out.status[j], j == 5 ? JointStatus::kMissing : JointStatus::kMeasured);
      if (j != 5) {
        EXPECT_EQ(out.skeleton.joints[j].position, m.joints[j].position);
      }
    }
  }
  m.joints.pop_back();
  EXPECT_THROW(unfiltered(m), std::invalid_argument);
}

TEST(JointFilter, BadOptionsAreNamed) {
  JointFilterOptions options;
  EXPECT_EQ(jointFilterOptionsProblem(options), "");
  options.process_noise = -1;
  EXPECT_EQ(jointFilterOptionsProblem(options).rfind("process_noise:", 0), 0u);
  EXPECT_THROW(JointFilter{options}, std::invalid_argument);
  options = JointFilterOptions();
  options.bone_stiffness = 1.5;
  EXPECT_EQ(jointFilterOptionsProblem(options).rfind("bone_stiffness:", 0), 0u);
  options = JointFilterOptions();
  options.max_rejections = 0;
  EXPECT_EQ(jointFilterOptionsProblem(options).rfind("max_rejections:", 0), 0u);
  // Every parameter the adapters read has a name and exactly one target.
  for (const auto& p : jointFilterParameters(options))
    EXPECT_NE(p.real == nullptr, p.integer == nullptr) << p.name;
  EXPECT_THROW(JointFilter().update(0, Skeleton3DEstimate()), std::invalid_argument);
}
