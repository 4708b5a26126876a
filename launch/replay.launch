<launch>
  <!-- Replays a bag into transfusion_pose.launch on sim time. The bag starts when the graph is
       ready (play_when_ready.py: the model loaded, every image topic subscribed), so no frame is
       lost at start; /use_sim_time is deleted again on shutdown. -->
  <arg name="bag" doc="the bag to play (images + camera_info per camera, optional /CAMERA/roi)"/>
  <arg name="loop" default="false" doc="play the bag in a loop"/>
  <arg name="rate" default="1.0" doc="playback rate factor"/>
  <arg name="delay" default="0.0" doc="extra seconds between graph ready and playback"/>
  <arg name="wait_for_node" default=" "
       doc="also wait until this node (a test's recorder) subscribes to every camera_info topic"/>
  <arg name="play_args" default=" "
       doc="extra rosbag play arguments, e.g. --wait-for-subscribers (tests) or --topics"/>
  <arg name="rig" default="$(find transfusion_pose)/config/rigs/h36m_s9.yaml"
       doc="rig file of the cameras in the bag"/>
  <arg name="model" default="$(find transfusion_pose)/models/transfusion_pose.pt"
       doc="exported TorchScript model"/>
  <arg name="localiser" default="$(find transfusion_pose)/models/localiser.pt"
       doc="person localiser model (no ROI and no track: find the person); a space: none"/>
  <arg name="rviz" default="false" doc="start rviz with config/transfusion_pose.rviz"/>
  <!-- Defaults of one space: roslaunch lists an empty default as a required argument. -->
  <arg name="bond" default=" " doc="extra nodelet load flags, e.g. --no-bond (tests)"/>
  <arg name="publish_rig_tf" default="true" doc="publish the rig's camera poses as static TF"/>
  <arg name="threads" default=" " doc="torch intra-op threads of the pair nodelet (empty: the nodelet's default)"/>
  <arg name="precision" default=" " doc="network precision: fp32, bf16 or auto (empty: the nodelet's default)"/>
  <arg name="use_roi" default=" "
       doc="crop from the /CAMERA/roi person boxes of a bag written with make_test_bag.py --roi (empty: the nodelet's default)"/>
  <arg name="max_wait" default=" " doc="triangulation: wait this long for missing views, s (empty: the nodelet's default)"/>
  <arg name="camera_timeout" default=" " doc="a camera silent this long is not waited for, s (empty: the nodelet's default)"/>
  <arg name="sync_check_period" default=" "
       doc="warn when a pair's inputs never synchronise, every this many s (empty: the nodelet's default)"/>
  <arg name="output" default="screen" doc="node output: screen or log"/>

  <param name="use_sim_time" value="true"/>
  <node if="$(arg loop)" pkg="transfusion_pose" type="play_when_ready.py" name="rosbag_play"
        output="$(arg output)">
    <param name="bag" value="$(arg bag)"/>
    <param name="rig" value="$(arg rig)"/>
    <param name="play_args" value="--loop -d $(arg delay) -r $(arg rate) $(arg play_args)"/>
    <param name="wait_for_node" value="$(arg wait_for_node)"/>
  </node>
  <node unless="$(arg loop)" pkg="transfusion_pose" type="play_when_ready.py" name="rosbag_play"
        output="$(arg output)">
    <param name="bag" value="$(arg bag)"/>
    <param name="rig" value="$(arg rig)"/>
    <param name="play_args" value="-d $(arg delay) -r $(arg rate) $(arg play_args)"/>
    <param name="wait_for_node" value="$(arg wait_for_node)"/>
  </node>

  <include file="$(find transfusion_pose)/launch/transfusion_pose.launch">
    <arg name="rig" value="$(arg rig)"/>
    <arg name="model" value="$(arg model)"/>
    <arg name="rviz" value="$(arg rviz)"/>
    <arg name="bond" value="$(arg bond)"/>
    <arg name="publish_rig_tf" value="$(arg publish_rig_tf)"/>
    <arg name="threads" value="$(arg threads)"/>
    <arg name="precision" value="$(arg precision)"/>
    <arg name="localiser" value="$(arg localiser)"/>
    <arg name="use_roi" value="$(arg use_roi)"/>
    <arg name="max_wait" value="$(arg max_wait)"/>
    <arg name="camera_timeout" value="$(arg camera_timeout)"/>
    <arg name="sync_check_period" value="$(arg sync_check_period)"/>
    <arg name="output" value="$(arg output)"/>
  </include>
</launch>
