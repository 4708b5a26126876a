<launch>
  <!-- The triangulation host of a graph spread over several hosts (README "Several hosts"),
       usually the one running roscore: a nodelet manager with the triangulation nodelet, the
       rig's static TF (rig_tf_publisher.py) and optionally rviz (rviz:=true); the pair nodelets
       run on the pair hosts (pair_host.launch). Every argument of transfusion_pose.launch passes
       through (rig, max_wait, camera_timeout, rviz, ...). -->
  <include file="$(find transfusion_pose)/launch/transfusion_pose.launch" pass_all_args="true">
    <arg name="pair_fusion" value="false"/>
  </include>
</launch>
