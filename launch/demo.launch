<launch>
  <!-- The demo: the shipped model on a bag made by scripts/make_demo.sh (setup.sh runs it): a
       synthetic person walking among occluders, seen by the Human3.6M S9 rig at 480 px, played
       in a loop into the graph with rviz once the model has loaded. No ROIs: the person
       localiser finds the person at start and after every loop (use_roi:=true crops from the
       bag's person boxes instead, as a detector would give them). -->
  <arg name="demo_dir" default="$(find transfusion_pose)/build/demo"
       doc="where make_demo.sh wrote demo.bag and rig.yaml"/>
  <arg name="rviz" default="true" doc="start rviz"/>
  <arg name="loop" default="true" doc="play the bag in a loop"/>
  <arg name="use_roi" default=" " doc="crop from the bag's person ROIs instead of finding the person with the localiser (empty: the nodelet's default)"/>
  <arg name="model" default="$(find transfusion_pose)/models/transfusion_pose.pt"
       doc="exported TorchScript model"/>
  <include file="$(find transfusion_pose)/launch/replay.launch">
    <arg name="bag" value="$(arg demo_dir)/demo.bag"/>
    <arg name="rig" value="$(arg demo_dir)/rig.yaml"/>
    <arg name="model" value="$(arg model)"/>
    <arg name="loop" value="$(arg loop)"/>
    <arg name="rviz" value="$(arg rviz)"/>
    <arg name="use_roi" value="$(arg use_roi)"/>
  </include>
</launch>
