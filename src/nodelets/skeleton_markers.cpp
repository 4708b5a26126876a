#include "skeleton_markers.h"

#include <tf2_eigen/tf2_eigen.h>

#include <algorithm>

#include "ros_conversions.h"
#include "transfusion_pose/pipeline.h"
#include "transfusion_pose/skeleton.h"

namespace transfusion_pose {

namespace {

std_msgs::ColorRGBA jointColour(int joint) {
  std_msgs::ColorRGBA c;
  const std::string& name = jointNames()[joint];
  const bool right = name[0] == 'r' && name != "root", left = name[0] == 'l';
  c.r = right ? 1.0f : 0.2f;
  c.g = right || left ? 0.2f : 1.0f;
  c.b = left ? 1.0f : 0.2f;
  c.a = 1.0f;
  return c;
}

}  // namespace

Skeleton3D skeletonMessage(const FilteredSkeleton& filtered, const std_msgs::Header& header,
                           const std::string& body_id) {
  Skeleton3D msg = toSkeletonMsg(filtered.skeleton, body_id);
  msg.header = header;
  for (const JointStatus status : filtered.status)
    msg.status.push_back(static_cast<uint8_t>(status));
  return msg;
}

visualization_msgs::MarkerArray skeletonMarkers(const FilteredSkeleton& filtered,
                                                const std_msgs::Header& header, double lifetime,
                                                bool delete_all_first) {
  const Skeleton3DEstimate& skeleton = filtered.skeleton;
  auto alpha = [&filtered](int joint) {
    return filtered.status[joint] == JointStatus::kPredicted ? 0.3f : 1.0f;
  };
  visualization_msgs::MarkerArray array;
  if (delete_all_first) {
    visualization_msgs::Marker clear;
    clear.header = header;
    clear.action = visualization_msgs::Marker::DELETEALL;
    array.markers.push_back(clear);
  }
  for (int j = 0; j < kNumJoints; ++j) {
    if (!skeleton.joints[j].valid) continue;
    visualization_msgs::Marker sphere;
    sphere.header = header;
    sphere.ns = "joints";
    sphere.id = j;
    sphere.type = visualization_msgs::Marker::SPHERE;
    sphere.action = visualization_msgs::Marker::ADD;
    sphere.pose.position = toPoint(skeleton.joints[j].position);
    sphere.pose.orientation.w = 1.0;
    sphere.scale.x = sphere.scale.y = sphere.scale.z = 0.06;
    sphere.color = jointColour(j);
    sphere.color.a = alpha(j);
    sphere.lifetime = ros::Duration(lifetime);
    array.markers.push_back(sphere);
  }
  visualization_msgs::Marker lines;
  lines.header = header;
  lines.ns = "limbs";
  lines.id = 0;
  lines.type = visualization_msgs::Marker::LINE_LIST;
  lines.action = visualization_msgs::Marker::ADD;
  lines.pose.orientation.w = 1.0;
  lines.scale.x = 0.025;
  lines.color.r = lines.color.g = lines.color.b = 0.9f;
  lines.color.a = 1.0f;
  lines.lifetime = ros::Duration(lifetime);
  for (const auto& limb : limbs()) {
    if (!skeleton.joints[limb.first].valid || !skeleton.joints[limb.second].valid) continue;
    lines.points.push_back(toPoint(skeleton.joints[limb.first].position));
    lines.points.push_back(toPoint(skeleton.joints[limb.second].position));
    std_msgs::ColorRGBA c = lines.color;
    c.a = std::min(alpha(limb.first), alpha(limb.second));
    lines.colors.push_back(c);  // per vertex: both ends of the limb alike
    lines.colors.push_back(c);
  }
  if (!lines.points.empty()) array.markers.push_back(lines);
  return array;
}

std::vector<geometry_msgs::TransformStamped> bodyTransforms(const Skeleton3DEstimate& skeleton,
                                                            const std_msgs::Header& header,
                                                            const std::string& body_id) {
  const Eigen::Isometry3d world_T_body = bodyPose(skeleton);
  std::vector<geometry_msgs::TransformStamped> transforms;
  geometry_msgs::TransformStamped body = tf2::eigenToTransform(world_T_body);
  body.header = header;
  body.child_frame_id = bodyFrameName(body_id);
  transforms.push_back(body);
  const Eigen::Isometry3d body_T_world = world_T_body.inverse();
  for (int j = 0; j < kNumJoints; ++j) {
    if (j == jointIndex("root") || !skeleton.joints[j].valid) continue;
    Eigen::Isometry3d body_T_joint = Eigen::Isometry3d::Identity();
    body_T_joint.translation() = body_T_world * skeleton.joints[j].position;
    geometry_msgs::TransformStamped joint = tf2::eigenToTransform(body_T_joint);
    joint.header.stamp = header.stamp;
    joint.header.frame_id = body.child_frame_id;
    joint.child_frame_id = jointFrameName(j, body_id);
    transforms.push_back(joint);
  }
  return transforms;
}

}  // namespace transfusion_pose
