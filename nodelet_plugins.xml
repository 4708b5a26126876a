<library path="lib/libtransfusion_pose_nodelets">
  <class name="transfusion_pose/PairFusionNodelet" type="transfusion_pose::PairFusionNodelet"
         base_class_type="nodelet::Nodelet">
    <description>
      Synchronises image + camera_info of a pair of neighbouring cameras, crops the person, runs the
      TransFusion cross-view network and publishes Keypoints2D per view with the input stamps.
    </description>
  </class>
  <class name="transfusion_pose/TriangulationNodelet" type="transfusion_pose::TriangulationNodelet"
         base_class_type="nodelet::Nodelet">
    <description>
      Gathers the Keypoints2D of all views of one instant, triangulates them and publishes Skeleton3D,
      rviz markers, REP-155 TF frames and the person box feedback for the crops.
    </description>
  </class>
</library>
