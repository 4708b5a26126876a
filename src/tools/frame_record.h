// Pose-file records of the tools' results (offline_pipeline, triangulate_poses): one frame's
// skeleton and a view's 2D joints, and those joints read back.
#pragma once

#include <cmath>
#include <string>
#include <vector>

#include "transfusion_pose/heatmap_decoding.h"
#include "transfusion_pose/joint_filter.h"
#include "transfusion_pose/pose_file.h"

namespace transfusion_pose {

// A frame's joints (null where not triangulated) with their confidence, views, reprojection
// error and the filter's status.
inline FrameRecord skeletonRecord(const std::string& id, const FilteredSkeleton& filtered) {
  FrameRecord record;
  record.id = id;
  for (size_t j = 0; j < filtered.skeleton.joints.size(); ++j) {
    const TriangulatedJoint& joint = filtered.skeleton.joints[j];
    record.joints_3d.push_back(joint.valid ? joint.position
                                           : Eigen::Vector3d::Constant(std::nan("")));
    record.confidence.push_back(joint.valid ? joint.confidence : 0.f);
    record.num_views.push_back(joint.valid ? joint.num_views : 0);
    record.reprojection_error.push_back(joint.valid ? static_cast<float>(joint.reprojection_error)
                                                    : 0.f);
    record.status.push_back(static_cast<int>(filtered.status[j]));
  }
  return record;
}

// A view's 2D joints; an invalid joint (no positive heatmap peak) is written with confidence 0.
inline ViewRecord viewRecord(const std::vector<Joint2D>& joints, const cv::Rect2d& crop) {
  ViewRecord v;
  for (const Joint2D& joint : joints) {
    v.joints_2d.emplace_back(joint.x, joint.y);
    v.confidence.push_back(joint.valid ? joint.confidence : 0.f);
  }
  v.has_crop = true;
  v.crop = crop;
  return v;
}

// viewRecord's joints read back: valid where the confidence is positive and the pixel finite.
inline std::vector<Joint2D> viewJoints(const ViewRecord& view) {
  std::vector<Joint2D> joints(view.joints_2d.size());
  for (size_t j = 0; j < joints.size(); ++j) {
    joints[j].x = view.joints_2d[j].x();
    joints[j].y = view.joints_2d[j].y();
    joints[j].confidence = j < view.confidence.size() ? view.confidence[j] : 0.f;
    joints[j].valid = joints[j].confidence > 0 && view.joints_2d[j].allFinite();
  }
  return joints;
}

}  // namespace transfusion_pose
