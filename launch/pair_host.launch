<launch>
  <!-- One pair host of a graph spread over several hosts (README "Several hosts"): its own
       nodelet manager NAME_manager with one pair-fusion nodelet NAME for this host's pairs,
       reading compressed images by default (a raw camera needs about 10x the bandwidth).
       It publishes <camera>/keypoints of its cameras for the triangulation host and reads
       triangulation/skeleton back (crop feedback). Every argument of transfusion_pose.launch
       passes through (rig, model, threads, localiser, ...). Run it on the pair host with
       ROS_MASTER_URI pointing at the master and ROS_IP (or ROS_HOSTNAME) set to this host's
       address, or start it from multi_host.launch. -->
  <arg name="name" doc="name of this host's pair nodelet, unique in the graph (its manager: NAME_manager)"/>
  <arg name="pairs" doc="the rig pairs this host runs, e.g. [[cam1, cam3]]"/>
  <arg name="image_transport" default="compressed"
       doc="transport of the images (compressed: JPEG/PNG on IMAGE_TOPIC/compressed; raw)"/>
  <include file="$(find transfusion_pose)/launch/transfusion_pose.launch" pass_all_args="true">
    <arg name="manager" value="$(arg name)_manager"/>
    <arg name="pair_fusion_name" value="$(arg name)"/>
    <arg name="triangulation" value="false"/>
    <arg name="publish_rig_tf" value="false"/>
  </include>
</launch>
