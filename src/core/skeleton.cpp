#include "transfusion_pose/skeleton.h"

namespace transfusion_pose {

const std::array<std::string, kNumJoints>& jointNames() {
  static const std::array<std::string, kNumJoints> names = {
      "root", "rhip", "rkne", "rank", "lhip", "lkne", "lank", "belly", "neck",
      "nose", "head", "lsho", "lelb", "lwri", "rsho", "relb", "rwri"};
  return names;
}

const std::array<int, kNumJoints>& unionToH36m() {
  static const std::array<int, kNumJoints> map = {0,  1,  2,  3,  4,  5,  6,  7, 9,
                                                  11, 12, 14, 15, 16, 17, 18, 19};
  return map;
}

const std::vector<std::pair<int, int>>& limbs() {
  // Children lists of the official body.py, flattened to (parent, child).
  static const std::vector<std::pair<int, int>> edges = [] {
    const std::vector<std::vector<int>> children = {{1, 4, 7}, {2}, {3},         {},   {5}, {6},
                                                    {},        {8}, {9, 11, 14}, {10}, {},  {12},
                                                    {13},      {},  {15},        {16}, {}};
    std::vector<std::pair<int, int>> out;
    for (int parent = 0; parent < static_cast<int>(children.size()); ++parent)
      for (int child : children[parent]) out.emplace_back(parent, child);
    return out;
  }();
  return edges;
}

const std::vector<double>& nominalLimbLengths() {
  // (0,1) (0,4) hips, (0,7) spine, (1,2) (2,3) (4,5) (5,6) thighs and shins, (7,8) chest,
  // (8,9) neck, (8,11) (8,14) shoulders, (9,10) head, (11,12) ... (15,16) upper arms, forearms.
  static const std::vector<double> lengths = {0.135, 0.135, 0.235, 0.450, 0.460, 0.450,
                                              0.460, 0.265, 0.180, 0.165, 0.165, 0.125,
                                              0.285, 0.255, 0.285, 0.255};
  return lengths;
}

int jointIndex(const std::string& name) {
  const auto& names = jointNames();
  for (int i = 0; i < kNumJoints; ++i)
    if (names[i] == name) return i;
  return -1;
}

std::string bodyFrameName(const std::string& body_id) { return "body_" + body_id; }

namespace {
// REP-155 link names where one exists; the root is the body frame itself.
const std::array<const char*, kNumJoints> rep155 = {
    "body", "r_hip", "r_knee",     "r_ankle", "l_hip",   "l_knee",     "l_ankle", "torso",  "neck",
    "nose", "head",  "l_shoulder", "l_elbow", "l_wrist", "r_shoulder", "r_elbow", "r_wrist"};
}  // namespace

bool isBodyFrameName(const std::string& frame) {
  const std::string name = frame.rfind('/', 0) == 0 ? frame.substr(1) : frame;
  for (const char* prefix : rep155) {
    const std::string p = std::string(prefix) + "_";
    if (name.size() > p.size() && name.compare(0, p.size(), p) == 0 &&
        name.find('_', p.size()) == std::string::npos)
      return true;
  }
  return false;
}

std::string jointFrameName(int joint, const std::string& body_id) {
  if (joint < 0 || joint >= kNumJoints) return "joint" + std::to_string(joint) + "_" + body_id;
  return std::string(rep155[joint]) + "_" + body_id;
}

}  // namespace transfusion_pose
