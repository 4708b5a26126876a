// The published skeleton as a message, for rviz and TF: joint spheres (right red, left blue, centre
// green) and limb lines, predicted joints (a gap bridged by the temporal filter) faint; the REP-155
// body frame and its joint frames.
#pragma once

#include <geometry_msgs/TransformStamped.h>
#include <std_msgs/Header.h>
#include <visualization_msgs/MarkerArray.h>

#include <string>
#include <vector>

#include "transfusion_pose/Skeleton3D.h"
#include "transfusion_pose/joint_filter.h"

namespace transfusion_pose {

// The Skeleton3D of a filtered skeleton, with each joint's status (measured, predicted, missing).
Skeleton3D skeletonMessage(const FilteredSkeleton& filtered, const std_msgs::Header& header,
                           const std::string& body_id);

// delete_all_first: a DELETEALL leads (start, reset), so no marker of an old timeline remains.
visualization_msgs::MarkerArray skeletonMarkers(const FilteredSkeleton& filtered,
                                                const std_msgs::Header& header, double lifetime,
                                                bool delete_all_first);

// world -> body_<id>, then body -> <joint>_<id> (position only) for every joint with a position.
std::vector<geometry_msgs::TransformStamped> bodyTransforms(const Skeleton3DEstimate& skeleton,
                                                            const std_msgs::Header& header,
                                                            const std::string& body_id);

}  // namespace transfusion_pose
