<launch>
  <!-- Replays a bag (rosbag play with clock, use_sim_time) into transfusion_pose.launch. -->
  <arg name="bag"/>
  <arg name="loop" default="false"/>
  <arg name="rate" default="1.0"/>
  <arg name="delay" default="2.0"/>
  <!-- extra rosbag play arguments, e.g. the wait-for-subscribers flag (tests) or a topics list -->
  <arg name="play_args" default=""/>
  <arg name="rig" default="$(find transfusion_pose)/config/rigs/h36m_s9.yaml"/>
  <arg name="model" default="$(find transfusion_pose)/models/transfusion_pose.pt"/>
  <arg name="rviz" default="false"/>
  <arg name="bond" default=""/>
  <arg name="publish_rig_tf" default="true"/>
  <arg name="threads" default="2"/>
  <!-- crop from the /<camera>/roi person boxes of a bag written with make_test_bag.py roi -->
  <arg name="use_roi" default="false"/>
  <arg name="max_wait" default="0.15"/>
  <arg name="camera_timeout" default="1.0"/>
  <arg name="sync_check_period" default="15.0"/>
  <arg name="output" default="screen"/>

  <param name="use_sim_time" value="true"/>
  <node if="$(arg loop)" pkg="rosbag" type="play" name="rosbag_play" output="$(arg output)"
        args="--clock --loop -d $(arg delay) -r $(arg rate) $(arg play_args) $(arg bag)"/>
  <node unless="$(arg loop)" pkg="rosbag" type="play" name="rosbag_play" output="$(arg output)"
        args="--clock -d $(arg delay) -r $(arg rate) $(arg play_args) $(arg bag)"/>

  <include file="$(find transfusion_pose)/launch/transfusion_pose.launch">
    <arg name="rig" value="$(arg rig)"/>
    <arg name="model" value="$(arg model)"/>
    <arg name="rviz" value="$(arg rviz)"/>
    <arg name="bond" value="$(arg bond)"/>
    <arg name="publish_rig_tf" value="$(arg publish_rig_tf)"/>
    <arg name="threads" value="$(arg threads)"/>
    <arg name="use_roi" value="$(arg use_roi)"/>
    <arg name="max_wait" value="$(arg max_wait)"/>
    <arg name="camera_timeout" value="$(arg camera_timeout)"/>
    <arg name="sync_check_period" value="$(arg sync_check_period)"/>
    <arg name="output" value="$(arg output)"/>
  </include>
</launch>
