<launch>
  <!-- Live multi-view 3D pose: a nodelet manager with the pair-fusion nodelet (every pair of the
       rig, or ~pairs), the triangulation nodelet, static TFs of the rig file and optionally rviz.
       Inputs: the rig's image_topic / camera_info_topic per camera. Outputs: <camera>/keypoints,
       triangulation/skeleton, triangulation/markers, TF body_<id> and joint frames. -->
  <arg name="rig" default="$(find transfusion_pose)/config/rigs/h36m_s9.yaml"/>
  <arg name="model" default="$(find transfusion_pose)/models/transfusion_pose.pt"/>
  <arg name="manager" default="transfusion_pose_manager"/>
  <arg name="start_manager" default="true"/>
  <arg name="rviz" default="false"/>
  <!-- Tests pass the no-bond flag of nodelet load here (see the README). -->
  <arg name="bond" default=""/>
  <arg name="publish_rig_tf" default="true"/>
  <arg name="threads" default="2"/>
  <arg name="approximate_sync" default="true"/>
  <arg name="queue_size" default="5"/>
  <arg name="slop" default="0.02"/>
  <arg name="image_transport" default="raw"/>
  <arg name="subpixel" default="false"/>
  <arg name="track_timeout" default="1.0"/>
  <arg name="use_roi" default="false"/>
  <arg name="sync_check_period" default="15.0"/>
  <arg name="body_id" default="b0001"/>
  <arg name="max_sync_diff" default="0.005"/>
  <arg name="max_wait" default="0.15"/>
  <arg name="camera_timeout" default="1.0"/>
  <arg name="view_rule" default="weighted"/>
  <arg name="intrinsics" default="camera_info"/>
  <arg name="output" default="screen"/>

  <node if="$(arg start_manager)" pkg="nodelet" type="nodelet" name="$(arg manager)"
        args="manager" output="$(arg output)">
    <param name="num_worker_threads" value="4"/>
  </node>

  <node pkg="nodelet" type="nodelet" name="pair_fusion" output="$(arg output)"
        args="load transfusion_pose/PairFusionNodelet $(arg manager) $(arg bond)">
    <param name="rig" value="$(arg rig)"/>
    <param name="model" value="$(arg model)"/>
    <param name="threads" value="$(arg threads)"/>
    <param name="approximate_sync" value="$(arg approximate_sync)"/>
    <param name="queue_size" value="$(arg queue_size)"/>
    <param name="slop" value="$(arg slop)"/>
    <param name="image_transport" value="$(arg image_transport)"/>
    <param name="subpixel" value="$(arg subpixel)"/>
    <param name="track_timeout" value="$(arg track_timeout)"/>
    <param name="use_roi" value="$(arg use_roi)"/>
    <param name="sync_check_period" value="$(arg sync_check_period)"/>
    <!-- crop feedback: the triangulated root -->
    <remap from="skeleton" to="triangulation/skeleton"/>
  </node>

  <node pkg="nodelet" type="nodelet" name="triangulation" output="$(arg output)"
        args="load transfusion_pose/TriangulationNodelet $(arg manager) $(arg bond)">
    <param name="rig" value="$(arg rig)"/>
    <param name="body_id" value="$(arg body_id)"/>
    <param name="max_sync_diff" value="$(arg max_sync_diff)"/>
    <param name="max_wait" value="$(arg max_wait)"/>
    <param name="camera_timeout" value="$(arg camera_timeout)"/>
    <param name="view_rule" value="$(arg view_rule)"/>
    <param name="intrinsics" value="$(arg intrinsics)"/>
  </node>

  <node if="$(arg publish_rig_tf)" pkg="transfusion_pose" type="rig_tf_publisher.py"
        name="rig_tf_publisher" output="$(arg output)">
    <param name="rig" value="$(arg rig)"/>
  </node>

  <node if="$(arg rviz)" pkg="rviz" type="rviz" name="rviz"
        args="-d $(find transfusion_pose)/config/transfusion_pose.rviz"/>
</launch>
