<launch>
  <!-- The graph on three hosts, started from the master host (README "Several hosts"): here
       roscore, triangulation, the rig's static TF and optionally rviz (triangulation_host.launch);
       on pair_host_1 and pair_host_2 one pair nodelet each (pair_host.launch), started over ssh
       by roslaunch (<machine>: the hosts must be in ~/.ssh/known_hosts, python3-paramiko
       installed). Every node advertises the address of its host (ROS_HOSTNAME), so
       ROS_MASTER_URI must be http://MASTER_ADDRESS:11311 in the shell running this file. Every
       argument of transfusion_pose.launch passes through to all hosts (rig, model, threads,
       image_transport, ...). For more pair hosts copy a group. -->
  <arg name="master_address" doc="address of this host (roscore, triangulation) as the pair hosts reach it"/>
  <arg name="pair_host_1" doc="address of the host running pairs_1"/>
  <arg name="pair_host_2" doc="address of the host running pairs_2"/>
  <arg name="pairs_1" default="[[cam1, cam3]]" doc="the rig pairs of pair_host_1"/>
  <arg name="pairs_2" default="[[cam2, cam4]]" doc="the rig pairs of pair_host_2"/>
  <arg name="env_loader" default="$(find transfusion_pose)/scripts/env_loader.sh"
       doc="script that sets up ROS on a pair host and runs its arguments (same path on every host)"/>
  <!-- Defaults of one space: roslaunch lists an empty default as a required argument. -->
  <arg name="user" default=" " doc="ssh user on the pair hosts (empty: the ssh default)"/>

  <group>
    <machine name="triangulation_host" address="$(arg master_address)" default="true"/>
    <env name="ROS_HOSTNAME" value="$(arg master_address)"/>
    <include file="$(find transfusion_pose)/launch/triangulation_host.launch" pass_all_args="true"/>
  </group>

  <group>
    <machine name="pair_host_1" address="$(arg pair_host_1)" env-loader="$(arg env_loader)"
             user="$(eval arg('user').strip())" default="true"/>
    <env name="ROS_HOSTNAME" value="$(arg pair_host_1)"/>
    <include file="$(find transfusion_pose)/launch/pair_host.launch" pass_all_args="true">
      <arg name="name" value="pair_fusion_1"/>
      <arg name="pairs" value="$(arg pairs_1)"/>
      <arg name="rviz" value="false"/>  <!-- rviz:=true is for the master's display -->
    </include>
  </group>

  <group>
    <machine name="pair_host_2" address="$(arg pair_host_2)" env-loader="$(arg env_loader)"
             user="$(eval arg('user').strip())" default="true"/>
    <env name="ROS_HOSTNAME" value="$(arg pair_host_2)"/>
    <include file="$(find transfusion_pose)/launch/pair_host.launch" pass_all_args="true">
      <arg name="name" value="pair_fusion_2"/>
      <arg name="pairs" value="$(arg pairs_2)"/>
      <arg name="rviz" value="false"/>  <!-- rviz:=true is for the master's display -->
    </include>
  </group>
</launch>
