"""transfusion_pose: TransFusion multi-view 3D human pose (Ma et al., BMVC 2021) for ROS 1.

Module names mirror the C++ core (camera_model, crop, gpe, epipolar_field, heatmap_decoding,
skeleton, rig, network/model), so a concept has the same name on both sides.
"""
