// The H36M 17-joint skeleton TransFusion predicts, the 20-channel union layout of its heatmaps,
// the limbs for drawing, and REP-155 (ROS4HRI) frame names for TF.
#pragma once

#include <array>
#include <string>
#include <utility>
#include <vector>

namespace transfusion_pose {

constexpr int kNumJoints = 17;       // H36M "actual" joints, output order everywhere
constexpr int kNumUnionJoints = 20;  // heatmap channels of the official model

// root, rhip, rkne, rank, lhip, lkne, lank, belly, neck, nose, head, lsho, lelb, lwri, rsho, relb,
// rwri
const std::array<std::string, kNumJoints>& jointNames();
// Union channel of each H36M joint: {0,1,2,3,4,5,6,7,9,11,12,14,15,16,17,18,19}.
const std::array<int, kNumJoints>& unionToH36m();
// (parent, child) joint index pairs from the official body.py children lists.
const std::vector<std::pair<int, int>>& limbs();
// Bone length (m) of each limb, parallel to limbs(), for a 1.75 m adult: rounded means of the
// H36M S9 and synthetic benchmark bodies. The triangulation uses them to tell a joint that is off
// by a limb from one that is off by metres.
const std::vector<double>& nominalLimbLengths();
// Index of a joint name, -1 when unknown.
int jointIndex(const std::string& name);

// REP-155 body root frame "body_<id>".
std::string bodyFrameName(const std::string& body_id);
// REP-155 frame of a joint, e.g. "l_wrist_<id>"; the root is "body_<id>", belly maps to REP-155's
// "torso", and the joints REP-155 has no link for get "neck_<id>" / "nose_<id>".
std::string jointFrameName(int joint, const std::string& body_id);
// True for a frame name of that scheme (any body id): the nodelets' own TF output, which they
// do not need to hear back.
bool isBodyFrameName(const std::string& frame);

}  // namespace transfusion_pose
