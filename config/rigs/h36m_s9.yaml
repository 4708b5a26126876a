# Human3.6M S9 rig, converted by scripts/convert_h36m_rig.py from h36m_cameras.json.
# Poses: optical frame in the world (world_T_cam), metres; the H36M world has z up.
world_frame: world
cameras:
  - name: cam1
    image_topic: /cam1/image_raw
    camera_info_topic: /cam1/camera_info
    frame_id: cam1_optical_frame
    intrinsics: h36m_s9/cam1.yaml
    pose:
      translation: [2.04445852504166, 4.935117279847931, 1.48122752752863]
      rotation: [-0.15548216519302366, -0.7532095219421879, 0.6199594553496106, 0.15540587532369707]
  - name: cam2
    image_topic: /cam2/image_raw
    camera_info_topic: /cam2/camera_info
    frame_id: cam2_optical_frame
    intrinsics: h36m_s9/cam2.yaml
    pose:
      translation: [1.9909596621548, -5.12381055155997, 1.56880481574437]
      rotation: [-0.763473495951105, -0.14132238291163635, 0.11933968541027701, 0.6187844895878944]
  - name: cam3
    image_topic: /cam3/image_raw
    camera_info_topic: /cam3/camera_info
    frame_id: cam3_optical_frame
    intrinsics: h36m_s9/cam3.yaml
    pose:
      translation: [-1.67099215489414, 5.21198574196124, 1.52838799771705]
      rotation: [-0.1367100448062241, 0.768945442356471, -0.610073861407513, 0.13357826902463654]
  - name: cam4
    image_topic: /cam4/image_raw
    camera_info_topic: /cam4/camera_info
    frame_id: cam4_optical_frame
    intrinsics: h36m_s9/cam4.yaml
    pose:
      translation: [-1.69604347097168, -3.82709988628541, 1.59141272727883]
      rotation: [-0.7823407313379529, 0.14276143750296344, -0.14794870029911025, 0.5879399069050243]
pairs: [[cam1, cam3], [cam2, cam4]]
