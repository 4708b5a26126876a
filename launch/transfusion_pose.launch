<launch>
  <!-- Live multi-view 3D pose: a nodelet manager with the pair-fusion nodelet (every pair of the
       rig, or ~pairs), the triangulation nodelet, static TFs of the rig file and optionally rviz.
       Inputs: the rig's image_topic / camera_info_topic per camera. Outputs: <camera>/keypoints,
       triangulation/skeleton, triangulation/markers, TF body_<id> and joint frames. -->
  <arg name="rig" default="$(find transfusion_pose)/config/rigs/h36m_s9.yaml" doc="rig file (cameras, topics, intrinsics, poses, pairs)"/>
  <arg name="localiser" default="$(find transfusion_pose)/models/localiser.pt"
       doc="person localiser model (finds the person with no ROI and no track); a space: none"/>
  <arg name="model" default="$(find transfusion_pose)/models/transfusion_pose.pt" doc="exported TorchScript model (metadata inside)"/>
  <arg name="manager" default="transfusion_pose_manager" doc="nodelet manager name"/>
  <arg name="start_manager" default="true" doc="start the manager here (false: load into an existing one)"/>
  <arg name="rviz" default="false" doc="start rviz with config/transfusion_pose.rviz"/>
  <!-- Tests pass the no-bond flag of nodelet load here (see the README). -->
  <!-- Defaults of one space: roslaunch lists an empty default as a required argument. A nodelet
       parameter is set only when its argument is given, so its default stays in one place (the
       C++ option struct, README "Parameters"). -->
  <arg name="bond" default=" " doc="extra nodelet load flags, e.g. --no-bond (tests)"/>
  <arg name="publish_rig_tf" default="true" doc="publish the rig's camera poses as static TF (rig_tf_publisher.py)"/>
  <arg name="threads" default=" " doc="torch intra-op threads of the pair nodelet (empty: the nodelet's default)"/>
  <arg name="approximate_sync" default=" " doc="ApproximateTime (true) or ExactTime (false) sync of a pair's 4 inputs (empty: the nodelet's default)"/>
  <arg name="queue_size" default=" " doc="message_filters queue size per input (empty: the nodelet's default)"/>
  <arg name="slop" default=" " doc="ApproximateTime max interval, s (empty: the nodelet's default)"/>
  <arg name="image_transport" default=" " doc="image_transport of the inputs (raw, compressed where the plugin exists) (empty: the nodelet's default)"/>
  <arg name="subpixel" default=" " doc="Gaussian heatmap peak refinement between cells (false: the official cell argmax) (empty: the nodelet's default)"/>
  <arg name="subpixel_blur" default=" " doc="heatmap cells, sigma of the Gaussian smoothing the sub-cell fit reads the peak through (0: the raw map) (empty: the nodelet's default)"/>
  <arg name="flip_test" default=" " doc="also run each pair mirrored left-right and average the heatmaps: lower error, twice the network time (empty: the nodelet's default)"/>
  <arg name="track_timeout" default=" " doc="crop feedback: the last skeleton is used for this long, s (empty: the nodelet's default)"/>
  <arg name="use_roi" default=" " doc="crop from /CAMERA/roi person boxes when fresh (empty: the nodelet's default)"/>
  <arg name="sync_check_period" default=" " doc="warn when a pair's inputs never synchronise, every this many s (empty: the nodelet's default)"/>
  <arg name="body_id" default=" " doc="skeleton id in messages and TF frame names (empty: the nodelet's default)"/>
  <arg name="max_sync_diff" default=" " doc="keypoints within this many s are one instant (empty: the nodelet's default)"/>
  <arg name="max_wait" default=" " doc="publish an instant after waiting this long for missing views, s (empty: the nodelet's default)"/>
  <arg name="camera_timeout" default=" " doc="a camera silent this long is not waited for, s (empty: the nodelet's default)"/>
  <arg name="view_rule" default=" " doc="triangulation view rule: weighted or official (empty: the nodelet's default)"/>
  <arg name="intrinsics" default=" " doc="intrinsics source of triangulation: camera_info or rig (empty: the nodelet's default)"/>
  <arg name="filter" default=" " doc="temporal filter of the skeleton, true/false (empty: the nodelet's default)"/>
  <arg name="filter_max_prediction" default=" " doc="s, predict a lost joint this long (empty: the nodelet's default)"/>
  <arg name="precision" default=" "
       doc="network precision: fp32 (exact), bf16 (AMX/AVX512-BF16 CPUs), auto (empty: the nodelet's default)"/>
  <arg name="pairs" default=" "
       doc="subset of the rig's pairs for this pair nodelet, e.g. [[cam1, cam3]] (empty: all)"/>
  <arg name="output" default="screen" doc="node output: screen or log"/>
  <!-- Parts of the graph, for a graph spread over several hosts (pair_host.launch,
       triangulation_host.launch). -->
  <arg name="pair_fusion" default="true" doc="start the pair-fusion nodelet"/>
  <arg name="pair_fusion_name" default="pair_fusion"
       doc="node name of the pair-fusion nodelet (unique per host when there are several)"/>
  <arg name="triangulation" default="true" doc="start the triangulation nodelet"/>

  <node if="$(arg start_manager)" pkg="nodelet" type="nodelet" name="$(arg manager)"
        args="manager" output="$(arg output)">
    <param name="num_worker_threads" value="4"/>
    <!-- glibc keeps freed tensor buffers resident instead of handing them back and page-faulting
         them in again on every network run (measured ~3.4 ms/MiB of fresh pages); a process-wide
         setting, so it belongs to the manager's process, not to a nodelet. -->
    <env name="MALLOC_MMAP_MAX_" value="0"/>
    <env name="MALLOC_TRIM_THRESHOLD_" value="4294967295"/>
  </node>

  <node if="$(arg pair_fusion)" pkg="nodelet" type="nodelet" name="$(arg pair_fusion_name)"
        output="$(arg output)"
        args="load transfusion_pose/PairFusionNodelet $(arg manager) $(arg bond)">
    <param name="rig" value="$(arg rig)"/>
    <param name="model" value="$(arg model)"/>
    <param if="$(eval str(arg('threads')).strip() != '')" name="threads" value="$(eval str(arg('threads')).strip())"/>
    <param if="$(eval str(arg('precision')).strip() != '')" name="precision" value="$(eval str(arg('precision')).strip())"/>
    <param name="localiser" value="$(eval arg('localiser').strip())"/>
    <rosparam if="$(eval arg('pairs').strip() != '')" param="pairs" subst_value="true">$(arg pairs)</rosparam>
    <param if="$(eval str(arg('approximate_sync')).strip() != '')" name="approximate_sync" value="$(eval str(arg('approximate_sync')).strip())"/>
    <param if="$(eval str(arg('queue_size')).strip() != '')" name="queue_size" value="$(eval str(arg('queue_size')).strip())"/>
    <param if="$(eval str(arg('slop')).strip() != '')" name="slop" value="$(eval str(arg('slop')).strip())"/>
    <param if="$(eval str(arg('image_transport')).strip() != '')" name="image_transport" value="$(eval str(arg('image_transport')).strip())"/>
    <param if="$(eval str(arg('subpixel')).strip() != '')" name="subpixel" value="$(eval str(arg('subpixel')).strip())"/>
    <param if="$(eval str(arg('subpixel_blur')).strip() != '')" name="subpixel_blur" value="$(eval str(arg('subpixel_blur')).strip())"/>
    <param if="$(eval str(arg('flip_test')).strip() != '')" name="flip_test" value="$(eval str(arg('flip_test')).strip())"/>
    <param if="$(eval str(arg('track_timeout')).strip() != '')" name="track_timeout" value="$(eval str(arg('track_timeout')).strip())"/>
    <param if="$(eval str(arg('use_roi')).strip() != '')" name="use_roi" value="$(eval str(arg('use_roi')).strip())"/>
    <param if="$(eval str(arg('sync_check_period')).strip() != '')" name="sync_check_period" value="$(eval str(arg('sync_check_period')).strip())"/>
    <!-- crop feedback: the triangulated root -->
    <remap from="skeleton" to="triangulation/skeleton"/>
  </node>

  <node if="$(arg triangulation)" pkg="nodelet" type="nodelet" name="triangulation"
        output="$(arg output)"
        args="load transfusion_pose/TriangulationNodelet $(arg manager) $(arg bond)">
    <param name="rig" value="$(arg rig)"/>
    <param if="$(eval str(arg('body_id')).strip() != '')" name="body_id" value="$(eval str(arg('body_id')).strip())"/>
    <param if="$(eval str(arg('max_sync_diff')).strip() != '')" name="max_sync_diff" value="$(eval str(arg('max_sync_diff')).strip())"/>
    <param if="$(eval str(arg('max_wait')).strip() != '')" name="max_wait" value="$(eval str(arg('max_wait')).strip())"/>
    <param if="$(eval str(arg('camera_timeout')).strip() != '')" name="camera_timeout" value="$(eval str(arg('camera_timeout')).strip())"/>
    <param if="$(eval str(arg('view_rule')).strip() != '')" name="view_rule" value="$(eval str(arg('view_rule')).strip())"/>
    <param if="$(eval str(arg('intrinsics')).strip() != '')" name="intrinsics" value="$(eval str(arg('intrinsics')).strip())"/>
    <param if="$(eval str(arg('filter')).strip() != '')" name="filter" value="$(eval str(arg('filter')).strip())"/>
    <param if="$(eval str(arg('filter_max_prediction')).strip() != '')" name="filter_max_prediction"
           value="$(eval str(arg('filter_max_prediction')).strip())"/>
  </node>

  <node if="$(arg publish_rig_tf)" pkg="transfusion_pose" type="rig_tf_publisher.py"
        name="rig_tf_publisher" output="$(arg output)">
    <param name="rig" value="$(arg rig)"/>
  </node>

  <node if="$(arg rviz)" pkg="rviz" type="rviz" name="rviz"
        args="-d $(find transfusion_pose)/config/transfusion_pose.rviz"/>
</launch>
