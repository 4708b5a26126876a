// The repository's Human3.6M S9 rig (config/rigs/h36m_s9.yaml) as camera models: the real
// cameras (with distortion) that the gtests project and triangulate through.
#pragma once

#include <string>
#include <vector>

#include "transfusion_pose/rig.h"

namespace transfusion_pose {

inline std::vector<CameraModel> h36mCameras() {
  std::vector<CameraModel> cams;
  for (const RigCamera& rc :
       loadRig(std::string(TRANSFUSION_POSE_SOURCE_DIR) + "/config/rigs/h36m_s9.yaml").cameras)
    cams.push_back(rc.model());
  return cams;
}

}  // namespace transfusion_pose
